"""The validation report: validation/REPORT.md and the figures in validation/figures/.

Reads every run of the campaign (validation/runs.py) from RUNS/<name>/compress.csv and
summary.json, recomputes each run's entanglement transition from the CSV rows with
yadefiber.compress.detectTransition (so that a revised criterion needs no rerun), fits the
scaling laws of Rodney, Fivel & Dendievel, PRL 95, 108004 (2005) and sets every headline number
beside the reference's.

    /usr/bin/python3 validation/report.py [--runs validation/runs] [--out validation]
    yade -n -x validation/report.py [--runs DIR] [--out DIR]

The fitting functions (linearFit ... transitionWidth) are pure, arrays in and numbers out; they
accept rho_c as a scalar or one value per point, so that two configurations can be fitted
together, each beyond its own rho_c.
"""
import argparse
import csv
import importlib.util
import json
import math
import os
import sys
import time
import types

import numpy as np
# figures are drawn on Agg canvases directly: no pyplot state, no display, nothing changed for the caller
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import NullFormatter

# inside `yade -x` __file__ is the yade executable: the script is then sys.argv[0]
HERE = os.path.dirname(os.path.abspath(__file__ if __file__.endswith(".py") else sys.argv[0]))
ROOT = os.path.dirname(HERE)

# The reference's values, and the bands used here to call ours "inside" (a convention of this
# report, stated in it: the reference gives no error bars).
REF_ALPHA_RHOC, RIGID_RODS = 4.6, 5.1
REF_EXPONENT = {"energy": 2.0, "modulus": 3.0, "contacts": 1.0}
BANDS = {"alphaRhoC": (0.9 * REF_ALPHA_RHOC, 1.1 * REF_ALPHA_RHOC), "caging": 1.0, "energy": (1.8, 2.2),
         "modulus": (2.7, 3.3), "contacts": (0.8, 1.2), "bendRatio": (5.0, 20.0)}
REF_MAX_STRAIN = 5e-4  # "the uniaxial deformation of the fibers never exceeds 0.05 %"
ONSET_Z = 0.5  # contacts per fiber at which the transition region starts (transition width)
EXCEPTION_ALPHA = 10  # "short fibers ... strongly indent each other and do not follow the same scaling law"


def refCaging(alpha):
    """The reference's caging number: close to 8 for alpha <= 50, 4 for alpha = 100."""
    return 4.0 if alpha >= 100 else 8.0


# ---- fits (pure) ---------------------------------------------------------------------------------
def linearFit(x, y):
    """Least-squares line y = slope x + intercept: dict(slope, slopeErr, intercept, r2, n), or None
    with fewer than 2 points (slopeErr is nan with exactly 2)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    n = len(x)
    if n < 2 or np.ptp(x) == 0:
        return None
    xm, ym = x.mean(), y.mean()
    sxx = ((x - xm) ** 2).sum()
    slope = ((x - xm) * (y - ym)).sum() / sxx
    intercept = ym - slope * xm
    ssr = ((y - slope * x - intercept) ** 2).sum()
    sst = ((y - ym) ** 2).sum()
    return {"slope": float(slope), "slopeErr": math.sqrt(ssr / (n - 2) / sxx) if n > 2 else float("nan"),
            "intercept": float(intercept), "r2": float(1 - ssr / sst) if sst > 0 else 1.0, "n": n}


def powerFit(x, y):
    """y = A x^k by least squares in log-log over the points with x > 0 and y > 0:
    dict(exponent, err, prefactor, n), or None with fewer than 2 such points."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    m = np.isfinite(x) & np.isfinite(y) & (x > 0) & (y > 0)
    f = linearFit(np.log(x[m]), np.log(y[m]))
    if f is None:
        return None
    return {"exponent": f["slope"], "err": f["slopeErr"], "prefactor": math.exp(f["intercept"]), "n": f["n"]}


def _beyond(rho, y, rhoc):
    """(rho, y, rho_c) arrays restricted to rho > rho_c, y finite and > 0."""
    rho, y = np.asarray(rho, float), np.asarray(y, float)
    rhoc = np.broadcast_to(np.asarray(rhoc, float), rho.shape)
    m = (rho > rhoc) & np.isfinite(y) & (y > 0)
    return rho[m], y[m], rhoc[m]


def energyExponent(rho, energy, rhoc):
    """a of E/N_F ~ (rho - rho_c)^a (reference 2)."""
    r, e, c = _beyond(rho, energy, rhoc)
    return powerFit(r - c, e)


def pressureFormExponent(rho, pressure, rhoc):
    """a implied by P ~ rho^2 (rho - rho_c)^(a-1): the log-log slope of P/rho^2, plus 1."""
    r, p, c = _beyond(rho, pressure, rhoc)
    f = powerFit(r - c, p / r ** 2)
    if f:
        f["exponent"] += 1.0
    return f


def powerLawExponent(rho, y, rhoc):
    """beta of y ~ rho^beta over the points beyond rho_c (reference 3 for P and B of long fibers)."""
    r, v, _ = _beyond(rho, y, rhoc)
    return powerFit(r, v)


def bulkModel(rho, rhoc, a):
    """The reference's B(rho) / prefactor = rho^2 (rho - rho_c)^(a-2) ((a+1) rho - 2 rho_c)."""
    return rho ** 2 * (rho - rhoc) ** (a - 2) * ((a + 1) * rho - 2 * rhoc)

def bulkFormExponent(rho, bulk, rhoc):
    """a of B ~ rho^2 (rho - rho_c)^(a-2) ((a+1) rho - 2 rho_c), least squares in log B with the
    prefactor profiled out: a grid over a, then golden section; the error from the model
    linearised in (log prefactor, a). None with fewer than 3 points."""
    r, b, c = _beyond(rho, bulk, rhoc)
    n = len(r)
    if n < 3:
        return None
    y = np.log(b)

    def residual(a):
        res = y - np.log(bulkModel(r, c, a))
        return res - res.mean()

    def ssr(a):
        return float((residual(a) ** 2).sum())
    lo = max(-2.0, float(np.max(2 * c / r - 1))) + 1e-9  # (a+1) rho - 2 rho_c > 0 at every point
    grid = np.linspace(lo, 12.0, 800)
    i = int(np.argmin([ssr(a) for a in grid]))
    left, right = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
    g = (math.sqrt(5) - 1) / 2
    while right - left > 1e-12:
        x1, x2 = right - g * (right - left), left + g * (right - left)
        if ssr(x1) < ssr(x2):
            right = x2
        else:
            left = x1
    a = 0.5 * (left + right)
    jac = np.column_stack([np.ones(n), np.log(r - c) + r / ((a + 1) * r - 2 * c)])
    cov = ssr(a) / (n - 2) * np.linalg.pinv(jac.T @ jac)
    prefactor = math.exp(float((y - np.log(bulkModel(r, c, a))).mean()))
    return {"exponent": float(a), "err": float(math.sqrt(max(cov[1, 1], 0.0))), "prefactor": prefactor, "n": n}


def inverseFit(alpha, rhoc):
    """rho_c = c / alpha by least squares: dict(c, err, n) (err nan for one point), None if empty."""
    w, y = 1.0 / np.asarray(alpha, float), np.asarray(rhoc, float)
    n = len(w)
    if n == 0:
        return None
    c = float((w * y).sum() / (w * w).sum())
    err = math.sqrt(((y - c * w) ** 2).sum() / (n - 1) / (w * w).sum()) if n > 1 else float("nan")
    return {"c": c, "err": err, "n": n}


def contactSlope(rho, z, rhoc):
    """Linear fit z = slope rho + z0 over rho > rho_c: dict(slope, slopeErr, r2, n) or None."""
    rho, z = np.asarray(rho, float), np.asarray(z, float)
    m = rho > np.broadcast_to(np.asarray(rhoc, float), rho.shape)
    return linearFit(rho[m], z[m])


def contactExponent(rho, z, rhoc, zc):
    """b of z - z_c ~ (rho - rho_c)^b (reference 1: z linear beyond the transition)."""
    rho, z = np.asarray(rho, float), np.asarray(z, float)
    rhoc = np.broadcast_to(np.asarray(rhoc, float), rho.shape)
    zc = np.broadcast_to(np.asarray(zc, float), rho.shape)
    m = rho > rhoc
    return powerFit(rho[m] - rhoc[m], z[m] - zc[m])


def transitionWidth(rho, z, rhoc, onsetZ=ONSET_Z):
    """(rho_c - rho_onset) / rho_c, rho_onset the first density (in row order) with z >= onsetZ;
    None when no row reaches onsetZ or rho_c is None."""
    if rhoc is None:
        return None
    for r, zz in zip(rho, z):
        if zz >= onsetZ:
            return float((rhoc - r) / rhoc)
    return None


def ratioStats(num, den):
    """(median, min, max, n) of num/den over the points with den > 0, or None."""
    num, den = np.asarray(num, float), np.asarray(den, float)
    m = den > 0
    if not m.any():
        return None
    q = num[m] / den[m]
    return float(np.median(q)), float(q.min()), float(q.max()), int(m.sum())


# ---- data -------------------------------------------------------------------------------------
BOOLS = {"true": True, "1": True, "false": False, "0": False}


def parseRow(raw):
    """One CSV row as Python types: increment/steps int, converged/stable bool (True/False or 1/0),
    phase str ('load' if absent), empty cells None, the rest float."""
    row = {}
    for k, v in raw.items():
        v = (v or "").strip()
        if k == "phase":
            row[k] = v or "load"
        elif v == "":
            row[k] = None
        elif k in ("converged", "stable", "early_stop"):
            if v.lower() not in BOOLS:
                raise ValueError("column %s: %r is not a bool (True/False or 1/0)" % (k, v))
            row[k] = BOOLS[v.lower()]
        elif k in ("increment", "steps"):
            row[k] = int(float(v))
        else:
            row[k] = float(v)
    row.setdefault("phase", "load")
    return row


def readCsv(path):
    """compress.csv as a list of typed rows (see parseRow)."""
    with open(path, newline="") as f:
        return [parseRow(r) for r in csv.DictReader(f)]


def importLibrary():
    """detectTransition and the version of yadefiber (build/python tried when not importable)."""
    try:
        import yadefiber
    except ImportError:
        sys.path.insert(0, os.path.join(ROOT, "build", "python"))
        import yadefiber
    from yadefiber.compress import detectTransition
    return detectTransition, getattr(yadefiber, "__version__", "?")


def importSibling(name):
    """validation/<name>.py as a module (loaded from its path)."""
    spec = importlib.util.spec_from_file_location("validation_" + name, os.path.join(HERE, name + ".py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def importRuns():
    """validation/runs.py as a module (loaded from its path, as validation/runs/ is a directory)."""
    return importSibling("runs")


def primaryCriterion(tr):
    """'primary' if the library has it; otherwise 'energy', falling back to 'pressure'."""
    if "primary" in tr:
        return "primary"
    for name in ("energy", "pressure"):
        if tr.get(name):
            return name
    return "energy" if "energy" in tr else next(iter(tr), None)


def shortStepsOut(rho, bulk, increment):
    """B with NaN where the density step from the previous increment is below half the
    schedule's relative increment (the last step, clipped to the schedule's end density): a
    backward difference over a short step is dominated by the relaxation's noise."""
    rho, bulk = np.asarray(rho, float), np.array(bulk, float)
    step = np.concatenate([[np.nan], rho[1:] / rho[:-1] - 1.0])[:len(rho)]
    bulk[~(step >= 0.5 * increment)] = np.nan
    return bulk


def loadRun(spec, runsDir, state, detect):
    """Everything the report needs about one run: rows, summary, transition, arrays, fits."""
    d = os.path.join(runsDir, spec["name"])
    run = {"spec": spec, "name": spec["name"], "state": state(spec), "rows": [], "summary": {}, "error": None}
    try:
        if os.path.exists(os.path.join(d, "compress.csv")):
            run["rows"] = readCsv(os.path.join(d, "compress.csv"))
        if os.path.exists(os.path.join(d, "summary.json")):
            with open(os.path.join(d, "summary.json")) as f:
                run["summary"] = json.load(f)
    except (OSError, ValueError, csv.Error) as e:
        run["error"] = "unreadable (%s)" % e
        run["rows"] = []
    if run["state"] == "missing" and run["rows"]:
        run["state"] = "partial"
    rows = run["rows"]
    try:
        run["transition"] = detect(rows) if rows else {}
    except (KeyError, TypeError, ValueError) as e:
        run["error"], run["transition"] = "no transition: detectTransition failed (%r)" % e, {}
    run["primary"] = primaryCriterion(run["transition"])
    t = run["transition"].get(run["primary"]) if run["primary"] else None
    run["rhoc"], run["zc"] = (t["packing_density"], t["caging_number"]) if t else (None, None)
    load = [r for r in rows if r["phase"] == "load"]
    col = lambda k: np.array([np.nan if r.get(k) is None else r[k] for r in load], float)  # noqa: E731
    run["a"] = a = {k: col(k) for k in ("density", "contacts_per_fiber", "energy_per_fiber", "pressure",
                                        "bulk_modulus", "e_stretch", "e_bend", "e_contact", "max_stretch_strain")}
    # B of row k is the backward difference between increments k-1 and k: at their geometric mean
    a["rhoB"] = np.sqrt(a["density"] * np.concatenate([[np.nan], a["density"][:-1]]))
    a["bulk_modulus"] = shortStepsOut(a["density"], a["bulk_modulus"], spec["increment"])
    run["steps"] = sum(r.get("steps") or 0 for r in rows)
    run["wall"] = run["summary"].get("wall_s_total") if run["state"] == "finished" else None
    if run["wall"] is None and rows:
        run["wall"] = sum(r.get("wall_s") or 0.0 for r in rows)
    run["fits"] = fitRuns([run]) if run["rhoc"] is not None else {}
    return run


def fitRuns(runs):
    """All beyond-transition fits over the loading rows of one or several runs (each with its own
    rho_c), pooled: energy, pForm, pPower, bForm, bPower, zLinear, zPower, bendStretch, bendContact,
    maxStrain."""
    runs = [r for r in runs if r["rhoc"] is not None and len(r["a"]["density"])]
    if not runs:
        return {}
    cat = lambda k: np.concatenate([r["a"][k] for r in runs])  # noqa: E731
    rc = np.concatenate([np.full(len(r["a"]["density"]), r["rhoc"]) for r in runs])
    zc = np.concatenate([np.full(len(r["a"]["density"]), r["zc"]) for r in runs])
    rho, z = cat("density"), cat("contacts_per_fiber")
    ent = rho > rc
    strain = cat("max_stretch_strain")
    # rms strain of all bonds, from the stretch energy: e_stretch = (alpha - 1) K_S/2 <eps^2> per fiber
    rms = np.concatenate([np.sqrt(2 * r["a"]["e_stretch"] / ((r["spec"]["alpha"] - 1) * max(r["spec"]["KS"], 1e-300)))
                          for r in runs])
    atC = [float(np.sqrt(2 * r["a"]["e_stretch"][r["a"]["density"] > r["rhoc"]][0]
                         / ((r["spec"]["alpha"] - 1) * max(r["spec"]["KS"], 1e-300))))
           for r in runs if (r["a"]["density"] > r["rhoc"]).any()]
    return {"rmsStrainAtRhoc": max(atC) if atC else None,
            "rmsStrainMax": float(np.nanmax(rms)) if np.isfinite(rms).any() else None,
            "energy": energyExponent(rho, cat("energy_per_fiber"), rc),
            "pForm": pressureFormExponent(rho, cat("pressure"), rc),
            "pPower": powerLawExponent(rho, cat("pressure"), rc),
            "bForm": bulkFormExponent(cat("rhoB"), cat("bulk_modulus"), rc),
            "bPower": powerLawExponent(cat("rhoB"), cat("bulk_modulus"), rc),
            "zLinear": contactSlope(rho, z, rc), "zPower": contactExponent(rho, z, rc, zc),
            "bendStretch": ratioStats(cat("e_bend")[ent], cat("e_stretch")[ent]),
            "bendContact": ratioStats(cat("e_bend")[ent], cat("e_contact")[ent]),
            "maxStrain": float(np.nanmax(strain)) if np.isfinite(strain).any() else None}


# ---- formatting -------------------------------------------------------------------------------
def num(v, fmt="%.3g"):
    """v formatted, or n/a for None and non-finite values."""
    return "n/a" if v is None or (isinstance(v, float) and not math.isfinite(v)) else fmt % v


def fitStr(f, fmt="%.2f"):
    """'2.01 ± 0.03 (n=8)' or n/a."""
    if not f:
        return "n/a"
    return "%s ± %s (n=%d)" % (fmt % f["exponent"], num(f["err"], "%.2g"), f["n"])


def vsRef(v, ref, fmt="%.2f"):
    """'(ref 4.6, +0.12)': the reference value and our difference from it."""
    return "(ref %g, %s)" % (ref, "n/a" if v is None else ("%+" + fmt[1:]) % (v - ref))


def duration(s):
    """Seconds as s, min or h."""
    if s is None:
        return "n/a"
    return "%.0f s" % s if s < 120 else ("%.1f min" % (s / 60) if s < 7200 else "%.2f h" % (s / 3600))


def inside(v, band):
    """"inside/outside the band lo–hi" for v, or n/a."""
    if v is None:
        return "n/a"
    return "%s the band %.3g–%.3g" % ("inside" if band[0] <= v <= band[1] else "outside", band[0], band[1])


def mean(vals):
    """Mean of the values that are not None, or None."""
    vals = [v for v in vals if v is not None]
    return sum(vals) / len(vals) if vals else None


def table(header, rows):
    """A Markdown table as lines."""
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return out + ["| " + " | ".join(str(c) for c in r) + " |" for r in rows] + [""]


def label(run):
    """The run's name, with '(partial)' or '(not run)' unless it is finished."""
    return run["name"] + {"finished": "", "missing": " (not run)"}.get(run["state"], " (%s)" % run["state"])


# ---- figures ----------------------------------------------------------------------------------
def save(fig, path):
    """Write the figure as PNG on an Agg canvas; returns the file name."""
    FigureCanvasAgg(fig)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return os.path.basename(path)


def plotRunCurves(axZ, axE, run, color, marker):
    """z and E/N_F against rho; unstable increments as small open symbols, as the reference."""
    a, rows = run["a"], [r for r in run["rows"] if r["phase"] == "load"]
    stable = np.array([bool(r.get("stable")) for r in rows])
    ls = "-" if run["state"] == "finished" else "--"
    for ax, y in ((axZ, a["contacts_per_fiber"]), (axE, a["energy_per_fiber"])):
        ax.plot(a["density"], y, ls, color=color, lw=0.8, label=label(run))
        ax.plot(a["density"][stable], y[stable], marker, color=color, ms=4)
        ax.plot(a["density"][~stable], y[~stable], marker, mfc="none", color=color, ms=2.5)
    for name, t in run["transition"].items():
        if t:
            main = name == run["primary"]
            for ax in (axZ, axE):
                ax.axvline(t["packing_density"], color=color if main else "0.6", lw=1.2 if main else 0.7,
                           ls="-" if main else ":", alpha=1.0 if main else 0.6)


def figContacts(runs, alpha, figdir):
    """Fig. 1 for one alpha: z and E/N_F against rho for both configurations."""
    fig = Figure(figsize=(10, 4))
    axZ, axE = fig.add_subplot(121), fig.add_subplot(122)
    for run, color, marker in zip(runs, ("tab:blue", "tab:red", "tab:green"), ("s", "D", "o")):
        plotRunCurves(axZ, axE, run, color, marker)
    axZ.set(xlabel="relative density rho", ylabel="contacts per fiber z", title="alpha = %d" % alpha)
    axE.set(xlabel="relative density rho", ylabel="E/N_F [K_B]", yscale="log", title="alpha = %d" % alpha)
    axZ.legend(fontsize=8, title="solid line: rho_c (primary); dotted: other criteria", title_fontsize=7)
    return save(fig, os.path.join(figdir, "fig1_alpha%d.png" % alpha))


def figPacking(ref, fit, figdir):
    """Fig. 2: rho_c against alpha (open symbols: partial runs) with the fit and the reference lines."""
    fig = Figure(figsize=(5.5, 4.2))
    ax = fig.add_subplot(111)
    for seed, marker, color in ((1, "s", "tab:blue"), (2, "D", "tab:red")):
        for r in (r for r in ref if r["spec"]["seed"] == seed):
            ax.plot(r["spec"]["alpha"], r["rhoc"], marker, color=color,
                    mfc=None if r["state"] == "finished" else "none")
        ax.plot([], [], marker, color=color, label="configuration %d" % seed)
    if any(r["state"] != "finished" for r in ref):
        ax.plot([], [], "s", color="k", mfc="none", label="partial run")
    al = np.linspace(8, 110, 200)
    if fit:
        ax.plot(al, fit["c"] / al, "k-", label="fit %.2f/alpha" % fit["c"])
    if fit and fit.get("onset"):
        pts = fit["onset"]["points"]
        ax.plot([a for a, _ in pts], [v for _, v in pts], "^", color="tab:green", mfc="none",
                label="energy onset (fit %.2f/alpha)" % fit["onset"]["c"])
        ax.plot(al, fit["onset"]["c"] / al, "-", color="tab:green", lw=0.8)
    ax.plot(al, REF_ALPHA_RHOC / al, "k--", label="reference 4.6/alpha")
    ax.plot(al, RIGID_RODS / al, "k:", label="rigid rods 5.1/alpha")
    ax.set(xscale="log", yscale="log", xlabel="aspect ratio alpha", ylabel="packing density rho_c")
    ax.set_xticks([10, 20, 30, 50, 100], ["10", "20", "30", "50", "100"])
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.legend(fontsize=8)
    return save(fig, os.path.join(figdir, "fig2_packing_density.png"))


def figScaling(byAlpha, figdir):
    """E/N_F against rho - rho_c, P and B against rho beyond rho_c (log-log), with the fitted laws."""
    fig = Figure(figsize=(14, 4.2))
    axes = [fig.add_subplot(131 + i) for i in range(3)]
    colors = dict(zip((10, 20, 30, 50, 100), ("tab:gray", "tab:blue", "tab:green", "tab:orange", "tab:red")))
    for alpha, runs in sorted(byAlpha.items()):
        c, used = colors.get(alpha, "k"), [[], [], []]
        for run in (r for r in runs if r["rhoc"] is not None):
            a, rc = run["a"], run["rhoc"]
            for i, (x, y, rho) in enumerate(((a["density"] - rc, a["energy_per_fiber"], a["density"]),
                                             (a["density"], a["pressure"], a["density"]),
                                             (a["rhoB"], a["bulk_modulus"], a["rhoB"]))):
                m = (rho > rc) & (y > 0)
                axes[i].plot(x[m], y[m], "s" if run["spec"]["seed"] == 1 else "D", color=c, ms=3, mfc="none")
                used[i].extend(x[m])
        f = fitRuns(runs)
        for ax, key, xs in zip(axes, ("energy", "pPower", "bPower"), used):
            if f.get(key) and xs:
                xs = np.geomspace(min(xs), max(xs), 20)
                ax.plot(xs, f[key]["prefactor"] * xs ** f[key]["exponent"], "-", color=c,
                        label="alpha %d: %.2f" % (alpha, f[key]["exponent"]))
    for ax, xl, yl in zip(axes, ("rho - rho_c", "rho", "rho (geometric mean of the two increments)"),
                          ("E/N_F [K_B]", "P [K_B/D^3]", "B [K_B/D^3]")):
        ax.set(xscale="log", yscale="log", xlabel=xl, ylabel=yl)
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.legend(fontsize=7, title="fitted exponent", title_fontsize=7)
    return save(fig, os.path.join(figdir, "fig3_scaling.png"))


def figCurves(groups, figdir, name, title):
    """z(rho) (and E/N_F) of several runs, one panel pair per group {title: [(label, run)]}."""
    fig = Figure(figsize=(10, 3.8 * len(groups)))
    for i, (gtitle, items) in enumerate(groups.items()):
        axZ, axE = fig.add_subplot(len(groups), 2, 2 * i + 1), fig.add_subplot(len(groups), 2, 2 * i + 2)
        for (lab, run), color in zip(items, ("tab:blue", "tab:green", "tab:red", "tab:purple", "tab:orange")):
            a = run["a"]
            ls = "-" if run["state"] == "finished" else "--"
            axZ.plot(a["density"], a["contacts_per_fiber"], "o" + ls, ms=3, color=color, label=lab)
            axE.plot(a["density"], a["energy_per_fiber"], "o" + ls, ms=3, color=color, label=lab)
            if run["rhoc"] is not None:
                axZ.axvline(run["rhoc"], color=color, lw=0.7, ls=":")
        axZ.set(xlabel="rho", ylabel="contacts per fiber z", title="%s %s" % (title, gtitle))
        axE.set(xlabel="rho", ylabel="E/N_F [K_B]", yscale="log", title="%s %s" % (title, gtitle))
        axZ.legend(fontsize=8)
    return save(fig, os.path.join(figdir, name))


def figFlexSummary(flex, figdir):
    """Caging number and transition width against K_S/K_B, one line per alpha."""
    fig = Figure(figsize=(10, 3.8))
    axC, axW = fig.add_subplot(121), fig.add_subplot(122)
    for alpha, items in flex.items():
        pts = [(k, r["zc"], transitionWidth(r["a"]["density"], r["a"]["contacts_per_fiber"], r["rhoc"]))
               for k, r in items]
        k = [p[0] for p in pts if p[1] is not None]
        axC.plot(k, [p[1] for p in pts if p[1] is not None], "o-", label="alpha = %d" % alpha)
        axW.plot([p[0] for p in pts if p[2] is not None], [p[2] for p in pts if p[2] is not None], "o-",
                 label="alpha = %d" % alpha)
    ks = sorted({k for items in flex.values() for k, _ in items})
    for ax, yl in ((axC, "caging number"), (axW, "transition width (rho_c - rho_onset) / rho_c")):
        ax.set(xscale="log", xlabel="K_S/K_B = K_I/K_B", ylabel=yl)
        ax.set_xticks(ks, ["%g" % k for k in ks])
        ax.xaxis.set_minor_formatter(NullFormatter())
    axC.legend(fontsize=8)
    return save(fig, os.path.join(figdir, "fig5_flexibility_summary.png"))


# ---- report sections --------------------------------------------------------------------------
def protocol(runsMod):
    """The protocol paragraph(s) of runs.py's docstring, on one line."""
    doc = runsMod.__doc__ or ""
    paras = doc.split("\n\n")
    idx = next((i for i, p in enumerate(paras) if p.strip().startswith("Protocol")), None)
    return " ".join(" ".join(paras[idx:] if idx is not None else paras[:1]).split())


def shortPath(path):
    """path relative to the checkout when inside it, else absolute."""
    rel = os.path.relpath(path, ROOT)
    return path if rel.startswith("..") else rel


def header(runs, runsMod, libVersion, args):
    """How the report was made: commands, protocol, date, software, criteria, bands."""
    soft = {}
    for r in runs:
        for k, v in r["summary"].get("software", {}).items():
            soft.setdefault(k, set()).add(str(v))
    threads = sorted({str(r["summary"]["threads"]) for r in runs if "threads" in r["summary"]})
    crit = {}
    for r in runs:
        crit.update(r["summary"].get("criteria", {}))
    out = ["# Validation report: entanglement transition of semiflexible fibers", "",
           "Reference: Rodney, Fivel & Dendievel, *Discrete modeling of the mechanics of entangled materials*, "
           "PRL 95, 108004 (2005).", "",
           "Generated %s by" % time.strftime("%Y-%m-%d %H:%M %Z"), "", "```",
           "/usr/bin/python3 validation/runs.py      # run or resume the campaign (--quick: only %s)"
           % ", ".join(runsMod.QUICK),
           "/usr/bin/python3 validation/report.py    # this report (here: --runs %s --out %s)"
           % (shortPath(args.runs), shortPath(args.out)), "```", "",
           "**Protocol.** " + protocol(runsMod), "",
           "**Discussion** of what is reproduced and what is not, with the checks made: "
           "[docs/VALIDATION.md](../docs/VALIDATION.md).", "",
           "**Software** (summary.json of the runs): " + (", ".join(
               "%s %s" % (k, "/".join(sorted(v))) for k, v in sorted(soft.items())) or "n/a")
           + "; threads per run: %s. Transitions recomputed with yadefiber %s." % ("/".join(threads) or "n/a",
                                                                                libVersion), ""]
    names = sorted({k for r in runs for k in r["transition"]})
    out += ["**Transition criteria** (yadefiber.compress.detectTransition; the primary one gives rho_c for every "
            "fit: 'primary' when the library has it, otherwise 'energy', falling back to 'pressure'):", ""]
    out += ["- `%s`: %s" % (k, crit.get(k, "see detectTransition")) for k in names] + [""]
    out += ["**Bands** used below to call a value inside the reference (a convention of this report; the "
            "reference gives no error bars): alpha rho_c 4.6 ± 10 %; caging number ± 1 around 8 (alpha <= 50) or "
            "4 (alpha = 100); energy exponent 2 ± 0.2; P and B power-law exponents 3 ± 0.3; contact exponent "
            "1 ± 0.2; bending/stretching and bending/contact energy 5–20 (\"about 10\").", ""]
    return out


def statusSection(runs):
    """Every run of the campaign: state (finished, partial with its increments, not run), parameters, rho_c."""
    rows = []
    for r in runs:
        s = r["spec"]
        st = r["error"] or {"finished": "finished", "missing": "not run"}.get(
            r["state"], "partial, %d increments" % len(r["rows"]))
        rows.append((r["name"], s["group"], st, len(r["rows"]), s["alpha"], s["seed"], s["fibers"],
                     "%g" % (s["KS"] / s["KB"]), s["relax"], "%g" % s["tol"], "%g" % s["steps"],
                     r["primary"] or "n/a", num(r["rhoc"], "%.4f"), num(r["zc"], "%.2f")))
    return ["## Runs", ""] + table(("run", "group", "state", "increments", "alpha", "seed", "N_F", "K_S/K_B",
                                    "relax", "tol", "budget", "primary", "rho_c", "caging"), rows)


def transitionSection(runs):
    """rho_c and caging number of every run by every criterion detectTransition returns."""
    names = sorted({k for r in runs for k in r["transition"]})
    rows = [[label(r)] + ["%s / %s" % (num(t["packing_density"], "%.4f"), num(t["caging_number"], "%.2f"))
                          if t else "n/a" for t in (r["transition"].get(k) for k in names)]
            for r in runs if r["rows"]]
    return ["## Transition of every run by every criterion (rho_c / caging number)", ""] + \
        table(["run"] + names, rows)


def mainSection(ref, fit, figs):
    """Figs. 1 and 2, the c/alpha fit and the main table, one row per alpha."""
    out = ["## Packing density, caging number and scaling (Figs. 1–3 of the reference)", ""]
    out += ["![contacts and energy, alpha = %d](figures/%s)" % (al, f) for al, f in figs["fig1"]] + [""]
    if fit:
        c = fit["c"]
        out += ["Least-squares fit over %d runs: **rho_c = c/alpha with c = %.3f ± %s** (reference 4.6, %+.1f %%; "
                "rigid rods 5.1, %+.1f %%)." % (fit["n"], c, num(fit["err"], "%.2g"), 100 * (c / REF_ALPHA_RHOC - 1),
                                                100 * (c / RIGID_RODS - 1)), ""]
        on = fit.get("onset")
        if on:
            out += ["The onset of the energy (criterion `energy`: zero of the E/N_F ~ (rho - rho_c)^2 line, where the "
                    "network starts to carry load) gives **c = %.3f ± %s** over %d runs (reference 4.6, %+.1f %%); "
                    "alpha rho_c by run: %s." % (on["c"], num(on["err"], "%.2g"), on["n"],
                                                 100 * (on["c"] / REF_ALPHA_RHOC - 1),
                                                 ", ".join("%d: %.2f" % (a, a * v) for a, v in on["points"])), ""]
    if figs.get("fig2"):
        out += ["![packing density](figures/%s)" % figs["fig2"], ""]
    rows = []
    for alpha in sorted({r["spec"]["alpha"] for r in ref}):
        s = sorted((r for r in ref if r["spec"]["alpha"] == alpha), key=lambda r: r["spec"]["seed"])
        f, exc = fitRuns(s), "*" if alpha == EXCEPTION_ALPHA else ""
        arc, zm = mean([r["rhoc"] * alpha for r in s if r["rhoc"] is not None]), mean([r["zc"] for r in s])

        def ex(key, refValue):
            return "%s %s" % (fitStr(f.get(key)), vsRef(f[key]["exponent"] if f.get(key) else None, refValue) + exc)
        each = lambda fmt, key: " / ".join(num(r[key], fmt) for r in s)  # noqa: E731
        rcRef = REF_ALPHA_RHOC / alpha
        if not any(r["rows"] for r in s):
            rows.append(("%d" % alpha, "not run (ref %.4f)" % rcRef, "(ref 4.6)", "(ref %g)" % refCaging(alpha),
                         "(ref 2)" + exc, "(ref 3)" + exc, "(ref 3)" + exc, "", ""))
            continue
        rows.append(("%d" % alpha, " / ".join(num(r["rhoc"], "%.4f") + label(r)[len(r["name"]):] for r in s)
                     + " (ref %.4f, %s)" % (rcRef, " / ".join(num(None if r["rhoc"] is None else r["rhoc"] - rcRef,
                                                                  "%+.4f") for r in s)),
                     "%s %s" % (num(arc, "%.2f"), vsRef(arc, REF_ALPHA_RHOC)),
                     "%s %s" % (each("%.2f", "zc"), vsRef(zm, refCaging(alpha), "%.1f")),
                     ex("energy", REF_EXPONENT["energy"]), ex("pPower", REF_EXPONENT["modulus"]),
                     ex("bPower", REF_EXPONENT["modulus"]), each("%d", "steps"),
                     " / ".join(duration(r["wall"]) for r in s)))
    out += ["### Main table", "", "Configurations 1 / 2; exponents fitted over both configurations together "
            "(loading rows with rho > rho_c, positive values; log-log least squares, ± standard error).", ""]
    out += table(("alpha", "rho_c (config 1 / 2)", "alpha rho_c (mean)", "caging number", "energy exponent a",
                  "P exponent beta", "B exponent beta", "steps", "wall time"), rows)
    out += ["\\* alpha = 10 is the reference's exception: short fibers indent each other instead of bending and do "
            "not follow the scaling laws.", ""]
    return out


def scalingSection(byAlpha, figs):
    """Exponents per run and per alpha (both configurations), contacts and energy split."""
    out = ["## Scaling beyond the transition", ""]
    if figs.get("fig3"):
        out += ["![scaling](figures/%s)" % figs["fig3"], ""]
    out += ["Forms of the reference: E/N_F ~ (rho - rho_c)^a, P ~ rho^2 (rho - rho_c)^(a-1), "
            "B ~ rho^2 (rho - rho_c)^(a-2) ((a+1) rho - 2 rho_c) (a = 2), and P, B ~ rho^beta (beta = 3 for long "
            "fibers). B of an increment is the backward difference of P, placed at the geometric mean density of "
            "the two increments.", ""]
    rows, crows, erows = [], [], []
    for alpha, runs in sorted(byAlpha.items()):
        for run in runs + ([] if len(runs) < 2 else [None]):
            f = fitRuns(runs) if run is None else run["fits"]
            name = ("alpha %d, both" % alpha) if run is None else label(run)
            if alpha == EXCEPTION_ALPHA:
                name += " *"
            rows.append((name, fitStr(f.get("energy")), fitStr(f.get("pForm")), fitStr(f.get("pPower")),
                         fitStr(f.get("bForm")), fitStr(f.get("bPower"))))
            zl = f.get("zLinear")
            crows.append((name, "%s ± %s" % (num(zl["slope"], "%.1f"), num(zl["slopeErr"], "%.2g")) if zl else "n/a",
                          num(zl["r2"], "%.4f") if zl else "n/a", zl["n"] if zl else 0, fitStr(f.get("zPower"))))
            rs = lambda st: "%.1f (%.1f–%.1f, n=%d)" % st if st else "n/a"  # noqa: E731
            pc = lambda v: num(100 * v, "%.3g %%") if v is not None else "n/a"  # noqa: E731
            erows.append((name, rs(f.get("bendStretch")), rs(f.get("bendContact")), pc(f.get("rmsStrainAtRhoc")),
                          pc(f.get("rmsStrainMax")), pc(f.get("maxStrain"))))
    out += table(("run", "energy a", "a from P form", "P beta", "a from B form", "B beta"), rows)
    out += ["\\* alpha = 10: the reference's exception (short fibers indent, do not bend).", "",
            "### Contacts per fiber beyond the transition", "",
            "Reference: z increases linearly beyond the transition (exponent 1 of z - z_c against rho - rho_c).", ""]
    out += table(("run", "dz/drho", "R^2", "points", "exponent of z - z_c"), crows)
    out += ["### Energy split", "", "Over the entangled increments (rho > rho_c); reference: bending energy about 10 "
            "times both the stretching and the contact energy, uniaxial fiber strain below 0.05 %.", ""]
    out += table(("run", "e_bend/e_stretch median (range)", "e_bend/e_contact median (range)",
                  "rms bond strain just beyond rho_c", "largest rms bond strain", "largest max_stretch_strain"), erows)
    out += ["rms bond strain = sqrt(2 e_stretch / ((alpha - 1) K_S)) over all bonds; max_stretch_strain is the "
            "single most stretched or compressed segment of the network.", ""]
    return out


def monotone(vals):
    """How the list changes: 'increases', 'decreases', 'does not change' or 'is not monotonic'
    (strictly; None entries dropped; None with fewer than two values)."""
    v = [x for x in vals if x is not None]
    if len(v) < 2:
        return None
    d = np.diff(v)
    if (d == 0).all():
        return "does not change"
    return "increases" if (d > 0).all() else ("decreases" if (d < 0).all() else "is not monotonic")


def flexSection(flex, figs):
    """Caging number and transition width against K_S/K_B; returns (lines, trend sentences)."""
    out = ["## Flexibility (K_S/K_B = K_I/K_B = 1, 10, 100)", "",
           "Transition width = (rho_c - rho_onset)/rho_c, rho_onset the first loading increment with z >= %g. "
           "Reference: more flexible fibers give a more gradual transition and larger caging numbers, more so for "
           "longer fibers." % ONSET_Z, ""]
    rows, trend = [], []
    for alpha, items in flex.items():
        cag, wid, ks = [], [], [k for k, _ in items]
        for k, r in items:
            a = r["a"]
            w = transitionWidth(a["density"], a["contacts_per_fiber"], r["rhoc"])
            on = next((d for d, z in zip(a["density"], a["contacts_per_fiber"]) if z >= ONSET_Z), None)
            cag.append(r["zc"])
            wid.append(w)
            rows.append((alpha, "%g" % k, label(r), num(on, "%.4f"), num(r["rhoc"], "%.4f"), num(r["zc"], "%.2f"),
                         num(w, "%.3f")))
        for what, vals in (("caging number", cag), ("transition width", wid)):
            m = monotone(vals)
            if m:
                trend.append("alpha = %d: the %s %s with K_S/K_B (%s): %s the reference (larger for more flexible "
                             "fibers)." % (alpha, what, m, ", ".join("%g: %s" % (k, num(v, "%.3g"))
                                                                     for k, v in zip(ks, vals)),
                                           "as" if m == "increases" else "unlike"))
    out += table(("alpha", "K_S/K_B", "run", "rho_onset", "rho_c", "caging number", "width"), rows)
    out += ["- " + t for t in trend] + ([""] if trend else ["Not enough runs with a transition to judge.", ""])
    out += ["![flexibility: z(rho)](figures/%s)" % f for f in (figs.get("fig4"), figs.get("fig5")) if f] + [""]
    return out, trend


#: The flexible run that records the contact number under every definition.
FORCE_CARRYING_RUN = "a20-K100-s1-defs"


def forceCarryingSection(runs):
    """The flexible fibers (K_S/K_B = K_I/K_B = 100) counted by the contacts that carry force:
    two fibers are in contact when any of their node pairs is closer than D (a Hertz force),
    one contact per fiber pair. The energy criterion's rho_c (the zero of the sqrt(E/N_F)
    line) and the first relaxed increment with a pressure above 1e-6 K_B/D^3, each with its z
    by that count and at 0.996 D."""
    r = next((x for x in runs if x["name"] == FORCE_CARRYING_RUN), None)
    rows = [x for x in (r["rows"] if r else []) if x.get("phase", "load") == "load" and x.get("contacts_overlap") is not None]
    if not rows:
        return []
    alpha = r["spec"]["alpha"]
    dens = [x["density"] for x in rows]
    at = lambda key, rho: float(np.interp(rho, dens, [x[key] for x in rows]))  # noqa: E731
    out = ["### The flexible fibers by the contacts that carry force (%s)" % label(r), "",
           "K_S/K_B = K_I/K_B = 100, alpha = 20, configuration 1, converged FIRE. Here no node pair comes closer than "
           "0.996 D, so the reference's count finds no contact, yet the energy rises. Rule: two fibers are in "
           "contact when any node pair of theirs is closer than D, i.e. carries a Hertz force, counted once per "
           "fiber pair.", ""]
    crit = []
    t = (r["transition"] or {}).get("energy")
    if t:
        crit.append(("energy (zero of the sqrt(E/N_F) line)", t["packing_density"]))
    first = next((x for x in rows if x.get("converged") and (x.get("pressure") or 0) > 1e-6), None)
    if first:
        crit.append(("first relaxed increment with P > 1e-6 K_B/D^3", first["density"]))
    out += table(("criterion", "alpha rho_c", "z, r < D (force-carrying)", "z, 0.999 D", "z, 0.996 D"),
                 [(name, "%.2f" % (alpha * rho), "%.2f" % at("contacts_overlap", rho), "%.2f" % at("contacts_d0999", rho),
                   "%.2f" % at("contacts_per_fiber", rho)) for name, rho in crit])
    out += ["Per increment, from the first with a force-carrying contact:", ""]
    start = next((i for i, x in enumerate(rows) if x["contacts_overlap"] > 0), len(rows))
    out += table(("alpha rho", "z, r < D", "z, 0.999 D", "z, 0.996 D", "E/N_F (K_B)", "P (K_B/D^3)"),
                 [("%.2f" % (alpha * x["density"]), "%.2f" % x["contacts_overlap"], num(x.get("contacts_d0999"), "%.2f"),
                   "%.2f" % x["contacts_per_fiber"], num(x.get("energy_per_fiber"), "%.3g"), num(x.get("pressure"), "%.3g"))
                  for x in rows[max(start - 1, 0):]])
    return out


def relativeSpread(values):
    """(max - min) / |median| of the finite values; None with fewer than two or a zero median."""
    v = [x for x in values if x is not None and math.isfinite(x)]
    if len(v) < 2 or np.median(v) == 0:
        return None
    return (max(v) - min(v)) / abs(float(np.median(v)))


def budgetSection(budget, figs, title="Relaxation budget", noun="relaxation budget", figKey="fig6"):
    """Table of the runs of one protocol study (the budget, or the initial density), z and E/N_F at
    three densities all finished runs reached (beyond rho_c of the reference run when possible),
    and a verdict computed from the spreads."""
    out = ["## %s (alpha = %d, configuration %d)" % (title, budget[0]["spec"]["alpha"], budget[0]["spec"]["seed"]), ""]
    have = [r for r in budget if r["rows"]]
    if not have:
        return out + ["No %s run has data." % noun, ""], None
    done = [r for r in have if r["state"] == "finished"] or have
    base = next((r for r in done if r["spec"]["group"] == "reference"), done[0])
    lo, hi = max(np.nanmin(r["a"]["density"]) for r in done), min(np.nanmax(r["a"]["density"]) for r in done)
    dens = [d for d in base["a"]["density"] if lo <= d <= hi]
    dens = [d for d in dens if base["rhoc"] is not None and d > base["rhoc"]] or dens
    dens = [dens[i] for i in sorted(set(np.linspace(0, len(dens) - 1, 3).round().astype(int)))] if dens else []

    def at(r, key):
        return [float(np.interp(d, r["a"]["density"], r["a"][key], left=np.nan, right=np.nan)) if r["rows"]
                else None for d in dens]
    rows = [(label(r), "%.4g" % r["spec"]["rho0"], r["spec"]["relax"], "%g" % r["spec"]["tol"], "%g" % r["spec"]["steps"],
             num(r["rhoc"], "%.4f"),
             num(r["zc"], "%.2f")) + tuple(num(v, "%.2f") for v in at(r, "contacts_per_fiber"))
            + tuple(num(v, "%.3g") for v in at(r, "energy_per_fiber")) + ("%d" % r["steps"], duration(r["wall"]))
            for r in budget]
    out += table(("run", "rho0", "relax", "tol", "steps/increment", "rho_c", "caging") + tuple("z(%.4f)" % d for d in dens)
                 + tuple("E/N_F(%.4f)" % d for d in dens) + ("steps", "wall time"), rows)
    srho = relativeSpread([r["rhoc"] for r in have])
    scag = relativeSpread([r["zc"] for r in have])
    sz = [relativeSpread(v) for v in zip(*[at(r, "contacts_per_fiber") for r in have])]
    sz = max([v for v in sz if v is not None], default=None)
    inc = base["spec"]["increment"]
    pct = lambda v: num(None if v is None else 100 * v, "%.1f %%")  # noqa: E731
    nPartial = sum(r["state"] != "finished" for r in have)
    partial = " (%d of them partial, so provisional)" % nPartial if nPartial else ""
    if srho is None:
        verdict = "Fewer than two %s runs with a transition: no verdict on the dependence." % noun
    else:
        dep = srho > inc or (sz is not None and sz > 0.05)
        verdict = ("Across the %d runs with data%s rho_c spreads by %s (one density increment is %.0f %%), the caging "
                   "number by %s and z at the common densities by up to %s: the results %s on the %s "
                   "(criterion: a rho_c spread above one increment or a z spread above 5 %%)." % (
                       len(have), partial, pct(srho), 100 * inc, pct(scag), pct(sz), "depend" if dep else "do not depend",
                       noun))
    # each run against the base run (the reference run of the campaign): how many density increments
    # its rho_c moved and how far its z strays at the common densities
    pairs, tighter = [], []
    for r in have:
        if r is base or r["rhoc"] is None or base["rhoc"] is None:
            continue
        steps_ = math.log(r["rhoc"] / base["rhoc"]) / math.log1p(inc)
        dz = [abs(a - b) / b for a, b in zip(at(r, "contacts_per_fiber"), at(base, "contacts_per_fiber"))
              if a is not None and b is not None and math.isfinite(a) and math.isfinite(b) and b > 0]
        dzMax = max(dz) if dz else None
        pairs.append("%s: rho_c %+.1f increments, z within %s" % (label(r), steps_, pct(dzMax)))
        if (r["spec"]["relax"] == base["spec"]["relax"] and 0 < r["spec"]["tol"] < base["spec"]["tol"]
                and r["spec"]["rho0"] == base["spec"]["rho0"]):
            tighter.append((r, steps_, dzMax))
    if pairs:
        verdict += " Against %s: %s." % (label(base), "; ".join(pairs))
    # convergence of the campaign's own setting: the same relaxation to a tighter tolerance
    for r, steps_, dzMax in tighter:
        same = abs(steps_) <= 1 and dzMax is not None and dzMax <= 0.05
        verdict += (" Convergence of the campaign's setting (%s to %g): relaxing to %g instead moves rho_c by %+.1f "
                    "increments and z by at most %s, so %s; looser budgets end the ramp earlier." % (
                        base["spec"]["relax"], base["spec"]["tol"], r["spec"]["tol"], steps_, pct(dzMax),
                        "the results do not depend on the budget once it is reached" if same else
                        "the results still depend on the tolerance"))
    out += [verdict, ""]
    if figs.get(figKey):
        out += ["![%s: z(rho)](figures/%s)" % (noun, figs[figKey]), ""]
    return out, verdict


def wallSection(runs):
    """Relaxation steps and wall time of every run, and the total."""
    rows = [(label(r), len(r["rows"]), "%d" % r["steps"], duration(r["wall"]),
             r["summary"].get("threads", "n/a")) for r in runs]
    total = sum(r["wall"] or 0 for r in runs)
    return ["## Wall time", ""] + table(("run", "increments", "relaxation steps", "wall time", "threads"), rows) + \
        ["Total: %s over %d runs with data." % (duration(total), sum(1 for r in runs if r["rows"])), ""]


def differencesSection(byAlpha, fit, flexTrend, budgetVerdict, startVerdict=None):
    """Each headline number against the reference and its band, from the numbers."""
    out = ["## Differences from the reference", ""]
    if fit:
        out.append("- rho_c = c/alpha: c = %.3f vs 4.6 (%+.1f %%), %s; rigid rods 5.1 (%+.1f %%)." % (
            fit["c"], 100 * (fit["c"] / REF_ALPHA_RHOC - 1), inside(fit["c"], BANDS["alphaRhoC"]),
            100 * (fit["c"] / RIGID_RODS - 1)))
    for alpha, runs in sorted(byAlpha.items()):
        f = fitRuns(runs)
        arc = mean([r["rhoc"] * alpha for r in runs if r["rhoc"] is not None])
        zc, zr = mean([r["zc"] for r in runs]), refCaging(alpha)
        parts = ["alpha rho_c %s vs 4.6, %s" % (num(arc, "%.2f"), inside(arc, BANDS["alphaRhoC"])),
                 "caging number %s vs %g, %s" % (num(zc, "%.2f"), zr, inside(zc, (zr - BANDS["caging"],
                                                                                zr + BANDS["caging"])))]
        for key, what, ref, band in (("energy", "energy exponent", 2, "energy"), ("pPower", "P exponent", 3, "modulus"),
                                     ("bPower", "B exponent", 3, "modulus"), ("zPower", "contact exponent", 1,
                                                                              "contacts")):
            v = f[key]["exponent"] if f.get(key) else None
            parts.append("%s %s vs %g, %s" % (what, num(v, "%.2f"), ref, inside(v, BANDS[band])))
        for key, what in (("bendStretch", "e_bend/e_stretch"), ("bendContact", "e_bend/e_contact")):
            v = f[key][0] if f.get(key) else None
            parts.append("%s %s vs ~10, %s" % (what, num(v, "%.1f"), inside(v, BANDS["bendRatio"])))
        ms = f.get("maxStrain")
        parts.append("largest stretch strain %s %s 0.05 %%" % (
            num(None if ms is None else 100 * ms, "%.3g %%"), "n/a" if ms is None else
            ("below" if ms < REF_MAX_STRAIN else "above")))
        out.append("- alpha = %d%s: %s." % (alpha, " (the reference's exception for the scaling laws)"
                                            if alpha == EXCEPTION_ALPHA else "", "; ".join(parts)))
    out += ["- Flexibility: " + t for t in flexTrend]
    if budgetVerdict:
        out.append("- Budget: " + budgetVerdict)
    if startVerdict:
        out.append("- Initial density (not given by the reference): " + startVerdict)
    return out + [""]


def yadeSection(prefix, outDir):
    """The native-YADE comparison (validation/compare_yade.py): its curves, residuals and wall
    times beside ours, from PREFIX.csv/.json/.png; [] when it was not run."""
    if not os.path.exists(prefix + ".csv"):
        return []
    with open(prefix + ".csv") as f:
        rows = list(csv.DictReader(f))
    settings = {}
    if os.path.exists(prefix + ".json"):
        with open(prefix + ".json") as f:
            settings = json.load(f).get("settings", {})
    by = {c: {int(r["increment"]): r for r in rows if r["code"] == c} for c in ("yade", "yadefiber")}
    out = ["## Native YADE on the same network (validation/compare_yade.py)", ""]
    if settings:
        out += ["N_F = %s, alpha = %s, rho %s -> %s in %s increments. YADE: CohFrictMat bonds + frictionless "
                "Hertz-Mindlin, cell shrunk by velGrad over %s steps, NewtonIntegrator damping %s, relaxed to "
                "max|F| D/K_B < %g or %s steps. Ours: %s. Mapping of K_S, K_B, K_I to YADE's parameters and what "
                "YADE cannot express: docs/YADE_COMPARISON.md." % (
                    settings.get("nf"), settings.get("alpha"), settings.get("rho0"), settings.get("rho1"),
                    settings.get("increments"), settings.get("strain_steps"), settings.get("damping"),
                    settings.get("tol", float("nan")), settings.get("max_steps"),
                    "FIRE to %g" % settings.get("ours_tol") if settings.get("relax", "fire") == "fire"
                    else "quenched Verlet, same tolerance and budget"), ""]
    hdr = ("increment", "rho", "YADE z", "YADE P", "YADE residual", "YADE steps", "YADE wall",
           "ours z", "ours P", "ours residual", "ours steps", "ours wall")
    body = []
    for k in sorted(set(by["yade"]) | set(by["yadefiber"])):
        y, o = by["yade"].get(k), by["yadefiber"].get(k)
        cells = [str(k), num(float((y or o)["rho"]), "%.4f")]
        for r in (y, o):
            cells += (["n/a"] * 5 if r is None else
                      [num(float(r["contactsPerFiber"]), "%.2f"), num(float(r["pressure"]), "%.3g"),
                       num(float(r["residual"]), "%.2g"), r["steps"], duration(float(r["wallTime"]))])
        body.append(cells)
    out += table(hdr, body)
    tot = {c: sum(float(r["wallTime"]) for r in by[c].values()) for c in by}
    steps = {c: sum(int(r["steps"]) for r in by[c].values()) for c in by}
    unconv = {c: sum(float(r["residual"]) > settings.get("tol" if c == "yade" else "ours_tol", float("inf"))
                     for r in by[c].values()) for c in by}
    out += ["Total: YADE %s (%d steps, %d of %d increments above its tolerance), ours %s (%d steps, %d of %d)."
            % (duration(tot["yade"]), steps["yade"], unconv["yade"], len(by["yade"]), duration(tot["yadefiber"]),
               steps["yadefiber"], unconv["yadefiber"], len(by["yadefiber"])), ""]
    if os.path.exists(prefix + ".png"):
        out += ["![native YADE vs ours](%s)" % os.path.relpath(prefix + ".png", outDir), ""]
    return out


# ---- main -------------------------------------------------------------------------------------
def main(argv=None):
    """Command line entry: returns the exit status (2 with a message for a missing runs directory)."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", default=os.path.join(HERE, "runs"), help="runs directory (default validation/runs)")
    p.add_argument("--out", default=HERE, help="output directory: REPORT.md there, figures in OUT/figures "
                                               "(default validation)")
    p.add_argument("--yade", default=os.path.join(HERE, "compare_yade"),
                   help="prefix of validation/compare_yade.py's output (default validation/compare_yade)")
    args = p.parse_args(argv)
    args.runs, args.out, args.yade = os.path.abspath(args.runs), os.path.abspath(args.out), os.path.abspath(args.yade)
    if not os.path.isdir(args.runs):
        sys.stderr.write("report.py: error: no runs directory %s: run the campaign first "
                         "(/usr/bin/python3 validation/runs.py) or give --runs DIR\n" % args.runs)
        return 2
    try:
        detect, libVersion = importLibrary()
    except ImportError as e:
        sys.stderr.write("report.py: error: cannot import yadefiber (%s): build it or set "
                         "PYTHONPATH=build/python\n" % e)
        return 2
    runsMod = importRuns()
    runsMod.RUNS_DIR = args.runs  # state() looks for the runs in --runs
    runs = [loadRun(s, args.runs, runsMod.state, detect) for s in runsMod.campaign()]
    for r in runs:
        r["dir"] = os.path.join(args.runs, r["name"])
    figdir = os.path.join(args.out, "figures")
    os.makedirs(figdir, exist_ok=True)
    ref = [r for r in runs if r["spec"]["group"] == "reference"]
    byAlpha = {}
    for r in sorted(ref, key=lambda r: r["spec"]["seed"]):
        if r["rows"]:
            byAlpha.setdefault(r["spec"]["alpha"], []).append(r)
    withRc = [r for r in ref if r["rhoc"] is not None]
    fit = inverseFit([r["spec"]["alpha"] for r in withRc], [r["rhoc"] for r in withRc])
    # the onset of the energy (zero of the E ~ (rho - rho_c)^2 line), beside the primary criterion
    onset = [(r["spec"]["alpha"], r["transition"]["energy"]["packing_density"]) for r in ref
             if (r["transition"] or {}).get("energy")]
    fit["onset"] = inverseFit([a for a, _ in onset], [v for _, v in onset]) if (fit and onset) else None
    if fit and fit["onset"]:
        fit["onset"]["points"] = onset
    figs = {"fig1": [(al, figContacts(rs, al, figdir)) for al, rs in sorted(byAlpha.items())]}
    if withRc:
        figs["fig2"] = figPacking(withRc, fit, figdir)
    if any(r["rhoc"] is not None for rs in byAlpha.values() for r in rs):
        figs["fig3"] = figScaling(byAlpha, figdir)
    flex = {}  # alpha -> [(K_S/K_B, run)]: the flexibility runs and the reference run of the same fibers
    for al in sorted({r["spec"]["alpha"] for r in runs if r["spec"]["group"] == "flexibility"}):
        members = [r for r in runs if r["spec"]["alpha"] == al and r["spec"]["seed"] == 1
                   and r["spec"]["group"] in ("reference", "flexibility")]
        flex[al] = sorted(((r["spec"]["KS"] / r["spec"]["KB"], r) for r in members), key=lambda t: t[0])
    withData = {al: [(k, r) for k, r in items if r["rows"]] for al, items in flex.items()}
    withData = {al: items for al, items in withData.items() if items}
    if withData:
        figs["fig4"] = figCurves({"alpha = %d" % al: [("K_S/K_B = %g" % k, r) for k, r in items]
                                  for al, items in withData.items()}, figdir, "fig4_flexibility_z.png", "flexibility,")
        figs["fig5"] = figFlexSummary(withData, figdir)
    budget = [r for r in runs if r["spec"]["group"] == "budget"]
    if budget:
        b0 = budget[0]["spec"]
        budget += [r for r in ref if r["spec"]["alpha"] == b0["alpha"] and r["spec"]["seed"] == b0["seed"]]
        budget.sort(key=lambda r: (r["spec"]["relax"] != "fire", -r["spec"]["tol"]))
        items = [("%s tol %g, %g steps" % (r["spec"]["relax"], r["spec"]["tol"], r["spec"]["steps"]), r)
                 for r in budget if r["rows"]]
        if items:
            figs["fig6"] = figCurves({"": items}, figdir, "fig6_budget.png", "relaxation budget, alpha = %d"
                                     % b0["alpha"])
    start = [r for r in runs if r["spec"]["group"] == "start"]
    if start:
        s0 = start[0]["spec"]
        start += [r for r in ref if r["spec"]["alpha"] == s0["alpha"] and r["spec"]["seed"] == s0["seed"]]
        start.sort(key=lambda r: r["spec"]["rho0"])
        items = [("rho0 = %.4g" % r["spec"]["rho0"], r) for r in start if r["rows"]]
        if items:
            figs["fig7"] = figCurves({"": items}, figdir, "fig7_start.png", "initial density, alpha = %d" % s0["alpha"])
    flexLines, flexTrend = flexSection(flex, figs)
    budgetLines, verdict = budgetSection(budget, figs) if budget else ([], None)
    startLines, startVerdict = (budgetSection(start, figs, "Initial density", "initial density", "fig7")
                                if start else ([], None))
    lines = (header(runs, runsMod, libVersion, args) + statusSection(runs) + transitionSection(runs)
             + mainSection(ref, fit, figs) + scalingSection(byAlpha, figs) + flexLines + forceCarryingSection(runs) + budgetLines
             + startLines + importSibling("protocol").section(types.SimpleNamespace(**globals()), runs, figdir, detect)
             + importSibling("moduli").section(types.SimpleNamespace(**globals()), runs, figdir, args.runs)
             + importSibling("beyond").section(types.SimpleNamespace(**globals()), runs, figdir)
             + importSibling("dense").section(types.SimpleNamespace(**globals()), runs, figdir)
             + yadeSection(args.yade, args.out) + wallSection(runs)
             + differencesSection(byAlpha, fit, flexTrend, verdict, startVerdict))
    path = os.path.join(args.out, "REPORT.md")
    with open(path + ".tmp", "w") as f:
        f.write("\n".join(lines))
    os.replace(path + ".tmp", path)
    print("wrote %s and %d figures in %s (%d of %d runs finished)" % (
        path, len(figs["fig1"]) + len(figs) - 1, figdir, sum(r["state"] == "finished" for r in runs), len(runs)))
    return 0


if __name__ == "__main__":
    code = main(sys.argv[1:])
    sys.stdout.flush()
    sys.stderr.flush()
    if "yade.system" in sys.modules:
        os._exit(code)  # yade -x ignores the script's exit status
    sys.exit(code)
