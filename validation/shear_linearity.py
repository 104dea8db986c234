"""The linear regime of the shear modulus (issue 30): G of relaxed states along the alpha = 20
compression at shears gamma = 2e-3, 1e-3 (the moduli runs' value), 5e-4 and 2.5e-4.

    nice /usr/bin/python3 validation/shear_linearity.py [--out validation/runs/a20-G-linearity]
        [--every 3] [--alpha 20] [--seed 1]

The compression is the moduli runs' (validation/runs.py, a20-G-s1): N_F = 400 fibers from
FiberNetwork.random(seed), 4 % increments from 0.5 to 2.2 x 4.6/alpha, FIRE to 1e-5. At every
`every`-th increment with z >= 1 (and the first one), yadefiber.mechanics.ShearProbe (the moduli
runs' settings: the state relaxed further to 1e-7, then +-gamma in xy, fibers' centres on the
affine map, FIRE to 1e-7) measures G at each gamma, and the affine G. In the linear regime G
does not depend on gamma; the ratio G(gamma)/G(1e-3) shows how far it holds.
Writes OUT/linearity.csv (one row per state and gamma) and OUT/summary.json. Minutes on one
thread.
"""
import argparse
import csv
import json
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(os.path.dirname(HERE), "build", "python"))

import yadefiber  # noqa: E402
from yadefiber import compress as C  # noqa: E402
from yadefiber.mechanics import ShearProbe  # noqa: E402

GAMMAS = (2e-3, 1e-3, 5e-4, 2.5e-4)
COLUMNS = ["increment", "density", "contacts_per_fiber", "gamma", "G", "G_affine", "ratio_to_1e-3", "converged"]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default=os.path.join(HERE, "runs", "a20-G-linearity"))
    p.add_argument("--alpha", type=int, default=20)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--fibers", type=int, default=400)
    p.add_argument("--every", type=int, default=3, help="probe every k-th increment with z >= 1 (default 3)")
    p.add_argument("--threads", type=int, default=1)
    a = p.parse_args(argv)
    yadefiber.setNumThreads(a.threads)
    rc = 4.6 / a.alpha
    rho0, rho1 = round(0.5 * rc, 6), round(min(2.2 * rc, 0.7), 6)
    net = yadefiber.FiberNetwork.random(nFibers=a.fibers, alpha=a.alpha, density=rho0, seed=a.seed)
    comp = C.FiberIsoCompressor(net, relax="fire", tolerance=C.TOLERANCE, maxSteps=C.MAX_STEPS)
    probe = ShearProbe(relax="fire", tolerance=1e-7, maxSteps=200000)
    os.makedirs(a.out, exist_ok=True)
    rows, probed, t0 = [], 0, time.time()
    for row in comp.compress(C.densitySchedule(rho0, rho1, 0.04)):
        if row["contacts_per_fiber"] < 1:
            continue
        probed += 1
        if (probed - 1) % a.every:
            continue
        got = {g: probe.measure(net, g) for g in GAMMAS}
        for g in GAMMAS:
            m = got[g]
            rows.append({"increment": row["increment"], "density": row["density"],
                         "contacts_per_fiber": row["contacts_per_fiber"], "gamma": g, "G": m["G"],
                         "G_affine": m["G_affine"], "ratio_to_1e-3": m["G"] / got[1e-3]["G"] if got[1e-3]["G"] else "",
                         "converged": int(m["converged"])})
        print("increment %d rho %.4f z %.2f: G %s" % (row["increment"], row["density"], row["contacts_per_fiber"],
              " ".join("%.3g" % got[g]["G"] for g in GAMMAS)), flush=True)
    with open(os.path.join(a.out, "linearity.csv.tmp"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        w.writerows(rows)
    os.replace(os.path.join(a.out, "linearity.csv.tmp"), os.path.join(a.out, "linearity.csv"))
    with open(os.path.join(a.out, "summary.json"), "w") as f:
        json.dump({"alpha": a.alpha, "seed": a.seed, "fibers": a.fibers, "rho0": rho0, "rho1": rho1, "increment": 0.04,
                   "tolerance": C.TOLERANCE, "probe_tolerance": 1e-7, "gammas": list(GAMMAS), "every": a.every,
                   "wall_s": time.time() - t0, "yadefiber": yadefiber.__version__, "finished": True}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
