"""Speed against error of the static relaxation: which method reaches the relaxed state cheapest.

    /usr/bin/python3 validation/speed_vs_error.py [--alphas 20,50] [--factors 1.3,2.0] [--quick] [--keep]

Problem: the relaxation of one compression increment, the unit of work of the reference
protocol. For alpha in --alphas and rho in (1.3 rho_c, 2 rho_c) with rho_c = 4.6/alpha (1.3 rho_c
is the end of our transition for alpha = 20; at rho_c itself the relaxed network is free, with
z = E = 0, and relative errors mean nothing), N_F = 400
fibers placed at random at 0.5 rho_c (seed 1) are compressed with FIRE (tol 1e-5) in 10 %
density steps to rho/1.04; the cell is then shrunk affinely to rho (fibers translated rigidly):
that unrelaxed state is the start of every method below (cached in validation/runs/sve-*.npz).

- reference: FIRE to max|F| D/K_B < 1e-9 (tightly converged);
- quenched Verlet (the reference's method) at dtFactor 0.16 (K_B dt^2/(m D^2), the reference
  value) and 0.32, observed along one trajectory after 1e4 ... 2e6 steps (the budget);
- FIRE 2.0 at tolerances 1e-3 ... 1e-7 (default parameters), and at tolerance 1e-5 with
  dtFactor 0.08 / 0.32 and dtMaxRatio 2.

For each: CPU seconds of this single-threaded process (time.process_time, robust to other jobs
on the machine), steps, the final residual, and the relative errors in contacts per fiber,
E/N_F and pressure against the reference. Writes OUT/speed_vs_error.json, .md (table) and
.png (error against CPU time, Pareto front marked). A script that prints numbers, not a test.
"""
import argparse
import json
import os
import sys
import time

import yadefiber
from yadefiber import compress as C

HERE = os.path.dirname(os.path.abspath(__file__))
CACHE = os.path.join(HERE, "runs")


def startState(alpha, rho, nf=400, seed=1):
    """The unrelaxed state at rho (see module doc; fibers placed with `seed`), from the cache
    when present."""
    os.makedirs(CACHE, exist_ok=True)
    path = os.path.join(CACHE, "sve-a%d-rho%.5f%s%s.npz" % (alpha, rho, "" if seed == 1 else "-s%d" % seed,
                                                          "" if nf == 400 else "-nf%d" % nf))
    if os.path.exists(path):
        return C.loadCheckpoint(path)[0]
    rc = 4.6 / alpha
    net = yadefiber.FiberNetwork.random(nFibers=nf, alpha=alpha, density=0.5 * rc, seed=seed)
    comp = C.FiberIsoCompressor(net, relax="fire", tolerance=1e-5, maxSteps=200000)
    comp.relaxHere()
    for r in C.densitySchedule(0.5 * rc, rho / 1.04, 0.10):
        comp.step(r)
    net.scaleCell((net.density / rho) ** (1.0 / 3.0), "fibers")
    net.vel[:] = 0.0
    C.saveCheckpoint(path, net)
    return net


def measure(net):
    o = C.observe(net)
    return {"z": o["contacts_per_fiber"], "E": o["energy_per_fiber"], "P": o["pressure"]}


def errors(obs, ref):
    # relative errors; z's is taken against max(z_ref, 1) so that a free network (z_ref = 0)
    # gives the number of contacts per fiber wrongly kept
    floors = {"z": 1.0, "E": 1e-300, "P": 1e-300}

    def rel(k):
        return abs(obs[k] - ref[k]) / max(abs(ref[k]), floors[k])
    return {"err_z": rel("z"), "err_E": rel("E"), "err_P": rel("P")}


def runFire(start, tol, maxSteps, **kw):
    net = start.copy()
    f = yadefiber.FireIntegrator(tolerance=tol, **kw)
    t0 = time.process_time()
    try:
        r = f.run(net, maxSteps)
    except yadefiber.InstabilityError as e:  # a setting that blows up is a result, not a crash
        return None, {"cpu_s": time.process_time() - t0, "steps": e.step, "unstable": str(e)}
    return net, {"cpu_s": time.process_time() - t0, "steps": r.steps, "residual": r.residual,
                 "converged": bool(r.converged)}


def runQuench(start, budgets, dtFactor):
    """One quenched-Verlet trajectory observed at each budget (a fixed-budget run is a prefix)."""
    net = start.copy()
    q = yadefiber.QuenchedVerletIntegrator(tolerance=0.0, dtFactor=dtFactor)
    done, cpu, out = 0, 0.0, []
    for b in budgets:
        t0 = time.process_time()
        try:
            r = q.run(net, b - done)
        except yadefiber.InstabilityError as e:
            out.append((b, None, cpu + time.process_time() - t0, {"unstable": str(e), "step": done + e.step}))
            break
        cpu += time.process_time() - t0
        done = b
        out.append((b, r.residual, cpu, measure(net)))
    return out


def pareto(points):
    """Indices of the points not dominated in (cpu_s, err_max)."""
    keep = []
    for i, p in enumerate(points):
        if not any(q["cpu_s"] <= p["cpu_s"] and q["err_max"] <= p["err_max"] and
                   (q["cpu_s"] < p["cpu_s"] or q["err_max"] < p["err_max"]) for q in points):
            keep.append(i)
    return keep


def study(alpha, rho, quick):
    start = startState(alpha, rho)
    refNet, refInfo = runFire(start, 1e-9, 400000 if quick else 2000000)
    ref = measure(refNet)
    print("alpha=%d rho=%.4f nodes=%d reference FIRE 1e-9: steps=%d residual=%.2e cpu=%.1f s z=%.3f E=%.4g P=%.4g"
          % (alpha, rho, start.numNodes, refInfo["steps"], refInfo["residual"], refInfo["cpu_s"], ref["z"], ref["E"],
             ref["P"]), flush=True)
    pts, unstable = [], []

    def add(method, setting, info, obs):
        if obs is None or "unstable" in obs or "unstable" in info:
            msg = (info.get("unstable") or obs.get("unstable")).split(":")[0]
            unstable.append({"method": method, "setting": setting, "cpu_s": info["cpu_s"], "error": msg})
            print("  %-28s UNSTABLE (%s)" % (method + " " + setting, msg), flush=True)
            return
        p = dict(alpha=alpha, rho=rho, method=method, setting=setting, **info, **obs, **errors(obs, ref))
        p["err_max"] = max(p["err_z"], p["err_E"], p["err_P"])
        pts.append(p)
        print("  %-28s steps=%8d cpu=%8.2f s residual=%.2e  err z=%.2e E=%.2e P=%.2e" % (
            method + " " + setting, p["steps"], p["cpu_s"], p["residual"], p["err_z"], p["err_E"], p["err_P"]),
            flush=True)

    for tol in ((1e-3, 1e-4, 1e-5, 1e-6) if quick else (1e-3, 1e-4, 1e-5, 1e-6, 1e-7)):
        net, info = runFire(start, tol, 300000)
        add("FIRE", "tol=%g" % tol, info, measure(net) if net else None)
    for kw in ({"dtFactor": 0.08}, {"dtFactor": 0.32}, {"dtMaxRatio": 2.0}):
        net, info = runFire(start, 1e-5, 300000, **kw)  # an unstable variant must not eat 2e6 steps
        add("FIRE", "tol=1e-05 " + " ".join("%s=%g" % i for i in kw.items()), info, measure(net) if net else None)
    full = [10000, 30000, 100000, 300000, 1000000, 2000000]
    for dtf, budgets in ((0.16, full[:4] if quick else full), (0.32, full[:3] if quick else full[:4])):
        for b, res, cpu, obs in runQuench(start, budgets, dtf):
            add("QV dtFactor=%g" % dtf, "budget=%d" % b, {"cpu_s": cpu, "steps": b, "residual": res,
                                                         "converged": res is not None and res <= 1e-5}, obs)
    for i in pareto(pts):
        pts[i]["pareto"] = True
    return {"alpha": alpha, "rho": rho, "nodes": start.numNodes, "reference": dict(refInfo, **ref), "points": pts,
            "unstable": unstable}


def writeOutputs(out, results):
    with open(os.path.join(out, "speed_vs_error.json"), "w") as f:
        json.dump(results, f, indent=1)
    lines = ["# Speed against error of one relaxation increment", "",
             "Generated by `/usr/bin/python3 validation/speed_vs_error.py` (see its docstring for the problem). "
             "CPU seconds of one thread; errors relative to FIRE converged to 1e-9; * = on the Pareto front "
             "(no other point both cheaper and more accurate in the largest of the three errors).", ""]
    for r in results:
        lines += ["## alpha = %d, rho = %.4f (%d nodes); reference: %d FIRE steps, residual %.1e, z = %.3f, "
                  "E/N_F = %.4g, P = %.4g" % (r["alpha"], r["rho"], r["nodes"], r["reference"]["steps"],
                                             r["reference"]["residual"], r["reference"]["z"], r["reference"]["E"],
                                             r["reference"]["P"]), "",
                  "| method | setting | steps | CPU s | residual | err z | err E/N_F | err P | |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for p in r["points"]:
            lines.append("| %s | %s | %d | %.2f | %.1e | %.1e | %.1e | %.1e | %s |" % (
                p["method"], p["setting"], p["steps"], p["cpu_s"], p["residual"], p["err_z"], p["err_E"], p["err_P"],
                "*" if p.get("pareto") else ""))
        for u in r.get("unstable", []):
            lines.append("Unstable: %s %s (%s, after %.1f CPU s)." % (u["method"], u["setting"], u["error"], u["cpu_s"]))
        lines.append("")
    with open(os.path.join(out, "speed_vs_error.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, len(results), figsize=(5.5 * len(results), 4.5), squeeze=False)
    for ax, r in zip(axes[0], results):
        methods = sorted({p["method"] for p in r["points"]})
        for m, mk in zip(methods, "osD^v"):
            ps = [p for p in r["points"] if p["method"] == m]
            ax.loglog([p["cpu_s"] for p in ps], [max(p["err_max"], 1e-12) for p in ps], mk + "-", label=m, alpha=0.8)
        front = sorted((p for p in r["points"] if p.get("pareto")), key=lambda p: p["cpu_s"])
        ax.step([p["cpu_s"] for p in front], [max(p["err_max"], 1e-12) for p in front], "k:", where="post",
                label="Pareto front")
        ax.set_xlabel("CPU s (1 thread)")
        ax.set_ylabel("max relative error (z, E/N_F, P)")
        ax.set_title("alpha=%d, rho=%.3f (rho alpha=%.2f)" % (r["alpha"], r["rho"], r["alpha"] * r["rho"]))
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "speed_vs_error.png"), dpi=110)


def main(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--alphas", default="20,50", help="comma-separated aspect ratios (default 20,50)")
    p.add_argument("--quick", action="store_true", help="shorter budgets (QV to 3e5, FIRE to 1e-6)")
    p.add_argument("--out", default=HERE, help="output directory (default validation/)")
    p.add_argument("--factors", default="1.3,2.0", help="densities in units of 4.6/alpha (default 1.3,2.0)")
    p.add_argument("--keep", action="store_true",
                   help="keep the studies of OUT/speed_vs_error.json at other (alpha, rho), replace the rest")
    p.add_argument("--combine", nargs="+", metavar="JSON", default=None,
                   help="run nothing: write OUT's table and plot from these speed_vs_error.json files")
    a = p.parse_args(argv)
    os.makedirs(a.out, exist_ok=True)
    if a.combine:
        results = []
        for path in a.combine:
            with open(path) as f:
                results += json.load(f)
        writeOutputs(a.out, sorted(results, key=lambda r: (r["alpha"], r["rho"])))
        return 0
    try:
        alphas = [int(s) for s in a.alphas.split(",")]
    except ValueError:
        p.error("invalid --alphas = %r: must be comma-separated integers" % a.alphas)
    try:
        factors = [float(s) for s in a.factors.split(",")]
    except ValueError:
        p.error("invalid --factors = %r: must be comma-separated numbers" % a.factors)
    yadefiber.setNumThreads(1)
    results = []
    old = os.path.join(a.out, "speed_vs_error.json")
    if a.keep and os.path.exists(old):
        with open(old) as f:
            results = json.load(f)
    for alpha in alphas:
        for f in factors:
            rho = f * 4.6 / alpha
            r = study(alpha, rho, a.quick)
            results = [x for x in results if not (x["alpha"] == alpha and abs(x["rho"] - rho) < 1e-12)] + [r]
            writeOutputs(a.out, results)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
