"""Speed and memory of yade-fiber's QuenchedVerletIntegrator against LAMMPS (and native YADE).

    PYTHONPATH=build-h3/python /usr/bin/python3 bench/benchmark.py [--quick] [--alphas 20,50] [--json OUT]

For each alpha and rho in (0.5, 1, 2) rho_c (rho_c = 4.6/alpha), N_F = 400 fibers from
FiberNetwork.random(seed=1), relaxed briefly with FIRE (realistic overlaps), it prints:

- ours: ns per node-step of QuenchedVerletIntegrator.run(net, steps) (forces, integration and
  neighbour-list upkeep amortised; wall time of the run call) with 1 and 2 threads; the
  one-thread run of each repeat pinned to one CPU, the first two CPUs in turn by repeat, and
  LAMMPS's serial run of that repeat to the same CPU (this machine's two virtual CPUs differ in
  speed by up to a third and change over the day; unpinned, a run lands on either);
  memory per node: net.memoryBytes()/N (the network: node arrays, topology, neighbour list),
  the peak during the timed run with 1 and 2 threads (the larger of the copy's memoryBytes()
  before and after the run, plus the run's scratchBytes: a second position buffer, the threads' private copies and remapped list), and
  the growth of the process RSS across building, relaxing and running the network, divided by N
  (includes Python/numpy temporaries);
- LAMMPS on the exported network (yadefiber.lammps.export: pair_style table linear 200001,
  bond/angle harmonic, fix nve = plain velocity Verlet with our dt): ns per atom-step from its
  "Loop time" (excludes its setup), serial `lmp` and `mpirun -np 2 lmp`, and its reported
  per-rank memory (summed over ranks) per atom;
- 2t/1t: the two-thread speed-up, and its ceiling on this machine: two independent one-thread
  runs at once, one pinned to each CPU (timePair), take a and b ns per node-step; two threads
  cannot do more node-steps per second than both together, so 2t/1t <= t1 (1/a + 1/b) (on this
  machine's virtual CPUs one of the two runs slows down while the other does not);
- ratios LAMMPS/ours (> 1: ours faster) at equal core counts, of the medians of --repeats (3)
  timings of ours and LAMMPS taken in turn (the machine's speed drifts within minutes);
- YADE: validation/yade_native.py (another engineer's native-YADE model), if present, called as
  `yade -jN -n -x validation/yade_native.py --input net.npz --time-steps K` for N = 1, 2, which
  prints {"ns_per_body_step": ...}; else "YADE: not available".

Then the linear-scaling rows: ns per node-step at ~1e4 and ~1e6 nodes (1e6 only without --quick),
unrelaxed and in a compression increment, with the neighbour-list builds and the list skin; the
sizes are timed in turn, in 3 rounds (the one-thread runs of a round pinned to one CPU, the
CPUs in turn), and the medians of the rounds compared; in a round the small network's 100 steps
(about a millisecond) are timed 21 times and the median taken. A table of the ratios repeat by
repeat follows the main table.
This is a script that prints numbers, not a test. The machine is shared: the load average is
printed with the results, read the numbers with it.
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

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

import yadefiber  # noqa: E402
import yadefiber.lammps as ylmp  # noqa: E402
from netio import readNetworkNpz, writeNetworkNpz  # noqa: E402

SOURCE = os.path.dirname(HERE)
YADE_NATIVE = os.path.join(SOURCE, "validation", "yade_native.py")


def machine():
    """The CPU this run is on, from /proc/cpuinfo: model name, family and model (AMD family 25
    is Zen 3/4, 26 Zen 5), the number of logical CPUs and the vector extensions the kernels
    can use (figures from different CPUs do not compare)."""
    info, count = {}, 0  # (left empty where /proc/cpuinfo cannot be read)
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, value = line.partition(":")
                key = key.strip()
                if key == "processor":
                    count += 1
                elif count == 1 and key in ("model name", "cpu family", "model", "flags"):
                    info[key] = value.strip()
    except OSError:
        pass
    flags = info.get("flags", "").split()
    return {"cpu": info.get("model name", "unknown"), "family": info.get("cpu family", "?"),
            "model": info.get("model", "?"), "cpus": count,
            "vector": " ".join(x for x in ("avx512f", "avx2") if x in flags) or "none"}


def rssBytes():
    """Current resident set size of this process (bytes), from /proc/self/status."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    return 0


class pinnedTo:
    """Within the block, the calling thread runs on CPU `cpu` only (None: no change)."""

    def __init__(self, cpu):
        self.cpu = cpu

    def __enter__(self):
        if self.cpu is not None:
            self.saved = os.sched_getaffinity(0)
            os.sched_setaffinity(0, {self.cpu})

    def __exit__(self, *exc):
        if self.cpu is not None:
            os.sched_setaffinity(0, self.saved)


def timeOurs(net, steps, threads, stats=None, afterWarmUp=None, cpu=None):
    """ns per node-step of QuenchedVerletIntegrator on a copy of net with `threads` threads;
    stats (a dict), when given, receives the neighbour-list builds of the timed steps and the
    list skin at the end; afterWarmUp, when given, is called between the warm-up and the timed run;
    cpu, when given (one thread only), the CPU the run is pinned to."""
    with pinnedTo(cpu):
        return _timeOurs(net, steps, threads, stats, afterWarmUp)


def _timeOurs(net, steps, threads, stats, afterWarmUp):
    yadefiber.setNumThreads(threads)
    work = net.copy()
    integ = yadefiber.QuenchedVerletIntegrator(tolerance=0.0)
    integ.run(work, 10)                       # warm-up: neighbour list, caches, thread pool
    if afterWarmUp is not None:
        afterWarmUp()
    builds, mem0 = work.numNeighborBuilds, work.memoryBytes()
    t0 = time.perf_counter()
    res = integ.run(work, steps)
    wall = time.perf_counter() - t0
    if stats is not None:
        stats["rebuilds"] = work.numNeighborBuilds - builds
        stats["listSkin"] = work.listSkin
        stats["peakBytes"] = max(mem0, work.memoryBytes()) + res.scratchBytes
    return 1e9 * wall / (steps * len(work.pos))


def timePair(npz, steps):
    """What this machine gives two threads at best: two independent one-thread runs at once, each
    pinned to one of the first two CPUs (child processes on the network written to `npz` by
    writeNetworkNpz, released together after their warm-ups); their ns per node-step [a, b], or
    None with fewer than two CPUs. The node-steps per second of two threads are at most those of
    the two together, 1/a + 1/b: the ceiling of the two-thread speed-up is t1 (1/a + 1/b), t1 a
    one-thread run alone."""
    cpus = sorted(os.sched_getaffinity(0))[:2]
    if len(cpus) < 2:
        return None
    env = dict(os.environ, OMP_NUM_THREADS="1")
    procs = [subprocess.Popen([sys.executable, os.path.abspath(__file__), "--pair-child", npz, str(steps), str(c)],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env) for c in cpus]
    try:
        for p in procs:
            if p.stdout.readline().strip() != "ready":
                raise RuntimeError("pair child failed before its timed run")
        for p in procs:                       # both released at once
            p.stdin.write("go\n")
            p.stdin.flush()
        return [float(p.communicate(timeout=600)[0].split()[-1]) for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()


def pairChild(npz, steps, cpu):
    """The child of timePair: pinned to `cpu`, the network of `npz` timed with one thread once the
    parent says go; prints "ready", then the ns per node-step."""
    os.sched_setaffinity(0, {cpu})
    d = readNetworkNpz(npz)
    net = yadefiber.FiberNetwork(pos=d["pos"], fiberOffsets=d["fiberOffsets"], cellSize=tuple(d["cellSize"]),
                                 D=float(d["D"]), KS=float(d["KS"]), KB=float(d["KB"]), KI=float(d["KI"]),
                                 mass=float(d["mass"]))

    def ready():
        print("ready", flush=True)
        sys.stdin.readline()
    print(timeOurs(net, steps, 1, afterWarmUp=ready), flush=True)


def runLammps(net, workdir, steps, nprocs, tablePoints, cpu=None):
    """(ns per atom-step from LAMMPS's loop time, memory bytes per atom summed over ranks); cpu, when
    given (serial runs), the CPU the run is pinned to (taskset)."""
    ylmp.export(net, workdir, pairStyle="table", angleStyle="harmonic", tablePoints=tablePoints, steps=steps,
                thermoEvery=steps, dumpForces=False)
    cmd = ["lmp", "-in", "in.fiber", "-log", "log.lammps", "-screen", "none"]
    if nprocs > 1:
        cmd = ["mpirun", "--allow-run-as-root", "--oversubscribe", "-np", str(nprocs)] + cmd
    elif cpu is not None and shutil.which("taskset"):
        cmd = ["taskset", "-c", str(cpu)] + cmd
    env = dict(os.environ, OMP_NUM_THREADS="1")
    r = subprocess.run(cmd, cwd=workdir, env=env, capture_output=True, text=True)
    with open(os.path.join(workdir, "log.lammps")) as f:
        log = f.read()
    if r.returncode != 0:
        raise RuntimeError("LAMMPS failed (%s):\n%s\n%s" % (" ".join(cmd), log[-2000:], r.stderr[-2000:]))
    loop, procs, nsteps, atoms = ylmp.readLoopTime(log)
    if atoms != len(net.pos):
        raise RuntimeError("LAMMPS lost atoms: %d of %d" % (atoms, len(net.pos)))
    mem = re.findall(r"Per MPI rank memory allocation \(min/avg/max\) = \S+ \| (\S+) \| \S+ Mbytes", log)
    memPerAtom = float(mem[-1]) * 2 ** 20 * procs / atoms if mem else float("nan")
    return 1e9 * loop / (nsteps * atoms), memPerAtom


def runYade(net, workdir, steps, threads):
    """ns per body-step from validation/yade_native.py, or None (with the reason) if it fails."""
    npz = writeNetworkNpz(net, os.path.join(workdir, "net.npz"))
    cmd = ["yade", "-j%d" % threads, "-n", "-x", YADE_NATIVE, "--input", npz, "--time-steps", str(steps)]
    try:
        r = subprocess.run(cmd, cwd=workdir, capture_output=True, text=True, timeout=600)
    except subprocess.TimeoutExpired:
        return None, "timeout"
    for line in reversed(r.stdout.splitlines()):
        if line.startswith("{"):
            try:
                return float(json.loads(line)["ns_per_body_step"]), ""
            except (ValueError, KeyError):
                break
    return None, "no JSON line (rc %d): %s" % (r.returncode, (r.stderr or r.stdout)[-300:].strip())


def buildNetwork(nFibers, alpha, rho, fireSteps, seed=1):
    net = yadefiber.FiberNetwork.random(nFibers, alpha, rho, seed=seed)
    res = yadefiber.FireIntegrator().run(net, fireSteps)
    net.vel[:] = 0.0                          # timed runs start from rest
    return net, res.residual


def fmt(x, spec="%.0f"):
    return "-" if x is None or x != x else spec % x


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="small networks and few steps (seconds)")
    ap.add_argument("--alphas", default="20,50", help="comma-separated aspect ratios (default 20,50)")
    ap.add_argument("--json", metavar="OUT", help="also write all figures to this JSON file")
    ap.add_argument("--steps", type=int, help="timed steps (default 2000, quick 200)")
    ap.add_argument("--yade-steps", type=int, help="timed YADE steps (default 100, quick 20)")
    ap.add_argument("--no-lammps", action="store_true", help="skip LAMMPS")
    ap.add_argument("--no-yade", action="store_true", help="skip native YADE")
    ap.add_argument("--table-points", type=int, default=200001, help="LAMMPS Hertz table size")
    ap.add_argument("--repeats", type=int, default=3,
                    help="timings of ours and LAMMPS per network, interleaved; medians compared (default 3)")
    ap.add_argument("--pair-child", nargs=3, metavar=("NPZ", "STEPS", "CPU"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.pair_child:
        return pairChild(args.pair_child[0], int(args.pair_child[1]), int(args.pair_child[2]))
    alphas = [int(a) for a in args.alphas.split(",")]
    nFibers = 40 if args.quick else 400
    steps = args.steps or (200 if args.quick else 2000)
    yadeSteps = args.yade_steps or (20 if args.quick else 100)
    fireSteps = 200
    haveLammps = shutil.which("lmp") is not None and not args.no_lammps
    haveMpi = shutil.which("mpirun") is not None
    haveYade = os.path.exists(YADE_NATIVE) and shutil.which("yade") is not None and not args.no_yade
    serialCpus = sorted(os.sched_getaffinity(0))[:2]  # (never empty)

    def serialCpu(r):
        """The CPU of the serial runs of repeat (or round) r: the first two CPUs in turn."""
        return serialCpus[r % len(serialCpus)]

    def serialCpuNames(count):
        return ", ".join(str(serialCpu(r)) for r in range(count))
    tmp = tempfile.mkdtemp(prefix="fiberbench")
    out = {"quick": args.quick, "steps": steps, "nFibers": nFibers, "repeats": args.repeats, "loadavg_start": os.getloadavg(),
           "version": yadefiber.__version__, "machine": machine(), "rows": [], "scaling": []}
    print("yade-fiber %s benchmark: N_F=%d, %d timed steps, FIRE %d steps first, medians of %d interleaved timings "
          "of ours and LAMMPS (serial runs of a repeat both pinned to cpu %s); load average %.2f %.2f %.2f"
          % ((yadefiber.__version__, nFibers, steps, fireSteps, args.repeats,
              serialCpuNames(args.repeats))
             + os.getloadavg()))
    m = out["machine"]
    print("machine: %s, family %s model %s, %d logical CPUs, %s" % (m["cpu"], m["family"], m["model"], m["cpus"], m["vector"]))
    if not haveYade:
        print("YADE: not available (%s)" % ("--no-yade" if args.no_yade else "no " + YADE_NATIVE))
    head = ("alpha rho/rc     N | ours ns/node-step 1t   2t | 2t/1t ceil | B/node net peak 1t 2t  RSS "
            "| LAMMPS ns/atom-step 1p   2p | B/atom | LAMMPS/ours 1   2 | YADE ns/body-step j1   j2")
    print(head)
    for alpha in alphas:
        for factor in (0.5, 1.0, 2.0):
            rho = factor * 4.6 / alpha
            rss0 = rssBytes()
            net, residual = buildNetwork(nFibers, alpha, rho, fireSteps)
            n = len(net.pos)
            row = {"alpha": alpha, "rho_over_rhoc": factor, "rho": rho, "N": n, "fireResidual": residual,
                   "contactsPerNode": None}
            # ours and LAMMPS interleaved, `repeats` times: the medians are compared (this machine's
            # speed drifts by tens of percent within minutes)
            ours, lmp, peak, pair, cpusUsed = {1: [], 2: []}, {}, {1: {}, 2: {}}, [], []
            pairNpz = writeNetworkNpz(net, os.path.join(tmp, "pair_a%d_r%g.npz" % (alpha, factor)))
            row["lammps_mem_per_atom"] = {}
            for rep in range(args.repeats):
                # the serial runs of a repeat, ours and LAMMPS's, on the same CPU, the CPUs taken in
                # turn: this machine's two virtual CPUs differ in speed by up to a third, and an
                # unpinned run lands on either
                cpu = serialCpu(rep)
                cpusUsed.append(cpu)
                for t in (1, 2):
                    ours[t].append(timeOurs(net, steps, t, peak[t], cpu=cpu if t == 1 else None))
                ab = timePair(pairNpz, steps)
                if ab is not None:
                    pair.append(ab)
                if rep == 0:
                    row["memoryBytes_per_node"] = net.memoryBytes() / n
                    row["peakBytes_per_node"] = {t: peak[t]["peakBytes"] / n for t in (1, 2)}
                    row["rssGrowth_per_node"] = (rssBytes() - rss0) / n
                if haveLammps:
                    for p in ((1, 2) if haveMpi else (1,)):
                        d = os.path.join(tmp, "lmp_a%d_r%g_p%d" % (alpha, factor, p))
                        ns, row["lammps_mem_per_atom"][p] = runLammps(net, d, steps, p, args.table_points,
                                                                      cpu=cpu if p == 1 else None)
                        lmp.setdefault(p, []).append(ns)
            row["ours_ns"] = {t: float(np.median(v)) for t, v in ours.items()}
            row["lammps_ns"] = {p: float(np.median(v)) for p, v in lmp.items()}
            row["samples"] = {"ours": ours, "lammps": lmp, "pair": pair, "serial_cpu": cpusUsed}
            # the two-thread speed-up and its ceiling on this machine (two one-thread runs at once)
            row["speedup_2t"] = row["ours_ns"][1] / row["ours_ns"][2]
            if pair:
                a, b = (float(np.median([p[k] for p in pair])) for k in (0, 1))
                row["pair_ns"] = [a, b]
                row["speedup_ceiling"] = row["ours_ns"][1] * (1 / a + 1 / b)
            row["yade_ns"] = {}
            if haveYade:
                for j in (1, 2):
                    ns, why = runYade(net, tmp, yadeSteps, j)
                    row["yade_ns"][j] = ns
                    if ns is None:
                        row.setdefault("yade_error", {})[j] = why
            ratio = {k: row["lammps_ns"][k] / row["ours_ns"][k] for k in row["lammps_ns"]}
            row["ratio_lammps_over_ours"] = ratio
            # the same ratios repeat by repeat (ours and LAMMPS's serial runs of a repeat on one CPU)
            row["by_repeat"] = {"lammps_over_ours": {k: [a / b for a, b in zip(v, ours[k])] for k, v in lmp.items()},
                                "speedup_2t": [a / b for a, b in zip(ours[1], ours[2])]}
            out["rows"].append(row)
            print("%5d %6.2f %6d | %20s %4s | %5s %4s | %10s %7s %2s %4s | %22s %4s | %6s | %13s %3s | %20s %4s"
                  % (alpha, factor, n, fmt(row["ours_ns"][1], "%.1f"), fmt(row["ours_ns"][2], "%.1f"),
                     fmt(row["speedup_2t"], "%.2f"), fmt(row.get("speedup_ceiling"), "%.2f"),
                     fmt(row["memoryBytes_per_node"]), fmt(row["peakBytes_per_node"][1]),
                     fmt(row["peakBytes_per_node"][2]), fmt(row["rssGrowth_per_node"]),
                     fmt(row["lammps_ns"].get(1)), fmt(row["lammps_ns"].get(2)),
                     fmt(row["lammps_mem_per_atom"].get(1)),
                     fmt(ratio.get(1), "%.2f"), fmt(ratio.get(2), "%.2f"),
                     fmt(row["yade_ns"].get(1)), fmt(row["yade_ns"].get(2))), flush=True)
            for j, why in row.get("yade_error", {}).items():
                print("   YADE -j%d failed: %s" % (j, why))
            del net

    print("by repeat (the serial runs of a repeat on the CPU named): alpha rho/rc | cpu | LAMMPS/ours 1 2 | 2t/1t")
    for row in out["rows"]:
        br = row["by_repeat"]
        for r, cpu in enumerate(row["samples"]["serial_cpu"]):
            print("%5d %6.2f | %3d | %13s %4s | %5.2f" % (
                row["alpha"], row["rho_over_rhoc"], cpu,
                fmt(br["lammps_over_ours"][1][r] if 1 in br["lammps_over_ours"] else None, "%.2f"),
                fmt(br["lammps_over_ours"][2][r] if 2 in br["lammps_over_ours"] else None, "%.2f"),
                br["speedup_2t"][r]))
    # linear scaling: same alpha (20), rho = rho_c/2, ~1e4 and ~1e6 nodes, both prepared and timed
    # alike, in two states: 'unrelaxed' (the same FIRE steps from the random placement: fast nodes
    # somewhere at every step, the list goes stale often) and 'increment' (relaxed by FIRE to 1e-4,
    # then one 3 % compression increment: the state a compression spends its time in). The sizes
    # are timed in turn, `rounds` times, and the medians compared: the large network's cost is
    # set by memory, which other tenants of the host share, and it drifts by tens of percent
    # within minutes.
    prep = 50 if args.quick else 200
    sizes = [(500, 100)] + ([] if args.quick else [(50000, 100)])
    rounds = 1 if args.quick else 3
    print("linear scaling (alpha=20, rho=rho_c/2; unrelaxed: FIRE %d steps first; increment: FIRE to 1e-4, "
          "then rho x 1.03; the sizes timed in turn, medians of %d rounds, the one-thread runs of a round on cpu "
          "%s; below 1e5 nodes a round is the median of 21 timings):"
          % (prep, rounds, serialCpuNames(rounds)))
    print("      N | state     | ours ns/node-step 1t   2t | list builds 1t 2t | list skin/D | steps | B/node")
    states = []  # (state, net, steps, prep result, memoryBytes per node) by size, then state
    for nf, nsteps in sizes:
        net, _ = buildNetwork(nf, 20, 0.5 * 4.6 / 20, prep)
        nsteps = nsteps if not args.quick else 50
        states.append(("unrelaxed", net.copy(), nsteps, None, net.memoryBytes() / len(net.pos)))
        res = yadefiber.FireIntegrator(tolerance=1e-4).run(net, 2000 if args.quick else 30000)
        net.scaleCell(1.03 ** (-1.0 / 3.0), mode="fibers")
        net.vel[:] = 0.0
        states.append(("increment", net, nsteps, res, net.memoryBytes() / len(net.pos)))
    samples = [{1: [], 2: []} for _ in states]
    stats = [{1: {}, 2: {}} for _ in states]
    for r in range(rounds):
        # (the one-thread runs of a round, of both sizes, on one CPU, the CPUs in turn by round)
        cpu = serialCpu(r)
        for k, (state, net, nsteps, _, _) in enumerate(states):
            # 100 steps of 1e4 nodes take about a millisecond, too short to time once on a shared
            # machine: the small network is timed `repeats` times (each on a fresh copy of the
            # same state) and the median taken; the large one (seconds) once
            repeats = 21 if len(net.pos) < 100000 else 1
            for t in (1, 2):
                samples[k][t].append(float(np.median([timeOurs(net, nsteps, t, stats[k][t], cpu=cpu if t == 1 else None)
                                                      for _ in range(repeats)])))
    for k, (state, net, nsteps, res, mem) in enumerate(states):
        rec = {"N": len(net.pos), "state": state, "steps": nsteps, "rounds": rounds, "samples": samples[k],
               "ours_ns": {t: float(np.median(samples[k][t])) for t in (1, 2)},
               "rebuilds": {t: stats[k][t]["rebuilds"] for t in (1, 2)}, "listSkin": stats[k][1]["listSkin"],
               "memoryBytes_per_node": mem}
        if res is not None:
            rec["prep_residual"], rec["prep_steps"] = res.residual, res.steps
        out["scaling"].append(rec)
        print("%7d | %-9s | %20s %4s | %14d %2d | %11.2f | %5d | %6.0f" % (
            rec["N"], state, fmt(rec["ours_ns"][1]), fmt(rec["ours_ns"][2]), rec["rebuilds"][1],
            rec["rebuilds"][2], rec["listSkin"], nsteps, rec["memoryBytes_per_node"]), flush=True)
    del states
    for state in ("unrelaxed", "increment"):
        rs = [r for r in out["scaling"] if r["state"] == state]
        if len(rs) == 2:
            byRound = {t: " ".join("%.2f" % (b / a) for a, b in zip(rs[0]["samples"][t], rs[1]["samples"][t]))
                       for t in (1, 2)}
            print("%s: cost at %d nodes / cost at %d nodes = %.2f (1 thread), %.2f (2 threads); target <= 1.5; "
                  "by round %s (1 thread), %s (2 threads)"
                  % (state, rs[1]["N"], rs[0]["N"], rs[1]["ours_ns"][1] / rs[0]["ours_ns"][1],
                     rs[1]["ours_ns"][2] / rs[0]["ours_ns"][2], byRound[1], byRound[2]))
    out["loadavg_end"] = os.getloadavg()
    print("load average at the end: %.2f %.2f %.2f" % os.getloadavg())
    shutil.rmtree(tmp, ignore_errors=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1, default=str)
    return out


if __name__ == "__main__":
    main()
