"""Two builds of the module side by side: ns per node-step of QuenchedVerletIntegrator on the six
benchmark networks, the builds alternated in one run (the machine's speed drifts within minutes).

    /usr/bin/python3 bench/compare_builds.py --before OLD/python --after build/python \\
        [--steps 2000] [--repeats 4] [--threads 1,2] [--alphas 20,50]

OLD/python and build/python are the staged module directories of two builds (e.g. a build of the
commit before a change, in a worktree). The networks are benchmark.py's: N_F = 400 fibers from
FiberNetwork.random(seed=1) at rho = 0.5, 1 and 2 x 4.6/alpha, 200 FIRE steps, built once with the
"after" module and written to .npz. Each timing is a child process that imports one build and
times `steps` steps after a 10-step warm-up (benchmark.timeOurs), one-thread runs pinned to the
first CPU. The order alternates ABBA by repeat. Printed: the median ns per node-step of each build
and the ratio after/before (< 1: the change is faster), with the per-repeat ratios.
This is a script that prints numbers, not a test; read them with the load average it prints.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))


def child(args):
    """--child MODULE_DIR NPZ STEPS THREADS: print the ns per node-step of one timed run."""
    moduleDir, npz, steps, threads = args[0], args[1], int(args[2]), int(args[3])
    sys.path.insert(0, moduleDir)
    sys.path.insert(0, HERE)
    import yadefiber  # noqa: F401  (the build under test, first on the path)
    from benchmark import timeOurs
    from netio import readNetworkNpz
    d = readNetworkNpz(npz)
    net = yadefiber.FiberNetwork(pos=d["pos"], fiberOffsets=d["fiberOffsets"], cellSize=tuple(d["cellSize"]),
                                 D=float(d["D"]), KS=float(d["KS"]), KB=float(d["KB"]), KI=float(d["KI"]),
                                 mass=float(d["mass"]))
    cpu = sorted(os.sched_getaffinity(0))[0] if threads == 1 else None
    print(json.dumps({"ns": timeOurs(net, steps, threads, cpu=cpu), "module": yadefiber.__file__}))


def build(moduleDir, workdir, alphas):
    """The networks (name -> npz path), built with the module of moduleDir."""
    code = r"""
import sys, json
sys.path.insert(0, %r); sys.path.insert(0, %r)
from benchmark import buildNetwork
from netio import writeNetworkNpz
out = {}
for alpha in %r:
    for f in (0.5, 1.0, 2.0):
        net, _ = buildNetwork(400, alpha, f * 4.6 / alpha, 200)
        name = "a%%d-%%grhoc" %% (alpha, f)
        out[name] = writeNetworkNpz(net, %r + "/" + name + ".npz")
print(json.dumps(out))
""" % (moduleDir, HERE, list(alphas), workdir)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return json.loads(r.stdout.strip().splitlines()[-1])


def timeOne(moduleDir, npz, steps, threads):
    env = dict(os.environ, OMP_NUM_THREADS=str(threads))
    env.pop("PYTHONPATH", None)
    r = subprocess.run([sys.executable, os.path.abspath(__file__), "--child", moduleDir, npz, str(steps), str(threads)],
                       capture_output=True, text=True, env=env)
    if r.returncode != 0:
        raise RuntimeError("child failed: " + r.stderr[-500:])
    d = json.loads(r.stdout.strip().splitlines()[-1])
    if not d["module"].startswith(os.path.abspath(moduleDir)):
        raise RuntimeError("child imported %s, not the build in %s" % (d["module"], moduleDir))
    return d["ns"]


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "--child":
        return child(argv[1:])
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--before", required=True, help="staged module directory of the reference build")
    p.add_argument("--after", required=True, help="staged module directory of the changed build")
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--repeats", type=int, default=4)
    p.add_argument("--threads", default="1,2")
    p.add_argument("--alphas", default="20,50")
    a = p.parse_args(argv)
    before, after = os.path.abspath(a.before), os.path.abspath(a.after)
    threads = [int(t) for t in a.threads.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        nets = build(after, tmp, [int(x) for x in a.alphas.split(",")])
        print("load average at start: %.2f %.2f %.2f" % os.getloadavg())
        print("%-12s %2s %10s %10s %7s  per repeat" % ("network", "t", "before", "after", "ratio"))
        allRatios = []
        for name, npz in nets.items():
            for t in threads:
                tb, ta, ratios = [], [], []
                for r in range(a.repeats):
                    order = (before, after) if r % 2 == 0 else (after, before)
                    got = {m: timeOne(m, npz, a.steps, t) for m in order}
                    tb.append(got[before])
                    ta.append(got[after])
                    ratios.append(got[after] / got[before])
                mb, ma = statistics.median(tb), statistics.median(ta)
                allRatios.append(ma / mb)
                print("%-12s %2d %10.2f %10.2f %7.3f  %s" % (name, t, mb, ma, ma / mb,
                                                            " ".join("%.3f" % x for x in ratios)), flush=True)
        print("geometric mean of the ratios: %.3f" % statistics.geometric_mean(allRatios))
        print("load average at end: %.2f %.2f %.2f" % os.getloadavg())
    return 0


if __name__ == "__main__":
    sys.exit(main())
