"""Regenerate tests/data/reference.yaml: the force, energy and trajectory reference of the core.

    PYTHONPATH=build/python /usr/bin/python3 tests/data/regenerate.py [--check]

Each case builds a network from a seed, brings it to a state with realistic overlaps and
records, at one and at two threads:
- the forces' SHA-256 (their float64 bytes, little-endian, node-major): the "same bits" claim;
- the energies by term and the virial, to a relative tolerance (their sums may be reordered);
- for the trajectory cases, the SHA-256 of the positions and velocities after a fixed number of
  quenched-Verlet or FIRE steps (split runs and the shared arrays).
Bits are those of the machine and build named in the file (x86-64 with AVX-512, -march=native):
tests/python/test_reference_data.py compares the checksums only there and the tolerances
everywhere. --check compares instead of writing (what the test does).
"""
import argparse
import datetime
import hashlib
import os
import subprocess
import sys

import numpy as np
import yaml

import yadefiber as yf

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, "reference.yaml")
ENERGY_TOLERANCE = 1e-12  # relative, of each term and of the virial's largest component


def sha(a):
    return hashlib.sha256(np.ascontiguousarray(a, dtype="<f8").tobytes()).hexdigest()


def _relaxed(net, steps):
    if steps:
        yf.FireIntegrator(tolerance=1e-300).run(net, steps)
    return net


def networks():
    """name -> (description, a function building the network)."""
    def sheared():
        net = yf.FiberNetwork.random(300, 10, 0.3, seed=3)
        h = np.array(net.hSize, dtype=float)
        h[0, 1] += 0.2 * h[1, 1]
        net.deformCell(h.tolist(), "fibers")
        return _relaxed(net, 100)
    return {
        "a20-dense": ("150 fibers, alpha 20, rho 0.23 (about 4.6/alpha), seed 1, 200 FIRE steps: the half list's "
                      "Dense sums at one thread", lambda: _relaxed(yf.FiberNetwork.random(150, 20, 0.23, seed=1), 200)),
        "a20-sparse": ("150 fibers, alpha 20, rho 0.115, seed 2, 200 FIRE steps: PerBlock sums",
                       lambda: _relaxed(yf.FiberNetwork.random(150, 20, 0.115, seed=2), 200)),
        "a10-sheared": ("300 fibers, alpha 10, rho 0.3, seed 3, sheared by 0.2 in xy, 100 FIRE steps: the triclinic "
                        "minimum image", sheared),
        "a50-large": ("2700 fibers, alpha 50, rho 0.09, seed 4 (135000 nodes, above kLargeNetworkNodes: the full list "
                      "and prefetching at one thread), no relaxation",
                      lambda: yf.FiberNetwork.random(2700, 50, 0.09, seed=4)),
    }


def observe(net):
    e = net.energy()
    w = np.array(net.virial(), dtype=float)
    return dict(forces_sha256=sha(net.forces()), stretch=float(e["stretch"]), bend=float(e["bend"]),
                contact=float(e["contact"]), virial=[[float(x) for x in row] for row in w])


def trajectory(net, kind, steps, threads, split):
    yf.setNumThreads(threads)
    net = net.copy()
    if kind == "quench":
        yf.QuenchedVerletIntegrator(tolerance=0.0, splitSteps=split).run(net, steps)
    else:
        yf.FireIntegrator(tolerance=1e-300, splitSteps=split).run(net, steps)
    return dict(positions_sha256=sha(net.pos), velocities_sha256=sha(net.vel))


TRAJECTORIES = (("quench", 300), ("fire", 300))


def compute():
    cases = {}
    for name, (desc, build) in networks().items():
        yf.setNumThreads(1)
        net = build()
        case = dict(description=desc, nodes=int(net.numNodes), observables={})
        for threads in (1, 2):
            yf.setNumThreads(threads)
            case["observables"]["threads%d" % threads] = observe(net)
        if name in ("a20-dense", "a20-sparse"):
            case["trajectories"] = {}
            for kind, steps in TRAJECTORIES:
                for threads, split in ((1, True), (2, True), (2, False)):
                    key = "%s-%d-threads%d%s" % (kind, steps, threads, "" if split else "-shared")
                    case["trajectories"][key] = trajectory(net, kind, steps, threads, split)
        cases[name] = case
    yf.setNumThreads(1)
    return cases


def header():
    try:
        commit = subprocess.run(["git", "-C", HERE, "rev-parse", "--short", "HEAD"], capture_output=True,
                                text=True).stdout.strip()
    except OSError:
        commit = "unknown"
    return dict(
        generated=datetime.date.today().isoformat(), commit=commit,
        regenerate="PYTHONPATH=build/python /usr/bin/python3 tests/data/regenerate.py",
        machine="x86-64 with AVX-512F and AVX-512VL, built with -march=native (FIBER_NATIVE=ON)",
        energy_tolerance=ENERGY_TOLERANCE,
        note="the checksums hold on the machine and build named here; the energies and virial within "
             "energy_tolerance (relative) everywhere")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--check", action="store_true", help="compare with reference.yaml instead of writing it")
    a = p.parse_args(argv)
    cases = compute()
    if a.check:
        with open(OUT) as f:
            ref = yaml.safe_load(f)
        bad = [n for n in cases if cases[n] != ref["cases"].get(n)]
        print("differ:", bad or "none")
        return 1 if bad else 0
    with open(OUT, "w") as f:
        yaml.safe_dump(dict(header(), cases=cases), f, sort_keys=False, width=110)
    print("wrote", OUT)
    return 0


if __name__ == "__main__":
    sys.exit(main())
