"""The fiber engines of yadefiber.engines in O.engines (inside yade): YADE's clock, O.cell as a
control, the compressor engine against the plain FiberIsoCompressor, getStress, YADE's keywords.
Run through tests/python/run_in_yade.py; every test skips in plain python3."""
import time

import numpy as np
import pytest

import yadefiber
from yadefiber.compress import FiberIsoCompressor, densitySchedule


def m2a(m):
    return np.array([[m[i, j] for j in range(3)] for i in range(3)], dtype=float)


def defaultEngines(w):
    """YADE's engines of a new session (with its GlobalStiffnessTimeStepper)."""
    return [w.ForceResetter(), w.InsertionSortCollider([w.Bo1_Sphere_Aabb()]),
            w.InteractionLoop([w.Ig2_Sphere_Sphere_ScGeom()], [w.Ip2_FrictMat_FrictMat_FrictPhys()],
                              [w.Law2_ScGeom_FrictPhys_CundallStrack()]),
            w.GlobalStiffnessTimeStepper(), w.NewtonIntegrator()]


def separated():
    """Three straight fibers far apart: zero force, so a relaxation leaves every node where it is."""
    pos = [[2.0 + k, 3.0, 3.0] for k in range(5)] + [[3.0, 8.0 + k, 9.0] for k in range(4)] + \
          [[9.0, 9.0, 2.0 + k] for k in range(6)]
    return yadefiber.FiberNetwork(pos, [0, 5, 9, 15], hSize=[[14.0, 1.0, 0.0], [0.0, 13.0, 0.5], [0.0, 0.0, 12.0]])


def centres(net):
    return np.array([[c[0], c[1], c[2]] for c in (net.fiberCentre(f) for f in range(net.numFibers))])


def shapes(net):
    """Node positions relative to their fiber's first node (a rigid translation keeps them)."""
    off, pos = net.fiberOffsets, np.array(net.pos)
    return np.concatenate([pos[off[f]:off[f + 1]] - pos[off[f]] for f in range(net.numFibers)])


def test_relaxer_carries_the_clock_and_mutes_the_time_stepper(yade, O):
    from yadefiber import engines
    w = yade.wrapper
    net = yadefiber.FiberNetwork.random(12, 8, 0.3, seed=3)
    ref = net.copy()
    q = yadefiber.QuenchedVerletIntegrator(tolerance=0.0)
    eng = engines.FiberRelaxer(net, q, stepsPerIteration=50, label="fiberRelax")
    O.engines = defaultEngines(w)[:4] + [eng] + [w.NewtonIntegrator()]
    O.run(4, True)
    dt = q.timeStep(net)
    assert O.iter == 4 and fiberRelax.fiberSteps == 200 and fiberRelax.iterations == 4  # noqa: F821 (YADE label)
    assert O.dt == 50 * dt
    assert O.time == pytest.approx(200 * dt, rel=1e-14)
    assert fiberRelax.fiberTime == pytest.approx(200 * dt, rel=1e-14)  # noqa: F821
    assert O.engines[3].dead and not O.dynDt
    assert isinstance(eng, engines.FiberRelaxer) and isinstance(eng, yade.wrapper.PyRunner)
    assert not isinstance(eng, engines.FiberPeriIsoCompressor)
    # the engine is nothing but the relaxation: the same positions as a plain run of 200 steps
    yadefiber.QuenchedVerletIntegrator(tolerance=0.0).run(ref, 200)
    np.testing.assert_array_equal(np.array(net.pos), np.array(ref.pos))


def test_compressor_engine_is_the_compressor(yade, O):
    """One increment per YADE iteration, the same rows and positions as FiberIsoCompressor itself;
    O.iter counts increments, O.time sums the fiber time, doneHook runs once at the goal."""
    import __main__
    from yade import plot
    from yadefiber import engines
    plot.reset()
    __main__.fiberCompDone = 0
    net = yadefiber.FiberNetwork.random(10, 8, 0.05, seed=4)
    ref = net.copy()
    eng = engines.FiberPeriIsoCompressor(net, goal=0.08, increment=0.1, relax="quench", tolerance=1e-6,
                                         maxSteps=600, plotEvery=1, label="fiberComp",
                                         doneHook="fiberCompDone += 1")
    O.engines = [eng]
    O.run(8, True)
    comp = FiberIsoCompressor(ref, relax="quench", tolerance=1e-6, maxSteps=600)
    rows = list(comp.compress(densitySchedule(ref.density, 0.08, 0.1)))
    assert len(rows) == 5 and eng.done and __main__.fiberCompDone == 1
    assert [r["density"] for r in eng.rows] == [r["density"] for r in rows]
    assert [r["steps"] for r in eng.rows] == [r["steps"] for r in rows]
    np.testing.assert_array_equal(np.array(net.pos), np.array(ref.pos))
    dt = comp.relaxer.timeStep(ref)
    assert eng.fiberSteps == sum(r["steps"] for r in rows)
    assert O.time == pytest.approx(eng.fiberSteps * dt, rel=1e-13)
    assert plot.data["iter"][:5] == [0, 1, 2, 3, 4]
    assert plot.data["increment"][:5] == [1, 2, 3, 4, 5]
    assert plot.data["density"][4] == rows[-1]["density"]
    assert O.cell.hSize == net.hSize


def test_wait_returns_after_the_paused_iterations_last_engine(yade, O):
    """doneHook='O.pause()' stops the loop from inside an iteration whose later engines still run:
    O.run(n, True) and O.wait() return only once they have (YADE's own wait returns at once, and a
    script's next line, or its end, then races the simulation thread)."""
    import __main__
    from yadefiber import engines
    __main__.lastSlowIter = None
    net = yadefiber.FiberNetwork.random(10, 8, 0.05, seed=4)
    O.engines = [engines.FiberPeriIsoCompressor(net, goal=0.08, increment=0.1, relax="quench", tolerance=1e-6,
                                                maxSteps=600, label="fiberComp", doneHook="O.pause()"),
                 yade.wrapper.PyRunner(command="import time; time.sleep(0.3); lastSlowIter = O.iter", iterPeriod=1)]
    O.run(100, True)
    seen = (O.subStep, O.running, __main__.lastSlowIter, O.iter)
    O.run(1)
    O.wait()
    seen += (__main__.lastSlowIter, O.iter)
    for _ in range(500):  # should the hook fail: let the thread leave the loop, or O.reset() would hang
        if O.subStep == -1:
            break
        time.sleep(0.01)
    assert seen[:4] == (-1, False, 4, 5)  # the 5th iteration reached the goal, and ran its last engine
    assert seen[4:] == (5, 6)


def test_a_users_hsize_reaches_the_network(yade, O):
    """O.cell.hSize changed by hand: the next iteration maps every fiber's centre affinely, keeps
    its shape, and the mirror does not put the old cell back."""
    from yade.minieigenHP import Matrix3
    from yadefiber import engines
    net = separated()
    c0, s0 = centres(net), shapes(net)
    h0 = m2a(net.hSize)
    O.engines = [engines.FiberRelaxer(net, yadefiber.QuenchedVerletIntegrator(tolerance=0.0), stepsPerIteration=5)]
    O.run(1, True)
    F = np.array([[1.1, 0.05, 0.0], [0.0, 0.95, 0.0], [0.02, 0.0, 1.2]])
    h1 = F @ h0
    O.cell.hSize = Matrix3(*h1.ravel())
    O.run(2, True)
    np.testing.assert_array_equal(m2a(net.hSize), h1)
    np.testing.assert_array_equal(m2a(O.cell.hSize), h1)
    np.testing.assert_allclose(centres(net), c0 @ F.T, rtol=0, atol=1e-12)
    np.testing.assert_allclose(shapes(net), s0, rtol=0, atol=1e-12)


@pytest.mark.parametrize("newton", [False, True], ids=["fiber engine alone", "with NewtonIntegrator"])
def test_velgrad_deforms_the_network(yade, O, newton):
    """O.cell.velGrad deforms the network: integrated by YADE's NewtonIntegrator when it is there, by
    the engine over its fiber time (hSize += t velGrad hSize) when it is not."""
    from yade.minieigenHP import Matrix3
    from yadefiber import engines
    net = separated()
    c0, s0 = centres(net), shapes(net)
    h0 = m2a(net.hSize)
    q = yadefiber.QuenchedVerletIntegrator(tolerance=0.0)
    O.engines = [engines.FiberRelaxer(net, q, stepsPerIteration=5)] + ([yade.wrapper.NewtonIntegrator()] if newton else [])
    L = np.diag([0.01, -0.02, 0.0])
    O.cell.velGrad = Matrix3(*L.ravel())
    O.run(4, True)
    h = m2a(net.hSize)
    if not newton:
        t = 5 * q.timeStep(net)
        expected = h0.copy()
        for _ in range(4):
            expected = expected + t * (L @ expected)
        np.testing.assert_allclose(h, expected, rtol=1e-14, atol=0)
    assert h[0, 0] > h0[0, 0] * 1.01 and h[1, 1] < h0[1, 1] * 0.99
    F = h @ np.linalg.inv(h0)  # the map the network went through
    np.testing.assert_allclose(F, np.diag(np.diag(F)), atol=1e-15)
    np.testing.assert_allclose(centres(net), c0 @ F.T, rtol=0, atol=1e-12)
    np.testing.assert_allclose(shapes(net), s0, rtol=0, atol=1e-12)
    O.cell.velGrad = Matrix3(0, 0, 0, 0, 0, 0, 0, 0, 0)
    O.run(2, True)
    np.testing.assert_array_equal(m2a(net.hSize), m2a(O.cell.hSize))


def test_get_stress_and_plot_data(yade, O):
    from yade import plot
    from yadefiber import engines, yadeview
    plot.reset()
    net = yadefiber.FiberNetwork.random(12, 8, 0.3, seed=3)
    O.engines = [engines.FiberRelaxer(net, yadefiber.FireIntegrator(tolerance=1e-9), stepsPerIteration=20, plotEvery=1)]
    O.run(2, True)
    s = yadeview.getStress()
    assert s == net.stress() and s[0, 0] < 0  # compressed random packing: YADE's sign, compression negative
    assert -(s[0, 0] + s[1, 1] + s[2, 2]) / 3 == pytest.approx(net.pressure(), rel=1e-12)
    assert plot.data["sxx"][-1] == s[0, 0] and plot.data["szz"][-1] == s[2, 2]
    assert plot.data["time"][-1] == pytest.approx(O.time - O.dt, rel=1e-12)  # recorded before YADE adds O.dt


@pytest.mark.parametrize("kw, match", [
    (dict(goal=0.3, keepProportions=False), "keepProportions"),
    (dict(goal=0.3, stresses=[-1e-3]), "exactly one"),
    (dict(), "exactly one"),
    (dict(stresses=[1e-3]), "stresses entry"),
    (dict(goal=0.3, increment=0), "increment"),
    (dict(goal=0.3, iterPeriod=0), "iterPeriod"),
    (dict(goal=0.3, doneHook=3), "doneHook"),
    (dict(goal=-1), r"goal=-1; allowed: a relative density in \(0, 1\)"),
    (dict(goal=float("nan")), "goal=nan"),
    (dict(goal="0.1"), "goal='0.1'"),
    (dict(goal=0.3, maxUnbalanced=float("inf")), "maxUnbalanced=inf"),
    (dict(goal=0.3, stressTolerance=0), "stressTolerance=0"),
    (dict(stresses=[-1e-3, "x"]), "stresses entry 'x'"),
])
def test_compressor_refuses_bad_keywords(yade, O, kw, match):
    from yadefiber import engines
    with pytest.raises((ValueError, TypeError), match=match):
        engines.FiberPeriIsoCompressor(yadefiber.FiberNetwork.random(4, 5, 0.1, seed=1), **kw)


def test_max_unbalanced_is_the_tolerance_and_dead_is_respected(yade, O):
    from yadefiber import engines
    net = yadefiber.FiberNetwork.random(4, 5, 0.1, seed=1)
    e = engines.FiberPeriIsoCompressor(net, goal=0.12, maxUnbalanced=3e-4, dead=True, label="c")
    assert e.compressor.tolerance == 3e-4 and e.dead
    O.engines = [e]
    O.run(2, True)
    assert e.iterations == 0 and net.density == pytest.approx(0.1, rel=1e-12)


def test_iter_period_spreads_the_fiber_time_over_the_period(yade, O):
    """iterPeriod=2: the engine runs at iterations 0, 2, 4, ...; O.dt = its fiber time / 2, so O.time is
    the fiber time at every iteration where it runs."""
    from yadefiber import engines
    net = separated()
    q = yadefiber.QuenchedVerletIntegrator(tolerance=0.0)
    e = engines.FiberRelaxer(net, q, stepsPerIteration=10, iterPeriod=2)
    O.engines = [e]
    O.run(4, True)
    assert e.iterations == 2 and e.fiberSteps == 20
    assert O.time == pytest.approx(e.fiberTime, rel=1e-14) and e.fiberTime == pytest.approx(20 * q.timeStep(net))


def test_cross_links_go_through_save_and_load(yade, O, tmp_path):
    """A cross-linked network in a saved scene: restore() brings back its bonds, and the run goes
    on bit for bit as it did in the session that saved it."""
    from yadefiber import engines
    net = yadefiber.FiberNetwork.random(30, 10, 0.25, seed=1)
    yadefiber.FireIntegrator(tolerance=1e-3).run(net, 2000)
    assert net.crossLink(fraction=1.0, KX=1.0, seed=0) > 0
    links = [tuple(l) for l in net.crossLinks]
    O.engines = [engines.FiberRelaxer(net, yadefiber.QuenchedVerletIntegrator(tolerance=0.0), stepsPerIteration=50,
                                      label="fr")]
    O.run(2, True)
    fn = str(tmp_path / "x.yade.gz")
    O.save(fn)
    O.run(2, True)
    ref, eref = np.array(net.pos), net.energy()["crosslink"]
    O.load(fn)
    (e,) = engines.restore()
    assert [tuple(l) for l in e.net.crossLinks] == links
    O.run(2, True)
    assert np.array_equal(np.array(e.net.pos), ref) and e.net.energy()["crosslink"] == eref > 0


def test_load_in_the_same_session_needs_restore_and_goes_back(yade, O, tmp_path):
    """O.save, run on, O.load: the engine does not run on from the session's later state (its PyRunner
    asks for restore()); restore() brings back the saved network."""
    from yadefiber import engines
    net = yadefiber.FiberNetwork.random(12, 8, 0.3, seed=3)
    O.engines = [engines.FiberRelaxer(net, yadefiber.QuenchedVerletIntegrator(tolerance=0.0), stepsPerIteration=30,
                                      label="fr")]
    O.run(2, True)
    saved = np.array(net.pos)
    fn = str(tmp_path / "s.yade.gz")
    O.save(fn)
    O.run(2, True)
    assert not np.array_equal(np.array(net.pos), saved)
    O.load(fn)
    with pytest.raises(Exception, match=r"restore\(\)"):
        O.run(1, True)
    O.load(fn)
    (e,) = engines.restore()
    assert np.array_equal(np.array(e.net.pos), saved) and e.iterations == 2 and O.iter == 2
    O.run(2, True)
    again = net.copy()  # the first run's state after 4 iterations
    np.testing.assert_array_equal(np.array(e.net.pos), np.array(again.pos))
