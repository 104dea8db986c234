"""The report's section on the pressure and bulk modulus far beyond rho_c (the 'dense' runs of
validation/runs.py), called by validation/report.py.

The reference's exponent 3 (P, B ~ rho^beta, beta = a + 1 = 3 for long fibers) is the limit of its
own forms, P ~ rho^2 (rho - rho_c)^(a-1) and B ~ rho^2 (rho - rho_c)^(a-2) ((a+1) rho - 2 rho_c),
where rho >> rho_c. Their local log-log slopes are

    d ln P / d ln rho = 2 + (a - 1) rho / (rho - rho_c),
    d ln B / d ln rho = 2 + (a - 2) rho / (rho - rho_c) + (a + 1) rho / ((a + 1) rho - 2 rho_c),

both 3 + O(rho_c / rho) for a = 2. A fit of rho^beta close to rho_c therefore reads a larger beta
even where the forms hold. This section measures the local slopes of P and B in windows of
consecutive increments and sets them beside the forms' slopes (a = 2, and the a fitted from the
P form), with the run's own rho_c by its primary criterion (the end of the transition) and by
the energy criterion (its onset). The slopes of B come from B at the geometric mean density of
two increments (report.py's rhoB), without the steps shorter than half the schedule's, which
report.loadRun leaves out.

The functions take the report module (``rep``) for its fits and formatting.
"""
import math
import os

import numpy as np

#: increments per window of the local slopes (5 % increments: a density span of 28 %)
WINDOW = 5


def pressureFormSlope(rho, rhoc, a=2.0):
    """d ln P / d ln rho of P ~ rho^2 (rho - rho_c)^(a-1)."""
    rho = np.asarray(rho, float)
    return 2.0 + (a - 1.0) * rho / (rho - rhoc)


def bulkFormSlope(rho, rhoc, a=2.0):
    """d ln B / d ln rho of B ~ rho^2 (rho - rho_c)^(a-2) ((a+1) rho - 2 rho_c)."""
    rho = np.asarray(rho, float)
    return 2.0 + (a - 2.0) * rho / (rho - rhoc) + (a + 1.0) * rho / ((a + 1.0) * rho - 2.0 * rhoc)


def localSlopes(rep, rho, y, rhoc, window=WINDOW):
    """Log-log slopes of y(rho) over consecutive, non-overlapping windows of `window` points
    beyond rho_c (y finite and > 0), the last window ending at the last point: a list of dicts
    (lo, hi, mid: the window's densities, the geometric mean in the middle; slope, err, n)."""
    r, v, _ = rep._beyond(rho, y, rhoc)
    out = []
    for end in range(len(r), window - 1, -window):
        f = rep.powerFit(r[end - window:end], v[end - window:end])
        if f:
            lo, hi = float(r[end - window]), float(r[end - 1])
            out.append({"lo": lo, "hi": hi, "mid": math.sqrt(lo * hi), "slope": f["exponent"], "err": f["err"],
                        "n": f["n"]})
    return out[::-1]


def _rhoc(run, criterion):
    t = (run.get("transition") or {}).get(criterion)
    return t["packing_density"] if t else None


def runSlopes(rep, run):
    """(P windows, B windows) of one run beyond its end of the transition (run["rhoc"] set)."""
    a = run["a"]
    pw = localSlopes(rep, a["density"], a["pressure"], run["rhoc"])
    bw = localSlopes(rep, a["rhoB"], a["bulk_modulus"], run["rhoc"])
    return pw, bw


def runLines(rep, run, pw, bw):
    """The table of one dense run with a transition, from its windows (runSlopes)."""
    a = run["a"]
    name, alpha = run["name"], run["spec"]["alpha"]
    rhocEnd, rhocOnset = run["rhoc"], _rhoc(run, "energy")
    fitA = rep.pressureFormExponent(a["density"], a["pressure"], rhocEnd)
    aP = fitA["exponent"] if fitA else None
    out = ["%s (%s, %d increments, up to rho = %.3f): end of the transition (%s) at alpha rho_c = %.2f, "
           "z = %.2f; energy onset at alpha rho_c = %s. a from the P form over all increments beyond the end: %s."
           % (name, run["state"], len(run["rows"]), float(np.nanmax(a["density"])), run["primary"], alpha * rhocEnd,
              run["zc"], "%.2f" % (alpha * rhocOnset) if rhocOnset else "n/a", rep.fitStr(fitA)), ""]
    num = lambda v: "n/a" if v is None else "%.2f" % v  # noqa: E731
    rows = []
    for w in pw:
        b = min(bw, key=lambda x: abs(x["mid"] - w["mid"]), default=None)
        rows.append(("%.3f-%.3f" % (w["lo"], w["hi"]), "%.2f" % (w["mid"] / rhocEnd),
                     "%.2f ± %.2f" % (w["slope"], w["err"]), num(pressureFormSlope(w["mid"], rhocEnd)),
                     num(pressureFormSlope(w["mid"], rhocOnset) if rhocOnset else None),
                     num(pressureFormSlope(w["mid"], rhocEnd, aP) if aP is not None else None),
                     "%.2f ± %.2f (at %.3f)" % (b["slope"], b["err"], b["mid"]) if b else "n/a",
                     num(bulkFormSlope(b["mid"], rhocEnd)) if b else "n/a"))
    out += rep.table(("densities", "rho / rho_c (end)", "P: local beta", "P form, a = 2", "P form, a = 2, onset rho_c",
                      "P form, fitted a", "B: local beta", "B form, a = 2"), rows)
    out += [""]
    return out


def section(rep, runs, figdir):
    """Markdown lines of the section; runs are the report's loaded runs (all groups)."""
    dense = [r for r in runs if r["spec"]["group"] == "dense"]
    if not dense:
        return []
    out = ["## Far beyond rho_c: the pressure's exponent", "",
           "The reference's P, B ~ rho^3 is the limit rho >> rho_c of its forms P ~ rho^2 (rho - rho_c)^(a-1) and "
           "B ~ rho^2 (rho - rho_c)^(a-2) ((a+1) rho - 2 rho_c), whose local slopes are d ln P / d ln rho = 2 + (a-1) "
           "rho / (rho - rho_c) (4 at 2 rho_c, 3.33 at 4 rho_c for a = 2) and the like for B. The dense runs continue "
           "the reference campaign's schedule to rho = 0.5. Local beta: the log-log slope over windows of %d "
           "consecutive increments beyond the end of the transition; beside it, the forms' slopes at the window's "
           "middle density." % WINDOW, ""]
    done = []  # (run, P windows, B windows) of the runs with a transition
    for run in dense:
        if run["rhoc"] is None:
            out += ["%s: %s, %d increments; no transition in range yet." % (run["name"], run["state"],
                                                                          len(run["rows"])), ""]
            continue
        done.append((run,) + runSlopes(rep, run))
        out += runLines(rep, *done[-1])
    for alpha in sorted({d[0]["spec"]["alpha"] for d in done}):
        out += figureLines(rep, [d for d in done if d[0]["spec"]["alpha"] == alpha], figdir)
    return out


def figureLines(rep, runs, figdir):
    """The local slopes of P and B of the runs of one alpha ((run, P windows, B windows)) against
    rho, with the forms' slopes."""
    if not runs[0][1]:
        return []
    alpha = runs[0][0]["spec"]["alpha"]
    fig = rep.Figure(figsize=(6.5, 4.2))
    ax = fig.add_subplot(1, 1, 1)
    for k, (run, pw, bw) in enumerate(runs):
        ax.errorbar([w["mid"] for w in pw], [w["slope"] for w in pw], yerr=[w["err"] for w in pw], fmt="o",
                    color="C%d" % k, label="P, %s" % run["name"])
        if bw:
            ax.errorbar([w["mid"] for w in bw], [w["slope"] for w in bw], yerr=[w["err"] for w in bw], fmt="s",
                        color="C%d" % k, mfc="none", label="B, %s" % run["name"])
    run = runs[0][0]
    mids = [w["mid"] for _, pw, _ in runs for w in pw]
    grid = np.geomspace(max(run["rhoc"] * 1.15, min(mids) * 0.9), max(mids) * 1.1, 100)
    ax.plot(grid, pressureFormSlope(grid, run["rhoc"]), "k-", label="P form, a = 2, rho_c = end (%s)" % run["name"])
    onset = _rhoc(run, "energy")
    if onset:
        ax.plot(grid, pressureFormSlope(grid, onset), "k--", label="P form, a = 2, rho_c = onset (%s)" % run["name"])
    ax.axhline(3.0, color="k", lw=0.8, ls=":", label="beta = 3")
    ax.set_xscale("log")
    ax.set_xlabel("relative density rho")
    ax.set_ylabel("local exponent d ln y / d ln rho")
    ax.set_title("alpha = %d: local exponents of P and B" % alpha)
    ax.legend(fontsize=7)
    fn = "fig11_dense_slopes_a%d.png" % alpha
    rep.save(fig, os.path.join(figdir, fn))
    return ["![local exponents, alpha = %d](figures/%s)" % (alpha, fn), ""]
