"""The compression protocol of scripts/compress.py on LAMMPS, over MPI.

Run:  mpirun -np N /usr/bin/python3 -m yadefiber.lammps_compress [options]

The same protocol as ``scripts/compress.py --relax fire``: N_F straight fibers of alpha nodes
placed at random (FiberNetwork.random) or a checkpoint of ours (--from-checkpoint); the cell
shrinks along ``yadefiber.compress.densitySchedule(rho0, rho1, increment)``; at every increment
each fiber is translated rigidly with its centre of mass on the affine map, and the network is
relaxed from rest by LAMMPS's FIRE to max_i |F_i| D / K_B <= tol, the budget of --steps
iterations spent in two halves (contacts_mid after the first; the second half restarts
FIRE). LAMMPS holds the network on all ranks (yadefiber._lammps_mpi) and computes the energy
split and the pressure; rank 0 gathers the positions and counts contacts with our rule
(FiberNetwork.contacts, the same definitions as yadefiber.compress.contactDefinitions).

Writes, like scripts/compress.py, OUT/compress.csv (yadefiber.compress.CSV_COLUMNS + phase;
contacts_change is empty, there is no trace), OUT/summary.json (the transition by
yadefiber.compress.detectTransition) and OUT/checkpoint.npz (yadefiber.compress.saveCheckpoint,
after the start and after every increment; read it with loadCheckpoint, or continue it on
either code). LAMMPS's files and log go to OUT/lammps/.

Bad input (an unknown or invalid option, a checkpoint of another format or model, more ranks
than the network can be split over) is reported in one line on rank 0 and every rank exits
with status 2; an error during the run, status 1.
"""
import argparse
import json
import math
import os
import sys
import time

import numpy as np

PROG = "yadefiber.lammps_compress"
# Our scripts/compress.py's defaults, for the options both have.
DEFAULTS = dict(alpha=20, fibers=400, seed=1, rho0=0.12, rho1=0.4, increment=0.03, tol=1e-5, steps=100000,
                KS=1.0, KB=1.0, KI=1.0, effectiveDiameter=0.996, stabilityTol=0.02, retain=0.9,
                out="out/lammps_compress")
#: Options that describe the network: with --from-checkpoint they come from the checkpoint and
#: may only be given with the checkpoint's values.
MODEL_OPTIONS = ("alpha", "fibers", "seed", "rho0", "KS", "KB", "KI")


class UsageError(ValueError):
    """A command-line parameter or input file is invalid (the message names it)."""


class _Parser(argparse.ArgumentParser):
    """argparse, raising UsageError instead of exiting, and printing (--help) on rank 0 only."""
    silent = False

    def error(self, message):
        raise UsageError(message)

    def _print_message(self, message, file=None):
        if not self.silent:
            argparse.ArgumentParser._print_message(self, message, file)

    def exit(self, status=0, message=None):
        raise _Exit(status, message)


class _Exit(Exception):
    def __init__(self, status, message):
        Exception.__init__(self, message)
        self.status, self.message = status, message


def parseArgs(argv, silent=False):
    """The command line as a namespace; options not given are None (defaults: DEFAULTS).
    silent: print nothing (--help) on this rank."""
    p = _Parser(prog="mpirun -np N python3 -m " + PROG, description=__doc__.split("\n\n")[0])
    d = DEFAULTS
    p.add_argument("--alpha", type=int, help="aspect ratio = nodes per fiber (integer >= 2) [%d]" % d["alpha"])
    p.add_argument("--fibers", type=int, help="number of fibers N_F (>= 1) [%d]" % d["fibers"])
    p.add_argument("--seed", type=int, help="random seed of the initial network (>= 0) [%d]" % d["seed"])
    p.add_argument("--rho0", type=float, help="initial relative density, in (0, 1) [%g]; with --from-checkpoint "
                                              "the checkpoint's density" % d["rho0"])
    p.add_argument("--rho1", type=float, help="final relative density, in (0, 1), > rho0 [%g]" % d["rho1"])
    p.add_argument("--increment", type=float, help="relative density increment per step, in (0, 1) [%g]"
                   % d["increment"])
    p.add_argument("--tol", type=float, help="residual max|F| D/K_B ending an increment's FIRE relaxation (> 0) "
                                             "[%g]" % d["tol"])
    p.add_argument("--steps", type=int, help="FIRE iteration budget per increment (>= 2) [%d]" % d["steps"])
    p.add_argument("--KS", type=float, help="stretch stiffness (>= 0) [%g]" % d["KS"])
    p.add_argument("--KB", type=float, help="bending stiffness (>= 0) [%g]" % d["KB"])
    p.add_argument("--KI", type=float, help="Hertz interaction stiffness (>= 0) [%g]" % d["KI"])
    p.add_argument("--effective-diameter", dest="effectiveDiameter", type=float,
                   help="contact distance in units of D, in (0, 1] [%g]" % d["effectiveDiameter"])
    p.add_argument("--stability-tol", dest="stabilityTol", type=float,
                   help="as scripts/compress.py: an unconverged increment is 'stable' when its contacts per fiber "
                        "changed by at most this fraction between the middle and the end of its budget [%g]"
                        % d["stabilityTol"])
    p.add_argument("--stability-retain", dest="retain", type=float,
                   help="as scripts/compress.py: 'stable' needs z >= this fraction of contacts_start [%g]"
                        % d["retain"])
    p.add_argument("--no-overlap", dest="overlap", action="store_false", default=True,
                   help="start from a non-overlapping random sequential addition (as scripts/compress.py)")
    p.add_argument("--from-checkpoint", dest="fromCheckpoint", metavar="PATH",
                   help="start from this checkpoint of ours (yadefiber.compress.saveCheckpoint) instead of a "
                        "random network; its record (rows) is continued")
    p.add_argument("--stop-after", dest="stopAfter", type=int, default=None,
                   help="stop after this many increments of the schedule (0: load the network, write the "
                        "checkpoint and stop) [all]")
    p.add_argument("--table-points", dest="tablePoints", type=int, default=None,
                   help="points of the Hertz pair table [yadefiber.lammps.export's default]")
    p.add_argument("--angle-table-points", dest="angleTablePoints", type=int, default=None,
                   help="points of the bending angle table [238762: a grid point at the kink of the "
                        "compensated force column, see yadefiber.lammps.ANGLE_TABLE_POINTS]")
    p.add_argument("--threads", type=int, default=1, help="OpenMP threads of rank 0's contact count [1]")
    p.add_argument("--out", help="output directory [%s]" % d["out"])
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.silent = silent
    return p.parse_args(argv)


def _need(ok, name, value, allowed):
    if not ok:
        raise UsageError("invalid --%s = %r: %s" % (name, value, allowed))


def validate(a):
    """Check the options (UsageError naming the first bad one); fill the defaults, except the
    model options when starting from a checkpoint (they are then checked against it)."""
    fin = lambda v: isinstance(v, (int, float)) and math.isfinite(v)  # noqa: E731
    for k, v in DEFAULTS.items():
        if getattr(a, k) is None and not (a.fromCheckpoint and k in MODEL_OPTIONS):
            setattr(a, k, v)
    if a.alpha is not None:
        _need(a.alpha >= 2, "alpha", a.alpha, "must be an integer >= 2")
    if a.fibers is not None:
        _need(a.fibers >= 1, "fibers", a.fibers, "must be an integer >= 1")
    if a.seed is not None:
        _need(a.seed >= 0, "seed", a.seed, "must be an integer >= 0")
    if a.rho0 is not None:
        _need(fin(a.rho0) and 0 < a.rho0 < 1, "rho0", a.rho0, "must be in (0, 1)")
    _need(fin(a.rho1) and 0 < a.rho1 < 1, "rho1", a.rho1, "must be in (0, 1)")
    if a.rho0 is not None:
        _need(a.rho0 < a.rho1, "rho1", a.rho1, "must be > rho0 = %r for a compression" % a.rho0)
    _need(fin(a.increment) and 0 < a.increment < 1, "increment", a.increment, "must be in (0, 1)")
    _need(fin(a.tol) and a.tol > 0, "tol", a.tol, "must be finite and > 0 (FIRE's force tolerance)")
    _need(a.steps >= 2, "steps", a.steps, "must be an integer >= 2")
    for k in ("KS", "KB", "KI"):
        v = getattr(a, k)
        if v is not None:
            _need(fin(v) and v >= 0, k, v, "must be finite and >= 0")
    if None not in (a.KS, a.KB, a.KI):
        _need(a.KS > 0 or a.KB > 0 or a.KI > 0, "KB", a.KB, "at least one of KS, KB, KI must be > 0")
    _need(fin(a.effectiveDiameter) and 0 < a.effectiveDiameter <= 1, "effective-diameter", a.effectiveDiameter,
          "must be in (0, 1] (units of D)")
    _need(fin(a.stabilityTol) and 0 <= a.stabilityTol < 1, "stability-tol", a.stabilityTol, "must be in [0, 1)")
    _need(fin(a.retain) and 0 <= a.retain <= 1, "stability-retain", a.retain, "must be in [0, 1]")
    _need(a.stopAfter is None or a.stopAfter >= 0, "stop-after", a.stopAfter, "must be an integer >= 0")
    _need(a.tablePoints is None or a.tablePoints >= 2, "table-points", a.tablePoints, "must be an integer >= 2")
    _need(a.angleTablePoints is None or a.angleTablePoints >= 2, "angle-table-points", a.angleTablePoints,
          "must be an integer >= 2")
    _need(a.threads >= 1, "threads", a.threads, "must be an integer >= 1")
    if a.fromCheckpoint is not None:
        _need(os.path.isfile(a.fromCheckpoint), "from-checkpoint", a.fromCheckpoint, "no such file")


def networkFromCheckpoint(a):
    """(net, state) of --from-checkpoint, checked against the options that describe the model
    (UsageError) and against what the LAMMPS model can express."""
    from . import compress as C
    try:
        net, state = C.loadCheckpoint(a.fromCheckpoint)
    except C.CheckpointError as e:
        raise UsageError("invalid --from-checkpoint = %r: %s" % (a.fromCheckpoint, e)) from None
    if state.get("partial"):
        raise UsageError("invalid --from-checkpoint = %r: it holds an increment in progress (a traced quench run); "
                         "finish it with scripts/compress.py --resume first" % a.fromCheckpoint)
    if len(net.fixedNodes) or len(net.externalForces):
        raise UsageError("invalid --from-checkpoint = %r: its network has clamped nodes or external loads, which "
                         "the LAMMPS model does not have" % a.fromCheckpoint)
    if net.numCrossLinks:
        raise UsageError("invalid --from-checkpoint = %r: its network has %d cross-links, which this driver does not "
                         "model (yadefiber.lammps.export writes them for a single relaxation)"
                         % (a.fromCheckpoint, net.numCrossLinks))
    sizes = np.diff(np.asarray(net.fiberOffsets))
    have = {"fibers": int(net.numFibers), "KS": net.KS, "KB": net.KB, "KI": net.KI, "rho0": net.density}
    if len(set(sizes.tolist())) == 1:
        have["alpha"] = int(sizes[0])
    for k in ("alpha", "fibers", "KS", "KB", "KI", "rho0"):
        v = getattr(a, k)
        if v is None:
            continue
        if k not in have:
            raise UsageError("invalid --alpha = %r: the checkpoint %s has fibers of %d to %d nodes"
                             % (v, a.fromCheckpoint, sizes.min(), sizes.max()))
        same = math.isclose(v, have[k], rel_tol=1e-12) if k == "rho0" else v == have[k]
        if not same:
            raise UsageError("invalid --%s = %r: the checkpoint %s is of another model (%s = %r); leave --%s out "
                             "to take it from the checkpoint" % (k, v, a.fromCheckpoint, k, have[k], k))
    if a.seed is not None:
        raise UsageError("invalid --seed = %r: a network from --from-checkpoint has no seed" % (a.seed,))
    if net.density >= a.rho1:
        raise UsageError("invalid --rho1 = %r: must be > the checkpoint's density %r for a compression"
                         % (a.rho1, net.density))
    for k in ("alpha", "fibers", "KS", "KB", "KI", "rho0"):
        if k in have:
            setattr(a, k, have[k])
    return net, state


def settingsOf(a):
    """The run's parameters as scripts/compress.py's summary lists them (so that its readers, and
    its --resume for a run started from a random network, find them), plus this driver's."""
    out = {k: getattr(a, k) for k in ("alpha", "fibers", "seed", "rho0", "rho1", "increment", "tol", "steps", "KS",
                                      "KB", "KI", "effectiveDiameter", "stabilityTol", "retain", "overlap")}
    out.update(unload=False, stresses=None, relax="fire", quenchRule="node", trace=False, freeStop=None, lengths=None,
               uniaxial=None, lateralStress=None, shearModulus=False, shearGamma=1e-3, pores=False, crosslinkAt=None,
               crosslinkFraction=1.0, KX=1.0,
               fromCheckpoint=a.fromCheckpoint, tablePoints=a.tablePoints, angleTablePoints=a.angleTablePoints)
    return out


def writeCsv(path, rows):
    """OUT/compress.csv: yadefiber.compress.CSV_COLUMNS + phase, in scripts/compress.py's format
    (empty cell for None, 1/0 for booleans, repr for floats), atomically."""
    from . import compress as C
    cols = C.CSV_COLUMNS + ["phase"]
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        f.write(",".join(cols) + "\n")
        for r in rows:
            vals = []
            for c in cols:
                v = r.get(c)
                if v is None:
                    vals.append("")
                elif isinstance(v, bool):
                    vals.append("1" if v else "0")
                elif isinstance(v, float):
                    vals.append(repr(v))
                else:
                    vals.append(str(v))
            f.write(",".join(vals) + "\n")
    os.replace(tmp, path)


def writeSummary(path, a, rows, wallTotal, finished, extra):
    """OUT/summary.json with scripts/compress.py's keys (packing_density, caging_number and
    transition from yadefiber.compress.detectTransition, parameters, increments, finished,
    wall_s_total, threads, software, criteria) and 'lammps' (version, ranks, styles)."""
    from . import compress as C
    from ._version import __version__
    summary = C.transitionSummary(rows)
    criteria = C.criteriaText(a.retain, a.stabilityTol)
    criteria["primary"] = "the reference criterion (no trace in a LAMMPS run)"
    summary.update({
        "alpha": a.alpha, "n_fibers": a.fibers, "seed": a.seed,
        "parameters": settingsOf(a),
        "criteria": criteria,
        "increments": len(rows), "finished": finished,
        "wall_s_total": wallTotal,
        "threads": a.threads,
        "software": {"yadefiber": __version__, "python": sys.version.split()[0]},
        "lammps": extra,
    })
    summary["software"]["lammps"] = extra.get("version")
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump(summary, f, indent=2)
    os.replace(tmp, path)
    return summary


class _Record:
    """What yadefiber.compress.saveCheckpoint reads from a compressor."""

    def __init__(self, rows, wallTotal):
        self.rows, self.traces, self.partial, self.wallTotal = rows, [], None, wallTotal
        self.stressControl = None


class Driver:
    """The compression on LAMMPS (collective: every rank makes one and calls run()).

    a: the validated options; comm: the mpi4py communicator. Rank 0 holds ``net`` (our network,
    updated from LAMMPS after every increment), ``rows`` (the record) and writes the files."""

    def __init__(self, a, comm):
        """a: the validated options; comm: the mpi4py communicator."""
        self.a, self.comm = a, comm
        self.rank = comm.Get_rank()
        self.net, self.rows, self.wallTotal = None, [], 0.0
        self.out = os.path.abspath(a.out)
        self.paths = {k: os.path.join(self.out, v) for k, v in
                      (("csv", "compress.csv"), ("summary", "summary.json"), ("checkpoint", "checkpoint.npz"))}
        self.session = None

    # ---- rank-0 work, with its errors made collective ----------------------------------------
    def onRoot(self, fn, status=1):
        """Run fn() on rank 0; its result is returned on rank 0 (None elsewhere). An exception on
        rank 0 becomes a DriverError on every rank (with `status`: 2 for bad input)."""
        from ._lammps_mpi import DriverError
        err, res = None, None
        if self.rank == 0:
            try:
                res = fn()
            except DriverError as e:
                err = (str(e), e.status)
            except (UsageError, ValueError, OSError) as e:
                err = (str(e), status)
            except Exception as e:  # anything else on rank 0 must not leave the others waiting
                err = ("%s: %s" % (type(e).__name__, e), 1)
        err = self.comm.bcast(err, root=0)
        if err:
            raise DriverError(err[0], err[1])
        return res

    def prepare(self):
        """Rank 0: the network (random or from the checkpoint) and the schedule."""
        import yadefiber
        from . import compress as C
        a = self.a
        yadefiber.setNumThreads(a.threads)
        if a.fromCheckpoint:
            net, state = networkFromCheckpoint(a)
            rows, wall = state["rows"], state.get("wallTotal", 0.0)
        else:
            net = yadefiber.FiberNetwork.random(nFibers=a.fibers, alpha=a.alpha, density=a.rho0, seed=a.seed,
                                                KS=a.KS, KB=a.KB, KI=a.KI, overlap=a.overlap)
            rows, wall = [], 0.0
        plan = C.densitySchedule(net.density, a.rho1, a.increment)
        if a.stopAfter is not None:
            plan = plan[:a.stopAfter]
        os.makedirs(self.out, exist_ok=True)
        self.net, self.rows, self.wallTotal = net, rows, wall
        return plan

    def run(self):
        """The whole run; returns the summary on rank 0."""
        from ._lammps_mpi import LammpsFibers
        a = self.a
        plan = self.comm.bcast(self.onRoot(self.prepare, status=2), root=0)
        self.session = s = LammpsFibers(self.comm, self.net, os.path.join(self.out, "lammps"),
                                        a.tablePoints, a.angleTablePoints)
        rho = self.comm.bcast(self.net.density if self.rank == 0 else None, root=0)
        densest = max([rho] + plan)
        s.checkSplitAt((rho / densest) ** (1.0 / 3.0), "rho = %.4g" % densest)
        pos = self.net.pos if self.rank == 0 else None
        s.loadExact(pos)
        self.extra = {"version": s.version, "ranks": s.size, "pairStyle": "table", "angleStyle": "table",
                      "driver": PROG, "log": s.logPath}
        self.gatherInto()      # the network as LAMMPS holds it (bitwise the one loaded)
        self.onRoot(lambda: self.save(False))
        if self.rank == 0 and not a.quiet:
            print("%s: LAMMPS %d on %d ranks, alpha=%s N_F=%d nodes=%d rho %.5g -> %g (%d increments), FIRE tol=%g "
                  "steps=%d; LAMMPS log %s" % (PROG, s.version, s.size, a.alpha, s.numFibers, s.numNodes, rho,
                                               a.rho1, len(plan), a.tol, a.steps, s.logPath), flush=True)
            print("%4s %8s %7s %10s %10s %7s %8s %5s %8s" % ("inc", "rho", "z", "E/N_F", "P", "steps", "residual",
                                                           "conv", "wall"), flush=True)
        for target in plan:
            self.increment(target)
        summary = self.onRoot(lambda: self.save(self.a.stopAfter is None))
        s.close()
        return summary

    def pull(self):
        """Rank 0 (after a collective gather): copy LAMMPS's positions and velocities into net."""
        self.net.pos = self._gathered[0]
        self.net.vel = self._gathered[1]

    def gatherInto(self):
        """Collective: gather LAMMPS's state into rank 0's net."""
        self._gathered = self.session.gather()
        self.onRoot(self.pull)

    def save(self, finished):
        """Rank 0: checkpoint, CSV and summary of the record so far."""
        from . import compress as C
        C.saveCheckpoint(self.paths["checkpoint"], self.net, _Record(self.rows, self.wallTotal),
                         extra={"lammps": self.extra})
        writeCsv(self.paths["csv"], self.rows)
        return writeSummary(self.paths["summary"], self.a, self.rows, self.wallTotal, finished, self.extra)

    def contacts(self):
        """Contacts per fiber of rank 0's network, by our rule."""
        return self.net.contacts(self.a.effectiveDiameter * self.net.D)["perFiber"]

    def increment(self, target):
        """One increment: affine step to `target`, FIRE in two halves, observables, checkpoint."""
        from . import compress as C
        a, s = self.a, self.session
        t0 = time.perf_counter()

        def affine():
            net = self.net
            H = np.array(net.hSize, dtype=float).reshape(3, 3)
            f = (net.density / target) ** (1.0 / 3.0)
            Hn = f * H
            return Hn @ np.linalg.inv(H), f * s.box(), Hn
        F, boxNew, Hn = self.comm.bcast(self.onRoot(affine), root=0)
        s.affineStep(F, boxNew)
        self.gatherInto()

        def start():
            self.net.hSize = Hn.tolist()
            return self.contacts()
        zStart = self.onRoot(start)
        half = a.steps // 2
        steps, res = s.relax(a.tol, half)
        conv = res <= a.tol
        self.gatherInto()
        zMid = self.onRoot(self.contacts)
        if not conv:
            st2, res = s.relax(a.tol, a.steps - half)
            steps += st2
            conv = res <= a.tol
        obs = s.observe()
        self.gatherInto()

        def record():
            net = self.net
            nf = net.numFibers
            row = {"increment": len(self.rows) + 1, "phase": "load", "density": net.density,
                   "contacts_per_fiber": self.contacts(), "energy_per_fiber": obs["total"] / nf,
                   "e_stretch": obs["stretch"] / nf, "e_bend": obs["bend"] / nf, "e_contact": obs["contact"] / nf,
                   "pressure": obs["pressure"], "max_stretch_strain": net.maxStretchStrain()}
            C.completeRow(row, self.rows[-1] if self.rows else None, zMid, zStart, conv, a.stabilityTol, a.retain, nf)
            row.update({"residual": obs["residual"], "steps": int(steps), "converged": bool(conv),
                        "early_stop": False, "contacts_change": None})
            row.update(C.contactDefinitions(net))
            row["wall_s"] = time.perf_counter() - t0
            self.wallTotal += row["wall_s"]
            self.rows.append(row)
            self.save(False)
            if not a.quiet:
                print("%4d %8.5f %7.3f %10.3e %10.3e %7d %8.1e %5s %7.1fs" % (
                    row["increment"], row["density"], z, row["energy_per_fiber"], row["pressure"], row["steps"],
                    row["residual"], "yes" if conv else "no", row["wall_s"]), flush=True)
            return row
        return self.onRoot(record)


def main(argv, comm=None):
    """Run the driver on `comm` (default MPI.COMM_WORLD); returns the exit status (0, 1 bad run,
    2 bad input). Errors are printed by rank 0 only, in one line."""
    from ._lammps_mpi import DriverError
    if comm is None:
        from mpi4py import MPI
        comm = MPI.COMM_WORLD
    rank = comm.Get_rank()

    def fail(msg, status):
        if rank == 0:
            sys.stderr.write("%s: error: %s\n" % (PROG, msg))
            sys.stderr.flush()
        return status

    driver = None
    try:
        try:
            a = parseArgs(argv, silent=rank != 0)
            validate(a)
        except _Exit as e:
            if e.message:
                return fail(e.message.strip(), e.status)
            return e.status
        except UsageError as e:
            return fail(str(e), 2)
        driver = Driver(a, comm)
        driver.run()
        return 0
    except DriverError as e:
        if driver is not None and driver.session is not None:
            driver.session.close()
        return fail(str(e), e.status)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
