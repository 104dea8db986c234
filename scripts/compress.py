# -*- coding: utf-8 -*-
"""Isostatic compression of a random fiber network: the entanglement transition.

The reference protocol (Rodney, Fivel & Dendievel, PRL 95, 108004 (2005)): N_F straight
fibers of alpha nodes placed and oriented at random in a cubic periodic cell; the cell is
shrunk in increments, each fiber translated rigidly with its centre on the affine map, then
relaxed statically. Prints one line per increment and writes DIR/compress.csv,
DIR/summary.json and DIR/compress.png; checkpoints DIR/checkpoint.npz after every increment
(resume with --resume DIR).

Run:  yade scripts/compress.py [options]          (GUI: the fibers move in the 3D view)
      yade -j2 -n -x scripts/compress.py [options] (headless, two threads)
      /usr/bin/python3 scripts/compress.py [options] (without yade)
"""
import argparse
import json
import math
import os
import sys

import yadefiber
from yadefiber import compress as C

# The default scene: the reference's alpha = 20, N_F = 400 network through the whole
# entanglement transition (rho alpha 2.4 -> 8) in 3 % density steps, about a minute on two cores.
DEFAULTS = dict(alpha=20, fibers=400, seed=1, rho0=0.12, rho1=0.4, increment=0.03, relax="fire", tol=1e-5,
                steps=100000, KS=1.0, KB=1.0, KI=1.0, effectiveDiameter=0.996, stabilityTol=0.02, retain=0.9,
                out="out/compress")


class UsageError(ValueError):
    """A command-line parameter is invalid (the message names it)."""


def parseArgs(argv):
    p = argparse.ArgumentParser(
        prog="compress.py", description=__doc__.split("\n\n")[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    d = DEFAULTS
    p.add_argument("--alpha", type=int, default=d["alpha"], help="aspect ratio = nodes per fiber (integer >= 2)")
    p.add_argument("--fibers", type=int, default=d["fibers"], help="number of fibers N_F (>= 1)")
    p.add_argument("--seed", type=int, default=d["seed"], help="random seed of the initial network (>= 0)")
    p.add_argument("--rho0", type=float, default=d["rho0"], help="initial relative density, in (0, 1)")
    p.add_argument("--rho1", type=float, default=d["rho1"], help="final relative density, in (0, 1), > rho0")
    p.add_argument("--increment", type=float, default=d["increment"],
                   help="relative density increment per step, in (0, 1)")
    p.add_argument("--unload", action="store_true", help="after reaching rho1, decompress back to rho0")
    p.add_argument("--stresses", type=str, default=None,
                   help="comma-separated target pressures (K_B/D^3) reached by stress control after the "
                        "strain schedule, e.g. 1e-4,1e-3")
    p.add_argument("--relax", choices=["fire", "quench"], default=d["relax"],
                   help="static relaxation: FIRE 2.0, or the reference quenched velocity Verlet")
    p.add_argument("--tol", type=float, default=d["tol"],
                   help="residual max|F| D/K_B ending an increment's relaxation (> 0; 0 with --relax quench "
                        "runs the whole --steps budget like the reference)")
    p.add_argument("--steps", type=int, default=d["steps"], help="step budget per increment (>= 2; reference 2000000)")
    p.add_argument("--KS", type=float, default=d["KS"], help="stretch stiffness (>= 0, energy)")
    p.add_argument("--KB", type=float, default=d["KB"], help="bending stiffness (>= 0, energy)")
    p.add_argument("--KI", type=float, default=d["KI"], help="Hertz interaction stiffness (>= 0, energy)")
    p.add_argument("--effective-diameter", dest="effectiveDiameter", type=float, default=d["effectiveDiameter"],
                   help="contact distance in units of D, in (0, 1]")
    p.add_argument("--stability-tol", dest="stabilityTol", type=float, default=d["stabilityTol"],
                   help="an unconverged increment is 'stable' (transition criterion) when its contacts per "
                        "fiber changed by at most this fraction between the middle and the end of its budget")
    p.add_argument("--stability-retain", dest="retain", type=float, default=d["retain"],
                   help="an increment is 'stable' (the reference's end of the transition) only when its "
                        "relaxation keeps at least this fraction of the contacts present right after the affine "
                        "map, in [0, 1]")
    p.add_argument("--no-overlap", dest="overlap", action="store_false",
                   help="start from a non-overlapping random sequential addition instead of the "
                        "reference's independent random placement (overlaps allowed, removed by the first "
                        "relaxation); the non-overlapping start jams later (first z >= 1 at alpha rho 5.83 "
                        "instead of 4.88 for the default scene) [overlap start unless given]")
    p.add_argument("--trace", action="store_true",
                   help="record contacts per fiber, E/N_F, pressure and max|F| at log-spaced steps inside every "
                        "increment (1, 1.25, 1.6, 2, ... 8 x 10^k) in DIR/trace.csv; with --relax quench the run "
                        "also checkpoints inside an increment and --resume continues it exactly [off unless given]")
    p.add_argument("--free-stop", dest="freeStop", type=float, default=None,
                   help="with --trace: end an increment early at a trace point where it has no contact and its "
                        "residual max|F| D/K_B is below this (the reference protocol: 1e-10) [never unless given]")
    p.add_argument("--checkpoint-every", dest="checkpointEvery", type=float, default=60.0,
                   help="with --trace and --relax quench: seconds between checkpoints inside an increment (>= 0)")
    p.add_argument("--threads", type=int, default=None, help="OpenMP threads (default: yade -jN or all cores)")
    p.add_argument("--out", default=d["out"], help="output directory")
    p.add_argument("--resume", metavar="DIR", default=None,
                   help="continue the interrupted run in DIR from its checkpoint (other options are "
                        "taken from DIR/summary.json)")
    p.add_argument("--no-plot", dest="plot", action="store_false", help="do not write compress.png [plot unless given]")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    return p.parse_args(argv)


def validate(a):
    def need(ok, name, value, allowed):
        if not ok:
            raise UsageError("invalid --%s = %r: %s" % (name, value, allowed))
    fin = lambda v: isinstance(v, (int, float)) and math.isfinite(v)
    need(a.alpha >= 2, "alpha", a.alpha, "must be an integer >= 2")
    need(a.fibers >= 1, "fibers", a.fibers, "must be an integer >= 1")
    need(a.seed >= 0, "seed", a.seed, "must be an integer >= 0")
    need(fin(a.rho0) and 0 < a.rho0 < 1, "rho0", a.rho0, "must be in (0, 1)")
    need(fin(a.rho1) and 0 < a.rho1 < 1, "rho1", a.rho1, "must be in (0, 1)")
    need(a.rho0 < a.rho1, "rho1", a.rho1, "must be > rho0 = %r for a compression" % a.rho0)
    need(fin(a.increment) and 0 < a.increment < 1, "increment", a.increment, "must be in (0, 1)")
    need(fin(a.tol) and a.tol >= 0, "tol", a.tol, "must be finite and >= 0")
    need(a.relax == "quench" or a.tol > 0, "tol", a.tol, "must be > 0 with --relax fire")
    need(a.steps >= 2, "steps", a.steps, "must be an integer >= 2")
    for k in ("KS", "KB", "KI"):
        v = getattr(a, k)
        need(fin(v) and v >= 0, k, v, "must be finite and >= 0")
    need(a.KS > 0 or a.KB > 0 or a.KI > 0, "KB", a.KB, "at least one of KS, KB, KI must be > 0")
    need(fin(a.effectiveDiameter) and 0 < a.effectiveDiameter <= 1, "effective-diameter", a.effectiveDiameter,
         "must be in (0, 1] (units of D)")
    need(a.threads is None or a.threads >= 1, "threads", a.threads, "must be an integer >= 1")
    need(fin(a.stabilityTol) and 0 <= a.stabilityTol < 1, "stability-tol", a.stabilityTol, "must be in [0, 1)")
    need(fin(a.retain) and 0 <= a.retain <= 1, "stability-retain", a.retain, "must be in [0, 1]")
    need(a.freeStop is None or (fin(a.freeStop) and a.freeStop > 0), "free-stop", a.freeStop, "must be a residual > 0")
    need(fin(a.checkpointEvery) and a.checkpointEvery >= 0, "checkpoint-every", a.checkpointEvery,
         "must be a number of seconds >= 0")
    need(a.freeStop is None or a.trace, "free-stop", a.freeStop, "needs --trace (it is checked at the trace points)")
    stresses = []
    if a.stresses:
        try:
            stresses = [float(s) for s in a.stresses.split(",")]
        except ValueError:
            raise UsageError("invalid --stresses = %r: must be comma-separated numbers" % a.stresses) from None
        need(all(fin(s) and s > 0 for s in stresses), "stresses", a.stresses, "target pressures must be > 0")
    a.stressList = stresses


def settingsOf(a):
    keys = ("alpha", "fibers", "seed", "rho0", "rho1", "increment", "unload", "stresses", "relax", "tol", "steps",
            "KS", "KB", "KI", "effectiveDiameter", "stabilityTol", "retain", "overlap", "trace", "freeStop")
    return {k: getattr(a, k) for k in keys}


def schedule(a):
    """(density, phase) of every increment of the run, in order."""
    out = [(r, "load") for r in C.densitySchedule(a.rho0, a.rho1, a.increment)]
    if a.unload:
        out += [(r, "unload") for r in C.densitySchedule(a.rho1, a.rho0, a.increment)]
    return out


class Progress:
    """One line per increment: density, contacts per fiber, E/N_F, pressure, steps, residual,
    elapsed time and the estimated time left (mean time per increment so far x increments left)."""

    def __init__(self, total, quiet, t0=0.0):
        self.total, self.quiet, self.t0 = total, quiet, t0

    def header(self):
        if not self.quiet:
            print("%4s %6s %8s %7s %10s %10s %7s %8s %5s %8s %8s" % (
                "inc", "phase", "rho", "z", "E/N_F", "P", "steps", "residual", "conv", "elapsed", "left"), flush=True)

    def __call__(self, row, elapsed):
        if self.quiet:
            return
        k = row["increment"]
        left = elapsed / k * (self.total - k) if k else float("nan")
        print("%4d %6s %8.5f %7.3f %10.3e %10.3e %7d %8.1e %5s %7.1fs %7.1fs" % (
            k, row.get("phase", "load"), row["density"], row["contacts_per_fiber"], row["energy_per_fiber"],
            row["pressure"], row["steps"], row["residual"], "yes" if row["converged"] else "no", elapsed, left),
            flush=True)


def writeCsv(path, rows):
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        f.write(",".join(C.CSV_COLUMNS + ["phase"]) + "\n")
        for r in rows:
            vals = []
            for c in C.CSV_COLUMNS + ["phase"]:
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


def writeTrace(path, traces):
    """DIR/trace.csv: one row per trace point (yadefiber.compress.TRACE_COLUMNS), atomically."""
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        f.write(",".join(C.TRACE_COLUMNS) + "\n")
        for r in traces:
            f.write(",".join(repr(r[c]) if isinstance(r[c], float) else str(r[c]) for c in C.TRACE_COLUMNS) + "\n")
    os.replace(tmp, path)


def writeSummary(path, a, comp, finished):
    tr = C.detectTransition(comp.rows)
    summary = {
        "packing_density": {k: (v["packing_density"] if v else None) for k, v in tr.items()},
        "caging_number": {k: (v["caging_number"] if v else None) for k, v in tr.items()},
        "transition": tr,
        "alpha": a.alpha, "n_fibers": a.fibers, "seed": a.seed,
        "parameters": settingsOf(a),
        "criteria": {"reference": "first stable increment with >= 1 contact per fiber: its relaxation kept >= %g %% "
                                  "of the contacts present after the affine map, and it converged or its contacts "
                                  "changed by <= %g %% between the middle and the end of the budget"
                                  % (100 * a.retain, 100 * a.stabilityTol),
                     "trace": "(traced runs) first increment with >= 1 contact per fiber whose contacts changed by "
                              "<= %g %% over the last decade of its steps (least-squares line through z against "
                              "log10 step), or that converged" % (100 * C.TRACE_TOLERANCE),
                     "trace_retain": "(traced runs) the trace criterion, and the relaxation kept >= %g %% of the "
                                     "contacts present after the affine map" % (100 * a.retain),
                     "primary": "the trace criterion on a traced run, else the reference criterion (headline "
                                "packing density and caging number)",
                     "pressure": "first relaxed increment with pressure > 1e-6 K_B/D^3 (relaxed: converged, or on "
                                 "a traced run settled by the trace criterion)",
                     "energy": "zero of a line through sqrt(E/N_F) vs rho over the first 6 relaxed increments "
                               "with >= 1 contact per fiber (E ~ (rho - rho_c)^2; relaxed as for pressure)"},
        "increments": len(comp.rows), "finished": finished,
        "wall_s_total": comp.wallTotal,
        "threads": yadefiber.numThreads(),
        "software": {"yadefiber": yadefiber.__version__, "python": sys.version.split()[0]},
    }
    try:
        import yade.config
        summary["software"]["yade"] = yade.config.version
    except Exception:
        pass
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump(summary, f, indent=2)
    os.replace(tmp, path)
    return summary


def plot(path, rows, summary):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rho = [r["density"] for r in rows]
    z = [r["contacts_per_fiber"] for r in rows]
    e = [r["energy_per_fiber"] for r in rows]
    st = [r["stable"] for r in rows]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax, y, lab in ((ax1, z, "contacts per fiber"), (ax2, e, "energy per fiber E/N_F  [K_B]")):
        ax.plot(rho, y, "-", color="0.6", lw=1)
        ax.plot([r for r, s in zip(rho, st) if s], [v for v, s in zip(y, st) if s], "s", color="tab:red",
                label="relaxed (stable)")
        ax.plot([r for r, s in zip(rho, st) if not s], [v for v, s in zip(y, st) if not s], "o", mfc="none",
                ms=4, color="k", label="not relaxed (transition)")
        rc = summary["packing_density"]["reference"]
        if rc:
            ax.axvline(rc, ls="--", color="tab:blue", label="rho_c = %.4f (alpha rho_c = %.2f)" % (rc, rc * summary["alpha"]))
        ax.set_xlabel("relative density rho")
        ax.set_ylabel(lab)
        ax.legend(fontsize=8)
    ax2.set_yscale("symlog", linthresh=1e-6)
    ax2.set_ylim(bottom=0)
    fig.suptitle("alpha = %d, N_F = %d, K_S/K_B = %g, K_I/K_B = %g, caging number %s" % (
        summary["alpha"], summary["n_fibers"], summary["parameters"]["KS"] / max(summary["parameters"]["KB"], 1e-300),
        summary["parameters"]["KI"] / max(summary["parameters"]["KB"], 1e-300),
        "%.2f" % summary["caging_number"]["reference"] if summary["caging_number"]["reference"] else "n/a"))
    fig.tight_layout()
    tmp = path + ".tmp.png"
    fig.savefig(tmp, dpi=110)
    os.replace(tmp, path)
    plt.close(fig)


def insideYade():
    return "yade.system" in sys.modules


def guiMode():
    if not insideYade():
        return False
    import yade.runtime
    return not getattr(yade.runtime.opts, "nogui", True)


def main(argv):
    a = parseArgs(argv)
    if a.resume:
        out = a.resume
        summaryPath = os.path.join(out, "summary.json")
        try:
            with open(summaryPath) as f:
                saved = json.load(f)["parameters"]
        except (OSError, ValueError, KeyError) as e:
            raise UsageError("invalid --resume = %r: %s has no readable summary (%s)" % (out, summaryPath, e)) from None
        for k, v in saved.items():
            setattr(a, k, v)
        a.out = out
    validate(a)
    if a.threads:
        yadefiber.setNumThreads(a.threads)
    os.makedirs(a.out, exist_ok=True)
    ckpt = os.path.join(a.out, "checkpoint.npz")
    csvPath, summaryPath = os.path.join(a.out, "compress.csv"), os.path.join(a.out, "summary.json")
    tracePath = os.path.join(a.out, "trace.csv")
    plan = schedule(a)

    if a.resume:
        net, state = C.loadCheckpoint(ckpt)
        rows = state["rows"]
    else:
        net = yadefiber.FiberNetwork.random(nFibers=a.fibers, alpha=a.alpha, density=a.rho0, seed=a.seed, KS=a.KS,
                                            KB=a.KB, KI=a.KI, overlap=a.overlap)
        rows = []
    comp = C.FiberIsoCompressor(net, relax=a.relax, tolerance=a.tol, maxSteps=a.steps,
                                effectiveDiameter=a.effectiveDiameter * net.D, checkpoint=ckpt,
                                stabilityTolerance=a.stabilityTol, retainFraction=a.retain, trace=a.trace,
                                freeStop=a.freeStop, checkpointEvery=a.checkpointEvery)
    comp.rows = rows
    if a.resume:
        comp.traces, comp.partial = state["traces"], state["partial"]
    comp.wallTotal = state["wallTotal"] if a.resume else 0.0
    if not a.resume:
        writeSummary(summaryPath, a, comp, False)  # parameters first: a killed run can be resumed
        C.saveCheckpoint(ckpt, net, comp)
    writeCsv(csvPath, rows)
    if a.trace:
        writeTrace(tracePath, comp.traces)

    view = None
    if insideYade():
        from yadefiber import yadeview
        view = yadeview
        view.mirror(net)
    progress = Progress(len(plan), a.quiet)
    if not a.quiet:
        print("yade-fiber %s: alpha=%d N_F=%d nodes=%d rho %g -> %g (%d increments), relax=%s tol=%g steps=%d, "
              "threads=%d%s" % (yadefiber.__version__, a.alpha, a.fibers, net.numNodes, a.rho0, a.rho1, len(plan),
                                a.relax, a.tol, a.steps, yadefiber.numThreads(),
                                (", resumed at increment %d" % (len(rows) + 1)) + (", step %d" % comp.partial["steps"] if comp.partial else "")
                                if a.resume else ""), flush=True)
        progress.header()

    def onIncrement(row):
        writeCsv(csvPath, comp.rows)
        if a.trace:
            writeTrace(tracePath, comp.traces)
        progress(row, comp.wallTotal)
        if view:
            view.mirror(net)

    comp.onIncrement = onIncrement
    todo = plan[len(rows):]

    def runAll():
        for rho, phase in todo:
            comp.step(rho, phase)
        if a.stressList:
            for _ in comp.compressToStress(a.stressList, increment=a.increment):
                pass
        return finish()

    def finish():
        summary = writeSummary(summaryPath, a, comp, True)
        if a.plot and comp.rows:
            plot(os.path.join(a.out, "compress.png"), comp.rows, summary)
        if not a.quiet:
            tr = summary["transition"]
            for k in [k for k in tr if k != "primary"]:
                v = tr[k]
                print("transition (%s criterion): %s" % (k, "rho_c = %.5f, alpha rho_c = %.3f, caging number %.3f"
                                                         % (v["packing_density"], v["packing_density"] * a.alpha,
                                                            v["caging_number"]) if v else "not reached"))
            print("wrote %s, %s%s; total %.1f s" % (csvPath, summaryPath,
                                                    ", compress.png" if a.plot else "", comp.wallTotal), flush=True)
        return summary

    if guiMode():
        # let YADE's loop drive one increment per iteration so the 3D view shows every increment
        from yade import O, PyRunner
        it = iter(todo)
        state_ = {"done": False}

        def stepOne():
            try:
                rho, phase = next(it)
                comp.step(rho, phase)
            except StopIteration:
                if not state_["done"]:
                    state_["done"] = True
                    finish()
                O.pause()
        view._compressStep = stepOne
        O.engines = [PyRunner(command="from yadefiber import yadeview; yadeview._compressStep()", iterPeriod=1)]
        try:
            from yade import qt
            qt.View()
        except Exception:
            pass
        O.run()
        return None
    return runAll()


if __name__ == "__main__" or insideYade():
    try:
        main(sys.argv[1:])
    except (UsageError, C.CheckpointError, ValueError, yadefiber.InstabilityError) as e:
        sys.stderr.write("compress.py: error: %s\n" % e)
        sys.stderr.flush()
        os._exit(2)
    if insideYade() and not guiMode():
        sys.stdout.flush()
        os._exit(0)
