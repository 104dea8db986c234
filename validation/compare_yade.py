"""Isostatic compression of the same fiber network in native YADE and in yadefiber, side by side.

The network is FiberNetwork.random(NF, alpha, rho0, seed) (straight fibers). Both codes compress
it from rho0 to rho1 in `increments` geometric density increments and relax after each:

- native YADE (validation/yade_native.py): the cell shrinks through O.cell.velGrad during
  `strainSteps` steps (Cell.homoDeform moves the spheres affinely, YADE's way), then
  NewtonIntegrator with Cundall damping relaxes until max|F| D/K_B < tol or `maxSteps`;
- yadefiber: scaleCell(f, 'fibers') (fibers translated affinely, the reference protocol), then
  FIRE to --ours-tol (default 1e-5, our converged default) within --ours-steps, or with
  --relax quench the QuenchedVerletIntegrator with YADE's tolerance and step budget.

After each increment: contacts per fiber (yadefiber's rule, 0.996 D, adjacent pairs of the same two
fibers grouped; for YADE through a FiberNetwork built at YADE's positions), pressure (YADE:
utils.getStress, Love-Weber; both positive in compression; plus Eq. (1)'s virial pressure of
YADE's configuration), residual, steps and wall time. Writes <out>.csv, <out>.json (settings, totals) and <out>.png;
<out> defaults to validation/compare_yade (validation/compare_yade_quick with --quick), which
validation/report.py puts into REPORT.md.

    yade -j2 -n -x validation/compare_yade.py --quick
    yade -j1 -n -x validation/compare_yade.py --threads 1         # full: alpha 20, 400 fibers
"""
import argparse
import csv
import math
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(sys.argv[0] if sys.argv and sys.argv[0].endswith(".py") else __file__))
sys.path.insert(0, HERE)
import yade_native as yn  # noqa: E402
import yadefiber  # noqa: E402
from yade import O, Matrix3  # noqa: E402

FIELDS = ["code", "increment", "rho", "contactsPerFiber", "pressure", "pressureEq1", "residual", "steps",
          "wallTime", "dt"]


def yadeIncrement(factor, strainSteps, maxSteps, tol, checkEvery, KB, D):
    """Shrink the cell by `factor` through velGrad, then relax; returns (steps, residual, wall)."""
    t0 = time.perf_counter()
    rate = math.log(factor) / (strainSteps * O.dt)
    O.cell.velGrad = Matrix3(rate, 0, 0, 0, rate, 0, 0, 0, rate)
    O.run(strainSteps, True)
    O.cell.velGrad = Matrix3.Zero
    steps, res = strainSteps, yn.residual(KB, D)
    while res > tol and steps < maxSteps:
        n = min(checkEvery, maxSteps - steps)
        O.run(n, True)
        steps += n
        res = yn.residual(KB, D)
    return steps, res, time.perf_counter() - t0


def run(args):
    fnet = yadefiber.FiberNetwork.random(args.nf, args.alpha, args.rho0, seed=args.seed)
    net = yn.fromFiberNetwork(fnet)
    nF = len(net["fiberOffsets"]) - 1
    D, KB = net["D"], net["KB"]
    volumeFactor = math.pi * D ** 3 * (3 * args.alpha - 1) / 12.0 * nF
    rhos = args.rho0 * (args.rho1 / args.rho0) ** (np.arange(args.increments + 1) / args.increments)
    rows = []
    print("network: NF=%d alpha=%d nodes=%d cell=%.3f rho0=%.4f" % (nF, args.alpha, len(net["pos"]),
                                                                    net["cellSize"][0], fnet.density), flush=True)
    # --- native YADE
    info = yn.buildScene(net, damping=args.damping, inertiaScale=args.inertia_scale)
    print("yade dt=%.4g (ours %.4g)" % (info["dt"], 0.4), flush=True)
    for k in range(1, args.increments + 1):
        factor = (rhos[k - 1] / rhos[k]) ** (1.0 / 3.0)
        steps, res, wall = yadeIncrement(factor, args.strain_steps, args.max_steps, args.tol, args.check_every, KB, D)
        view = yn.toFiberNetwork(net)
        rho = volumeFactor / O.cell.volume
        rows.append(dict(code="yade", increment=k, rho=rho, contactsPerFiber=view.contacts()["perFiber"],
                         pressure=yn.pressure(), pressureEq1=view.pressure(), residual=res, steps=steps,
                         wallTime=wall, dt=O.dt))
        print(rows[-1], flush=True)
    # --- yadefiber on the same initial network
    if not args.skip_ours:
        yadefiber.setNumThreads(args.threads)
        if args.relax == "fire":
            integ, budget = yadefiber.FireIntegrator(tolerance=args.ours_tol), args.ours_steps
        else:
            integ, budget = yadefiber.QuenchedVerletIntegrator(tolerance=args.tol), args.max_steps
        for k in range(1, args.increments + 1):
            t0 = time.perf_counter()
            fnet.scaleCell((rhos[k - 1] / rhos[k]) ** (1.0 / 3.0), mode="fibers")
            r = integ.run(fnet, budget)
            wall = time.perf_counter() - t0
            rows.append(dict(code="yadefiber", increment=k, rho=fnet.density,
                             contactsPerFiber=fnet.contacts()["perFiber"], pressure=fnet.pressure(),
                             pressureEq1=fnet.pressure(), residual=r.residual, steps=r.steps, wallTime=wall,
                             dt=integ.timeStep(fnet) if args.relax == "quench" else float("nan")))
            print(rows[-1], flush=True)
    return rows


def write(rows, out, args=None, total=None):
    if args is not None:
        import json
        with open(out + ".json", "w") as f:
            json.dump({"settings": vars(args), "total_wall_s": total,
                       "wall_s": {c: sum(r["wallTime"] for r in rows if r["code"] == c) for c in ("yade", "yadefiber")},
                       "steps": {c: sum(r["steps"] for r in rows if r["code"] == c) for c in ("yade", "yadefiber")},
                       "yadefiber_version": yadefiber.__version__}, f, indent=1)
    with open(out + ".csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=FIELDS)
        w.writeheader()
        for r in rows:
            w.writerow(r)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 3, figsize=(13, 4))
    for code, style in (("yade", "o-"), ("yadefiber", "s--")):
        rs = [r for r in rows if r["code"] == code]
        if not rs:
            continue
        rho = [r["rho"] for r in rs]
        ax[0].plot(rho, [r["contactsPerFiber"] for r in rs], style, label=code)
        ax[1].plot(rho, [max(r["pressure"], 1e-12) for r in rs], style, label=code + " pressure")
        if code == "yade":
            ax[1].plot(rho, [max(r["pressureEq1"], 1e-12) for r in rs], "x:", label="Eq.(1) virial of yade config")
        ax[2].plot(rho, [r["wallTime"] for r in rs], style, label=code)
    ax[0].set_ylabel("contacts per fiber")
    ax[1].set_ylabel("pressure P D^3/K_B")
    ax[1].set_yscale("log")
    ax[2].set_ylabel("wall time per increment [s]")
    for a in ax:
        a.set_xlabel("relative density")
        a.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out + ".png", dpi=100)


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="60 fibers, alpha 10, 4 increments (about a minute)")
    ap.add_argument("--nf", type=int, default=400)
    ap.add_argument("--alpha", type=int, default=20)
    ap.add_argument("--rho0", type=float, default=0.15)
    ap.add_argument("--rho1", type=float, default=0.40)
    ap.add_argument("--increments", type=int, default=8)
    ap.add_argument("--max-steps", type=int, default=10000,
                    help="YADE's step budget per increment (and ours with --relax quench)")
    ap.add_argument("--strain-steps", type=int, default=200, help="YADE steps under velGrad per increment")
    ap.add_argument("--check-every", type=int, default=250)
    ap.add_argument("--tol", type=float, default=1e-5,
                    help="YADE's max|F| D/K_B to stop relaxing (default 1e-5, as ours)")
    ap.add_argument("--damping", type=float, default=0.2)
    ap.add_argument("--inertia-scale", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--relax", choices=("fire", "quench"), default="fire",
                    help="our relaxation: FIRE to --ours-tol (default) or quenched Verlet with YADE's tol and budget")
    ap.add_argument("--ours-tol", type=float, default=1e-5, help="our FIRE tolerance, max|F| D/K_B (default 1e-5)")
    ap.add_argument("--ours-steps", type=int, default=100000, help="our FIRE step budget per increment")
    ap.add_argument("--skip-ours", action="store_true")
    ap.add_argument("--out", default=None, help="output prefix (default validation/compare_yade[_quick])")
    args = ap.parse_args(argv)
    if args.quick:
        args.nf, args.alpha, args.rho0, args.rho1, args.increments = 60, 10, 0.1, 0.3, 4
        args.max_steps = min(args.max_steps, 2000)
    if args.out is None:
        args.out = os.path.join(HERE, "compare_yade_quick" if args.quick else "compare_yade")
    for name in ("nf", "alpha", "increments", "max_steps", "strain_steps", "check_every", "ours_steps", "threads"):
        if getattr(args, name) < 1:
            ap.error("invalid --%s = %r: must be >= 1" % (name.replace("_", "-"), getattr(args, name)))
    for name in ("tol", "ours_tol"):
        if not getattr(args, name) > 0:
            ap.error("invalid --%s = %r: must be > 0" % (name.replace("_", "-"), getattr(args, name)))
    if not 0 < args.rho0 < 1 or not 0 < args.rho1 < 1:
        ap.error("invalid --rho0/--rho1 = %r/%r: relative densities must be in (0, 1)" % (args.rho0, args.rho1))
    t0 = time.perf_counter()
    rows = run(args)
    write(rows, args.out, args, time.perf_counter() - t0)
    print("wrote %s.csv %s.png in %.1f s" % (args.out, args.out, time.perf_counter() - t0), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
    sys.stdout.flush()
    os._exit(0)
