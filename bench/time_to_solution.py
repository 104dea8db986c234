"""Time to solution of a whole compression curve: yade-fiber's FIRE, the reference protocol and
LAMMPS's FIRE minimiser on the same schedule.

    PYTHONPATH=build/python /usr/bin/python3 bench/time_to_solution.py [--alpha 20] [--lammps-steps 20000]
                                                                       [--rho0 R --rho1 R --increment F] [--json OUT]

The network is FiberNetwork.random(N_F = 400, alpha, rho0, seed 1) (fibers placed independently at
random, as the main job); the schedule is the main job's (default: rho0 = 0.5 x 4.6/alpha to
1.75 x 4.6/alpha in 3 % steps). Each increment translates every fiber rigidly with its centre on
the affine map, then relaxes. Three relaxations, each on its own copy of the network:

- ours: FireIntegrator to max|F| D/K_B < --tol (default 1e-5), budget 1e5 steps, one thread;
- LAMMPS: the increment's start state exported with yadefiber.lammps.export (bond harmonic, the
  clamp-compensated angle table (angle_style harmonic stops at states that are not minima of Eq. 1),
  Hertz table), then `minimize 0 tol N 10N` with `min_style fire` and `min_modify norm max` (the
  same residual as ours), N = --lammps-steps, serial `lmp`; its positions are read back and the
  observables computed by our code with the same definitions (so the contact rule is identical).
  Time: LAMMPS's own "Loop time" (its setup and our file round trip excluded);
- the reference protocol (2e6 quenched-Verlet steps per increment) is not run: its time is
  estimated as 2e6 x nodes x (the measured cost of 2000 quenched-Verlet steps on that increment's
  start state), labelled as an estimate.

Prints one line per increment (density, contacts per fiber and convergence of ours and LAMMPS's)
and the totals. A benchmark that prints numbers, not a test; the load average is printed too.
"""
import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

import yadefiber
import yadefiber.lammps as ylmp
from yadefiber import compress as C

LMP = shutil.which("lmp")


def lammpsRelax(net, work, tol, steps):
    """Relax `net` in place with LAMMPS's FIRE; returns (loop seconds, iterations, stop reason)."""
    paths = ylmp.export(net, work, dumpForces=False, angleStyle="table")
    with open(paths["input"]) as f:
        script = f.read()
    mini = ("timestep %r\nmin_style fire\nmin_modify norm max\nthermo 100000\nminimize 0.0 %r %d %d\n"
            "write_dump all custom fiber.pos id xu yu zu modify sort id format float %%.17g\nrun 0"
            % (ylmp.defaultTimeStep(net), tol, steps, 10 * steps))
    script = script.replace("\nrun 0\n", "\n" + mini + "\n")
    with open(paths["input"], "w") as f:
        f.write(script)
    p = subprocess.run([LMP, "-in", os.path.basename(paths["input"]), "-log", "none"], cwd=work,
                       capture_output=True, text=True)
    if p.returncode != 0:
        raise RuntimeError("lmp failed: %s" % (p.stdout[-2000:] + p.stderr[-2000:]))
    d = ylmp.readDump(os.path.join(work, "fiber.pos"))
    net.pos[:, 0], net.pos[:, 1], net.pos[:, 2] = d["xu"], d["yu"], d["zu"]
    net.vel[:] = 0.0
    # the first "Loop time" line is the minimisation's (lammps.readLoopTime reads the last one,
    # here the trailing run 0)
    loop = re.findall(r"Loop time of (\S+) on \d+ procs for (\d+) steps", p.stdout)
    reason = re.findall(r"Stopping criterion = (.*)", p.stdout)
    return float(loop[0][0]), int(loop[0][1]), reason[0].strip() if reason else "?"


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--alpha", type=int, default=20)
    ap.add_argument("--fibers", type=int, default=400)
    ap.add_argument("--rho0", type=float, default=None, help="default 0.5 x 4.6/alpha")
    ap.add_argument("--rho1", type=float, default=None, help="default 1.75 x 4.6/alpha")
    ap.add_argument("--increment", type=float, default=0.03)
    ap.add_argument("--tol", type=float, default=1e-5)
    ap.add_argument("--lammps-steps", dest="lsteps", type=int, default=20000)
    ap.add_argument("--no-lammps", dest="lammps", action="store_false")
    ap.add_argument("--json", default=None, help="write all rows and totals here")
    a = ap.parse_args(argv)
    rc = 4.6 / a.alpha
    rho0, rho1 = a.rho0 or 0.5 * rc, a.rho1 or 1.75 * rc
    if a.lammps and not LMP:
        ap.error("lmp not found (apt-get install lammps) or use --no-lammps")
    yadefiber.setNumThreads(1)
    base = yadefiber.FiberNetwork.random(nFibers=a.fibers, alpha=a.alpha, density=rho0, seed=1)
    ours, lnet = base.copy(), base.copy()
    fire = yadefiber.FireIntegrator(tolerance=a.tol)
    qv = yadefiber.QuenchedVerletIntegrator(tolerance=0.0)
    work = tempfile.mkdtemp(prefix="tts-")
    rows, tot = [], {"ours_s": 0.0, "ours_steps": 0, "lammps_s": 0.0, "lammps_steps": 0, "reference_est_s": 0.0}
    print("alpha=%d N_F=%d nodes=%d rho %.4g -> %.4g in %g %% steps, tol %g, LAMMPS FIRE budget %d, load %s"
          % (a.alpha, a.fibers, base.numNodes, rho0, rho1, 100 * a.increment, a.tol, a.lsteps,
             open("/proc/loadavg").read().split()[0]), flush=True)
    print("%3s %8s | %7s %5s %7s %8s | %7s %5s %7s %8s %8s | %9s" % (
        "k", "rho", "z ours", "conv", "steps", "s", "z lmp", "conv", "steps", "s", "residual", "ref est s"))
    for k, rho in enumerate(C.densitySchedule(rho0, rho1, a.increment), 1):
        for n in (ours, lnet):
            n.scaleCell((n.density / rho) ** (1.0 / 3.0), "fibers")
            n.vel[:] = 0.0
        probe = ours.copy()  # the reference protocol's cost per step on this start state
        t0 = time.perf_counter()
        qv.run(probe, 2000)
        refEst = (time.perf_counter() - t0) / 2000 * 2e6
        fire.restart()
        t0 = time.perf_counter()
        r = fire.run(ours, 100000)
        tOurs = time.perf_counter() - t0
        row = {"k": k, "rho": rho, "z_ours": ours.contacts()["perFiber"], "conv_ours": bool(r.converged),
               "steps_ours": r.steps, "s_ours": tOurs, "E_ours": C.observe(ours)["energy_per_fiber"],
               "reference_est_s": refEst}
        if a.lammps:
            tl, il, why = lammpsRelax(lnet, work, a.tol, a.lsteps)
            f = lnet.forces()
            res = float(np.sqrt((f * f).sum(axis=1)).max() * lnet.D / lnet.KB)
            row.update({"z_lmp": lnet.contacts()["perFiber"], "conv_lmp": "force tolerance" in why, "steps_lmp": il,
                        "s_lmp": tl, "stop_lmp": why, "E_lmp": C.observe(lnet)["energy_per_fiber"],
                        "residual_lmp": res})
            tot["lammps_s"] += tl
            tot["lammps_steps"] += il
        rows.append(row)
        tot["ours_s"] += tOurs
        tot["ours_steps"] += r.steps
        tot["reference_est_s"] += refEst
        if a.json:  # after every increment: an interrupted run keeps what it measured
            with open(a.json, "w") as f:
                json.dump({"args": vars(a), "rows": rows, "totals": tot}, f, indent=1)
        print("%3d %8.4f | %7.3f %5s %7d %8.2f | %7s %5s %7s %8s %8s | %9.0f" % (
            k, rho, row["z_ours"], row["conv_ours"], r.steps, tOurs,
            "%.3f" % row["z_lmp"] if a.lammps else "-", row.get("conv_lmp", "-"), row.get("steps_lmp", "-"),
            "%.2f" % row["s_lmp"] if a.lammps else "-", "%.1e" % row["residual_lmp"] if a.lammps else "-", refEst),
            flush=True)
    ours = "totals: ours %.1f s (%d FIRE steps, %d of %d increments converged); " % (
        tot["ours_s"], tot["ours_steps"], sum(1 for r in rows if r["conv_ours"]), len(rows))
    lmp = ("LAMMPS FIRE %.1f s (%d steps, %d of %d increments converged); " % (
        tot["lammps_s"], tot["lammps_steps"], sum(1 for r in rows if r.get("conv_lmp")), len(rows))
           if a.lammps else "LAMMPS not run (--no-lammps); ")
    ratios = "ratios %sreference/ours %.0f" % (
        "LAMMPS/ours %.1f, " % (tot["lammps_s"] / tot["ours_s"]) if a.lammps and tot["ours_s"] else "",
        tot["reference_est_s"] / tot["ours_s"] if tot["ours_s"] else float("nan"))
    print(ours + lmp + "reference protocol (2e6 QV steps per increment) estimated %.0f s; " % tot["reference_est_s"]
          + ratios, flush=True)
    shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
