"""A yade-fiber network held by LAMMPS on MPI ranks: load, gather, per-fiber affine step, FIRE.

The engine of :mod:`yadefiber.lammps_compress`. Rank 0 holds our :class:`FiberNetwork` (the
record of the state between increments, used for checkpoints and for our contact rule); LAMMPS
holds the same network distributed over the ranks of an MPI communicator and does the work
that scales: the per-fiber affine step, the FIRE relaxation, energies and pressure.

The model is the one of :func:`yadefiber.lammps.export` (its data file and input script are
run as they are, with ``pairStyle='table'`` and ``angleStyle='table'``: see docs/LAMMPS.md for
the two styles and their measured errors).

Positions. LAMMPS stores a position as a wrapped coordinate x in the box and an integer image
flag n, unwrapped u = x + n . h (h the box matrix, columns a, b, c); every rank computes u for
its own atoms with :func:`unwrap`, the same expression on every rank. Not every double u is
fl(x + n . h) for some x in the box (a small negative u would need an x within one ulp of L), so
on loading the driver keeps, per atom, the rounding residual e = u - fl(x + n . h) in a LAMMPS
per-atom property (``fix property/atom d_fiberEx d_fiberEy d_fiberEz``, which travels with its
atom between ranks). fl(fl(x + n . h) + e) = u exactly (e is the difference of two doubles within
a few ulps of each other, exact by Sterbenz's lemma; checked on loading). The residual is
cleared as soon as LAMMPS moves the atoms (affine step, relaxation): from then on LAMMPS's
positions are the state. So a network loaded and gathered back without a step is bitwise the
one loaded.

Affine step. Every rank sums the unwrapped positions of its atoms per molecule (= fiber),
the sums are added over the ranks (MPI_Allreduce, N_F x 3 doubles), centre c_f = sum / n_f, and
every rank moves its atoms of fiber f to u + F c_f - c_f. LAMMPS's unwrapped position is
x + n . h with the box of the moment: ``change_box`` sets the new box without moving the atoms
(x + n . h_new from then on; it remaps them into the new box, which keeps x + n . h_new, and
migrates them), then each atom's x is moved by u + F c_f - c_f - (x + n . h_new), computed
before the box change and carried with its atom through the migration in a per-atom property;
``displace_atoms all move 0 0 0`` remaps the moved atoms into the box (image flags follow)
and migrates them again. (Shifting x alone would move an atom with a non-zero image flag by
n . (h_new - h) more, and change_box wraps atoms in the old box before changing it: fibers
crossing the boundary would be torn.) A fiber split
between ranks, or crossing the periodic boundary, moves as one rigid body.

Relaxation. ``min_style fire`` (LAMMPS's FIRE 2.0) with our FireIntegrator's parameters (dt0,
dt_max = dt0, dt_min = 0.02 dt0, N_delay 5, f_inc 1.1, f_dec 0.5, alpha 0.1, f_alpha 0.99,
initial delay, half step back, dmax 0.1 D) and ``min_modify norm max``: the force criterion is
max_i |F_i| <= tol K / D, our residual (K = K_B, or max(K_S, K_I) when K_B = 0).
"""
import math
import os

import numpy as np

from . import lammps as _export

#: The LAMMPS per-atom property holding the rounding residual of a loaded position.
CORRECTION = ("d_fiberEx", "d_fiberEy", "d_fiberEz")
#: The LAMMPS per-atom property holding an atom's displacement of the affine step.
DISPLACEMENT = ("d_fiberDx", "d_fiberDy", "d_fiberDz")
#: The oldest LAMMPS release with every feature used here: the ``lammps`` Python package with
#: ``lammps.numpy`` (stable release 29 Oct 2020); FIRE 2.0's ``min_modify`` keywords and
#: ``norm max`` came earlier in 2020. Tested only with 29 Sep 2021 update 2 (Debian's 20220106).
MIN_LAMMPS_VERSION = 20201029
#: The ghost cut-off of the exported input script, in units of D (``comm_modify cutoff``).
COMM_CUTOFF = 2.5
#: Our FireIntegrator's defaults as LAMMPS ``min_modify`` keywords (dmax is added in units of D).
FIRE_MODIFY = ("integrator eulerimplicit tmax 1.0 tmin 0.02 delaystep 5 dtgrow 1.1 dtshrink 0.5 alpha0 0.1 "
               "alphashrink 0.99 halfstepback yes initialdelay yes norm max")
_FMT = "%.17g"


class DriverError(RuntimeError):
    """An error every rank knows about (raised on all ranks of the communicator at once)."""

    def __init__(self, message, status=1):
        RuntimeError.__init__(self, message)
        self.status = status


def forceScaleK(params):
    """K of the residual max|F| D / K: K_B, or max(K_S, K_I) when K_B = 0 (our forceResidual)."""
    return params["KB"] if params["KB"] > 0 else max(params["KS"], params["KI"])


def imageBits(imageintBytes):
    """(IMGBITS, IMG2BITS, IMGMASK, IMGMAX) of LAMMPS's packed image flags for its imageint size."""
    if imageintBytes == 4:
        return 10, 20, 1023, 512
    if imageintBytes == 8:
        return 21, 42, 2097151, 1048576
    raise DriverError("LAMMPS reports an imageint of %r bytes; only 4 and 8 are known" % (imageintBytes,))


def decodeImages(packed, bits):
    """(n, 3) int64 image flags from LAMMPS's packed imageint array."""
    b1, b2, mask, imax = bits
    p = np.asarray(packed).astype(np.int64)
    return np.stack([(p & mask) - imax, ((p >> b1) & mask) - imax, (p >> b2) - imax], axis=1)


def unwrap(x, img, h):
    """Unwrapped positions x + n . h (h: 3x3, columns the box vectors), the one expression used
    on every rank, so that gathered positions do not depend on which rank owns an atom."""
    return x + img.astype(np.float64) @ h.T


def boxMatrix(lmp):
    """LAMMPS's box as (lo, h): lo the lower corner, h the 3x3 matrix with columns a, b, c."""
    lo, hi, xy, yz, xz, _, _ = lmp.extract_box()
    h = np.array([[hi[0] - lo[0], xy, xz], [0.0, hi[1] - lo[1], yz], [0.0, 0.0, hi[2] - lo[2]]])
    return np.array(lo, dtype=float), h


class LammpsFibers:
    """The network in LAMMPS on the ranks of ``comm`` (an mpi4py communicator). Collective:
    every method is called by every rank. Rank 0 passes the network (a FiberNetwork), the
    other ranks None.

    net: our network (rank 0 only); workdir: directory for the exported data file, tables, input
        script and LAMMPS's log (rank 0 only, created; on a file system all ranks see);
        tablePoints: points of the Hertz table (yadefiber.lammps.export's default unless given);
        angleTablePoints: points of the bending table (default yadefiber.lammps.ANGLE_TABLE_POINTS).
    """

    def __init__(self, comm, net, workdir, tablePoints=None, angleTablePoints=None, lmpFactory=None):
        self.comm = comm
        self.rank = comm.Get_rank()
        self.size = comm.Get_size()
        self.lmp = None
        self.pristine = True   # LAMMPS has not moved the atoms since they were loaded
        head = None
        if self.rank == 0:
            try:
                kw = {}
                if tablePoints is not None:
                    kw["tablePoints"] = tablePoints
                if angleTablePoints is not None:  # else export's default, ANGLE_TABLE_POINTS
                    kw["angleTablePoints"] = angleTablePoints
                os.makedirs(workdir, exist_ok=True)
                paths = _export.export(net, workdir, pairStyle="table", angleStyle="table", steps=0,
                                       dumpForces=False, **kw)
                with open(paths["input"]) as f:
                    lines = [l for l in f.read().splitlines() if l.strip() and not l.lstrip().startswith("#")]
                head = {"ok": True, "lines": lines, "workdir": os.path.abspath(workdir),
                        "offsets": np.asarray(net.fiberOffsets, dtype=np.int64),
                        "params": {k: float(getattr(net, k)) for k in ("D", "KS", "KB", "KI", "mass")},
                        "numNodes": int(net.numNodes)}
            except (OSError, ValueError) as e:
                head = {"ok": False, "message": "cannot write the LAMMPS input: %s" % e}
        head = comm.bcast(head, root=0)
        if not head["ok"]:
            raise DriverError(head["message"], 2)
        self.offsets = head["offsets"]
        self.sizes = np.diff(self.offsets).astype(np.float64)
        self.numFibers = len(self.offsets) - 1
        self.numNodes = head["numNodes"]
        self.params = head["params"]
        self.workdir = head["workdir"]
        lines = head["lines"]
        if self.size > self.numNodes:
            raise DriverError("%d MPI ranks for a network of %d nodes: at most one rank per node" %
                              (self.size, self.numNodes), 2)

        from lammps import lammps
        log = os.path.join(self.workdir, "log.lammps") if self.rank == 0 else "none"
        self.logPath = os.path.join(self.workdir, "log.lammps")
        factory = lmpFactory or lammps
        # The input script names its files relative to its directory, and LAMMPS checks them on
        # every rank: the work directory must be on a file system that all ranks see.
        self._cwd = os.getcwd()
        try:
            os.chdir(self.workdir)
            ok = True
        except OSError:
            ok = False
        if not self.comm.allreduce(ok, op=_mpiOp("LAND")):
            os.chdir(self._cwd)
            raise DriverError("the LAMMPS work directory %s is not readable on every rank (it must be on a file "
                              "system all ranks share)" % self.workdir, 2)
        try:
            self.lmp = factory(comm=comm, cmdargs=["-log", log, "-screen", "none", "-nocite"])
            self.version = self.lmp.version()
            if self.version < MIN_LAMMPS_VERSION:
                raise DriverError("LAMMPS %d is too old: the driver needs %d or newer" %
                                  (self.version, MIN_LAMMPS_VERSION), 2)
            k = next(i for i, l in enumerate(lines) if l.split()[0] == "read_data")
            self.lmp.commands_list(lines[:k + 1])
            self._checkSplit()
            self.lmp.commands_list(lines[k + 1:])
        finally:
            os.chdir(self._cwd)
        self.bits = imageBits(self.lmp.extract_setting("imageint"))
        L = self.lmp.command
        L("fix fiberCorrection all property/atom %s %s %s ghost no" % CORRECTION)
        L("fix fiberDisplacement all property/atom %s %s %s ghost no" % DISPLACEMENT)
        L("compute fiberP all pressure NULL virial")
        L("thermo_style custom step pe ebond eangle evdwl c_fiberP")
        L("thermo_modify format float %.17g norm no")
        L("thermo 0")
        D = self.params["D"]
        L("min_style fire")
        L("min_modify %s dmax %s" % (FIRE_MODIFY, _FMT % (0.1 * D)))
        L("timestep %s" % (_FMT % _export.defaultTimeStep(net if self.rank == 0 else _Params(self.params))))
        self._setCorrection(None)

    # ---- construction helpers ---------------------------------------------------------------
    def subdomainWidth(self):
        """The narrowest perpendicular width of this rank's sub-domain."""
        _, h = boxMatrix(self.lmp)
        if not self.lmp.extract_setting("triclinic"):
            lo, hi = np.array(self.lmp.extract_global("sublo")), np.array(self.lmp.extract_global("subhi"))
            return float(np.min(hi - lo))
        # a tilted box: the sub-domain is a fraction (in lamda units) of each perpendicular height
        lo, hi = np.array(self.lmp.extract_global("sublo_lambda")), np.array(self.lmp.extract_global("subhi_lambda"))
        a, b, c = h[:, 0], h[:, 1], h[:, 2]
        V = abs(np.linalg.det(h))
        heights = V / np.array([np.linalg.norm(np.cross(b, c)), np.linalg.norm(np.cross(c, a)),
                                np.linalg.norm(np.cross(a, b))])
        return float(np.min((hi - lo) * heights))

    def _checkSplit(self):
        """The processor grid must leave every sub-domain at least the ghost cut-off wide (checked
        again for the densest state by :meth:`checkSplitAt`)."""
        self.minWidth = self.comm.allreduce(self.subdomainWidth(), op=_mpiOp("MIN"))

    def checkSplitAt(self, scale, what):
        """DriverError (status 2) if the sub-domains, scaled by `scale` (the ratio of cell lengths
        at the densest state of the run to now), are narrower than the ghost cut-off."""
        cut = COMM_CUTOFF * self.params["D"]
        w = self.minWidth * scale
        if self.size > 1 and w < cut:
            _, h = boxMatrix(self.lmp)
            L = np.abs(np.diag(h)) * scale
            most = int(np.prod(np.maximum(np.floor(L / cut), 1)))
            raise DriverError("%d MPI ranks split the cell into sub-domains %.3g D wide at %s, narrower than "
                              "the ghost cut-off %.3g D (bonded neighbours must be ghosts); this network can be "
                              "split over at most %d rank%s" % (self.size, w / self.params["D"], what,
                                                                  COMM_CUTOFF, most, "" if most == 1 else "s"), 2)

    def _setCorrection(self, corrections):
        """Set the rounding residuals of this rank's atoms (an (nlocal, 3) array), or zero them."""
        nlocal = self.lmp.extract_setting("nlocal")
        if nlocal == 0:
            return
        for k, name in enumerate(CORRECTION):
            e = self.lmp.numpy.extract_atom(name, nelem=nlocal)
            e[:nlocal] = 0.0 if corrections is None else corrections[:, k]

    # ---- local views --------------------------------------------------------------------------
    def _local(self):
        """(tags, unwrapped positions, velocities, molecule ids) of this rank's atoms."""
        lmp = self.lmp
        n = lmp.extract_setting("nlocal")
        if n == 0:
            z = np.zeros((0, 3))
            return np.zeros(0, np.int64), z, z, np.zeros(0, np.int64)
        tag = np.array(lmp.numpy.extract_atom("id", nelem=n), dtype=np.int64)
        x = np.array(lmp.numpy.extract_atom("x", nelem=n, dim=3))
        v = np.array(lmp.numpy.extract_atom("v", nelem=n, dim=3))
        img = decodeImages(lmp.numpy.extract_atom("image", nelem=n), self.bits)
        mol = np.array(lmp.numpy.extract_atom("molecule", nelem=n), dtype=np.int64)
        _, h = boxMatrix(lmp)
        u = unwrap(x, img, h)
        if self.pristine:
            e = np.stack([lmp.numpy.extract_atom(name, nelem=n) for name in CORRECTION], axis=1)
            u = u + e
        return tag, u, v, mol

    def _gatherRows(self, tag, data):
        """Rank 0: the rows of `data` ((nlocal, k) on every rank) of all ranks, ordered by tag."""
        MPI = _mpi()
        k = data.shape[1]
        counts = self.comm.gather(len(tag), root=0)
        if self.rank == 0:
            counts = np.array(counts)
            tags = np.empty(counts.sum(), np.int64)
            rows = np.empty((counts.sum(), k))
            self.comm.Gatherv(np.ascontiguousarray(tag), [tags, counts, MPI.INT64_T])
            self.comm.Gatherv(np.ascontiguousarray(data), [rows, counts * k, MPI.DOUBLE])
            if len(tags) != self.numNodes or np.any(np.sort(tags) != np.arange(1, self.numNodes + 1)):
                raise DriverError("gathered %d atoms with ids other than 1..%d (atoms lost by LAMMPS?)"
                                  % (len(tags), self.numNodes))
            out = np.empty_like(rows)
            out[tags - 1] = rows
            return out, tags, counts
        self.comm.Gatherv(np.ascontiguousarray(tag), None)
        self.comm.Gatherv(np.ascontiguousarray(data), None)
        return None, None, None

    # ---- collective operations -----------------------------------------------------------------
    def gather(self, forces=False):
        """Rank 0: (pos, vel) of every node as (N, 3) arrays in our node order (unwrapped), plus
        the forces when forces=True (as last computed by LAMMPS); other ranks: None."""
        tag, u, v, _ = self._local()
        cols = [u, v]
        if forces:
            n = self.lmp.extract_setting("nlocal")
            cols.append(np.array(self.lmp.numpy.extract_atom("f", nelem=n, dim=3)) if n else np.zeros((0, 3)))
        rows, _, _ = self._gatherRows(tag, np.hstack(cols) if len(tag) else np.zeros((0, 3 * len(cols))))
        if rows is None:
            return None
        return tuple(rows[:, 3 * k:3 * k + 3] for k in range(len(cols)))

    def owners(self):
        """Rank 0: the rank that owns each node (N ints); other ranks: None (for tests)."""
        tag, _, _, _ = self._local()
        rows, _, _ = self._gatherRows(tag, np.full((len(tag), 1), float(self.rank)))
        return None if rows is None else rows[:, 0].astype(int)

    def images(self):
        """Rank 0: the LAMMPS image flags of each node ((N, 3) ints); other ranks: None."""
        n = self.lmp.extract_setting("nlocal")
        tag = np.array(self.lmp.numpy.extract_atom("id", nelem=n), dtype=np.int64) if n else np.zeros(0, np.int64)
        img = decodeImages(self.lmp.numpy.extract_atom("image", nelem=n), self.bits) if n else np.zeros((0, 3))
        rows, _, _ = self._gatherRows(tag, img.astype(float))
        return None if rows is None else rows.astype(np.int64)

    def loadExact(self, pos):
        """Make the gathered positions bitwise ``pos`` (rank 0: our (N, 3) unwrapped positions;
        others None): store each atom's rounding residual in LAMMPS (see the module doc).
        Returns, on rank 0, the largest |residual| (0 when LAMMPS's own representation is exact)."""
        self.pristine = True
        self._setCorrection(None)
        tag, u, _, _ = self._local()
        rows, tags, counts = self._gatherRows(tag, u)
        send = None
        biggest = None
        if self.rank == 0:
            e = pos - rows
            bad = np.any(rows + e != pos, axis=1)
            if np.any(bad):
                raise DriverError("node %d: its position is not fl(LAMMPS position + residual); cannot load it "
                                  "exactly" % int(np.flatnonzero(bad)[0]))
            send = np.ascontiguousarray(e[tags - 1])
            biggest = float(np.max(np.abs(e))) if len(e) else 0.0
        mine = np.empty((len(tag), 3))
        MPI = _mpi()
        if self.rank == 0:
            self.comm.Scatterv([send, counts * 3, MPI.DOUBLE], mine)
        else:
            self.comm.Scatterv(None, mine)
        self._setCorrection(mine)
        return biggest

    def affineStep(self, F, hNew):
        """Translate every fiber rigidly by F c - c (c its centre of mass, from the unwrapped
        positions summed over all ranks) and set the box to hNew (3x3, upper triangular, columns
        the box vectors, lower corner at the origin). Velocities are zeroed."""
        lmp = self.lmp
        F = np.asarray(F, dtype=float)
        tag, u, _, mol = self._local()
        sums = np.zeros((self.numFibers, 3))
        if len(tag):
            for k in range(3):
                sums[:, k] = np.bincount(mol - 1, weights=u[:, k], minlength=self.numFibers)
        self.comm.Allreduce(_mpi().IN_PLACE, sums, op=_mpiOp("SUM"))
        c = sums / self.sizes[:, None]
        shift = c @ F.T - c
        n = lmp.extract_setting("nlocal")
        if n:
            # LAMMPS's unwrapped position is x + n . h with the box of the moment: after change_box
            # (atoms not moved; remapped into the new box, which keeps x + n . hNew) an atom is at
            # x + n . hNew, so the displacement that puts it at u + shift is
            # u + shift - (x + n . hNew), computed now and carried with the atom through
            # change_box's migration in a per-atom property
            img = decodeImages(lmp.numpy.extract_atom("image", nelem=n), self.bits)
            x = lmp.numpy.extract_atom("x", nelem=n, dim=3)[:n]
            d = (u + shift[mol - 1]) - unwrap(x, img, np.asarray(hNew, dtype=float))
            for k, name in enumerate(DISPLACEMENT):
                lmp.numpy.extract_atom(name, nelem=n)[:n] = d[:, k]
            lmp.numpy.extract_atom("v", nelem=n, dim=3)[:n] = 0.0
        self.pristine = False
        self._setCorrection(None)
        self.setBox(hNew)
        n = lmp.extract_setting("nlocal")
        if n:
            x = lmp.numpy.extract_atom("x", nelem=n, dim=3)
            x[:n] += np.stack([lmp.numpy.extract_atom(name, nelem=n)[:n] for name in DISPLACEMENT], axis=1)
        # a move by zero: displace_atoms remaps the atoms into the box (from any distance; image
        # flags follow) and migrates them to their new ranks
        lmp.command("displace_atoms all move 0 0 0 units box")

    def setBox(self, h):
        """``change_box`` to the box h (columns a, b, c; lower corner at the origin), atoms not
        moved, then remapped into the new box and migrated (by change_box itself)."""
        h = np.asarray(h, dtype=float)
        cmd = "change_box all x final 0 %s y final 0 %s z final 0 %s" % tuple(_FMT % h[k, k] for k in range(3))
        if self.lmp.extract_setting("triclinic"):
            cmd += " xy final %s xz final %s yz final %s" % (_FMT % h[0, 1], _FMT % h[0, 2], _FMT % h[1, 2])
        self.lmp.command(cmd + " units box")

    def box(self):
        """The LAMMPS box matrix (3x3, columns a, b, c)."""
        return boxMatrix(self.lmp)[1]

    def relax(self, tol, steps):
        """FIRE from rest for at most `steps` iterations or until max_i |F_i| D / K <= tol.
        Returns (iterations, residual) with the residual of LAMMPS's forces at the end."""
        lmp = self.lmp
        n = lmp.extract_setting("nlocal")
        if n:
            lmp.numpy.extract_atom("v", nelem=n, dim=3)[:n] = 0.0
        self.pristine = False
        self._setCorrection(None)
        ftol = tol * forceScaleK(self.params) / self.params["D"]
        before = lmp.extract_global("ntimestep")
        lmp.command("minimize 0.0 %s %d %d" % (_FMT % ftol, steps, 2 * steps + 10))
        iters = lmp.extract_global("ntimestep") - before
        return int(iters), self.residual()

    def residual(self):
        """max_i |F_i| D / K of the forces LAMMPS holds (after a run or minimize)."""
        lmp = self.lmp
        n = lmp.extract_setting("nlocal")
        m = 0.0
        if n:
            f = lmp.numpy.extract_atom("f", nelem=n, dim=3)
            m = float(np.max(np.einsum("ij,ij->i", f[:n], f[:n])))
        m = self.comm.allreduce(m, op=_mpiOp("MAX"))
        return math.sqrt(m) * self.params["D"] / forceScaleK(self.params)

    def observe(self):
        """``run 0`` (forces, energies and virial at the current positions) and returns dict
        stretch, bend, contact, total (energy, units of K), pressure (virial only, positive in
        compression) and residual; the same on every rank."""
        lmp = self.lmp
        lmp.command("run 0")
        e = {"stretch": lmp.get_thermo("ebond"), "bend": lmp.get_thermo("eangle"),
             "contact": lmp.get_thermo("evdwl"), "total": lmp.get_thermo("pe")}
        e["pressure"] = lmp.extract_compute("fiberP", 0, 0)
        e["residual"] = self.residual()
        return {k: float(v) for k, v in e.items()}

    def close(self):
        if self.lmp is not None:
            self.lmp.close()
            self.lmp = None


class _Params:
    """The model parameters as attributes (defaultTimeStep on ranks without the network)."""

    def __init__(self, d):
        self.__dict__.update(d)


def _mpi():
    from mpi4py import MPI
    return MPI


def _mpiOp(name):
    return getattr(_mpi(), name)
