"""Traces inside increments and the reference's criterion read on them (seconds).

The reference ends the transition at "the first increment for which the number of contacts
stabilizes within the increment"; a traced run records z at log-spaced steps of every
increment (compress.traceSteps) and traceChange measures how much z still moves over the last
decade of steps."""
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import yadefiber
from yadefiber import compress as C

SOURCE_DIR = os.environ.get("FIBER_SOURCE_DIR", os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..")))
SCRIPT = os.path.join(SOURCE_DIR, "scripts", "compress.py")


def synthetic(zOf, budget=2000000):
    """A trace with z = zOf(step) at the trace points of the budget."""
    return [{"step": s, "contacts_per_fiber": zOf(s)} for s in [0] + C.traceSteps(budget)]


def test_trace_steps_hold_the_reference_points_the_middle_and_the_end():
    s = C.traceSteps(2000000)
    for k in range(7):
        for m in (1, 2, 5):
            if m * 10 ** k <= 2000000:
                assert m * 10 ** k in s
    assert s[-1] == 2000000 and 1000000 in s and s == sorted(set(s))
    assert C.traceSteps(7) == [1, 2, 3, 4, 5, 6, 7]
    assert 50 in C.traceSteps(101)  # the middle of an odd budget
    with pytest.raises(ValueError, match="maxSteps"):
        C.traceSteps(0)


def test_a_trace_that_stabilizes_is_stable():
    # z falls from 12 to a plateau of 8 over the first 1e4 steps, then stays
    tr = synthetic(lambda s: 8.0 + 4.0 * math.exp(-s / 2000.0))
    assert C.traceChange(tr) < 1e-6
    assert C.traceStable(tr, 0.01)


def test_a_trace_that_keeps_falling_is_not_stable():
    # z falling by 0.5 per decade of steps: 5 % of z = 10 per decade
    tr = synthetic(lambda s: 10.0 - 0.5 * (math.log10(s) - 6.3) if s > 0 else 12.0)
    assert C.traceChange(tr) == pytest.approx(0.05, rel=0.05)
    assert not C.traceStable(tr, 0.01)
    assert C.traceStable(tr, 0.06)


def test_noise_around_a_plateau_does_not_read_as_a_trend():
    # z = 8 with +-0.06 (0.75 %) alternating noise over the last decade, the two ends on opposite
    # sides: the end points differ by 1.5 %, more than f = 1 %; the fitted change is below it
    last = [s for s in C.traceSteps(2000000) if s >= 200000]
    noise = {s: (0.06 if k % 2 == 0 else -0.06) for k, s in enumerate(last)}
    noise[200000], noise[2000000] = -0.06, 0.06
    tr = synthetic(lambda s: 8.0 + noise.get(s, 0.0))
    ends = abs(tr[-1]["contacts_per_fiber"] - [r for r in tr if r["step"] == 200000][0]["contacts_per_fiber"]) / 8
    assert ends == pytest.approx(0.015)
    assert C.traceChange(tr) < 0.01
    assert C.traceStable(tr, 0.01)


def test_zero_contacts_throughout_is_no_change_and_a_short_trace_tells_nothing():
    assert C.traceChange(synthetic(lambda s: 0.0)) == 0.0
    assert C.traceChange([{"step": 0, "contacts_per_fiber": 3.0}, {"step": 1, "contacts_per_fiber": 2.0}]) is None
    assert not C.traceStable([{"step": 5, "contacts_per_fiber": 2.0}], 0.5)


def row(k, rho, z, change, zStart=None, converged=False, energy=1e-4, pressure=1e-4):
    return {"increment": k, "phase": "load", "density": rho, "contacts_per_fiber": z, "contacts_change": change,
            "contacts_start": z if zStart is None else zStart, "converged": converged, "stable": False,
            "energy_per_fiber": energy, "pressure": pressure}


def test_the_trace_criterion_and_its_retain_variant_on_rows():
    rows = [row(1, 0.10, 0.0, 0.0, zStart=4.0, converged=True, energy=0.0, pressure=0.0),
            row(2, 0.11, 3.0, 0.08, zStart=6.0),             # still falling: transition
            row(3, 0.12, 6.0, 0.004, zStart=8.0),            # settled, but lost 25 % of its start contacts
            row(4, 0.13, 8.0, 0.002, zStart=8.5)]            # settled and kept them
    tr = C.detectTransition(rows)
    assert tr["trace"]["increment"] == 3 and tr["primary"] == tr["trace"]
    assert tr["trace_retain"]["increment"] == 4
    assert C.detectTransition(rows, traceTolerance=0.1)["trace"]["increment"] == 2
    # the pressure criterion reads settled increments on a fixed-budget run
    assert tr["pressure"]["increment"] == 3
    # without traces nothing changes: primary is the reference criterion
    plain = [dict(r, contacts_change=None) for r in rows]
    tp = C.detectTransition(plain)
    assert "trace" not in tp and tp["primary"] == tp["reference"]


def test_free_stop_ends_an_exactly_relaxed_increment_early():
    # two short fibers far apart: no contact, straight, so the residual is 0 at once
    pos = [[1.0 + k, 2.0, 2.0] for k in range(3)] + [[1.0 + k, 6.0, 6.0] for k in range(3)]
    net = yadefiber.FiberNetwork(pos=pos, fiberOffsets=[0, 3, 6], cellSize=(10.0, 10.0, 10.0))
    comp = C.FiberIsoCompressor(net, relax="quench", tolerance=0.0, maxSteps=100000, trace=True, freeStop=1e-10)
    r = comp.step(net.density * 1.01)
    assert r["early_stop"] and r["converged"] and r["steps"] < 100000
    # without freeStop the whole budget is run
    comp2 = C.FiberIsoCompressor(net.copy(), relax="quench", tolerance=0.0, maxSteps=2000, trace=True)
    r2 = comp2.step(net.density * 1.02)
    assert r2["steps"] == 2000 and not r2["early_stop"]
    with pytest.raises(ValueError, match="freeStop"):
        C.FiberIsoCompressor(net, relax="quench", tolerance=0.0, freeStop=1e-10)  # needs trace


def test_a_traced_increment_runs_the_same_trajectory_as_one_run():
    a = yadefiber.FiberNetwork.random(nFibers=30, alpha=10, density=0.3, seed=2)
    b = a.copy()
    comp = C.FiberIsoCompressor(a, relax="quench", tolerance=0.0, maxSteps=3000, trace=True)
    comp.step(0.33)
    b.scaleCell((b.density / 0.33) ** (1 / 3), "fibers")
    b.vel[:] = 0.0
    yadefiber.QuenchedVerletIntegrator(tolerance=0.0).run(b, 3000)
    assert np.array_equal(np.asarray(a.pos), np.asarray(b.pos))
    steps = [t["step"] for t in comp.traces]
    assert steps == [0] + C.traceSteps(3000)


def test_contacts_with_a_fibers_own_periodic_image_are_counted_apart():
    # one straight fiber of 12 nodes along x in a cell 11.5 D long: its ends touch across the cell
    pos = [[0.5 + k, 3.0, 3.0] for k in range(12)]
    net = yadefiber.FiberNetwork(pos=pos, fiberOffsets=[0, 12], cellSize=(11.5, 6.0, 6.0))
    d = C.contactDefinitions(net)
    assert d["self_contacts"] == 1 and d["image_contacts"] == 1
    # a fiber bent back onto itself touches itself, not its image
    pos = [[1.0 + k, 3.0, 3.0] for k in range(5)] + [[5.0, 3.95, 3.0]] + [[4.0 - k, 3.95, 3.0] for k in range(4)]
    net = yadefiber.FiberNetwork(pos=pos, fiberOffsets=[0, 10], cellSize=(40.0, 40.0, 40.0))
    d = C.contactDefinitions(net)
    assert d["self_contacts"] >= 1 and d["image_contacts"] == 0
    assert d["contacts_overlap"] >= d["contacts_d0999"] >= d["contacts_d0990"]


def test_a_run_killed_inside_an_increment_resumes_it_exactly(tmp_path):
    args = ["--alpha", "10", "--fibers", "60", "--rho0", "0.25", "--rho1", "0.3", "--increment", "0.1",
            "--relax", "quench", "--tol", "0", "--steps", "200000", "--trace", "--no-plot", "--quiet"]
    env = dict(os.environ)
    full, part = str(tmp_path / "full"), str(tmp_path / "part")
    subprocess.run([sys.executable, SCRIPT] + args + ["--out", full], check=True, env=env, timeout=300)
    p = subprocess.Popen([sys.executable, SCRIPT] + args + ["--out", part, "--checkpoint-every", "0"], env=env)
    # kill it once a checkpoint inside an increment exists
    t0 = time.time()
    while time.time() - t0 < 120:
        time.sleep(0.05)
        try:
            _, st = C.loadCheckpoint(os.path.join(part, "checkpoint.npz"))
        except C.CheckpointError:
            continue
        if st["partial"] and st["partial"]["steps"] >= 1000:
            break
    p.send_signal(signal.SIGKILL)
    p.wait()
    assert st["partial"], "no checkpoint inside an increment was written"
    subprocess.run([sys.executable, SCRIPT, "--resume", part, "--quiet"], check=True, env=env, timeout=300)
    with open(os.path.join(full, "trace.csv")) as f1, open(os.path.join(part, "trace.csv")) as f2:
        assert f1.read() == f2.read()
    import csv
    strip = lambda path: [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(open(path))]  # noqa
    assert strip(os.path.join(full, "compress.csv")) == strip(os.path.join(part, "compress.csv"))
