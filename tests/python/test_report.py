"""validation/report.py: its fits recover known exponents, and it turns a runs directory into
REPORT.md and figures (synthetic runs, no simulation; seconds)."""
import importlib.util
import json
import math
import os
import re

import numpy as np
import pytest

from conftest import SOURCE_DIR

REPORT = os.path.join(SOURCE_DIR, "validation", "report.py")


@pytest.fixture(scope="module")
def report():
    spec = importlib.util.spec_from_file_location("validation_report", REPORT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


# ---- fits ------------------------------------------------------------------------------------
RHOC = 0.2
RHO = np.linspace(0.16, 0.5, 30)  # points at and below rho_c carry junk the fits must ignore
BEYOND = RHO > RHOC


def junkBelow(y):
    return np.where(BEYOND, y, 1e3)


def test_energy_exponent_of_a_square_law(report):
    f = report.energyExponent(RHO, junkBelow(3.0 * np.clip(RHO - RHOC, 0, None) ** 2), RHOC)
    assert abs(f["exponent"] - 2.0) < 1e-6
    assert f["n"] == BEYOND.sum()
    assert abs(f["prefactor"] - 3.0) < 1e-6


def test_pressure_form_gives_a(report):
    a = 2.5
    p = junkBelow(0.7 * RHO ** 2 * np.clip(RHO - RHOC, 1e-12, None) ** (a - 1))
    f = report.pressureFormExponent(RHO, p, RHOC)
    assert abs(f["exponent"] - a) < 1e-6


@pytest.mark.parametrize("a", [2.0, 2.5, 3.2])
def test_bulk_form_gives_a(report, a):
    d = np.clip(RHO - RHOC, 1e-12, None)
    b = junkBelow(4.0 * RHO ** 2 * d ** (a - 2) * ((a + 1) * RHO - 2 * RHOC))
    f = report.bulkFormExponent(RHO, b, RHOC)
    assert abs(f["exponent"] - a) < 1e-6
    assert f["err"] < 1e-6
    assert abs(f["prefactor"] - 4.0) < 1e-4


def test_power_law_rho_cubed(report):
    f = report.powerLawExponent(RHO, junkBelow(5.0 * RHO ** 3), RHOC)
    assert abs(f["exponent"] - 3.0) < 1e-9
    assert f["n"] == BEYOND.sum()


def test_power_fit_error_covers_the_truth_with_noise(report):
    rng = np.random.default_rng(4)
    x = np.linspace(0.01, 0.3, 40)
    f = report.powerFit(x, 2 * x ** 2 * np.exp(0.05 * rng.standard_normal(len(x))))
    assert 0 < f["err"] < 0.1
    assert abs(f["exponent"] - 2) < 4 * f["err"]


def test_inverse_fit_recovers_c(report):
    alpha = np.array([10, 20, 30, 50, 100, 10, 20])
    f = report.inverseFit(alpha, 4.37 / alpha)
    assert abs(f["c"] - 4.37) < 1e-12 and f["err"] < 1e-12 and f["n"] == 7
    noisy = report.inverseFit(alpha, 4.37 / alpha * (1 + 0.05 * np.cos(alpha)))
    assert noisy["err"] > 0 and abs(noisy["c"] - 4.37) < 0.3


def test_contact_slope_and_exponent(report):
    z = np.where(BEYOND, 3.0 + 80.0 * (RHO - RHOC), 0.0)
    lin = report.contactSlope(RHO, z, RHOC)
    assert abs(lin["slope"] - 80.0) < 1e-9 and abs(lin["r2"] - 1) < 1e-12
    assert abs(report.contactExponent(RHO, z, RHOC, 3.0)["exponent"] - 1.0) < 1e-9


def test_fits_take_one_rho_c_per_point(report):
    """Two configurations fitted together, each beyond its own rho_c."""
    rc = np.r_[np.full(30, 0.2), np.full(30, 0.23)]
    rho = np.r_[RHO, RHO]
    e = np.where(rho > rc, np.clip(rho - rc, 0, None) ** 2, 0.0)
    f = report.energyExponent(rho, e, rc)
    assert abs(f["exponent"] - 2) < 1e-9 and f["n"] == (rho > rc).sum()


def test_transition_width_and_degenerate_input(report):
    assert report.transitionWidth([0.1, 0.2, 0.3], [0.0, 0.6, 4.0], 0.25) == pytest.approx(0.2)
    assert report.transitionWidth([0.1, 0.2], [0.0, 0.1], 0.25) is None
    assert report.energyExponent([0.1], [1.0], 0.05) is None
    assert report.bulkFormExponent(RHO[:2], RHO[:2], 0.0) is None


# ---- end to end ------------------------------------------------------------------------------
COLUMNS = ["increment", "density", "contacts_per_fiber", "contacts_mid", "energy_per_fiber", "e_stretch", "e_bend",
           "e_contact", "pressure", "bulk_modulus", "max_stretch_strain", "residual", "steps", "converged", "stable",
           "wall_s", "phase"]


def writeRun(runs, name, alpha, kc, zc, finished=True, last=None, boolStyle=("True", "False")):
    """A run through the reference schedule whose true rho_c sits just below grid density kc."""
    rho0 = 0.5 * 4.6 / alpha
    dens = [rho0 * 1.04 ** k for k in range(1, 60) if rho0 * 1.04 ** k <= min(2.2 * 4.6 / alpha, 0.7)]
    dens = dens[:last]
    rhoc = rho0 * 1.04 ** kc * (1 - 1e-4)
    d = os.path.join(runs, name)
    os.makedirs(d)
    rows, prevP = [], None
    for i, rho in enumerate(dens, 1):
        x = max(rho - rhoc, 0.0)
        z = zc + 60.0 * x if x > 0 else (0.6 if rho > 0.9 * rhoc else 0.0)
        e = 2.0 * x ** 2 if x > 0 else 1e-11
        p = 10.0 * rho ** 2 * x if x > 0 else 1e-10
        b = "" if prevP is None else repr((p - prevP) / math.log(rho / dens[i - 2]))
        prevP = p
        vals = [i, rho, z, z, e, 0.08 * e, 0.8 * e, 0.12 * e, p, b, 2e-4, 1e-6, 1000 + i,
                boolStyle[0], boolStyle[0] if x > 0 or rho < 0.9 * rhoc else boolStyle[1], 0.5, "load"]
        rows.append(",".join(repr(v) if isinstance(v, float) else str(v) for v in vals))
    with open(os.path.join(d, "compress.csv"), "w") as f:
        f.write(",".join(COLUMNS) + "\n" + "\n".join(rows) + "\n")
    with open(os.path.join(d, "summary.json"), "w") as f:
        json.dump({"alpha": alpha, "finished": finished, "increments": len(rows), "wall_s_total": 0.5 * len(rows),
                   "threads": 1, "software": {"yadefiber": "test", "python": "3"}}, f)
    if not finished:
        open(os.path.join(d, "checkpoint.npz"), "w").close()
    return rho0 * 1.04 ** kc


def mainTableRow(text, alpha):
    table = text.split("### Main table", 1)[1]
    return next(line for line in table.splitlines() if line.startswith("| %d |" % alpha)).split("|")[1:-1]


def test_report_end_to_end(report, tmp_path, capsys):
    runs, out = str(tmp_path / "runs"), str(tmp_path / "out")
    rc1 = writeRun(runs, "a20-s1", 20, 17, 6.0)
    rc2 = writeRun(runs, "a20-s2", 20, 16, 7.0, boolStyle=("1", "0"))
    rc50 = writeRun(runs, "a50-s1", 50, 17, 5.0, finished=False, last=25)
    writeRun(runs, "a20-K10-s1", 20, 17, 9.0)
    writeRun(runs, "a20-s1-tol1e-4", 20, 17, 6.0)
    writeRun(runs, "a20-s1-tol1e-6", 20, 17, 6.0)
    assert report.main(["--runs", runs, "--out", out, "--yade", str(tmp_path / "none")]) == 0
    text = open(os.path.join(out, "REPORT.md")).read()
    assert "Native YADE" not in text  # no comparison output, no section

    row = mainTableRow(text, 20)
    assert float(row[2].split()[0]) == pytest.approx(20 * (rc1 + rc2) / 2, abs=0.006)  # alpha rho_c (mean)
    assert float(row[4].split()[0]) == pytest.approx(2.0, abs=0.02)  # energy exponent
    assert [float(v) for v in row[3].split("(")[0].split("/")] == pytest.approx([6.0, 7.0], abs=0.01)  # caging
    c = (rc1 / 20 + rc2 / 20 + rc50 / 50) / (2 / 20 ** 2 + 1 / 50 ** 2)
    assert float(re.search(r"c = ([0-9.]+)", text).group(1)) == pytest.approx(c, abs=1e-3)
    assert "partial" in mainTableRow(text, 50)[1]
    assert re.search(r"\| a100-s1 \| reference \| not run \| 0 \|", text)
    assert re.search(r"\| a50-s1 \| reference \| partial, 25 increments \| 25 \|", text)
    assert "the caging number increases with K_S/K_B" in text
    assert "do not depend on the relaxation" in text
    assert ("relaxing to 1e-06 instead moves rho_c by +0.0 increments and z by at most 0.0 %, so the results do not "
            "depend on the budget once it is reached") in text
    for fig in ("fig1_alpha20.png", "fig1_alpha50.png", "fig2_packing_density.png", "fig3_scaling.png",
                "fig4_flexibility_z.png", "fig5_flexibility_summary.png", "fig6_budget.png"):
        path = os.path.join(out, "figures", fig)
        assert "figures/" + fig in text
        with open(path, "rb") as f:
            assert f.read(8) == b"\x89PNG\r\n\x1a\n" and os.path.getsize(path) > 1000


def test_yade_comparison_section(report, tmp_path):
    """The compare_yade.py table: every increment of both codes, totals and unconverged counts."""
    runs, out, prefix = str(tmp_path / "runs"), str(tmp_path / "out"), str(tmp_path / "cmp")
    writeRun(runs, "a20-s1", 20, 17, 6.0)
    with open(prefix + ".csv", "w") as f:
        f.write("code,increment,rho,contactsPerFiber,pressure,pressureEq1,residual,steps,wallTime,dt\n")
        f.write("yade,1,0.2,4.5,2e-5,2e-5,3e-3,10000,120.0,0.316\nyade,2,0.3,8.25,1e-4,1e-4,5e-6,7000,80.0,0.316\n")
        f.write("yadefiber,1,0.2,0.5,1e-6,1e-6,9e-6,4000,2.0,nan\nyadefiber,2,0.3,7.75,2e-5,2e-5,8e-6,6000,3.0,nan\n")
    with open(prefix + ".json", "w") as f:
        json.dump({"settings": {"nf": 400, "alpha": 20, "rho0": 0.15, "rho1": 0.3, "increments": 2, "tol": 1e-5,
                                "ours_tol": 1e-5, "relax": "fire", "max_steps": 10000, "strain_steps": 200,
                                "damping": 0.2}}, f)
    assert report.main(["--runs", runs, "--out", out, "--yade", prefix]) == 0
    text = open(os.path.join(out, "REPORT.md")).read()
    sec = text.split("## Native YADE", 1)[1].split("\n## ", 1)[0]
    lines = [ln for ln in sec.splitlines() if ln.startswith("| 1 |") or ln.startswith("| 2 |")]
    assert len(lines) == 2
    cells = lines[1].split("|")[1:-1]
    assert [c.strip() for c in cells[:3]] == ["2", "0.3000", "8.25"] and cells[7].strip() == "7.75"
    assert "1 of 2 increments above its tolerance" in sec and "(10000 steps, 0 of 2)" in sec
    assert "FIRE to 1e-05" in sec and "docs/YADE_COMPARISON.md" in sec


def test_missing_runs_directory_is_a_clear_error(report, tmp_path, capsys):
    assert report.main(["--runs", str(tmp_path / "nothing"), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "no runs directory" in err and "nothing" in err
    assert not os.path.exists(tmp_path / "REPORT.md")


def test_campaign_holds_the_runs_the_validation_asks_for(tmp_path):
    """validation/runs.py: alpha 10-100 in two configurations (N_F 400, 750 at alpha = 100),
    K_S/K_B = K_I/K_B = 10 and 100 for alpha 20 and 50, all from 0.5 x 4.6/alpha, names unique."""
    spec = importlib.util.spec_from_file_location("validation_runs", os.path.join(SOURCE_DIR, "validation", "runs.py"))
    runs = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(runs)
    c = runs.campaign()
    assert len({r["name"] for r in c}) == len(c)
    ref = [r for r in c if r["group"] == "reference"]
    assert sorted((r["alpha"], r["seed"]) for r in ref) == sorted((a, s) for a in (10, 20, 30, 50, 100) for s in (1, 2))
    for r in ref:
        assert r["fibers"] == (750 if r["alpha"] == 100 else 400)
        assert r["KS"] == r["KI"] == r["KB"] == 1.0 and r["relax"] == "fire"
        assert r["rho0"] == pytest.approx(0.5 * 4.6 / r["alpha"], rel=1e-5) and r["rho1"] > 1.5 * 4.6 / r["alpha"]
    flex = {(r["alpha"], r["KS"]) for r in c if r["group"] == "flexibility" and r["KS"] == r["KI"]}
    assert flex == {(a, k) for a in (20, 50) for k in (10.0, 100.0)}
    assert any(r["group"] == "budget" and r["relax"] == "quench" and r["tol"] == 0 for r in c)
    assert [r["name"] for r in c if r["name"] in runs.QUICK] == ["a20-s1", "a20-s2"]
    cmd = runs.command(ref[0])
    assert cmd[:3] == ["yade", "-n", "-x"] and "--out" in cmd and "--quench-rule" not in cmd
    dense = next(r for r in c if r["name"] == "a100-s2-dense")
    assert (dense["alpha"], dense["fibers"], dense["rho1"], dense["relax"]) == (100, 750, 0.5, "fire")
    qcomp = next(r for r in c if r["name"] == "a20-qv-s1-qcomp")
    assert qcomp["quenchRule"] == "component" and qcomp["steps"] == 2000000 and qcomp["relax"] == "quench"
    runs.RUNS_DIR = str(tmp_path)  # no run there: the command of a fresh start
    cmd = runs.command(qcomp)
    assert cmd[cmd.index("--quench-rule") + 1] == "component"


# ---- the polydisperse and pore-space section (validation/beyond.py) --------------------------
@pytest.fixture(scope="module")
def beyond(report):
    import types
    return report.importSibling("beyond"), types.SimpleNamespace(**vars(report))


def _run(name, alpha, rhoc, rows=(), lengths=None):
    return {"name": name, "spec": {"alpha": alpha, "increment": 0.04}, "summary": {"lengths": lengths} if lengths else {},
            "rows": list(rows) or [{"phase": "load"}], "rhoc": rhoc, "zc": 8.0}


@pytest.mark.parametrize("at,verdict", [(35.0, "Number average"), (2900 / 70, "Length-weighted average"),
                                        (80.0, "Neither average")])
def test_the_mixture_is_compared_with_both_averages(beyond, at, verdict):
    mod, rep = beyond
    rc = lambda a: 0.3 * (a / 20.0) ** (math.log(0.16 / 0.3) / math.log(2.5))  # noqa: E731
    runs = [_run("a20-s1-base", 20, 0.3), _run("a50-s1-base", 50, 0.16),
            _run("a20-50-mix-s1", 35, rc(at), lengths={"alpha_number": 35.0, "alpha_length_weighted": 2900 / 70})]
    text = "\n".join(mod.mixtureLines(rep, runs))
    assert "**Which rho_c does the mixture follow?** a20-50-mix-s1: " + verdict[0].lower() + verdict[1:] in text
    assert "a20-50-mix-s2: not run yet" in text


@pytest.mark.parametrize("above,changes", [(-1.0, True), (-0.5, False)])
def test_the_largest_pore_law_below_and_above_rho_c(beyond, tmp_path, above, changes):
    mod, rep = beyond
    rhoc = 0.3
    rho = 0.1 * 1.04 ** np.arange(45)
    big = np.where(rho < rhoc, rho ** -0.5, rhoc ** -0.5 * (rho / rhoc) ** above) * (1 + 0.01 * np.sin(7 * np.arange(45)))
    rows = [{"phase": "load", "density": r, "largest_pore": b, "pore_median": 0.3 * b, "pore_p10": 0.1 * b,
             "pore_p90": 0.6 * b, "mean_pore_size": 0.2 * b, "porosity": 1 - r} for r, b in zip(rho, big)]
    run = _run("a20-pores-s1", 20, rhoc, rows)
    text = "\n".join(mod.poresLines(rep, [run], str(tmp_path)))
    assert ("it changes its law at rho_c: the exponent goes from -0.5" in text) == changes
    assert ("it shrinks smoothly through rho_c" in text) == (not changes)
    assert os.path.getsize(tmp_path / "fig10_pores_a20.png") > 1000


def test_the_linear_regime_of_g_is_read_from_the_ratios(report, tmp_path):
    import types
    mod = report.importSibling("moduli")
    path = tmp_path / "linearity.csv"
    lines = ["increment,density,contacts_per_fiber,gamma,G,G_affine,ratio_to_1e-3,converged"]
    for inc, z, gs in ((10, 2.0, (1e-5, 2e-6, -3e-6, 4e-5)), (20, 9.0, (0.0103, 0.01, 0.0099, 0.0101))):
        for g, G in zip((2e-3, 1e-3, 5e-4, 2.5e-4), gs):
            lines.append("%d,0.3,%g,%g,%g,0.05,,1" % (inc, z, g, G))
    path.write_text("\n".join(lines) + "\n")
    text = "\n".join(mod.linearityLines(types.SimpleNamespace(**vars(report)), str(path)))
    assert ("Of 2 states, G stays within 5 % of its value at gamma = 1e-3 over gamma = 0.00025-0.002 at z = 9.0; "
            "within 5-10 % at z = none; it moves by more, or changes sign, at z = 2.0") in text
    assert "| 20 | 0.3000 | 9.00 | 0.0103 (1.030) | 0.01 (1.000) | 0.0099 (0.990) | 0.0101 (1.010) |" in text


# ---- the pressure's exponent far beyond rho_c (validation/dense.py) --------------------------
@pytest.fixture(scope="module")
def dense(report):
    import types
    return report.importSibling("dense"), types.SimpleNamespace(**vars(report))


@pytest.mark.parametrize("a", [2.0, 1.5, 3.0])
def test_the_forms_slopes_are_the_log_derivatives_of_the_forms(dense, report, a):
    mod, _ = dense
    rhoc, rho, h = 0.13, np.array([0.15, 0.2, 0.3, 0.5]), 1e-6
    lnP = lambda r: np.log(r ** 2 * (r - rhoc) ** (a - 1))  # noqa: E731
    lnB = lambda r: np.log(report.bulkModel(r, rhoc, a))  # noqa: E731
    for lnY, slope in ((lnP, mod.pressureFormSlope), (lnB, mod.bulkFormSlope)):
        fd = (lnY(rho * math.exp(h)) - lnY(rho * math.exp(-h))) / (2 * h)
        assert slope(rho, rhoc, a) == pytest.approx(fd, rel=1e-7)
    # 3 only in the limit: 4 at 2 rho_c, 3.33 at 4 rho_c (a = 2)
    assert mod.pressureFormSlope([2 * rhoc, 4 * rhoc, 1e6 * rhoc], rhoc) == pytest.approx([4.0, 10 / 3, 3.0], abs=1e-5)


def _denseRun(report, rhoc, pressure, bulk, n=64):
    rho = 0.023 * 1.05 ** np.arange(n)
    rhoB = np.sqrt(rho * np.concatenate([[np.nan], rho[:-1]]))
    below = rho <= rhoc
    a = {"density": rho, "pressure": np.where(below, 0.0, pressure(rho)), "rhoB": rhoB,
         "bulk_modulus": np.where(below, 0.0, bulk(rhoB))}
    return {"name": "a100-s1-dense", "spec": {"alpha": 100, "group": "dense", "increment": 0.05}, "state": "finished",
            "rows": [{}] * n, "a": a, "rhoc": rhoc, "zc": 17.0, "primary": "primary",
            "transition": {"energy": {"packing_density": 0.05, "caging_number": 0.1}}}


def test_local_slopes_follow_the_forms_and_read_a_power_law_exactly(dense, report, tmp_path):
    mod, rep = dense
    rhoc = 0.133
    run = _denseRun(report, rhoc, lambda r: r ** 2 * (r - rhoc), lambda r: report.bulkModel(r, rhoc, 2.0))
    pw = mod.localSlopes(rep, run["a"]["density"], run["a"]["pressure"], rhoc)
    assert len(pw) >= 4 and pw[-1]["hi"] == pytest.approx(run["a"]["density"][-1])
    for w in pw[1:]:  # the first window starts at rho_c, where the slope diverges
        assert w["slope"] == pytest.approx(mod.pressureFormSlope(w["mid"], rhoc), abs=0.05)
    assert pw[-1]["slope"] < 3.5 < pw[0]["slope"]
    cube = mod.localSlopes(rep, run["a"]["density"], run["a"]["density"] ** 3, rhoc)
    assert all(w["slope"] == pytest.approx(3.0, abs=1e-9) for w in cube)
    text = "\n".join(mod.section(rep, [run], str(tmp_path)))
    last = "%.3f-%.3f" % (pw[-1]["lo"], pw[-1]["hi"])
    assert re.search(r"\| %s \| [0-9.]+ \| %.2f ± [0-9.]+ \| %.2f \|" % (re.escape(last), pw[-1]["slope"],
                                                                         mod.pressureFormSlope(pw[-1]["mid"], rhoc)),
                     text), text
    assert "a from the P form over all increments beyond the end: 2.00" in text
    assert os.path.getsize(tmp_path / "fig11_dense_slopes_a100.png") > 1000


def test_bulk_modulus_of_a_short_last_step_is_left_out(report, tmp_path):
    rho = np.array([0.4, 0.42, 0.441, 0.442])  # the last step clipped to the schedule's end
    assert np.isnan(report.shortStepsOut(rho, [1.0, 2.0, 3.0, 4.0], 0.05)).tolist() == [True, False, False, True]
    # and every fit of B takes it from loadRun's arrays: a run whose last step is clipped to 0.5 %
    runs = str(tmp_path / "runs")
    writeRun(runs, "a20-s1", 20, 17, 6.0)
    path = os.path.join(runs, "a20-s1", "compress.csv")
    lines = open(path).read().splitlines()
    last = lines[-1].split(",")
    last[0], last[1] = str(int(last[0]) + 1), repr(float(last[1]) * 1.005)
    open(path, "w").write("\n".join(lines + [",".join(last)]) + "\n")
    spec = {"name": "a20-s1", "alpha": 20, "KS": 1.0, "increment": 0.04}
    run = report.loadRun(spec, runs, lambda s: "finished", lambda rows: {})
    b = run["a"]["bulk_modulus"]
    assert np.isnan(b[-1]) and np.isfinite(b[1:-1]).all() and float(run["rows"][-1]["bulk_modulus"]) > 0
