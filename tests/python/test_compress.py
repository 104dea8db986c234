"""The compression controller and the main job scripts/compress.py (seconds each)."""
import csv
import json
import math
import os
import random
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import yadefiber
from yadefiber import compress as C

from conftest import SOURCE_DIR

SCRIPT = os.path.join(SOURCE_DIR, "scripts", "compress.py")
TINY = ["--alpha", "6", "--fibers", "30", "--rho0", "0.2", "--rho1", "0.45", "--increment", "0.12",
        "--steps", "4000", "--seed", "3", "--threads", "1"]


def runScript(args, timeout=120, yade=False):
    env = dict(os.environ)
    cmd = (["yade", "-n", "-x", SCRIPT] if yade else [sys.executable, SCRIPT]) + args
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)


def readCsv(path):
    with open(path) as f:
        return list(csv.DictReader(f))


# ---- schedule and affine map ---------------------------------------------------------------
@pytest.mark.parametrize("rho0,rho1,inc", [(0.1, 0.4, 0.05), (0.2, 0.21, 0.3), (0.4, 0.1, 0.1)])
def test_density_schedule_is_geometric_and_ends_at_rho1(rho0, rho1, inc):
    s = C.densitySchedule(rho0, rho1, inc)
    assert s[-1] == rho1
    ratios = [b / a for a, b in zip([rho0] + s[:-1], s)]
    f = 1 + inc if rho1 > rho0 else 1 / (1 + inc)
    for r in ratios[:-1]:
        assert r == pytest.approx(f, rel=1e-12)
    # the last step is no larger than a full increment and not vanishingly small
    last = abs(math.log(ratios[-1]))
    assert 0 < last <= math.log1p(inc) + 1e-12


def test_affine_fiber_translation_keeps_shapes_and_maps_centres():
    net = yadefiber.FiberNetwork.random(nFibers=25, alpha=8, density=0.05, seed=5)
    rng = np.random.default_rng(1)
    net.pos = net.pos + 0.05 * rng.standard_normal(net.pos.shape)  # bent fibers
    off = net.fiberOffsets
    before = np.array(net.pos)
    h0 = np.array([[float(net.hSize[i][j]) for j in range(3)] for i in range(3)])
    centres0 = np.array([before[off[f]:off[f + 1]].mean(axis=0) for f in range(net.numFibers)])
    net.scaleCell(0.8, "fibers")
    after = np.array(net.pos)
    h1 = np.array([[float(net.hSize[i][j]) for j in range(3)] for i in range(3)])
    F = h1 @ np.linalg.inv(h0)
    np.testing.assert_allclose(F, 0.8 * np.eye(3), rtol=1e-14)
    for f in range(net.numFibers):
        a, b = off[f], off[f + 1]
        c1 = after[a:b].mean(axis=0)
        np.testing.assert_allclose(c1, F @ centres0[f], rtol=0, atol=1e-12)
        # shape kept: every node moved by the same vector
        d = after[a:b] - before[a:b]
        np.testing.assert_allclose(d, np.broadcast_to(d[0], d.shape), rtol=0, atol=1e-12)


def test_observe_matches_network_methods():
    net = yadefiber.FiberNetwork.random(nFibers=20, alpha=10, density=0.3, seed=2)
    o = C.observe(net)
    e = net.energy()
    assert o["energy_per_fiber"] == pytest.approx(e["total"] / 20, rel=1e-14)
    assert o["e_stretch"] + o["e_bend"] + o["e_contact"] == pytest.approx(o["energy_per_fiber"], rel=1e-12)
    assert o["contacts_per_fiber"] == net.contacts()["perFiber"]
    assert o["pressure"] == net.pressure()


def test_bulk_modulus_is_log_derivative_of_relaxed_pressure():
    net = yadefiber.FiberNetwork.random(nFibers=30, alpha=6, density=0.4, seed=4)
    comp = C.FiberIsoCompressor(net, tolerance=1e-5, maxSteps=3000)
    r1 = comp.step(0.45)
    r2 = comp.step(0.5)
    assert r1["bulk_modulus"] is None
    assert r2["bulk_modulus"] == pytest.approx((r2["pressure"] - r1["pressure"]) / math.log(0.5 / r1["density"]),
                                               rel=1e-12)
    assert r2["density"] == pytest.approx(0.5, rel=1e-12)


def test_detect_transition_criteria():
    rows = []
    for k, (rho, z, p, conv, stable) in enumerate([(0.1, 0, 1e-9, True, True), (0.2, 3, 1e-7, False, False),
                                                   (0.3, 8.0, 2e-5, False, True), (0.4, 9, 1e-4, True, True)]):
        rows.append(dict(increment=k + 1, density=rho, contacts_per_fiber=z, pressure=p, converged=conv,
                         stable=stable))
    tr = C.detectTransition(rows, zMin=1.0, pressureThreshold=1e-6)
    assert tr["reference"]["packing_density"] == 0.3 and tr["reference"]["caging_number"] == 8.0
    assert tr["pressure"]["packing_density"] == 0.4  # 0.3 is above threshold but not converged
    assert C.detectTransition(rows[:2])["reference"] is None


def crossingPair(gap):
    """Two 5-node fibers crossing at right angles in a 12 D cell, centre distance `gap` D."""
    a = np.array([[-2.0 + k, 0.0, 0.0] for k in range(5)])
    b = np.array([[0.0, -2.0 + k, gap] for k in range(5)])
    return yadefiber.FiberNetwork(np.vstack([a, b]), [0, 5, 10], cellSize=(12.0, 12.0, 12.0))


class FrozenRelaxer:
    """A relaxer that moves nothing and reports convergence (the state after the affine map is kept)."""
    class Result:
        steps, residual, converged = 0, 0.0, True

    def run(self, net, steps):
        return self.Result()


@pytest.mark.parametrize("relaxer, retain, zEnd, stable", [
    (None, 0.9, 0.0, False),           # FIRE separates the pair: the contact made by the step is lost
    (FrozenRelaxer(), 0.9, 1.0, True),  # nothing moves: every contact kept
    (None, 0.0, 0.0, True),            # retainFraction 0 switches the start/end test off
])
def test_stable_means_the_relaxation_kept_the_contacts_of_the_affine_step(relaxer, retain, zEnd, stable):
    # the crossing fibers' centres are 1 D apart (no contact); a 2 % linear shrink brings the
    # pair to 0.98 D (< 0.996 D: one contact, z = 2 * 1 / 2 = 1 per fiber), then the relaxation
    # runs
    net = crossingPair(1.0)
    kw = {"relaxer": relaxer} if relaxer else {}
    comp = C.FiberIsoCompressor(net, tolerance=1e-9, maxSteps=20000, retainFraction=retain, **kw)
    row = comp.step(net.density / 0.98 ** 3)
    assert row["contacts_start"] == pytest.approx(1.0)
    assert row["contacts_per_fiber"] == pytest.approx(zEnd)
    assert row["stable"] is stable


def test_retain_fraction_is_validated():
    with pytest.raises(ValueError, match="retainFraction"):
        C.FiberIsoCompressor(crossingPair(1.0), retainFraction=1.5)


def test_energy_scaling_transition_recovers_rho_c():
    """Synthetic record E/N_F = 3 (rho - 0.25)^2 above 0.25, z = 40 (rho - 0.25) + 1: the fit
    returns rho_c = 0.25 and the caging number z(0.25) interpolated from the rows."""
    rows = []
    for k, rho in enumerate(np.linspace(0.2, 0.4, 11)):
        above = rho > 0.25 + 1e-12
        rows.append(dict(increment=k + 1, density=float(rho), converged=True, stable=True,
                         contacts_per_fiber=40 * (rho - 0.25) + 1 if above else 0.0,
                         energy_per_fiber=3 * (rho - 0.25) ** 2 if above else 0.0, pressure=0.0))
    tr = C.detectTransition(rows)["energy"]
    assert tr["packing_density"] == pytest.approx(0.25, abs=1e-12)
    # z interpolated between the rows at 0.24 (z = 0) and 0.26 (z = 1.4)
    assert tr["caging_number"] == pytest.approx(0.5 * 1.4, rel=1e-9)
    assert C.detectTransition(rows[:5])["energy"] is None  # fewer than 3 entangled increments


def test_stress_control_reaches_target_pressure():
    # entangled state (alpha rho = 5.2 > 4.6), where relaxations converge
    net = yadefiber.FiberNetwork.random(nFibers=30, alpha=8, density=0.5, seed=6)
    comp = C.FiberIsoCompressor(net, tolerance=1e-5, maxSteps=20000)
    assert comp.step(0.65)["converged"]
    target = 2.0 * net.pressure()
    rows = list(comp.compressToStress([target], increment=0.05, stressTolerance=0.05))
    assert rows, "no increment taken"
    assert abs(net.pressure() - target) <= 0.05 * target
    assert rows[-1]["density"] > 0.65 and rows[-1]["converged"]


def test_checkpoint_round_trip_is_bitwise(tmp_path):
    net = yadefiber.FiberNetwork.random(nFibers=10, alpha=5, density=0.2, seed=1, KS=2.0, KB=0.5, KI=3.0)
    net.vel = np.random.default_rng(0).standard_normal(net.vel.shape)
    path = str(tmp_path / "c.npz")
    C.saveCheckpoint(path, net)
    back, state = C.loadCheckpoint(path)
    assert np.array_equal(np.array(back.pos), np.array(net.pos))
    assert np.array_equal(np.array(back.vel), np.array(net.vel))
    assert np.array_equal(back.fiberOffsets, net.fiberOffsets)
    assert (back.KS, back.KB, back.KI, back.D) == (2.0, 0.5, 3.0, 1.0)
    assert back.energy() == net.energy()


@pytest.mark.parametrize("damage", ["truncate", "flip", "empty", "garbage"])
def test_damaged_checkpoint_gives_clear_error(tmp_path, damage):
    net = yadefiber.FiberNetwork.random(nFibers=10, alpha=5, density=0.2, seed=1)
    path = str(tmp_path / "c.npz")
    C.saveCheckpoint(path, net)
    data = open(path, "rb").read()
    if damage == "truncate":
        data = data[: len(data) // 2]
    elif damage == "flip":
        i = len(data) // 3
        data = data[:i] + bytes([data[i] ^ 0xFF]) + data[i + 1:]
    elif damage == "empty":
        data = b""
    else:
        data = b"not a checkpoint at all" * 10
    open(path, "wb").write(data)
    with pytest.raises(C.CheckpointError, match="c.npz"):
        C.loadCheckpoint(path)


# ---- the main job -----------------------------------------------------------------------------
def checkOutputs(out, args):
    rows = readCsv(os.path.join(out, "compress.csv"))
    for col in C.CSV_COLUMNS:
        assert col in rows[0], col
    rho0, rho1, inc = (float(args[args.index(k) + 1]) for k in ("--rho0", "--rho1", "--increment"))
    expected = C.densitySchedule(rho0, rho1, inc)
    assert [float(r["density"]) for r in rows] == pytest.approx(expected, rel=1e-12)
    assert [int(r["increment"]) for r in rows] == list(range(1, len(expected) + 1))
    for r in rows:
        assert int(r["steps"]) <= int(args[args.index("--steps") + 1])
        assert r["converged"] in ("0", "1") and r["stable"] in ("0", "1")
        for c in ("contacts_per_fiber", "energy_per_fiber", "pressure", "residual", "max_stretch_strain", "wall_s"):
            assert math.isfinite(float(r[c]))
        e = float(r["e_stretch"]) + float(r["e_bend"]) + float(r["e_contact"])
        assert e == pytest.approx(float(r["energy_per_fiber"]), rel=1e-9, abs=1e-300)
    with open(os.path.join(out, "summary.json")) as f:
        s = json.load(f)
    for k in ("packing_density", "caging_number", "alpha", "n_fibers", "seed", "parameters", "software"):
        assert k in s, k
    assert set(s["packing_density"]) == {"primary", "reference", "pressure", "energy"}
    assert s["packing_density"]["primary"] == s["packing_density"]["reference"]
    assert s["alpha"] == 6 and s["n_fibers"] == 30 and s["finished"] is True
    assert s["software"]["yadefiber"] == yadefiber.__version__
    assert os.path.getsize(os.path.join(out, "compress.png")) > 1000
    return rows


def test_main_job_end_to_end(tmp_path):
    out = str(tmp_path / "run")
    p = runScript(TINY + ["--out", out])
    assert p.returncode == 0, p.stderr
    rows = checkOutputs(out, TINY)
    # one progress line per increment
    lines = [l for l in p.stdout.splitlines() if l.strip() and l.split()[0].isdigit()]
    assert len(lines) == len(rows)


def test_main_job_inside_yade(tmp_path):
    out = str(tmp_path / "run")
    p = runScript(TINY + ["--out", out], yade=True, timeout=180)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    checkOutputs(out, TINY)


def test_help_lists_options_with_defaults():
    p = runScript(["--help"])
    assert p.returncode == 0
    for opt in ("--alpha", "--fibers", "--seed", "--rho0", "--rho1", "--increment", "--relax", "--tol", "--steps",
                "--KS", "--KB", "--KI", "--out", "--resume"):
        assert opt in p.stdout
    assert "default: 20" in p.stdout  # alpha


def test_same_seed_gives_identical_csv(tmp_path):
    outs = []
    for k in range(2):
        out = str(tmp_path / ("r%d" % k))
        p = runScript(TINY + ["--out", out, "--no-plot"])
        assert p.returncode == 0, p.stderr
        outs.append(readCsv(os.path.join(out, "compress.csv")))
    strip = lambda rows: [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]
    assert strip(outs[0]) == strip(outs[1])


def test_kill_and_resume_gives_the_uninterrupted_csv(tmp_path):
    """SIGKILL at a random moment of the run, resume, compare with an uninterrupted run
    (every column but the wall-clock time)."""
    args = TINY + ["--no-plot", "--quiet"]
    ref = str(tmp_path / "ref")
    p = runScript(args + ["--out", ref])
    assert p.returncode == 0, p.stderr
    full = readCsv(os.path.join(ref, "compress.csv"))
    t_full = sum(float(r["wall_s"]) for r in full)
    out = str(tmp_path / "killed")
    proc = subprocess.Popen([sys.executable, SCRIPT] + args + ["--out", out])
    # wait until the first checkpoint exists, then kill somewhere inside the run
    deadline = time.time() + 60
    while not os.path.exists(os.path.join(out, "checkpoint.npz")) and time.time() < deadline:
        time.sleep(0.02)
    time.sleep(random.Random(os.getpid()).uniform(0.1, 0.7) * max(t_full, 0.5))
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    partial = readCsv(os.path.join(out, "compress.csv"))
    p = runScript(["--resume", out, "--quiet", "--no-plot"])
    assert p.returncode == 0, p.stderr
    resumed = readCsv(os.path.join(out, "compress.csv"))
    strip = lambda rows: [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]
    assert strip(resumed) == strip(full)
    assert len(partial) <= len(full)


def test_resume_of_damaged_checkpoint_fails_clearly(tmp_path):
    out = str(tmp_path / "run")
    p = runScript(TINY + ["--out", out, "--no-plot", "--quiet"])
    assert p.returncode == 0
    ck = os.path.join(out, "checkpoint.npz")
    with open(ck, "r+b") as f:
        f.truncate(100)
    p = runScript(["--resume", out])
    assert p.returncode == 2
    assert "checkpoint" in p.stderr and "truncated or corrupted" in p.stderr


BAD_CLI = [
    (["--alpha", "1"], "--alpha"), (["--alpha", "0"], "--alpha"), (["--fibers", "0"], "--fibers"),
    (["--seed", "-1"], "--seed"), (["--rho0", "0"], "--rho0"), (["--rho0", "1.5"], "--rho0"),
    (["--rho0", "nan"], "--rho0"), (["--rho1", "1"], "--rho1"), (["--rho0", "0.3", "--rho1", "0.2"], "--rho1"),
    (["--increment", "0"], "--increment"), (["--increment", "-0.1"], "--increment"), (["--increment", "1"], "--increment"),
    (["--tol", "-1"], "--tol"), (["--tol", "0"], "--tol"), (["--tol", "inf"], "--tol"), (["--steps", "1"], "--steps"),
    (["--KS", "-1"], "--KS"), (["--KB", "nan"], "--KB"), (["--KI", "-0.5"], "--KI"),
    (["--KS", "0", "--KB", "0", "--KI", "0"], "--KB"), (["--effective-diameter", "0"], "--effective-diameter"),
    (["--effective-diameter", "1.2"], "--effective-diameter"), (["--threads", "0"], "--threads"),
    (["--stresses", "abc"], "--stresses"), (["--stresses", "-1e-3"], "--stresses"),
    (["--resume", "/nonexistent/dir"], "--resume"), (["--stability-tol", "-0.1"], "--stability-tol"),
    (["--alpha", "2.5"], "--alpha"), (["--relax", "newton"], "--relax"), (["--steps", "x"], "--steps"),
    (["--fibers", "2", "--rho0", "0.9", "--rho1", "0.95", "--alpha", "20", "--no-overlap"], "density"),
]


@pytest.mark.parametrize("args,name", BAD_CLI, ids=[" ".join(a) for a, _ in BAD_CLI])
def test_bad_command_line_is_refused_clearly(tmp_path, args, name):
    p = runScript(args + ["--out", str(tmp_path / "o"), "--quiet", "--no-plot"], timeout=60)
    assert p.returncode == 2, (p.returncode, p.stdout[-500:], p.stderr[-500:])
    assert name.lstrip("-") in p.stderr, p.stderr
    assert "Traceback" not in p.stderr


def test_fire_back_off_does_not_throw_nodes_away():
    """Regression: with the dmax cap active, FIRE's half-step back-off on P <= 0 used the full
    dt instead of the drift actually made, throwing nodes several D away (bonds stretched
    14x) on the 4th increment of this compression."""
    net = yadefiber.FiberNetwork.random(nFibers=200, alpha=20, density=0.12, seed=1, overlap=False)
    comp = C.FiberIsoCompressor(net, tolerance=1e-5, maxSteps=40000)
    for rho in C.densitySchedule(0.12, 0.4, 0.06)[:3]:
        comp.step(rho)
    net.scaleCell((net.density / 0.1515) ** (1.0 / 3.0))
    net.vel[:] = 0
    comp.relaxer.restart()
    worst = 0.0
    for _ in range(10):
        comp.relaxer.run(net, 10)
        worst = max(worst, net.maxStretchStrain())
    assert worst < 0.05, worst
    assert net.energy()["total"] < 0.1
