"""The report's section on the moduli beyond the reference (shear modulus, oedometric
compression), called by validation/report.py.

Reads the 'moduli' runs of validation/runs.py: a<alpha>-G-s<k> (isostatic compression with the
shear modulus G, relaxed and affine, at every increment with z >= 1; the bulk modulus B from the
same P(rho) curve) and a<alpha>-oedo-s<k> (oedometric compression along z: sigma_zz and the
lateral stresses). For each alpha it draws G, B and sigma_zz against rho on one figure and fits,
beyond rho_c of the isostatic run (its primary criterion):

- plain power laws y ~ rho^beta (the reference's beta = 3 for P and B of long fibers; van Wyk's
  3 for the uniaxial stress of wool);
- y ~ (rho - rho_c)^gamma;
- the reference's forms for P-like and B-like quantities (the pressure form for sigma_zz, the
  bulk form for B).

The functions take the report module (``rep``) for its fits and formatting.
"""
import math
import os

import numpy as np


def column(run, key):
    """(key, density) over the loading rows; the run's arrays where report.loadRun has them (B
    there leaves out a short clipped last step)."""
    if key in run["a"]:
        return run["a"][key], run["a"]["density"]
    load = [r for r in run["rows"] if r["phase"] == "load"]
    return np.array([np.nan if r.get(key) is None else r[key] for r in load], float), \
        np.array([r["density"] for r in load], float)


def figure(rep, alpha, iso, oedo, figdir):
    fig = rep.Figure(figsize=(11, 4.2))
    rep.FigureCanvasAgg(fig)
    ax, ax2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    styles = {1: "-", 2: "--"}
    for r in iso:
        seed = r["spec"]["seed"]
        g, rho = column(r, "shear_modulus")
        ga, _ = column(r, "shear_modulus_affine")
        b, _ = column(r, "bulk_modulus")
        rhoB = r["a"]["rhoB"]
        m = np.isfinite(g) & (g > 0)
        ax.plot(rho[m], g[m], "o" + styles[seed], color="tab:blue", ms=3, label="G relaxed, config %d" % seed)
        ma = np.isfinite(ga) & (ga > 0)
        ax.plot(rho[ma], ga[ma], "x" + styles[seed], color="tab:cyan", ms=3, label="G affine, config %d" % seed)
        mb = np.isfinite(b) & (b > 0) & (rhoB > (r["rhoc"] or 0))
        ax.plot(rhoB[mb], b[mb], "s" + styles[seed], color="tab:red", ms=3, label="B, config %d" % seed)
        with np.errstate(invalid="ignore", divide="ignore"):
            bAt = np.interp(rho, rhoB[mb], b[mb]) if mb.sum() > 1 else np.full_like(rho, np.nan)
            ratio = g / bAt
        mr = m & np.isfinite(ratio) & (rho > (r["rhoc"] or 0))
        ax2.plot(rho[mr], ratio[mr], "o" + styles[seed], color="tab:purple", ms=3, label="G / B, config %d" % seed)
    for r in oedo:
        s, rho = column(r, "stress_axial")
        lat, _ = column(r, "stress_lateral1")
        m = np.isfinite(s) & (s > 0)
        ax.plot(rho[m], s[m], "^" + styles[r["spec"]["seed"]], color="tab:green", ms=3,
                label="oedometric sigma_zz, config %d" % r["spec"]["seed"])
        with np.errstate(invalid="ignore", divide="ignore"):
            k0 = lat / s
        ax2.plot(rho[m], k0[m], "^" + styles[r["spec"]["seed"]], color="tab:green", ms=3,
                 label="oedometric sigma_xx / sigma_zz, config %d" % r["spec"]["seed"])
    for a in (ax, ax2):
        a.set_xscale("log")
        a.set_xlabel("relative density rho (log scale)")
        a.legend(fontsize=6)
    ax.set_yscale("log")
    ax.set_ylabel("modulus or stress [K_B / D^3] (log scale)")
    ax2.set_ylabel("ratio (linear scale)")
    fig.suptitle("alpha = %d: shear modulus, bulk modulus and oedometric stress" % alpha)
    name = "fig9_moduli_a%d.png" % alpha
    rep.save(fig, os.path.join(figdir, name))
    return name


def fits(rep, runs, key, rhoKey="density"):
    """Pooled fits of column key over the runs, each beyond its own rho_c: power law in rho,
    power law in rho - rho_c, and the reference's pressure form."""
    xs, ys, cs = [], [], []
    for r in runs:
        if r["rhoc"] is None:
            continue
        y, rho = column(r, key)
        if rhoKey == "rhoB":
            rho = r["a"]["rhoB"]
        xs.append(rho)
        ys.append(y)
        cs.append(np.full(len(rho), r["rhoc"]))
    if not xs:
        return {}
    x, y, c = np.concatenate(xs), np.concatenate(ys), np.concatenate(cs)
    r_, v_, c_ = rep._beyond(x, y, c)
    return {"power": rep.powerLawExponent(x, y, c), "excess": rep.powerFit(r_ - c_, v_),
            "pForm": rep.pressureFormExponent(x, y, c), "bForm": rep.bulkFormExponent(x, y, c) if key == "bulk_modulus"
            else None, "n": len(r_)}


def section(rep, runs, figdir, runsDir):
    mod = [r for r in runs if r["spec"]["group"] == "moduli"]
    out = ["## Beyond the reference: shear modulus and oedometric compression", "",
           "The shear modulus G = d sigma_xy / d gamma by simple shear +-1e-3 of each state with z >= 1 relaxed "
           "further (yadefiber.mechanics.ShearProbe: fibers' centres on the affine map, FIRE to 1e-7; G affine with every "
           "node on the map, unrelaxed), the bulk modulus B = dP/dln rho of the same isostatic compression, and "
           "sigma_zz of an oedometric compression along z (lateral cell fixed) over the same densities from the "
           "same start. Fits beyond rho_c of the isostatic run (its primary criterion), configurations pooled.", ""]
    if not any(r["rows"] for r in mod):
        return out + ["No moduli run has data yet (validation/runs.py --only a20-G-s1,...).", ""] + \
            linearityLines(rep, os.path.join(runsDir, "a20-G-linearity", "linearity.csv"))
    rows = []
    verdicts = []
    for alpha in sorted({r["spec"]["alpha"] for r in mod}):
        iso = [r for r in mod if r["spec"]["alpha"] == alpha and "-G-" in r["name"] and r["rows"]]
        oedo = [r for r in mod if r["spec"]["alpha"] == alpha and "-oedo-" in r["name"] and r["rows"]]
        if not iso and not oedo:
            continue
        name = figure(rep, alpha, iso, oedo, figdir)
        out += ["![moduli, alpha = %d](figures/%s)" % (alpha, name), ""]
        # the oedometric runs carry their own rho_c only by criteria that read contacts; take the
        # isostatic one of the same configuration
        rc = {r["spec"]["seed"]: r["rhoc"] for r in iso}
        for r in oedo:
            r["rhoc"] = rc.get(r["spec"]["seed"], r["rhoc"])
        fG = fits(rep, iso, "shear_modulus")
        fGa = fits(rep, iso, "shear_modulus_affine")
        fB = fits(rep, iso, "bulk_modulus", rhoKey="rhoB")
        fP = fits(rep, iso, "pressure")
        fS = fits(rep, oedo, "stress_axial")
        for label, f in (("G relaxed", fG), ("G affine", fGa), ("B", fB), ("P", fP), ("oedometric sigma_zz", fS)):
            rows.append(("%d" % alpha, label, rep.num(f.get("n"), "%d"), rep.fitStr(f.get("power")),
                         rep.fitStr(f.get("excess")), rep.fitStr(f.get("pForm")), rep.fitStr(f.get("bForm"))))
        g, b = fG.get("power"), fB.get("power")
        if g and b:
            d = g["exponent"] - b["exponent"]
            err = math.hypot(g["err"] if math.isfinite(g["err"]) else 0, b["err"] if math.isfinite(b["err"]) else 0)
            verdicts.append("alpha = %d: G ~ rho^%.2f against B ~ rho^%.2f, a difference of %.2f +- %.2f (%s)" % (
                alpha, g["exponent"], b["exponent"], d, err,
                "different beyond two standard errors" if abs(d) > 2 * err else "the same within two standard errors"))
    out += rep.table(("alpha", "quantity", "points", "y ~ rho^beta", "y ~ (rho - rho_c)^gamma",
                      "a of the P form", "a of the B form"), rows)
    out += ["", "**Does G scale with a different exponent from B?** " + ("; ".join(verdicts) + "." if verdicts else
            "not yet measured.") + " The exponents are fitted over the densities of the runs only (up to "
            "2.2 x 4.6/alpha), close to rho_c where the plain power law is not yet asymptotic; the reference's "
            "beta = 3 is its long-fiber limit.", ""]
    return out + linearityLines(rep, os.path.join(runsDir, "a20-G-linearity", "linearity.csv"))


def linearityLines(rep, path):
    """The linear regime: G of states along the alpha = 20 compression at four shears
    (validation/shear_linearity.py), as ratios to G at the runs' gamma = 1e-3."""
    out = ["### The linear regime of G (alpha = 20, configuration 1)", ""]
    if not os.path.exists(path):
        return out + ["Not run yet (validation/shear_linearity.py).", ""]
    rows = rep.readCsv(path)
    gammas = sorted({r["gamma"] for r in rows}, reverse=True)
    states = sorted({(r["increment"], r["density"], r["contacts_per_fiber"]) for r in rows})
    table, worst = [], {}
    for inc, rho, z in states:
        got = {r["gamma"]: r for r in rows if r["increment"] == inc}
        ref = got.get(1e-3, {}).get("G")
        cells = []
        for g in gammas:
            G = got.get(g, {}).get("G")
            cells.append("%.3g (%s)" % (G, "%.3f" % (G / ref) if ref else "-") if G is not None else "-")
            if ref and G is not None and g != 1e-3:
                worst[(inc, z)] = max(worst.get((inc, z), 0.0), abs(G / ref - 1))
        table.append(("%d" % inc, "%.4f" % rho, "%.2f" % z) + tuple(cells))
    out += ["G [K_B/D^3] at each shear, and its ratio to G at gamma = 1e-3, of every third state with z >= 1 "
            "(ShearProbe as in the runs: the state relaxed to 1e-7 first, FIRE to 1e-7 after the shear).", ""]
    out += rep.table(("increment", "rho", "z") + tuple("gamma = %g" % g for g in gammas), table)
    zs = lambda sel: ", ".join("%.1f" % z for (_, z), w in sorted(worst.items()) if sel(w)) or "none"  # noqa: E731
    out += ["", "Of %d states, G stays within 5 %% of its value at gamma = 1e-3 over gamma = %g-%g at z = %s; within "
            "5-10 %% at z = %s; it moves by more, or changes sign, at z = %s: the shear sets off rearrangements "
            "even at the smallest gamma. G of a single state is thus uncertain by about 10 %% or more at this size; "
            "the fits above pool the states along the curve (those with G > 0)." % (
                len(worst), min(gammas), max(gammas), zs(lambda w: w <= 0.05), zs(lambda w: 0.05 < w <= 0.10),
                zs(lambda w: w > 0.10)), ""]
    return out
