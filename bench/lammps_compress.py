"""Time per increment and node-steps per second of the LAMMPS compression driver
(yadefiber.lammps_compress) at np 1 and 2, beside ours (FiberIsoCompressor, FIRE, one
thread and two) at the same tolerance, measured in the same run; a weak scaling from np 1 to 2;
and the accuracy of the tabulated styles on the relaxed states.

Run:  nice -n 10 /usr/bin/python3 bench/lammps_compress.py [--increments 3] [--out bench/results/lammps_compress]

For alpha = 20 and 50 (N_F = 400): our relaxed start (an overlapping random network at
rho_start, relaxed by our FIRE to the tolerance; saved as a checkpoint), then --increments
increments of 3 % from it, by ours and by the driver from that checkpoint (mpirun -np 1 and 2).
Time per increment = the CSV's wall_s (affine step, relaxation, gathers, contacts, checkpoint);
node-steps per second = N x FIRE iterations / wall_s. Weak scaling: a fixed-work run (tol 1e-12,
a budget of --weak-steps iterations, one increment) of the alpha = 20 network at np 1 and of a
twice larger one (N_F = 800, same density) at np 2; efficiency = (node-steps/s at np 2) /
(2 x node-steps/s at np 1). Accuracy: on the last relaxed state of each driver run, LAMMPS's
energy split against ours on the gathered positions (relative) and max |F_LAMMPS - F_ours| /
max |F_ours| (forces by a `run 0` in a LAMMPS session of the checkpoint).
Writes OUT.json and OUT.txt.
"""
import argparse
import csv
import json
import os
import shutil
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
PYTHON = "/usr/bin/python3"
sys.path.insert(0, os.path.join(ROOT, "build", "python"))

import numpy as np  # noqa: E402

import yadefiber  # noqa: E402
from yadefiber import compress as C  # noqa: E402

CASES = [(20, 0.25), (50, 0.11)]   # (alpha, rho at the start): entangled, just past rho_c

FORCES = r'''
import sys, json
import numpy as np
from mpi4py import MPI
from yadefiber import compress as C
from yadefiber._lammps_mpi import LammpsFibers
net, _ = C.loadCheckpoint(sys.argv[1])
s = LammpsFibers(MPI.COMM_WORLD, net, sys.argv[2])
s.loadExact(net.pos)
obs = s.observe()
pos, vel, f = s.gather(forces=True)
s.close()
ours = net.forces()
e = net.energy()
json.dump({"force": float(np.max(np.abs(f - ours)) / np.max(np.abs(ours))),
           "energy": {k: (obs[k] - e[k]) / e[k] for k in ("stretch", "bend", "contact", "total")},
           "pressure": (obs["pressure"] - net.pressure()) / net.pressure()}, open(sys.argv[3], "w"))
'''


def env():
    e = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=os.path.join(ROOT, "build", "python"))
    return e


def readCsv(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def mpirun(n, args, timeout=3600):
    cmd = ["mpirun", "--allow-run-as-root", "--oversubscribe", "-np", str(n), PYTHON] + args
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env())
    if p.returncode:
        raise RuntimeError("%s failed:\n%s\n%s" % (" ".join(cmd), p.stdout[-2000:], p.stderr[-2000:]))
    return p


def start(path, alpha, fibers, rho, tol):
    if os.path.exists(path):          # the relaxed start of an earlier, interrupted run
        return C.loadCheckpoint(path)[0]
    net = yadefiber.FiberNetwork.random(nFibers=fibers, alpha=alpha, density=rho, seed=1)
    comp = C.FiberIsoCompressor(net, relax="fire", tolerance=tol, maxSteps=200000)
    comp.step(rho)
    C.saveCheckpoint(path, net)
    return net


def ours(path, rho1, inc, tol, steps, threads):
    yadefiber.setNumThreads(threads)
    net, _ = C.loadCheckpoint(path)
    comp = C.FiberIsoCompressor(net, relax="fire", tolerance=tol, maxSteps=steps)
    rows = list(comp.compress(C.densitySchedule(net.density, rho1, inc)))
    return [{"wall_s": r["wall_s"], "steps": r["steps"], "z": r["contacts_per_fiber"], "E": r["energy_per_fiber"],
             "converged": r["converged"]} for r in rows], net.numNodes


def driver(n, path, out, rho1, inc, tol, steps):
    shutil.rmtree(out, ignore_errors=True)
    t0 = time.perf_counter()
    mpirun(n, ["-m", "yadefiber.lammps_compress", "--from-checkpoint", path, "--rho1", repr(rho1), "--increment",
               repr(inc), "--tol", repr(tol), "--steps", str(steps), "--out", out, "--quiet"])
    total = time.perf_counter() - t0
    rows = readCsv(os.path.join(out, "compress.csv"))
    return [{"wall_s": float(r["wall_s"]), "steps": int(r["steps"]), "z": float(r["contacts_per_fiber"]),
             "E": float(r["energy_per_fiber"]), "converged": r["converged"] == "1"} for r in rows], total


def summarize(rows, nodes):
    wall = sum(r["wall_s"] for r in rows)
    steps = sum(r["steps"] for r in rows)
    return {"s_per_increment": wall / len(rows), "node_steps_per_s": nodes * steps / wall, "steps": steps,
            "rows": rows}


def main(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--increments", type=int, default=3)
    p.add_argument("--tol", type=float, default=1e-5)
    p.add_argument("--steps", type=int, default=100000)
    p.add_argument("--weak-steps", dest="weakSteps", type=int, default=2000)
    p.add_argument("--out", default=os.path.join(HERE, "results", "lammps_compress"))
    a = p.parse_args(argv)
    work = a.out + "_work"
    os.makedirs(work, exist_ok=True)
    res = {"load_start": os.getloadavg(), "tol": a.tol, "increments": a.increments, "cases": [],
           "host": os.uname().nodename, "cpus": os.cpu_count()}
    for alpha, rho in CASES:
        ck = os.path.join(work, "start_a%d.npz" % alpha)
        net = start(ck, alpha, 400, rho, a.tol)
        rho1 = net.density * 1.03 ** a.increments
        case = {"alpha": alpha, "fibers": 400, "nodes": net.numNodes, "rho_start": net.density, "rho1": rho1}
        for t in (1, 2):
            rows, nodes = ours(ck, rho1, 0.03, a.tol, a.steps, t)
            case["ours_%dt" % t] = summarize(rows, nodes)
        for n in (1, 2):
            out = os.path.join(work, "lmp_a%d_np%d" % (alpha, n))
            rows, total = driver(n, ck, out, rho1, 0.03, a.tol, a.steps)
            case["lammps_np%d" % n] = summarize(rows, net.numNodes)
            case["lammps_np%d" % n]["process_s"] = total
        acc = os.path.join(work, "acc_a%d.json" % alpha)
        script = os.path.join(work, "forces.py")
        with open(script, "w") as f:
            f.write(FORCES)
        mpirun(1, [script, os.path.join(work, "lmp_a%d_np1" % alpha, "checkpoint.npz"),
                   os.path.join(work, "acc_a%d" % alpha), acc])
        with open(acc) as f:
            case["accuracy"] = json.load(f)
        res["cases"].append(case)
        print(json.dumps({k: v for k, v in case.items() if k != "rows"}, default=str)[:400], flush=True)
    # weak scaling: fixed work (tol far below reach, one increment of weak-steps iterations)
    weak = {}
    for n, fibers in ((1, 400), (2, 800)):
        ck = os.path.join(work, "weak_%d.npz" % fibers)
        net = start(ck, 20, fibers, 0.25, a.tol)
        out = os.path.join(work, "weak_np%d" % n)
        rows, total = driver(n, ck, out, net.density * 1.01, 0.01, 1e-12, a.weakSteps)
        weak["np%d" % n] = dict(summarize(rows, net.numNodes), nodes=net.numNodes)
    weak["efficiency"] = weak["np2"]["node_steps_per_s"] / (2 * weak["np1"]["node_steps_per_s"])
    res["weak"] = weak
    res["load_end"] = os.getloadavg()
    with open(a.out + ".json", "w") as f:
        json.dump(res, f, indent=1)
    # the 1-minute load before the first timing: other work on the host (1 or more: a loaded host,
    # whose two-process and two-thread rows measure its contention, not scaling)
    state = "idle at the start" if res["load_start"][0] < 1.0 else "LOADED, figures are indicative"
    lines = ["LAMMPS compression driver vs ours (bench/lammps_compress.py), tol %g, %d increments of 3 %% from our "
             "relaxed start; load average %.2f at the start, %.2f at the end (%s)"
             % (a.tol, a.increments, res["load_start"][0], res["load_end"][0], state),
             "", "| alpha | N | code | s / increment | FIRE steps | node-steps / s |", "|---|---|---|---|---|---|"]
    for c in res["cases"]:
        for k, name in (("ours_1t", "ours 1 thread"), ("ours_2t", "ours 2 threads"), ("lammps_np1", "LAMMPS np 1"),
                        ("lammps_np2", "LAMMPS np 2")):
            r = c[k]
            lines.append("| %d | %d | %s | %.3g | %d | %.3g |" % (c["alpha"], c["nodes"], name, r["s_per_increment"],
                                                              r["steps"], r["node_steps_per_s"]))
    lines += ["", "weak scaling (alpha 20, rho 0.25, %d fixed FIRE iterations): np 1 N=%d %.3g node-steps/s, np 2 "
              "N=%d %.3g node-steps/s, efficiency %.2f" % (a.weakSteps, weak["np1"]["nodes"],
                                                          weak["np1"]["node_steps_per_s"], weak["np2"]["nodes"],
                                                          weak["np2"]["node_steps_per_s"], weak["efficiency"]), ""]
    for c in res["cases"]:
        acc = c["accuracy"]
        lines.append("alpha %d, last relaxed state: energy rel. error stretch %.2g bend %.2g contact %.2g total %.2g; "
                     "pressure %.2g; max|dF|/max|F| %.2g" % (c["alpha"], acc["energy"]["stretch"],
                                                             acc["energy"]["bend"], acc["energy"]["contact"],
                                                             acc["energy"]["total"], acc["pressure"], acc["force"]))
    for c in res["cases"]:
        zs = [(r["z"], s["z"]) for r, s in zip(c["ours_1t"]["rows"], c["lammps_np2"]["rows"])]
        lines.append("alpha %d: z ours / LAMMPS np 2 per increment: %s" % (c["alpha"], ", ".join(
            "%.3f/%.3f" % p for p in zs)))
    with open(a.out + ".txt", "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))
    shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main(sys.argv[1:])
