"""Export a :class:`FiberNetwork` to LAMMPS (data file + input script) and read LAMMPS output back.

The bead-chain model (Rodney, Fivel & Dendievel, PRL 95, 108004 (2005), Eq. 1) maps onto LAMMPS
``units lj``, ``atom_style molecular`` (one molecule per fiber) as follows::

    stretch  KS/2 (1 - r/D)^2          bond_style harmonic   K = KS/(2 D^2), r0 = D
                                       (LAMMPS: E = K (r - r0)^2)
    bending  KB/2 (theta - pi)^2       angle_style table (default): E and a force column
                                       compensating LAMMPS's sin clamp (below), or
                                       angle_style harmonic  K = KB/2, theta0 = 180
                                       (LAMMPS: E = K (theta - theta0)^2)
    Hertz    KI/2 (1 - r/D)^(5/2)      pair_style python (exact, slow) or pair_style table
             for r < D, every pair     (tabulated, fast; error in docs/LAMMPS.md)
             except consecutive nodes  special_bonds lj 0.0 1.0 1.0: only 1-2 pairs excluded,
                                       1-3 (and 1-4...) pairs of a fiber interact as in our model
    cross-link KX/2 ((r - r0)/D)^2     fix restrain, one `bond i j K K r0 r0` per cross-link,
    (FiberNetwork.crossLink)           K = KX/(2 D^2), r0 its rest length (LAMMPS: E = K (r - r0)^2),
                                       in <name>.crosslinks (included by the script); energy in pe
                                       (fix_modify energy yes) and printed as FIBER_CROSSLINK_ENERGY

Cross-links are restraints, not LAMMPS bonds: a bond would make its two nodes 1-2 neighbours,
whose Hertz term special_bonds lj 0 then drops, while our model keeps the Hertz repulsion between
cross-linked nodes (their rest length is below D: at creation the bond carries no force and the
contact's repulsion stays as it was); and a harmonic bond type has one r0, where every cross-link
has its own. The restraint is the same harmonic spring on the minimum-image distance.

Usage::

    import yadefiber, yadefiber.lammps
    net = yadefiber.FiberNetwork.random(100, 20, 0.2)
    paths = yadefiber.lammps.export(net, "lmp_run")   # then: cd lmp_run && lmp -in in.fiber

Restrictions and traps (details and measured errors in docs/LAMMPS.md):

- LAMMPS's ``angle_style harmonic`` (and ``table``) compute the exact energy, but divide the
  angular force by sin(theta) clamped below at 1e-3: for a triple within about 1e-3 rad of straight
  the bending force is too small by the factor sin(pi - theta)/1e-3 (at straight both are zero).
  Relaxed fibers are nearly straight, so this matters. ``angleStyle='table'`` (the default) writes a
  table whose force column is pre-multiplied by 1e-3/sin(theta) inside that range, which undoes the clamp up to
  the table's interpolation error (measured: exact harmonic export off by 2.8 % of the largest
  force on a FIRE-relaxed dense network; angle table with 180001 points: 1.7e-12 there, and up to
  6e-6 K_B/D on relaxed networks whose triples sit near the kink: hence ANGLE_TABLE_POINTS).
- ``pairStyle='python'`` needs LAMMPS built with the PYTHON package; it is exact but each pair
  goes through the Python interpreter (use it for checks). ``pairStyle='table'`` (default) is a
  ``linear`` table uniform in r^2 from ``tableInner`` to D; a pair closer than ``tableInner``
  stops LAMMPS with "Pair distance < table inner cutoff". Measured force error (max |dF| / max
  |F| over r in 0.05..0.999 D): 1.3e-4 at 10001 points, 2.3e-7 at 200001 (default).
- Two coincident nodes (r = 0) have a finite repulsion along +x in our model; in LAMMPS the force
  is undefined there.
- The cell must be orthorhombic or upper triangular (LAMMPS's restricted triclinic: a along x,
  b in the xy plane); tilts are reduced into [-L/2, L/2] by lattice vectors. Clamped nodes and
  external loads are not exported (ValueError).
- Bonded neighbours must be within the ghost cut-off on an MPI domain boundary: the script sets
  ``comm_modify cutoff`` to ``commCutoff`` (default 2.5 D), enough for bonds stretched by 100 %.
"""
import math
import os
import re

import numpy as np

__all__ = ["export", "writeDataFile", "writeCrossLinks", "hertzTable", "angleTable", "readDump", "readEnergies",
           "HERTZ_MODULE", "LAMMPS_SIN_CLAMP", "CROSSLINK_FIX"]

# LAMMPS's angle styles (harmonic, table) clamp sin(theta) from below at this value in the force.
LAMMPS_SIN_CLAMP = 1e-3
HERTZ_MODULE = "yadefiber_hertz"
#: The ID of the fix restrain that holds the cross-links in an exported script.
CROSSLINK_FIX = "crosslinks"
_FMT = "%.17g"

# The pair_style python module written next to the input script. It derives from nothing so that
# it needs no `lammps` Python package; LAMMPS calls map_coeff, check_units, compute_force (which
# returns -dE/dr / r, like fpair in LAMMPS) and compute_energy.
_HERTZ_PY = '''"""Hertz repulsion E = KI/2 (1 - r/D)^(5/2), r < D, for LAMMPS pair_style python.
Written by yadefiber.lammps.export; see docs/LAMMPS.md."""
import math

KI = %(KI)r
D = %(D)r


class Hertz(object):
    def __init__(self):
        self.units = "lj"
        self.pmap = dict()

    def map_coeff(self, name, ltype):
        self.pmap[ltype] = name

    def check_units(self, units):
        if units != self.units:
            raise Exception("Hertz pair potential needs units lj, got %%s" %% units)

    def compute_force(self, rsq, itype, jtype):
        r = math.sqrt(rsq)
        if r >= D:
            return 0.0
        return 1.25 * KI / D * (1.0 - r / D) ** 1.5 / r

    def compute_energy(self, rsq, itype, jtype):
        r = math.sqrt(rsq)
        if r >= D:
            return 0.0
        return 0.5 * KI * (1.0 - r / D) ** 2.5
'''


def _lammpsBox(net):
    """(h, tilts) with h the restricted-triclinic cell (columns a, b, c) with tilts reduced into
    [-L/2, L/2] (same lattice), tilts = (xy, xz, yz) or None if the cell is orthorhombic."""
    h = np.array(net.hSize, dtype=float).reshape(3, 3)
    scale = np.max(np.abs(np.diag(h)))
    if abs(h[1, 0]) > 1e-14 * scale or abs(h[2, 0]) > 1e-14 * scale or abs(h[2, 1]) > 1e-14 * scale:
        raise ValueError("lammps.export: hSize must be upper triangular (LAMMPS restricted triclinic: "
                         "a along x, b in the xy plane); got hSize=%s" % h.tolist())
    h[1, 0] = h[2, 0] = h[2, 1] = 0.0
    # reduce tilts: c -= k b (yz), then c -= k a (xz), b -= k a (xy); same lattice, so unwrapped
    # positions stay valid and only the image flags change
    h[:, 2] -= round(h[1, 2] / h[1, 1]) * h[:, 1]
    h[:, 2] -= round(h[0, 2] / h[0, 0]) * h[:, 0]
    h[:, 1] -= round(h[0, 1] / h[0, 0]) * h[:, 0]
    tilts = (h[0, 1], h[0, 2], h[1, 2])
    if all(t == 0.0 for t in tilts):
        tilts = None
    return h, tilts


def writeDataFile(net, path):
    """Write the LAMMPS data file (atom_style molecular): box, masses, atoms with image flags
    (positions wrapped into the box; wrapped + image . cell = our unwrapped position up to
    round-off), velocities if any is non-zero, bonds i-(i+1) and angles (i-1, i, i+1) of every
    fiber. Returns the counts."""
    pos = np.asarray(net.pos, dtype=float)
    offs = np.asarray(net.fiberOffsets, dtype=np.int64)
    n = len(pos)
    h, tilts = _lammpsBox(net)
    s = np.linalg.solve(h, pos.T).T          # fractional coordinates
    img = np.floor(s).astype(np.int64)
    wrapped = pos - img @ h.T
    bonds, angles, mol = [], [], np.empty(n, dtype=np.int64)
    for f in range(len(offs) - 1):
        a, b = int(offs[f]), int(offs[f + 1])
        mol[a:b] = f + 1
        bonds.extend((i, i + 1) for i in range(a, b - 1))
        angles.extend((i - 1, i, i + 1) for i in range(a + 1, b - 1))
    with open(path, "w") as out:
        out.write("LAMMPS data file written by yadefiber.lammps.export: %d fibers, D=%r KS=%r KB=%r KI=%r\n\n"
                  % (len(offs) - 1, net.D, net.KS, net.KB, net.KI))
        out.write("%d atoms\n%d bonds\n%d angles\n\n1 atom types\n1 bond types\n1 angle types\n\n"
                  % (n, len(bonds), len(angles)))
        out.write((_FMT + " " + _FMT + " xlo xhi\n") % (0.0, h[0, 0]))
        out.write((_FMT + " " + _FMT + " ylo yhi\n") % (0.0, h[1, 1]))
        out.write((_FMT + " " + _FMT + " zlo zhi\n") % (0.0, h[2, 2]))
        if tilts is not None:
            out.write((" ".join([_FMT] * 3) + " xy xz yz\n") % tilts)
        out.write("\nMasses\n\n1 %s\n\nAtoms # molecular\n\n" % (_FMT % net.mass))
        line = "%d %d 1 " + " ".join([_FMT] * 3) + " %d %d %d\n"
        for i in range(n):
            out.write(line % ((i + 1, mol[i]) + tuple(wrapped[i]) + tuple(img[i])))
        if bonds:
            out.write("\nBonds\n\n")
            for k, (i, j) in enumerate(bonds):
                out.write("%d 1 %d %d\n" % (k + 1, i + 1, j + 1))
        vel = np.asarray(net.vel, dtype=float)
        if np.any(vel != 0.0):
            out.write("\nVelocities\n\n")
            vline = "%d " + " ".join([_FMT] * 3) + "\n"
            for i in range(n):
                out.write(vline % ((i + 1,) + tuple(vel[i])))
        if angles:
            out.write("\nAngles\n\n")
            for k, (i, j, l) in enumerate(angles):
                out.write("%d 1 %d %d %d\n" % (k + 1, i + 1, j + 1, l + 1))
    return {"atoms": n, "bonds": len(bonds), "angles": len(angles)}


def writeCrossLinks(net, path):
    """Write the cross-links of ``net`` as one LAMMPS ``fix restrain`` command (ID CROSSLINK_FIX),
    one ``bond i j K K r0 r0`` per cross-link (atom ids from 1; Kstart = Kstop = K = KX/(2 D^2),
    r0start = r0stop = r0 its rest length, written twice as LAMMPS 2021 requires; the restraint's
    energy is E = K (r - r0)^2 = KX/2 ((r - r0)/D)^2), a continued line per bond. Returns the number of cross-links."""
    pairs = np.asarray(net.crossLinks, dtype=np.int64).reshape(-1, 2)
    rest = np.asarray(net.crossLinkRestLengths, dtype=float)
    K = float(net.KX) / (2.0 * float(net.D) ** 2)
    with open(path, "w") as out:
        out.write("# cross-links KX/2 ((r - r0)/D)^2 = K (r - r0)^2, K = KX/(2 D^2): KX=%r D=%r; "
                  "from yadefiber.lammps\n" % (float(net.KX), float(net.D)))
        out.write("fix %s all restrain" % CROSSLINK_FIX)
        for (i, j), r0 in zip(pairs, rest):
            out.write((" &\n  bond %d %d " + " ".join([_FMT] * 4)) % (i + 1, j + 1, K, K, r0, r0))
        out.write("\nfix_modify %s energy yes\n" % CROSSLINK_FIX)
    return len(pairs)


def hertzTable(path, D, KI, points, inner):
    """Write the pair_style table file (keyword HERTZ) for E = KI/2 (1 - r/D)^(5/2), points
    uniform in r^2 from inner to D (LAMMPS's internal grid, so its spline re-sampling is the
    identity when `pair_style table linear` uses the same number of points)."""
    rsq = np.linspace(inner ** 2, D ** 2, points)
    r = np.sqrt(rsq)
    r[-1] = D
    x = np.clip(1.0 - r / D, 0.0, None)
    e = 0.5 * KI * x ** 2.5
    f = 1.25 * KI / D * x ** 1.5
    with open(path, "w") as out:
        out.write("# Hertz E = KI/2 (1 - r/D)^(5/2), KI=%r D=%r, from yadefiber.lammps\n\n" % (KI, D))
        out.write("HERTZ\nN %d RSQ %s %s\n\n" % (points, _FMT % inner, _FMT % D))
        for k in range(points):
            out.write(("%d " + " ".join([_FMT] * 3) + "\n") % (k + 1, r[k], e[k], f[k]))


def angleTable(path, KB, points):
    """Write the angle_style table file (keyword BEND) for E = KB/2 (theta - pi)^2, with the force
    column -dE/dtheta multiplied by max(sin theta, c)/sin theta (c = LAMMPS_SIN_CLAMP): LAMMPS
    divides the tabulated force by max(sin theta, c), so the applied force is the exact one up to
    the linear interpolation error of the table. Angles in degrees; the force column is in energy
    per degree (LAMMPS multiplies it by 180/pi; measured: a per-radian column gives forces 57.3x
    too large)."""
    deg = np.linspace(0.0, 180.0, points)
    th = np.radians(deg)
    th[-1] = math.pi
    e = 0.5 * KB * (th - math.pi) ** 2
    dth = math.pi - th                       # >= 0; -dE/dtheta = KB dth
    sinDth = np.sin(dth)                     # = sin(theta), computed where it is accurate
    f = KB * dth
    # near straight: f c / sin(theta) = KB c dth / sin(dth), smooth, KB c at theta = pi.
    # (Near theta = 0, a fully folded triple, the clamp is left as LAMMPS has it.)
    near = (sinDth < LAMMPS_SIN_CLAMP) & (th > math.pi / 2)
    ratio = np.ones_like(dth)
    ratio[near] = LAMMPS_SIN_CLAMP * np.where(dth[near] > 0, dth[near] / np.where(dth[near] > 0, sinDth[near], 1.0), 1.0)
    f = np.where(near, KB * ratio, f)
    f *= math.pi / 180.0                     # LAMMPS reads this column as -dE/dtheta per degree
    with open(path, "w") as out:
        out.write("# Bending E = KB/2 (theta - pi)^2, KB=%r, force column compensates LAMMPS's clamp "
                  "of sin(theta) at %g; from yadefiber.lammps\n\n" % (KB, LAMMPS_SIN_CLAMP))
        out.write("BEND\nN %d EQ 180.0\n\n" % points)
        for k in range(points):
            out.write(("%d " + " ".join([_FMT] * 3) + "\n") % (k + 1, deg[k], e[k], f[k]))


def defaultTimeStep(net, dtFactor=0.16):
    """Our QuenchedVerletIntegrator's dt = sqrt(dtFactor m D^2 / max(KB, KS/4, KI/4))."""
    kEff = max(net.KB, net.KS / 4.0, net.KI / 4.0)
    return math.sqrt(dtFactor * net.mass * net.D ** 2 / kEff)


#: Points of the bending table. The table's force column compensates LAMMPS's clamp of
#: sin(theta) at 1e-3 and has a kink there (slope K_B above, ~0 below); linear interpolation over
#: the interval that straddles the kink is off by up to ~K_B h / 4 (h the spacing), which for
#: 180001 points is 4e-6 K_B / D on a triple 1e-3 rad from straight: measured
#: 6.0e-6 K_B / D on a relaxed alpha = 20 network at tol 1e-5, the size of the tolerance itself.
#: With 238762 points a grid point lies within 6e-7 spacings of the kink (238761 asin(1e-3)/pi
#: = 75.9999994...): measured 1.4e-11 (360001 points, no grid point there: 3.5e-6).
ANGLE_TABLE_POINTS = 238762


def export(net, directory, pairStyle="table", angleStyle="table", tablePoints=200001,
           tableInner=None, angleTablePoints=ANGLE_TABLE_POINTS, steps=0, timestep=None, thermoEvery=None,
           dumpForces=True, commCutoff=None, name="fiber"):
    """export(net, directory, pairStyle='table', angleStyle='table', ...) -> dict of paths.

    Writes ``<name>.data`` (atom_style molecular, one molecule per fiber, image flags) and
    ``in.<name>`` (units lj, bond harmonic K = KS/(2 D^2) r0 = D, the bending angle term, Hertz pair term, special_bonds lj 0 1 1 so only consecutive nodes are excluded)
    into `directory` (created), plus the pair/angle table or the pair_style python module.
    Run it with ``cd directory && lmp -in in.<name>`` (or ``mpirun -np P lmp -in in.<name>``).

    pairStyle: 'table' (default; linear, uniform in r^2, `tablePoints` points from `tableInner`,
        default 0.02 D, to D) or 'python' (exact, slow; needs LAMMPS's PYTHON package; the run
        directory must be the working directory or on PYTHONPATH).
    angleStyle: 'table' (default; `angleTablePoints` points over 0..180 degrees, force column
        compensating LAMMPS's clamp of sin(theta)) or 'harmonic' (angle harmonic K = KB/2,
        theta0 = 180: exact energy, but LAMMPS clamps sin(theta) >= 1e-3 in the force, so a triple
        within ~1e-3 rad of straight gets too small a bending force: on a slightly relaxed network
        of 40 fibers, alpha = 10, rho = 0.5, the force error reaches 0.003-2.5 of the largest
        force, against 1e-9-1e-7 with 'table'; docs/LAMMPS.md).
    steps: 0 = ``run 0`` (energies and forces of this configuration); > 0 adds ``fix nve`` (plain
        velocity Verlet, no quench) with `timestep` (default: our QuenchedVerletIntegrator's dt).
    The script prints one line ``FIBER_ENERGY pe ebond eangle evdwl`` (full precision) at the end
    and, if dumpForces, dumps ``id fx fy fz`` to ``<name>.forces`` (%.17g) at the last step; read
    them with readEnergies(logText) and readDump(path). Velocities are exported too.
    Cross-links (net.numCrossLinks > 0) go to ``<name>.crosslinks`` as a fix restrain
    (writeCrossLinks), included after the pair style; their energy is part of pe and printed as
    ``FIBER_CROSSLINK_ENERGY e`` (readEnergies: 'ecrosslink').
    """
    if len(net.fixedNodes) or len(net.externalForces):
        raise ValueError("lammps.export: clamped nodes (fixedNodes) and external loads (externalForces) "
                         "are not exported; clear them first")
    if pairStyle not in ("table", "python"):
        raise ValueError("lammps.export: pairStyle must be 'table' or 'python', got %r" % (pairStyle,))
    if angleStyle not in ("harmonic", "table"):
        raise ValueError("lammps.export: angleStyle must be 'harmonic' or 'table', got %r" % (angleStyle,))
    if steps < 0:
        raise ValueError("lammps.export: steps must be >= 0, got %r" % (steps,))
    D = float(net.D)
    tableInner = 0.02 * D if tableInner is None else float(tableInner)
    if not 0 < tableInner < D:
        raise ValueError("lammps.export: tableInner must be in (0, D), got %r" % (tableInner,))
    commCutoff = 2.5 * D if commCutoff is None else float(commCutoff)
    os.makedirs(directory, exist_ok=True)
    paths = {"data": os.path.join(directory, name + ".data"), "input": os.path.join(directory, "in." + name)}
    counts = writeDataFile(net, paths["data"])

    L = []
    L.append("# yade-fiber bead-chain network (Rodney et al. PRL 95, 108004 (2005), Eq. 1)")
    L.append("# written by yadefiber.lammps.export; see docs/LAMMPS.md. Energies in units of K, lengths D.")
    L.append("units lj\natom_style molecular\nboundary p p p\natom_modify map array sort 0 0.0")
    L.append("read_data %s.data" % name)
    L.append("# stretch KS/2 (1-r/D)^2 = K (r-r0)^2 with K = KS/(2 D^2), r0 = D")
    L.append("bond_style harmonic\nbond_coeff 1 %s %s" % (_FMT % (net.KS / (2 * D * D)), _FMT % D))
    L.append("# bending KB/2 (theta-pi)^2 = K (theta-theta0)^2 with K = KB/2, theta0 = 180")
    if angleStyle == "harmonic":
        L.append("# NOTE: angle harmonic clamps sin(theta) >= 1e-3 in its force (too small within ~1e-3 rad of straight)")
        L.append("angle_style harmonic\nangle_coeff 1 %s 180.0" % (_FMT % (net.KB / 2)))
    else:
        paths["angleTable"] = os.path.join(directory, name + "_bend.table")
        angleTable(paths["angleTable"], net.KB, angleTablePoints)
        L.append("# tabulated, force column compensating the sin(theta) >= 1e-3 clamp")
        L.append("angle_style table linear %d\nangle_coeff 1 %s_bend.table BEND" % (angleTablePoints, name))
    L.append("# Hertz KI/2 (1-r/D)^(5/2) for r < D on every pair except consecutive nodes (1-2)")
    if pairStyle == "python":
        paths["pairModule"] = os.path.join(directory, HERTZ_MODULE + ".py")
        with open(paths["pairModule"], "w") as out:
            out.write(_HERTZ_PY % {"KI": float(net.KI), "D": D})
        L.append("pair_style python %s\npair_coeff * * %s.Hertz fiber" % (_FMT % D, HERTZ_MODULE))
    else:
        paths["pairTable"] = os.path.join(directory, name + "_hertz.table")
        hertzTable(paths["pairTable"], D, net.KI, tablePoints, tableInner)
        L.append("pair_style table linear %d\npair_coeff 1 1 %s_hertz.table HERTZ %s"
                 % (tablePoints, name, _FMT % D))
    L.append("special_bonds lj 0.0 1.0 1.0")
    if net.numCrossLinks:
        paths["crossLinks"] = os.path.join(directory, name + ".crosslinks")
        counts["crossLinks"] = writeCrossLinks(net, paths["crossLinks"])
        L.append("# cross-links KX/2 ((r-r0)/D)^2 = K (r-r0)^2, K = KX/(2 D^2): restraints, not bonds (their")
        L.append("# nodes keep their Hertz term, which special_bonds would drop between bonded atoms)")
        L.append("include %s.crosslinks" % name)
    L.append("neighbor %s bin\nneigh_modify delay 0 every 1 check yes" % (_FMT % float(net.skin)))
    L.append("comm_modify cutoff %s" % (_FMT % commCutoff))
    L.append("thermo_style custom step pe ebond eangle evdwl\nthermo_modify format float %.17g norm no")
    if thermoEvery is not None:
        L.append("thermo %d" % thermoEvery)
    if dumpForces:
        paths["forces"] = os.path.join(directory, name + ".forces")
        L.append("dump forces all custom %d %s.forces id fx fy fz" % (max(steps, 1), name))
        L.append("dump_modify forces sort id format float %.17g")
    if steps > 0:
        dt = defaultTimeStep(net) if timestep is None else float(timestep)
        L.append("fix integrate all nve\ntimestep %s" % (_FMT % dt))
    L.append("run %d" % steps)
    L.append('print "FIBER_ENERGY $(pe:%.17g) $(ebond:%.17g) $(eangle:%.17g) $(evdwl:%.17g)"')
    if net.numCrossLinks:
        L.append('print "FIBER_CROSSLINK_ENERGY $(f_%s:%%.17g)"' % CROSSLINK_FIX)
    with open(paths["input"], "w") as out:
        out.write("\n".join(L) + "\n")
    paths.update(counts)
    return paths


def readDump(path):
    """Last frame of a `dump custom` text file -> dict column name -> numpy array, rows sorted by
    id (columns 'id', 'fx', ...)."""
    with open(path) as f:
        lines = f.read().splitlines()
    starts = [k for k, l in enumerate(lines) if l.startswith("ITEM: TIMESTEP")]
    if not starts:
        raise ValueError("readDump: %s has no ITEM: TIMESTEP" % path)
    frame = lines[starts[-1]:]
    nAtoms = int(frame[frame.index("ITEM: NUMBER OF ATOMS") + 1])
    k = next(k for k, l in enumerate(frame) if l.startswith("ITEM: ATOMS"))
    cols = frame[k].split()[2:]
    data = np.array([[float(x) for x in l.split()] for l in frame[k + 1:k + 1 + nAtoms]])
    order = np.argsort(data[:, cols.index("id")]) if "id" in cols else np.arange(nAtoms)
    data = data[order]
    out = {c: data[:, j] for j, c in enumerate(cols)}
    if "id" in out:
        out["id"] = out["id"].astype(np.int64)
    return out


def readEnergies(logText):
    """The FIBER_ENERGY line of an exported script's output -> dict pe, ebond, eangle, evdwl
    (units of K), i.e. total, stretch, bend, contact; with cross-links also ecrosslink (the
    FIBER_CROSSLINK_ENERGY line)."""
    m = re.findall(r"^FIBER_ENERGY (\S+) (\S+) (\S+) (\S+)\s*$", logText, re.M)
    if not m:
        raise ValueError("readEnergies: no FIBER_ENERGY line in the LAMMPS output")
    out = dict(zip(("pe", "ebond", "eangle", "evdwl"), (float(x) for x in m[-1])))
    x = re.findall(r"^FIBER_CROSSLINK_ENERGY (\S+)\s*$", logText, re.M)
    if x:
        out["ecrosslink"] = float(x[-1])
    return out


def readLoopTime(logText):
    """(loop seconds, procs, steps, atoms) of the last 'Loop time of T on P procs for S steps with
    A atoms' line of a LAMMPS log."""
    m = re.findall(r"Loop time of (\S+) on (\d+) procs for (\d+) steps with (\d+) atoms", logText)
    if not m:
        raise ValueError("readLoopTime: no 'Loop time' line in the LAMMPS output")
    t, p, s, a = m[-1]
    return float(t), int(p), int(s), int(a)
