"""Measure the error of the LAMMPS export's tabulated styles and of angle_style harmonic's clamp.

    PYTHONPATH=build-h3/python /usr/bin/python3 bench/lammps_accuracy.py

Prints, for each table size, max |F_lammps - F_ours| / max |F_ours| and the relative energy error
on (a) a dense random network relaxed briefly (contacts over all overlaps), (b) a pair scan of
two beads at 400 separations in (0.05 D, D), (c) three-node fibers bent by 1e-5..1e-1 rad from
straight. Numbers go into docs/LAMMPS.md. Needs `lmp` on PATH."""
import math
import os
import subprocess
import sys
import tempfile

import numpy as np

import yadefiber
import yadefiber.lammps as ylmp


def run(net, directory, **kw):
    ylmp.export(net, directory, **kw)
    env = dict(os.environ, PYTHONPATH=directory, OMP_NUM_THREADS="1")
    r = subprocess.run(["lmp", "-in", "in.fiber", "-log", "none"], cwd=directory, env=env,
                       capture_output=True, text=True)
    if r.returncode:
        sys.exit(r.stdout[-2000:] + r.stderr)
    d = ylmp.readDump(os.path.join(directory, "fiber.forces"))
    return ylmp.readEnergies(r.stdout), np.c_[d["fx"], d["fy"], d["fz"]]


def errors(net, directory, **kw):
    E, F = run(net, directory, **kw)
    Fo = net.forces()
    e = net.energy()
    dF = np.abs(F - Fo).max() / np.abs(Fo).max()
    dE = abs(E["pe"] - e["total"]) / abs(e["total"])
    return dF, dE


def pairScan():
    """Pairs of beads (one per 2-node fiber, no bond between them) at separations 0.05..0.999 D,
    each pair in its own box far from the others: 400 pairs in one run."""
    r = np.linspace(0.05, 0.999, 400)
    pos, offs = [], [0]
    for k, rk in enumerate(r):
        c = np.array([3.0 * (k % 20), 3.0 * (k // 20), 0.0])
        # two single-node fibers
        pos += [c, c + [rk, 0, 0]]
        offs += [offs[-1] + 1, offs[-1] + 2]
    return yadefiber.FiberNetwork(np.array(pos), offs, cellSize=[60.0, 60.0, 3.0])


def bends(deviations):
    pos, offs = [], [0]
    for k, dev in enumerate(deviations):
        a = 0.5 * dev
        c = np.array([4.0 * k + 2, 2.0, 2.0])
        pos += [c + [-math.cos(a), math.sin(a), 0], c, c + [math.cos(a), math.sin(a), 0]]
        offs.append(offs[-1] + 3)
    return yadefiber.FiberNetwork(np.array(pos), offs, cellSize=[4.0 * len(deviations), 4.0, 4.0])


def main():
    tmp = tempfile.mkdtemp(prefix="lmpacc")
    net = yadefiber.FiberNetwork.random(40, 20, 0.46, seed=1)
    yadefiber.FireIntegrator().run(net, 200)
    print("dense network alpha=20, N_F=40, rho=0.46 (2 rho_c), 200 FIRE steps: N=%d, E=%s"
          % (len(net.pos), net.energy()))
    print("  pair python, angle harmonic : max|dF|/max|F| = %.3g, |dE|/E = %.3g"
          % errors(net, tmp + "/py", pairStyle="python"))
    for n in (10001, 100001, 200001, 1000001):
        print("  pair table linear %7d + angle table 180001: max|dF|/max|F| = %.3g, |dE|/E = %.3g"
              % ((n,) + errors(net, tmp + "/t%d" % n, tablePoints=n, angleStyle="table")))
    for n in (1801, 18001, 180001):
        print("  angle table linear %6d   : max|dF|/max|F| = %.3g, |dE|/E = %.3g"
              % ((n,) + errors(net, tmp + "/a%d" % n, pairStyle="python", angleStyle="table",
                               angleTablePoints=n)))
    scan = pairScan()
    print("pair scan, 400 separations 0.05..0.999 D:")
    print("  pair python                : max|dF|/max|F| = %.3g, |dE|/E = %.3g"
          % errors(scan, tmp + "/spy", pairStyle="python"))
    for n in (10001, 100001, 200001, 1000001):
        print("  pair table linear %7d   : max|dF|/max|F| = %.3g, |dE|/E = %.3g"
              % ((n,) + errors(scan, tmp + "/s%d" % n, tablePoints=n)))
    devs = [1e-5, 1e-4, 5e-4, 9e-4, 1.1e-3, 1e-2, 1e-1]
    b = bends(devs)
    Fo = b.forces()
    for style, n in (("harmonic", 0), ("table", 18001), ("table", 180001)):
        E, F = run(b, tmp + "/b%s%d" % (style, n), pairStyle="python", angleStyle=style,
                   angleTablePoints=max(n, 2))
        ratios = [np.linalg.norm(F[3 * k]) / np.linalg.norm(Fo[3 * k]) for k in range(len(devs))]
        label = "angle %s%s" % (style, " %d" % n if n else "")
        print("  %-18s F_lammps/F_ours on an end node at pi-theta = %s: %s; energy rel err %.2g"
              % (label, devs, " ".join("%.6g" % x for x in ratios),
                 abs(E["eangle"] - b.energy()["bend"]) / b.energy()["bend"]))


if __name__ == "__main__":
    main()
