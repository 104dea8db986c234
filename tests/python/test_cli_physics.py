"""The main job's physics beyond the reference: polydisperse fibers, uniaxial compression, the
shear modulus and the pore space as per-increment observables (seconds each)."""
import json
import os

import numpy as np
import pytest

from yadefiber import compress as C

from test_compress import readCsv, runScript
from conftest import INSIDE_YADE

pytestmark = pytest.mark.skipif(INSIDE_YADE, reason="runs its own processes (python3 and yade): once, from /usr/bin/python3")

BASE = ["--fibers", "40", "--rho0", "0.33", "--rho1", "0.45", "--increment", "0.1", "--seed", "2", "--threads", "1",
        "--no-plot", "--quiet"]


def test_a_polydisperse_run_records_its_distribution_and_averages(tmp_path):
    out = str(tmp_path / "p")
    r = runScript(BASE + ["--lengths", "8:1,16:3", "--out", out])
    assert r.returncode == 0, r.stderr
    s = json.load(open(os.path.join(out, "summary.json")))
    L = s["lengths"]
    assert L["distribution"] == {"kind": "discrete", "values": [8, 16], "probabilities": [0.25, 0.75]}
    net, _ = C.loadCheckpoint(os.path.join(out, "checkpoint.npz"))
    a = np.diff(np.asarray(net.fiberOffsets))
    assert set(a) <= {8, 16} and L["alpha_number"] == pytest.approx(a.mean())
    assert L["alpha_length_weighted"] == pytest.approx((a * a).sum() / a.sum())
    assert s["alpha"] == pytest.approx(a.mean())
    assert float(readCsv(os.path.join(out, "compress.csv"))[-1]["density"]) == pytest.approx(0.45)


def test_oedometric_compression_from_the_command_line(tmp_path):
    out = str(tmp_path / "u")
    r = runScript(BASE + ["--alpha", "10", "--uniaxial", "x", "--out", out])
    assert r.returncode == 0, r.stderr
    rows = readCsv(os.path.join(out, "compress.csv"))
    assert all(row["stress_axial"] != "" and row["stress_lateral1"] != "" for row in rows)
    net, _ = C.loadCheckpoint(os.path.join(out, "checkpoint.npz"))
    h = np.array([[float(net.hSize[i][j]) for j in range(3)] for i in range(3)])
    assert h[1, 1] == h[2, 2] and h[0, 0] < h[1, 1]  # the cube shrank along x only
    assert float(rows[-1]["density"]) == pytest.approx(0.45)


def test_shear_modulus_and_pores_as_columns(tmp_path):
    out = str(tmp_path / "g")
    r = runScript(BASE + ["--alpha", "10", "--shear-modulus", "--pores", "--out", out])
    assert r.returncode == 0, r.stderr
    for row in readCsv(os.path.join(out, "compress.csv")):
        if float(row["contacts_per_fiber"]) >= 1:
            assert 0 < float(row["shear_modulus"]) < float(row["shear_modulus_affine"])
        else:
            assert row["shear_modulus"] == ""
        assert 0 < float(row["porosity"]) < 1 and float(row["largest_pore"]) > float(row["mean_inscribed"]) > 0
        q = [float(row[k]) for k in ("pore_p10", "pore_median", "pore_p90", "largest_pore")]
        assert 0 < q[0] <= q[1] <= q[2] <= q[3] and float(row["mean_pore_size"]) > 0


@pytest.mark.parametrize("args,name", [
    (["--lateral-stress", "1e-3"], "--lateral-stress"),
    (["--uniaxial", "z", "--lateral-stress", "-1"], "--lateral-stress"),
    (["--lengths", "8:x"], "--lengths"),
    (["--lengths", "1:1"], "--lengths"),
    (["--lengths", "8:1", "--no-overlap"], "--no-overlap"),
    (["--uniaxial", "z", "--pores"], "--pores"),
    (["--uniaxial", "z", "--unload"], "--uniaxial"),
    (["--shear-modulus", "--shear-gamma", "0"], "--shear-gamma"),
])
def test_bad_physics_options_are_one_line_errors(args, name, tmp_path):
    r = runScript(BASE + ["--alpha", "10", "--out", str(tmp_path / "bad")] + args)
    assert r.returncode == 2
    assert r.stderr.startswith("compress.py: error: invalid %s" % name) and r.stderr.count("\n") == 1, r.stderr
    assert not os.path.exists(str(tmp_path / "bad"))


def test_the_quench_rule_from_the_command_line(tmp_path):
    # quenched Verlet with each rule: the rule is recorded, kept by the checkpoint's
    # integrator, and the two rules relax to different states
    q = ["--alpha", "10", "--relax", "quench", "--tol", "0", "--steps", "3000"]
    runs = {}
    for rule in ("node", "component"):
        out = str(tmp_path / rule)
        r = runScript(BASE + q + ["--quench-rule", rule, "--out", out])
        assert r.returncode == 0, r.stderr
        s = json.load(open(os.path.join(out, "summary.json")))
        assert s["parameters"]["quenchRule"] == rule
        runs[rule] = readCsv(os.path.join(out, "compress.csv"))
    e = {rule: [float(row["energy_per_fiber"]) for row in rows] for rule, rows in runs.items()}
    assert len(e["node"]) == len(e["component"]) >= 2
    assert e["node"][-1] != pytest.approx(e["component"][-1], rel=1e-6)
    r = runScript(["--resume", str(tmp_path / "component"), "--quench-rule", "node", "--rho1", "0.5"])
    assert r.returncode == 2 and "quench-rule" in r.stderr.replace("quenchRule", "quench-rule"), r.stderr
