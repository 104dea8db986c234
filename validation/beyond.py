"""The report's section on polydispersity and the pore space (issue 31), called by
validation/report.py.

Reads the 'beyond' runs of validation/runs.py:
- a20-50-mix-s1 and -s2, 50/50 mixtures by number of alpha = 20 and 50 fibers, against the
  monodisperse runs of the same configuration (MIXTURES; the same protocol, each alone). The question: which aspect ratio sets the
  mixture's rho_c? rho_c(alpha) of the monodisperse runs is interpolated as a power law through
  the two (alpha rho_c is not constant here), and evaluated at the number-average and at the
  length-weighted average aspect ratio of the mixture; a prediction counts as followed when it
  lies within one density increment of the measured rho_c (the resolution of the schedule).
- a20-pores-s1, alpha = 20 with the pore space at every increment (yadefiber.pores.observer): the
  largest empty sphere, the quantiles of the tetrahedra's empty spheres, Torquato's mean pore
  size and the porosity against rho; power laws fitted below and above rho_c tell whether the
  largest pore changes its law at the transition (Ogston's random fibers: radius ~ phi^-1/2).

The functions take the report module (``rep``) for its fits and formatting.
"""
import math
import os

import numpy as np


def _byName(runs, name):
    for r in runs:
        if r["name"] == name:
            return r
    return None


def _alphas(run):
    """(number-average, length-weighted) aspect ratios of a run's fibers (its summary's, else
    the spec's alpha for both)."""
    lengths = run["summary"].get("lengths") or {}
    a = run["spec"]["alpha"]
    return lengths.get("alpha_number", a), lengths.get("alpha_length_weighted", a)


#: the mixtures and the monodisperse runs of the same configuration they are compared with
MIXTURES = (("a20-50-mix-s1", "a20-s1-base", "a50-s1-base"), ("a20-50-mix-s2", "a20-s2", "a50-s2"))


def mixtureLines(rep, runs):
    out = ["### A 50/50 mixture of alpha = 20 and 50", "",
           "rho_c by each run's primary criterion (converged FIRE). For each configuration the predictions "
           "interpolate rho_c(alpha) as a power law through the two monodisperse runs of that configuration, "
           "at the mixture's number-average and length-weighted aspect ratios; a prediction is followed when the "
           "mixture's rho_c lies within one increment of it.", ""]
    rows, verdicts = [], []
    for mixName, n20, n50 in MIXTURES:
        mix, a20, a50 = (_byName(runs, n) for n in (mixName, n20, n50))
        if not (mix and mix["rows"] and a20 and a50):
            verdicts.append("%s: not run yet" % mixName)
            continue
        missing = [r["name"] for r in (mix, a20, a50) if r["rhoc"] is None]
        if missing:
            verdicts.append("%s: no transition found yet in %s" % (mixName, ", ".join(missing)))
            continue
        an, aw = _alphas(mix)
        slope = math.log(a50["rhoc"] / a20["rhoc"]) / math.log(50.0 / 20.0)
        rc = lambda a: a20["rhoc"] * (a / 20.0) ** slope  # noqa: E731
        inc = mix["spec"]["increment"]
        for label, r, a in (("alpha = 20 alone (%s)" % n20, a20, 20.0), ("alpha = 50 alone (%s)" % n50, a50, 50.0)):
            rows.append((label, "%.1f" % a, "%.4f" % r["rhoc"], "%.2f" % (a * r["rhoc"]), rep.num(r["zc"], "%.2f"), ""))
        rows.append(("mixture (%s)" % mixName, "%.1f / %.1f" % (an, aw), "%.4f" % mix["rhoc"],
                     "%.2f / %.2f" % (an * mix["rhoc"], aw * mix["rhoc"]), rep.num(mix["zc"], "%.2f"), ""))
        followed = []
        for label, a in (("number average", an), ("length-weighted average", aw)):
            p = rc(a)
            ok = abs(math.log(mix["rhoc"] / p)) <= math.log(1 + inc) * (1 + 1e-9)
            if ok:
                followed.append(label)
            rows.append(("prediction, %s (rho_c ~ alpha^%.2f)" % (label, slope), "%.1f" % a, "%.4f" % p,
                         "%.2f" % (a * p), "", "%+.1f %%%s" % (100 * (mix["rhoc"] / p - 1),
                                                             " (within one increment)" if ok else "")))
        verdicts.append("%s: %s" % (mixName, " and ".join(followed) if followed else
                                    "neither average (both predictions miss by more than one increment)"))
    if rows:
        out += rep.table(("network", "alpha (number / length-weighted)", "rho_c", "alpha rho_c", "caging number",
                          "mixture against the prediction"), rows)
    out += ["", "**Which rho_c does the mixture follow?** %s. The scatter of rho_c between configurations of one "
            "alpha (a few per cent) is of the order of the increment, so each configuration reads as a tendency." %
            "; ".join(verdicts), ""]
    return out


def poresFigure(rep, run, figdir):
    load = [r for r in run["rows"] if r["phase"] == "load" and r.get("largest_pore") is not None]
    rho = np.array([r["density"] for r in load], float)
    col = lambda k: np.array([np.nan if r.get(k) is None else r[k] for r in load], float)  # noqa: E731
    fig = rep.Figure(figsize=(11, 4.2))
    rep.FigureCanvasAgg(fig)
    ax, ax2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    ax.plot(rho, col("largest_pore"), "o-", ms=3, label="largest empty sphere")
    ax.plot(rho, col("pore_p90"), "^-", ms=3, label="90 % quantile")
    ax.plot(rho, col("pore_median"), "s-", ms=3, label="median")
    ax.plot(rho, col("pore_p10"), "v-", ms=3, label="10 % quantile")
    ax.plot(rho, col("mean_pore_size"), "x--", ms=3, label="Torquato's mean pore size")
    ax2.plot(rho, col("porosity"), "o-", ms=3, label="porosity (random points)")
    # the beads (spheres of diameter D) fill 2 alpha / (3 alpha - 1) of the capped cylinders rho counts
    alpha = run["spec"]["alpha"]
    ax2.plot(rho, 1 - rho * 2 * alpha / (3 * alpha - 1), "--", color="grey",
             label="1 - the beads' volume fraction (no overlap)")
    for a in (ax, ax2):
        if run["rhoc"]:
            a.axvline(run["rhoc"], color="k", lw=0.8, ls=":", label="rho_c")
        a.set_xscale("log")
        a.set_xlabel("relative density rho (log scale)")
        a.legend(fontsize=7)
    ax.set_yscale("log")
    ax.set_ylabel("radius [D] (log scale)")
    ax2.set_ylabel("porosity")
    fig.suptitle("alpha = %d: the pore space along the compression" % run["spec"]["alpha"])
    name = "fig10_pores_a%d.png" % run["spec"]["alpha"]
    rep.save(fig, os.path.join(figdir, name))
    return name, rho, col


def poresLines(rep, runs, figdir):
    run = _byName(runs, "a20-pores-s1")
    out = ["### The pore space across the transition, alpha = 20", ""]
    if not (run and any(r.get("largest_pore") is not None for r in run["rows"])):
        return out + ["Not run yet (validation/runs.py --only a20-pores-s1).", ""]
    name, rho, col = poresFigure(rep, run, figdir)
    out += ["![pores, alpha = 20](figures/%s)" % name, "",
            "Empty spheres of the Delaunay tetrahedra of the node centres (CGAL's periodic triangulation: the "
            "circumsphere minus D/2), their quantiles by number, Torquato's mean pore size and the porosity from "
            "20000 random points, at every loading increment of %s." % run["name"], ""]
    rc = run["rhoc"]
    rows, slopes = [], {}
    for key, label in (("largest_pore", "largest empty sphere"), ("pore_median", "median empty sphere"),
                       ("mean_pore_size", "mean pore size")):
        y = col(key)
        parts = {"below": rho < rc, "above": rho > rc} if rc else {"all": np.isfinite(rho)}
        cells = []
        for part, m in parts.items():
            f = rep.powerFit(rho[m], y[m])  # (a slope and its error need 3 points)
            s, e = (f["exponent"], f["err"]) if f and f["n"] >= 3 else (float("nan"), float("nan"))
            slopes[(key, part)] = (s, e)
            cells.append("%.2f +- %.2f (%d points)" % (s, e, int(m.sum())) if math.isfinite(s) else "-")
        rows.append((label,) + tuple(cells))
    out += rep.table(("quantity", "exponent below rho_c", "exponent above rho_c"), rows)
    sb, eb = slopes.get(("largest_pore", "below"), (float("nan"),) * 2)
    sa, ea = slopes.get(("largest_pore", "above"), (float("nan"),) * 2)
    if rc and math.isfinite(sb) and math.isfinite(sa):
        d, err = sa - sb, math.hypot(eb, ea)
        verdict = ("it changes its law at rho_c: the exponent goes from %.2f to %.2f, a difference of %.2f +- %.2f, "
                   "beyond two standard errors" % (sb, sa, d, err) if abs(d) > 2 * err else
                   "it shrinks smoothly through rho_c: the exponents %.2f below and %.2f above differ by %.2f +- %.2f, "
                   "within two standard errors" % (sb, sa, d, err))
        out += ["", "**Does the largest pore shrink smoothly, or change its law at rho_c (%.4f)?** By the power laws "
                "fitted on either side, %s. For randomly placed straight fibers, Ogston's available fraction "
                "exp(-phi (1 + 2r/D)^2) makes the pore radius scale as phi^-1/2 once r >> D: the exponent -1/2 to "
                "compare with (the volume fraction phi is rho here)." % (rc, verdict),
                ""]
    return out


def section(rep, runs, figdir):
    out = ["## Beyond the reference: polydisperse fibers and the pore space", ""]
    return out + mixtureLines(rep, runs) + poresLines(rep, runs, figdir)
