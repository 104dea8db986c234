"""Validation of the cross-links (issue 31, part 1): does a cross-linked network carry load by
compressing its fibers, as the reference expects (Rodney, Fivel & Dendievel, PRL 95, 108004
(2005), outlook), where the plain network bends?

Protocol: an alpha = 20 network (N_F fibers, seed 1) is compressed isostatically from rho = 0.12
(alpha rho = 2.4) to RHO1 in relative steps INCREMENT and unloaded back, with scripts/compress.py
(FIRE to its default tolerance at every increment). The cross-linked run bonds every contact
(fraction 1, K_X = KX) of the relaxed state at about 1.5 rho_c (rho_c = 4.6/alpha, the
reference's alpha rho_c), then goes on; the plain run is the same without bonds. For each
increment: the bulk modulus B = rho dP/drho (compress.csv's bulk_modulus), the share of the
elastic energy stored in stretching E_S/E, in bending E_B/E, in contacts and in the cross-links,
and the hysteresis of P(rho) between loading and unloading.

Run (each compression about 5-10 minutes on two loaded cores):
    /usr/bin/python3 validation/crosslinks.py [OUTDIR]
Writes OUTDIR/crosslinks.md and crosslinks.json (default validation/crosslinks/), and keeps the
two runs' directories there (their summary.json records the parameters; a finished run is not
run again). validation/crosslinks.md and .json are the output of one such run.
"""
import csv
import json
import math
import os
import subprocess
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
SCRIPT = os.path.join(HERE, "..", "scripts", "compress.py")

ALPHA, FIBERS, SEED = 20, 200, 1
RHO0, RHO1, INCREMENT = 0.12, 0.46, 0.06
RHO_C = 4.6 / ALPHA
CROSSLINK_AT = 1.5 * RHO_C
KX = 1.0


def run(out, crossLinked):
    args = [sys.executable, SCRIPT, "--alpha", str(ALPHA), "--fibers", str(FIBERS), "--seed", str(SEED),
            "--rho0", str(RHO0), "--rho1", str(RHO1), "--increment", str(INCREMENT), "--unload", "--no-plot",
            "--quiet", "--out", out]
    if crossLinked:
        args += ["--crosslink-at", repr(CROSSLINK_AT), "--KX", repr(KX)]
    if os.path.exists(os.path.join(out, "summary.json")) and json.load(open(os.path.join(out, "summary.json")))["finished"]:
        return
    r = subprocess.run(args, capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError("compress.py failed:\n" + r.stderr)


def rows(out):
    with open(os.path.join(out, "compress.csv")) as f:
        out_ = []
        for r in csv.DictReader(f):
            out_.append({k: (float(v) if v not in ("", None) and k != "phase" else v) for k, v in r.items()})
        return out_


def shares(r):
    e = {k: r.get("e_" + k) or 0.0 for k in ("stretch", "bend", "contact", "crosslink")}
    total = sum(e.values())
    return {k: (v / total if total > 0 else float("nan")) for k, v in e.items()}


def hysteresis(rs, lo):
    """The area between the loading and unloading P(ln rho) curves over the densities >= lo
    (the cross-link density: where both runs load and unload the same network), relative to the
    area under the loading curve there (0: elastic, reversible)."""
    load = sorted((r["density"], r["pressure"]) for r in rs if r["phase"] == "load" and r["density"] >= lo)
    # the unloading branch starts at the last loaded state; both over their common densities
    unload = sorted([(r["density"], r["pressure"]) for r in rs if r["phase"] == "unload" and r["density"] >= lo]
                    + load[-1:])
    if len(unload) < 2 or len(load) < 2:
        return float("nan")
    # the unloading pressure interpolated (in ln rho) at the loading densities within its range
    grid = [p for p in load if unload[0][0] <= p[0] <= unload[-1][0]]
    if len(grid) < 2:
        return float("nan")
    lnU = [math.log(r) for r, _ in unload]
    atGrid = [(r, float(np.interp(math.log(r), lnU, [p for _, p in unload]))) for r, _ in grid]

    def area(pts):
        return sum(0.5 * (p0 + p1) * math.log(r1 / r0) for (r0, p0), (r1, p1) in zip(pts, pts[1:]))
    a = area(grid)
    return (a - area(atGrid)) / a if a > 0 else float("nan")


def bOverRho(rs, lo):
    """min and max of B/rho over the unloading rows with rho >= lo (constant: B linear in rho)."""
    v = [r["bulk_modulus"] / r["density"] for r in rs if r["phase"] == "unload" and r["density"] >= lo
         and isinstance(r.get("bulk_modulus"), float)]
    return (min(v), max(v)) if v else (float("nan"), float("nan"))


def main(outDir):
    os.makedirs(outDir, exist_ok=True)
    runs = {"plain": os.path.join(outDir, "plain"), "cross-linked": os.path.join(outDir, "crosslinked")}
    for name, out in runs.items():
        run(out, name == "cross-linked")
    data = {name: rows(out) for name, out in runs.items()}
    xl = json.load(open(os.path.join(runs["cross-linked"], "summary.json")))["crosslinks"]
    rhoX = xl["density"]
    result = {"alpha": ALPHA, "fibers": FIBERS, "seed": SEED, "rho_c": RHO_C, "crosslink_at": CROSSLINK_AT, "KX": KX,
              "crosslinks": xl, "hysteresis_above_crosslink_density": {k: hysteresis(v, rhoX) for k, v in data.items()},
              "B_over_rho_unloading": {k: bOverRho(v, 0) for k, v in data.items()}, "rows": data}
    h, b = result["hysteresis_above_crosslink_density"], result["B_over_rho_unloading"]
    top = {k: max((r for r in v if r["phase"] == "load"), key=lambda r: r["density"]) for k, v in data.items()}
    result["at_rho1"] = {k: dict(shares(r), pressure=r["pressure"], bulk_modulus=r.get("bulk_modulus"))
                         for k, r in top.items()}
    t = result["at_rho1"]
    lines = ["# Cross-linked against plain network, alpha = %d, N_F = %d (validation/crosslinks.py)" % (ALPHA, FIBERS),
             "",
             "Cross-linked run: %d bonds made at rho = %.4f (increment %s; asked for %.4f = 1.5 rho_c, "
             "rho_c = 4.6/alpha), K_X = %g, fraction 1." % (xl["bonds"], xl["density"] or float("nan"),
                                                           xl["increment"], CROSSLINK_AT, KX),
             "",
             "Hysteresis of P(rho) between rho = %.4f and %g (area between loading and unloading over the "
             "loading area): plain %.3f, cross-linked %.3f." % (rhoX, RHO1, h["plain"], h["cross-linked"]),
             "",
             "At rho1 = %g: stretch share E_S/E plain %.3f, cross-linked %.3f (bending %.3f, %.3f; cross-links "
             "%.3f); pressure %.3g, %.3g; B %.3g, %.3g. Load carried by fiber compression shows where E_S/E grows."
             % (RHO1, t["plain"]["stretch"], t["cross-linked"]["stretch"], t["plain"]["bend"],
                t["cross-linked"]["bend"], t["cross-linked"]["crosslink"], t["plain"]["pressure"],
                t["cross-linked"]["pressure"], t["plain"]["bulk_modulus"], t["cross-linked"]["bulk_modulus"]),
             "",
             "B/rho on unloading, min and max: plain %.3g .. %.3g, cross-linked %.3g .. %.3g (a bulk modulus "
             "linear in density has one value)." % (b["plain"] + b["cross-linked"]),
             "",
             "Pressure P in K_B/D^3 (positive in compression); B = rho dP/drho; E_S, E_B, E_X: stretch, bending "
             "and cross-link energy over the total.",
             "",
             "| phase | rho | P plain | P x-l | B plain | B x-l | E_S/E plain | E_S/E x-l | E_B/E plain | E_B/E x-l "
             "| E_X/E x-l |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for p, x in zip(data["plain"], data["cross-linked"]):
        sp, sx = shares(p), shares(x)
        fmt = lambda v: "" if v in (None, "") or (isinstance(v, float) and not math.isfinite(v)) else "%.3g" % v
        lines.append("| %s | %.4f | %s | %s | %s | %s | %s | %s | %s | %s | %s |" % (
            p["phase"], p["density"], fmt(p["pressure"]), fmt(x["pressure"]),
            fmt(p.get("bulk_modulus")), fmt(x.get("bulk_modulus")), fmt(sp["stretch"]),
            fmt(sx["stretch"]), fmt(sp["bend"]), fmt(sx["bend"]), fmt(sx["crosslink"])))
    with open(os.path.join(outDir, "crosslinks.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    with open(os.path.join(outDir, "crosslinks.json"), "w") as f:
        json.dump(result, f, indent=1)
    print("\n".join(lines[:8]))


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else os.path.join(HERE, "crosslinks"))
