"""The report's section on the reference's own protocol (quenched Verlet, 2e6 steps per
increment, traced), called by validation/report.py.

It reads the protocol runs (group 'protocol' of validation/runs.py) with their traces, and
sets beside them the converged FIRE runs of the same fibers and the reference:

- the transition by the trace criterion (z changes by at most f over the last decade of an
  increment's steps), by its variant with the retain condition, and by the energy and
  pressure criteria on trace-settled increments; how the result moves with f;
- the sweeps under the protocol (increment size, quench rule, placement) against a20-qv-s1;
- the scaling fits beyond each rho_c (energy, pressure, bulk modulus);
- z(t) inside the increments across the transition (a figure per alpha);
- the cell size against the fiber length at each rho_c, and contacts with a fiber's own image;
- the contact number at the transition under other contact definitions;
- the cost of every run, against LAMMPS at the same budget (from bench/results/benchmark.json).

The functions take the report module (``rep``) for its loaders, fits and formatting, so that
no fit is written twice.
"""
import csv
import json
import math
import os

import matplotlib.cm as cm
import numpy as np

F_VALUES = (0.002, 0.005, 0.01, 0.02, 0.05)
DEFINITIONS = (("0.99 D", "contacts_d0990"), ("0.996 D", "contacts_per_fiber"), ("0.999 D", "contacts_d0999"),
               ("r < D (force-carrying)", "contacts_overlap"), ("node pairs, unmerged (0.996 D)", "pairs_per_fiber"))
FINITE_SIZE = 1.5  # the reference: negligible size effects once the cell exceeds 1.5 fiber lengths


def readTrace(path):
    """trace.csv as {increment: [rows in step order]} (numbers as float, step as int)."""
    out = {}
    if not os.path.exists(path):
        return out
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            row = {k: (v if k == "phase" else (int(v) if k in ("increment", "step") else float(v))) for k, v in r.items()}
            out.setdefault(row["increment"], []).append(row)
    for rows in out.values():
        rows.sort(key=lambda r: r["step"])
    return out


def budgetCheck(run, traces):
    """Whether every finished increment of a protocol run kept the protocol: a loading row ran
    the spec's full budget of steps, or stopped early exactly relaxed (early_stop, no contact at
    0.996 D, residual below the spec's freeStop); its trace holds step 0 and ends at the row's
    steps. Returns (full, early, problems: ['increment k: why', ...])."""
    spec, full, early, problems = run["spec"], 0, 0, []
    for r in run["rows"]:
        k, steps = r["increment"], r.get("steps")
        if r.get("early_stop"):
            early += 1
            res = r.get("residual")
            if not (r.get("contacts_per_fiber") == 0 and res is not None and res < spec["freeStop"]
                    and steps is not None and steps <= spec["steps"]):
                problems.append("increment %d: stopped early at %s steps with z = %s and residual %s"
                                % (k, steps, r.get("contacts_per_fiber"), res))
        elif steps == spec["steps"]:
            full += 1
        else:
            problems.append("increment %d: %s steps, not %d" % (k, steps, spec["steps"]))
        tr = traces.get(k, [])
        if not tr or tr[0]["step"] != 0 or tr[-1]["step"] != steps:
            problems.append("increment %d: its trace %s" % (k, "is missing" if not tr else "runs over steps %d-%d"
                                                            % (tr[0]["step"], tr[-1]["step"])))
    return full, early, problems


def plannedIncrements(spec):
    """The number of increments of a run's loading schedule (as compress.densitySchedule)."""
    return int(math.ceil(abs(math.log(spec["rho1"] / spec["rho0"])) / math.log1p(spec["increment"]) - 1e-9))


def cellOverLength(alpha, nf, rho):
    """The edge of the cubic cell of nf fibers of aspect ratio alpha at density rho, in fiber
    lengths: V = pi D^3 (3 alpha - 1)/12 nf / rho."""
    return (math.pi * (3 * alpha - 1) / 12.0 * nf / rho) ** (1.0 / 3.0) / alpha


def fmtT(t, alpha):
    """'alpha rho_c / z' of a transition dict, or 'none in range'."""
    if not t:
        return "none in range"
    return "%.2f / %.2f" % (alpha * t["packing_density"], t["caging_number"])


def rowAt(run, t):
    if not t or t.get("increment") is None:
        return None
    for r in run["rows"]:
        if r["increment"] == t["increment"] and r["phase"] == "load":
            return r
    return None


def figTraces(rep, runs, alpha, figdir, detect):
    """z against the step inside the increments across the transition of each run of one alpha:
    from the first increment whose relaxation ends with z >= 0.5 (or the last free one) to two
    past the trace criterion's rho_c."""
    fig = rep.Figure(figsize=(5.6 * len(runs), 4.2))
    rep.FigureCanvasAgg(fig)
    for k, run in enumerate(runs):
        ax = fig.add_subplot(1, len(runs), k + 1)
        traces = readTrace(os.path.join(run["dir"], "trace.csv"))
        t = (detect(run["rows"]) or {}).get("trace") if run["rows"] else None
        load = [r for r in run["rows"] if r["phase"] == "load"]
        first = next((i for i, r in enumerate(load) if r["contacts_per_fiber"] >= 0.5), len(load))
        last = next((i for i, r in enumerate(load) if t and r["increment"] == t["increment"]), len(load) - 1)
        pick = load[max(first - 1, 0):min(last + 3, len(load))]
        colors = cm.viridis(np.linspace(0, 0.9, max(len(pick), 1)))
        for c, r in zip(colors, pick):
            tr = [x for x in traces.get(r["increment"], []) if x["step"] > 0]
            if not tr:
                continue
            mark = " (trace rho_c)" if t and r["increment"] == t["increment"] else ""
            ax.plot([x["step"] for x in tr], [x["contacts_per_fiber"] for x in tr], "-", color=c, lw=1.4 if mark else 0.9,
                    label="alpha rho = %.2f%s" % (alpha * r["density"], mark))
        ax.set_xscale("log")
        ax.set_xlabel("step inside the increment (log scale)")
        ax.set_ylabel("contacts per fiber z")
        ax.set_title("%s: alpha = %d, configuration %d" % (run["name"], alpha, run["spec"]["seed"]), fontsize=9)
        ax.legend(fontsize=6, ncol=2)
    name = "fig8_protocol_traces_a%d.png" % alpha
    rep.save(fig, os.path.join(figdir, name))
    return name


#: The sweeps under the reference protocol (alpha = 20, configuration 1): run, what differs from
#: a20-qv-s1, and the FIRE pair (baseline, sweep) of the same change, where the FIRE sweeps have one.
QV_SWEEPS = (("a20-qv-s1-inc1", "increments of 1 %", None),
             ("a20-qv-s1-inc10", "increments of 10 %", None),
             ("a20-qv-s1-qcomp", "quench per velocity component", None),
             ("a20-qv-s1-nooverlap", "non-overlapping placement", ("a20-s1-base", "a20-s1-nooverlap")))


def sweepSection(rep, runs, state):
    """The table of the sweeps under the reference protocol against a20-qv-s1, with the shift of
    alpha rho_c by the trace criterion, and that of FIRE for the same change."""
    base = state.get("a20-qv-s1")
    if not base or not base["rows"]:
        return []
    alpha = 20

    def crit(run, key):
        return (run["transition"] or {}).get(key) if run and run["rows"] else None

    def shift(run, ref, key):
        a, b = crit(run, key), crit(ref, key)
        return "%+.2f" % (alpha * (a["packing_density"] - b["packing_density"])) if a and b else "n/a"

    rows = [("a20-qv-s1", "(the protocol: 4 %, per node, overlapping placement)",
             "%s %d/%d" % (base["state"], len(base["rows"]), plannedIncrements(base["spec"])),
             fmtT(crit(base, "trace"), alpha), fmtT(crit(base, "trace_retain"), alpha), fmtT(crit(base, "energy"), alpha),
             "", "")]
    for name, what, firePair in QV_SWEEPS:
        r = state.get(name)
        if not r:
            continue
        planned = plannedIncrements(r["spec"])
        fire = ""
        if firePair and all(state.get(n) for n in firePair):
            fb, fs = (state[n] for n in firePair)
            fire = "%s (%s against %s)" % (shift(fs, fb, "reference"), firePair[1], firePair[0])
        if not r["rows"]:
            rows.append((name, what, "%s 0/%d" % (r["state"], planned), "no data", "no data", "no data", "n/a", fire))
            continue
        rows.append((name, what, "%s %d/%d" % (r["state"], len(r["rows"]), planned), fmtT(crit(r, "trace"), alpha),
                     fmtT(crit(r, "trace_retain"), alpha), fmtT(crit(r, "energy"), alpha),
                     shift(r, base, "trace"), fire))
    out = ["### What the reference leaves open, under its protocol (alpha = 20, configuration 1)", "",
           "Each run changes one thing of a20-qv-s1. Shift: the change of alpha rho_c by the trace criterion "
           "(f = 1 %); FIRE: the change of alpha rho_c by the FIRE runs' reference criterion for the same change, "
           "where the FIRE sweeps have it.", ""]
    out += rep.table(("run", "change", "state", "trace", "trace + retain", "energy", "shift of alpha rho_c (trace)",
                      "FIRE, same change"), rows)
    return out + ["Partial runs give the criteria on the increments done so far.", ""]


#: The converged FIRE runs at alpha = 100 with the reference's N_F = 750 and the large one.
FINITE_SIZE_RUNS = ("a100-s1", "a100-s2", "a100-n5800-s1")


def finiteSizeFire(rep, state):
    """alpha = 100 under converged FIRE: the transition of N_F = 750 (a cell of 1.08 L at
    4.6/alpha) against N_F = 5800 (1.5 L at rho = 0.133), each criterion with its cell size."""
    rows = []
    for name in FINITE_SIZE_RUNS:
        r = state.get(name)
        if not r or not r["rows"]:
            continue
        alpha, nf = r["spec"]["alpha"], r["spec"]["fibers"]
        for crit in ("reference", "energy", "pressure"):
            t = (r["transition"] or {}).get(crit)
            row = rowAt(r, t)
            ratio = cellOverLength(alpha, nf, t["packing_density"]) if t else None
            rows.append(("%s (%s %d/%d)" % (name, r["state"], len(r["rows"]), plannedIncrements(r["spec"])), "%d" % nf,
                         crit, fmtT(t, alpha), rep.num(ratio, "%.2f"), rep.num(row.get("image_contacts") if row else None,
                                                                            "%d")))
    if not rows:
        return []
    out = ["", "Converged FIRE at alpha = 100 with the reference's N_F = 750 and with N_F = 5800, whose cell stays "
           "above 1.5 L up to rho = 0.133 (alpha rho = 13.3, the end of the 750-fiber runs' transition):", ""]
    return out + rep.table(("run", "N_F", "criterion", "alpha rho_c / z", "cell / L", "image contacts"), rows)


def lammpsNsPerAtomStep(root):
    """{alpha: LAMMPS ns per atom-step on one process}, the mean over the benchmark's densities
    (bench/results/benchmark.json), or {} when absent."""
    path = os.path.join(root, "bench", "results", "benchmark.json")
    try:
        with open(path) as f:
            rows = json.load(f)["rows"]
    except (OSError, ValueError, KeyError):
        return {}
    out = {}
    for r in rows:
        ns = (r.get("lammps_ns") or {}).get("1")
        if ns:
            out.setdefault(r["alpha"], []).append(ns)
    return {a: float(np.mean(v)) for a, v in out.items()}


def section(rep, runs, figdir, detect):
    """Markdown lines of the section; runs are the report's loaded runs (all groups)."""
    proto = [r for r in runs if r["spec"]["group"] == "protocol"]
    out = ["## The reference's own protocol", "",
           "Quenched velocity Verlet (each node's velocity zeroed when F.v < 0), K_B dt^2/(m D^2) = 0.16, a fixed "
           "2e6 steps per increment, 4 % density increments from rho0 = 0.5 x 4.6/alpha, each fiber translated "
           "rigidly with its centre on the affine map; contacts below 0.996 D, one per fiber-fiber contact. The "
           "state is traced at log-spaced steps inside every increment (1, 1.25, 1.6, 2, ..., 8 x 10^k). An "
           "increment stops early only where it is exactly relaxed: no contact and max|F| D/K_B < 1e-10, checked at "
           "the trace points (column early_stop). The 4 % increment is the FIRE campaign's, so that the two "
           "protocols meet the same densities; 1 % and 10 % are in the sweep group.", "",
           "Criteria read on these runs (yadefiber.compress.detectTransition):", "",
           "- **trace** (the reference's, and nothing else): the first increment with z >= 1 whose z changes by at "
           "most f = 1 % over the last decade of its steps (the slope of a least-squares line through z against "
           "log10 step over the trace points in [2e5, 2e6], times one decade, over the mean z there). f was fixed "
           "before any protocol run was made; the table below shows how the result moves with it.",
           "- **trace + retain** (a variant, not in the reference): the trace criterion, and the relaxation kept "
           ">= 90 % of the contacts present right after the affine step.",
           "- **energy** and **pressure**: as for the FIRE runs, on the increments that are settled by the trace "
           "criterion (a fixed-budget run converges only where it stopped early).", ""]
    if not proto:
        return out + ["No protocol run has data yet.", ""]
    state = {r["name"]: r for r in runs}
    table = []
    byAlpha = {}
    for r in proto:
        byAlpha.setdefault(r["spec"]["alpha"], []).append(r)
    for alpha, rs in sorted(byAlpha.items()):
        rs.sort(key=lambda r: r["spec"]["seed"])
        fire = [state.get("a%d-s%d" % (alpha, r["spec"]["seed"])) for r in rs]
        cells = []
        for crit in ("trace", "trace_retain", "energy", "pressure"):
            cells.append(" ; ".join("%s" % fmtT((r["transition"] or {}).get(crit), alpha) if r["rows"] else "no data"
                                    for r in rs))
        fcells = []
        for crit in ("reference", "energy", "pressure"):
            fcells.append(" ; ".join(fmtT((f["transition"] or {}).get(crit), alpha) if f and f["rows"] else "no data"
                                     for f in fire))
        done = " ; ".join("%s %d/%d" % (r["state"], len(r["rows"]), plannedIncrements(r["spec"])) for r in rs)
        table.append(("%d" % alpha, done) + tuple(cells) + tuple(fcells) + ("4.60 / %g" % rep.refCaging(alpha),))
    out += ["### Side by side (alpha rho_c / caging number; configurations separated by ';')", ""]
    out += rep.table(("alpha", "protocol runs (state, increments done/planned)", "protocol: trace",
                      "protocol: trace + retain", "protocol: energy", "protocol: pressure", "FIRE 1e-5: reference",
                      "FIRE 1e-5: energy", "FIRE 1e-5: pressure", "reference"), table)
    out += ["", "Runs still partial give the criteria on the increments done so far ('none in range' may become a "
            "transition as the run goes on).", ""]
    underIt = [r for r in runs if r["spec"].get("freeStop") and r["spec"].get("relax") == "quench" and r["rows"]]
    checks = [(r["name"],) + budgetCheck(r, readTrace(os.path.join(r["dir"], "trace.csv"))) for r in underIt]
    full, early = sum(c[1] for c in checks), sum(c[2] for c in checks)
    problems = ["%s, %s" % (c[0], p) for c in checks for p in c[3]]
    out += ["The budget, checked on every finished increment of the %d runs with data under the protocol (the "
            "sweeps below included): %d ran the full 2e6 "
            "steps, %d stopped early exactly relaxed (z = 0 at 0.996 D and max|F| D/K_B < 1e-10 at the stop); each "
            "has its trace from step 0 to its last step. %s" % (len(checks), full, early,
                                                               "Not kept: " + "; ".join(problems) + "." if problems
                                                               else "No increment departs from the protocol."), ""]

    # sensitivity to f
    rows = []
    for alpha, rs in sorted(byAlpha.items()):
        for r in rs:
            if not r["rows"]:
                continue
            cells = [fmtT(detect(r["rows"], traceTolerance=f).get("trace"), alpha) for f in F_VALUES]
            cells += [fmtT(detect(r["rows"], traceTolerance=f).get("trace_retain"), alpha) for f in (0.01,)]
            rows.append((r["name"],) + tuple(cells))
    out += ["### How the trace criterion moves with f", ""]
    out += rep.table(("run",) + tuple("f = %g" % f for f in F_VALUES) + ("trace + retain, f = 0.01",), rows)
    out += [""]

    out += sweepSection(rep, runs, state)

    # fits with each rho_c
    rows = []
    for alpha, rs in sorted(byAlpha.items()):
        for crit in ("trace", "trace_retain", "energy"):
            members = []
            for r in rs:
                t = (r["transition"] or {}).get(crit)
                if t and r["rows"]:
                    members.append(dict(r, rhoc=t["packing_density"], zc=t["caging_number"]))
            fits = rep.fitRuns(members) if members else {}
            rows.append(("%d" % alpha, crit, "%d" % len(members), rep.fitStr(fits.get("energy")),
                         rep.fitStr(fits.get("pForm")), rep.fitStr(fits.get("bForm")), rep.fitStr(fits.get("pPower")),
                         rep.fitStr(fits.get("bPower"))))
    out += ["### Scaling beyond rho_c, with each criterion's rho_c (configurations pooled)", "",
            "Exponents: a of E/N_F ~ (rho - rho_c)^a (reference 2); a from P ~ rho^2 (rho - rho_c)^(a-1) and from "
            "B ~ rho^2 (rho - rho_c)^(a-2) ((a+1) rho - 2 rho_c) (reference 2); beta of P, B ~ rho^beta (reference 3 "
            "for long fibers).", ""]
    out += rep.table(("alpha", "rho_c from", "runs", "energy a", "P form a", "B form a", "P ~ rho^beta",
                      "B ~ rho^beta"), rows)
    out += [""]

    # z(t) figures
    out += ["### Inside the increments: z(t) across the transition", ""]
    for alpha, rs in sorted(byAlpha.items()):
        withData = [r for r in rs if r["rows"]]
        if withData:
            name = figTraces(rep, withData, alpha, figdir, detect)
            out += ["![z(t), alpha = %d](figures/%s)" % (alpha, name), ""]

    # finite size and contact definitions
    rows, crows = [], []
    for alpha, rs in sorted(byAlpha.items()):
        for r in rs:
            for crit in ("trace", "trace_retain", "energy"):
                t = (r["transition"] or {}).get(crit)
                if not t:
                    continue
                row = rowAt(r, t)
                ratio = cellOverLength(alpha, r["spec"]["fibers"], t["packing_density"])
                img = row.get("image_contacts") if row else None
                own = row.get("self_contacts") if row else None
                rows.append((r["name"], crit, "%.4f" % t["packing_density"], "%.2f" % ratio,
                             "yes" if ratio >= FINITE_SIZE else "**no**", rep.num(own, "%d"), rep.num(img, "%d")))
                if crit == "trace" and row:
                    crows.append((r["name"], "%.2f" % (alpha * t["packing_density"]))
                                 + tuple(rep.num(row.get(k), "%.2f") for _, k in DEFINITIONS))
    out += ["### Finite size", "",
            "The reference requires a cell of at least %.1f fiber lengths. Cell edge / L at each rho_c; contacts of a "
            "fiber with itself, and of those the ones with its own periodic image (its nodes at least D apart along "
            "the unwrapped fiber), at that increment. (For alpha = 100 and N_F = 750 the cell is 1.08 L at the "
            "reference's own rho_c = 4.6/alpha.)" % FINITE_SIZE, ""]
    out += rep.table(("run", "criterion", "rho_c", "cell / L", ">= 1.5 L", "self contacts", "image contacts"), rows)
    out += finiteSizeFire(rep, state)
    out += ["", "### The contact number at the trace criterion's transition under other definitions", ""]
    out += rep.table(("run", "alpha rho_c") + tuple(n for n, _ in DEFINITIONS), crows)
    out += [""]

    # cost
    ns = lammpsNsPerAtomStep(rep.ROOT)
    rows = []
    for r in proto + [x for x in runs if x["spec"]["group"] == "sweep" and x["spec"]["relax"] == "quench"]:
        if not r["rows"]:
            continue
        nodes = r["spec"]["alpha"] * r["spec"]["fibers"]
        steps = sum(x.get("steps") or 0 for x in r["rows"])
        wall = sum(x.get("wall_s") or 0.0 for x in r["rows"])
        lam = ns.get(r["spec"]["alpha"]) or ns.get(max(ns)) if ns else None
        threads = (r["summary"] or {}).get("threads")
        rows.append((r["name"], "%d" % len(r["rows"]), "%d" % nodes, "%.3g" % steps, rep.duration(wall),
                     rep.num(threads, "%d"), "%.3g" % (nodes * steps / wall) if wall > 0 else "n/a",
                     rep.duration(lam * 1e-9 * nodes * steps) if lam else "n/a"))
    out += ["### Cost", "",
            "Wall time of the increments done, node-steps per second, and LAMMPS's time for the same node-steps at "
            "its one-process speed in bench/results/benchmark.json (mean ns per atom-step over the benchmark's three "
            "densities of the same alpha; alpha = 100 uses alpha = 50's). The runs shared this machine's two cores "
            "with other work, so the rates are lower bounds.", ""]
    out += rep.table(("run", "increments", "nodes", "steps", "wall", "threads", "node-steps/s",
                      "LAMMPS, same steps (estimate)"), rows)
    out += [""]
    return out
