"""The validation runs of the reference study: one place that names them, runs what is missing,
resumes what was interrupted, and skips what is finished.

Every run is one `scripts/compress.py` job in its own directory under validation/runs/<name>
(compress.csv, summary.json, checkpoint.npz written after every increment). A run whose
summary.json says finished is skipped; one with a checkpoint is continued with --resume, so a
killed campaign loses at most the increment in progress.

    /usr/bin/python3 validation/runs.py --list            # the campaign and the state of each run
    /usr/bin/python3 validation/runs.py [--jobs 2]        # run (or resume) everything missing
    /usr/bin/python3 validation/runs.py --quick           # the alpha = 20 row only (2 configurations)
    /usr/bin/python3 validation/runs.py --only a20-s1,a50-s1
    /usr/bin/python3 validation/runs.py --quick --runs /tmp/q && /usr/bin/python3 validation/report.py --runs /tmp/q --out /tmp/q

Protocol of every run (the reference's, Rodney et al. 2005): N_F straight fibers placed and
oriented independently at random (overlaps allowed; the first relaxation removes them) at
rho0 = 0.5 x 4.6/alpha, compressed in 4 % density increments up to 2.2 x 4.6/alpha (at most
0.7; alpha = 100: 5 % increments up to 3.5 x 4.6/alpha), each fiber translated rigidly with its centre on the affine map, then relaxed with FIRE
to max|F| D/K_B < 1e-5 (budget 1e5 steps). Configurations 1 and 2 differ by the seed.
The budget study repeats alpha = 20, configuration 1, at tolerances 1e-4 and 1e-6 and with the
reference's quenched Verlet at a fixed budget (1e5 steps per increment); the start study repeats
it from initial densities 0.25 and 0.75 x 4.6/alpha.
"""
import argparse
import json
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
RUNS_DIR = os.path.join(HERE, "runs")
RHO_C_REF = 4.6  # alpha * rho_c of the reference


def _run(name, alpha, seed, nf=400, K=1.0, inc=0.04, tol=1e-5, relax="fire", steps=100000, group="reference",
         rho1Factor=2.2, rho0Factor=0.5, KS=None, trace=False, freeStop=None, overlap=True, shearModulus=False,
         uniaxial=None, lengths=None, pores=False, quenchRule="node"):
    rc = RHO_C_REF / alpha
    return dict(name=name, group=group, alpha=alpha, seed=seed, fibers=nf, KS=K if KS is None else KS, KI=K, KB=1.0,
                rho0=round(rho0Factor * rc, 6), rho1=round(min(rho1Factor * rc, 0.7), 6), increment=inc, tol=tol,
                relax=relax, steps=steps, trace=trace, freeStop=freeStop, overlap=overlap, shearModulus=shearModulus,
                uniaxial=uniaxial, lengths=lengths, pores=pores, quenchRule=quenchRule)


#: The reference's own protocol (issue 26): quenched velocity Verlet, K_B dt^2/(m D^2) = 0.16, a
#: fixed 2e6 steps per increment, traced at log-spaced steps; an increment ends early only where
#: it is exactly relaxed (no contact and max|F| D/K_B < 1e-10).
PROTOCOL = dict(relax="quench", tol=0.0, steps=2000000, trace=True, freeStop=1e-10, group="protocol")


def protocolRuns():
    """The reference-protocol runs, in the order they are to be run: alpha = 20, 50 (N_F = 400)
    and 100 (N_F = 750), configurations 1 and 2, 4 % increments from 0.5 x 4.6/alpha up to
    2.2 x 4.6/alpha (alpha = 100: 3.5 x, where this project's FIRE runs still had not settled)."""
    out = []
    for alpha, nf, top in ((20, 400, 2.2), (50, 400, 2.2), (100, 750, 3.5)):
        for seed in (1, 2):
            out.append(_run("a%d-qv-s%d" % (alpha, seed), alpha, seed, nf=nf, rho1Factor=top, **PROTOCOL))
    return out


def sweepRuns():
    """The sweeps over what the reference leaves open (issue 26), with converged FIRE (alpha =
    20 and 50, configuration 1) unless named -qv: the initial placement (non-overlapping random
    sequential addition instead of independent placement), the start density (0.25 and 0.75 x
    4.6/alpha; alpha = 20 has them in the 'start' group), the stretch stiffness (K_S/K_B = 10 and
    100 with K_I/K_B = 1), and, under the reference protocol at alpha = 20, the increment size
    (1 % and 10 %; 4 % is a20-qv-s1), the quench rule (per velocity component) and the
    placement. a<alpha>-s1-base is the baseline they are compared with."""
    out = []
    for alpha in (20, 50):
        # the baseline, rerun with the code of the sweeps (a20-s1 and a50-s1 predate the fibers'
        # spatial numbering, so the same seed gives the same fibers in another order)
        out.append(_run("a%d-s1-base" % alpha, alpha, 1, group="sweep"))
        out.append(_run("a%d-s1-nooverlap" % alpha, alpha, 1, overlap=False, group="sweep"))
        for ks in (10.0, 100.0):
            out.append(_run("a%d-KS%g-s1" % (alpha, ks), alpha, 1, KS=ks, group="sweep"))
    for f in (0.25, 0.75):
        out.append(_run("a50-s1-start%g" % f, 50, 1, rho0Factor=f, group="sweep"))
    for inc in (0.01, 0.10):
        out.append(_run("a20-qv-s1-inc%g" % (100 * inc), 20, 1, inc=inc, **dict(PROTOCOL, group="sweep")))
    # the quench rule: each velocity component zeroed on its own where F_c v_c < 0
    out.append(_run("a20-qv-s1-qcomp", 20, 1, quenchRule="component", **dict(PROTOCOL, group="sweep")))
    # the sweep point that moved the FIRE transition most (the non-overlapping placement),
    # under the reference protocol: does it move the same way?
    out.append(_run("a20-qv-s1-nooverlap", 20, 1, overlap=False, **dict(PROTOCOL, group="sweep")))
    # the flexible fibers again, now that every increment records the contact number under other
    # definitions (K = 100: no pair closer than 0.996 D, yet the energy rises)
    out.append(_run("a20-K100-s1-defs", 20, 1, K=100.0, group="sweep"))
    # finite size: enough alpha = 100 fibers for a cell of 1.5 L at rho = 0.133 (the FIRE runs'
    # end of the transition; 750 fibers give 1.08 L already at 4.6/alpha)
    out.append(_run("a100-n5800-s1", 100, 1, nf=5800, inc=0.05, rho1Factor=3.5, group="finite-size"))
    return out


def moduliRuns():
    """The moduli beyond the reference (issue 30), alpha = 20 and 50, configurations 1 and 2:
    the isostatic compression with the shear modulus G measured at every increment with z >= 1
    (B comes from the same curve), and the oedometric compression along z (lateral cell fixed)
    over the same densities. Converged FIRE, as the reference campaign."""
    out = []
    for alpha in (20, 50):
        for seed in (1, 2):
            out.append(_run("a%d-G-s%d" % (alpha, seed), alpha, seed, shearModulus=True, group="moduli"))
            out.append(_run("a%d-oedo-s%d" % (alpha, seed), alpha, seed, uniaxial="z", group="moduli"))
    return out


def beyondRuns():
    """Polydispersity and the pore space (issue 31), converged FIRE as the reference campaign:
    a 50/50 mixture (by number) of alpha = 20 and 50 fibers (N_F = 400, configurations 1 and 2),
    whose rho_c is compared with those of the monodisperse runs (the schedule scaled by the
    number-average aspect ratio 35, up to 3 x 4.6/35, past alpha = 20's transition); and alpha =
    20, configuration 1, with the pore space measured at every increment."""
    return [_run("a20-50-mix-s%d" % seed, 35, seed, lengths="20:1,50:1", rho1Factor=3.0, group="beyond")
            for seed in (1, 2)] + [_run("a20-pores-s1", 20, 1, pores=True, group="beyond")]


def denseRuns():
    """The reference's exponent 3 (P, B ~ rho^3 for long fibers) is a limit: with its own form P ~
    rho^2 (rho - rho_c)^(a-1), the local slope d ln P / d ln rho = 2 + (a - 1) rho / (rho - rho_c)
    reaches 3 only where rho >> rho_c; at 2 rho_c it is 4 (a = 2). The reference campaign stops
    at 2.2-3.5 x 4.6/alpha. These runs continue alpha = 100 (a100-s1 and -s2's schedule
    and fibers) up to rho = 0.5, about 4 x their end of the transition, where the form's slope is
    3.3. Converged FIRE, as the reference campaign; configurations 1 and 2."""
    return [_run("a100-s%d-dense" % seed, 100, seed, nf=750, inc=0.05, rho1Factor=0.5 * 100 / RHO_C_REF, group="dense")
            for seed in (1, 2)]


def campaign():
    """The list of runs (dicts), cheapest group first."""
    runs = []
    for alpha in (10, 20, 30, 50, 100):
        # alpha = 100 (75,000 nodes): 5 % steps; up to 3.5 x 4.6/alpha, because the contacts
        # still grew at 2 x (z = 5.6 at rho = 0.092)
        big = dict(nf=750, inc=0.05, rho1Factor=3.5) if alpha == 100 else {}
        for seed in (1, 2):
            runs.append(_run("a%d-s%d" % (alpha, seed), alpha, seed, **big))
    for alpha in (20, 50):
        for K in (10.0, 100.0):
            runs.append(_run("a%d-K%g-s1" % (alpha, K), alpha, 1, K=K, group="flexibility"))
    runs.append(_run("a20-s1-tol1e-4", 20, 1, tol=1e-4, group="budget"))
    runs.append(_run("a20-s1-tol1e-6", 20, 1, tol=1e-6, steps=300000, group="budget"))
    for f in (0.25, 0.75):  # the reference does not give its initial density
        runs.append(_run("a20-s1-start%g" % f, 20, 1, rho0Factor=f, group="start"))
    # the reference's quenched Verlet at a fixed budget (1e5 steps per increment, 6 % steps: the
    # reference's 2e6 steps, about 11 min per increment here, would take 7 hours for 40 increments)
    runs.append(_run("a20-s1-qv1e5", 20, 1, tol=0.0, relax="quench", steps=100000, group="budget", rho1Factor=1.5,
                     inc=0.06))

    runs.extend(protocolRuns())
    runs.extend(sweepRuns())
    runs.extend(moduliRuns())
    runs.extend(beyondRuns())
    runs.extend(denseRuns())

    def cost(r):  # rough: nodes x steps per relaxation (~alpha, ~sqrt(K) through the time step)
        extra = {"a20-s1-tol1e-6": 2.0, "a20-s1-qv1e5": 1.5}.get(r["name"], 1.0)  # QV: wanted early
        extra *= 20.0 if r["relax"] == "quench" and r["steps"] >= 1000000 else 1.0  # 2e6 steps per increment
        extra *= 0.04 / r["increment"]  # increments in the schedule
        return r["alpha"] ** 2 * r["fibers"] * max(r["KS"], 1.0) ** 0.5 * extra
    return sorted(runs, key=cost)


QUICK = ("a20-s1", "a20-s2")


def state(run):
    """'finished', 'partial' (checkpoint present) or 'missing'."""
    d = os.path.join(RUNS_DIR, run["name"])
    try:
        with open(os.path.join(d, "summary.json")) as f:
            if json.load(f).get("finished"):
                return "finished"
    except (OSError, ValueError):
        pass
    return "partial" if os.path.exists(os.path.join(d, "checkpoint.npz")) else "missing"


def command(run, threads=1):
    """The yade command line of a run (continues it when it has a checkpoint)."""
    d = os.path.join(RUNS_DIR, run["name"])
    base = ["yade", "-n", "-x", os.path.join(ROOT, "scripts", "compress.py")]
    if state(run) == "partial":
        return base + ["--resume", d, "--threads", str(threads), "--quiet", "--no-plot"]
    args = ["--alpha", run["alpha"], "--fibers", run["fibers"], "--seed", run["seed"], "--rho0", run["rho0"],
            "--rho1", run["rho1"], "--increment", run["increment"], "--relax", run["relax"], "--tol", run["tol"],
            "--steps", run["steps"], "--KS", run["KS"], "--KB", run["KB"], "--KI", run["KI"],
            "--threads", threads, "--out", d, "--quiet", "--no-plot"]
    if run.get("trace"):
        args.append("--trace")
    if run.get("freeStop"):
        args += ["--free-stop", run["freeStop"]]
    if not run.get("overlap", True):
        args.append("--no-overlap")
    if run.get("shearModulus"):
        args.append("--shear-modulus")
    if run.get("uniaxial"):
        args += ["--uniaxial", run["uniaxial"]]
    if run.get("lengths"):
        args += ["--lengths", run["lengths"]]
    if run.get("pores"):
        args.append("--pores")
    if run.get("quenchRule", "node") != "node":
        args += ["--quench-rule", run["quenchRule"]]
    return base + [str(a) for a in args]


def main(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--list", action="store_true", help="print the campaign and each run's state, run nothing")
    p.add_argument("--quick", action="store_true", help="only the alpha = 20 runs (%s)" % ", ".join(QUICK))
    p.add_argument("--only", default=None, help="comma-separated run names")
    p.add_argument("--jobs", type=int, default=1, help="runs at the same time (default 1)")
    p.add_argument("--threads", type=int, default=1, help="threads of each run (default 1)")
    p.add_argument("--runs", default=None, help="directory of the runs (default validation/runs)")
    a = p.parse_args(argv)
    global RUNS_DIR
    if a.runs:
        RUNS_DIR = os.path.abspath(a.runs)
    runs = campaign()
    names = [r["name"] for r in runs]
    if a.only:
        want = a.only.split(",")
        bad = [w for w in want if w not in names]
        if bad:
            p.error("invalid --only: unknown run(s) %s; known: %s" % (", ".join(bad), ", ".join(names)))
        runs = [r for r in runs if r["name"] in want]
    elif a.quick:
        runs = [r for r in runs if r["name"] in QUICK]
    if a.jobs < 1:
        p.error("invalid --jobs = %d: must be >= 1" % a.jobs)
    if a.threads < 1:
        p.error("invalid --threads = %d: must be >= 1" % a.threads)
    if a.list:
        for r in runs:
            print("%-18s %-11s %-8s alpha=%-3d NF=%-3d K=%-5g rho %.4g->%.4g tol=%g %s" % (
                r["name"], r["group"], state(r), r["alpha"], r["fibers"], r["KS"], r["rho0"], r["rho1"], r["tol"],
                r["relax"]))
        return 0
    os.makedirs(RUNS_DIR, exist_ok=True)
    todo = [r for r in runs if state(r) != "finished"]
    running, failed, t0 = [], [], time.time()
    while todo or running:
        while todo and len(running) < a.jobs:
            r = todo.pop(0)
            if state(r) == "finished":  # finished meanwhile by another invocation
                continue
            os.makedirs(os.path.join(RUNS_DIR, r["name"]), exist_ok=True)
            log = open(os.path.join(RUNS_DIR, r["name"], "run.log"), "a")
            print("[%6.0f s] start %s (%s)" % (time.time() - t0, r["name"], state(r)), flush=True)
            running.append((r, subprocess.Popen(command(r, a.threads), stdout=log, stderr=subprocess.STDOUT, cwd=ROOT), log))
        time.sleep(1.0)
        for item in list(running):
            r, proc, log = item
            if proc.poll() is None:
                continue
            running.remove(item)
            log.close()
            ok = proc.returncode == 0 and state(r) == "finished"
            print("[%6.0f s] %s %s (exit %d)" % (time.time() - t0, "done " if ok else "FAILED", r["name"],
                                                 proc.returncode), flush=True)
            if not ok:
                failed.append(r["name"])
    if failed:
        print("failed runs (see validation/runs/<name>/run.log): " + ", ".join(failed), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
