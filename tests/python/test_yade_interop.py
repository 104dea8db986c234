"""yadefiber inside yade: Vector3/Matrix3 in and out, the O.bodies mirror, VTK export, O.save/O.load,
the PyRunner driver and yade.plot. Tests using the `yade` fixture skip in plain python3; O is reset
before and after each of them (one global scene)."""
import os

import numpy as np
import pytest

import yadefiber
from conftest import INSIDE_YADE
from yadefiber import yadeview


def straight(n, x0=0.0, y=0.0, z=0.0):
    return [[x0 + k, y, z] for k in range(n)]


def overlapping(seed=2):
    """A random network dense enough to have Hertz overlaps (contact energy > 0)."""
    net = yadefiber.FiberNetwork.random(20, 8, 0.3, seed=seed)
    assert net.energy()["contact"] > 0
    return net


def v2a(v):
    return np.array([v[0], v[1], v[2]], dtype=float)


def m2a(m):
    return np.array([[m[i, j] for j in range(3)] for i in range(3)], dtype=float)


def assertMirrored(O, net, ids):
    """Every mirrored body sits exactly at its node, radius D/2, and the cell is net's cell."""
    assert len(ids) == net.numNodes
    pos = net.pos
    for i, bid in enumerate(ids):
        b = O.bodies[bid]
        assert b.shape.__class__.__name__ == "Sphere"
        assert b.shape.radius == 0.5 * net.D
        np.testing.assert_array_equal(v2a(b.state.pos), pos[i])
    assert O.periodic
    np.testing.assert_array_equal(m2a(O.cell.hSize), m2a(net.hSize))


# ---- plain python3 ---------------------------------------------------------------------------------
@pytest.mark.skipif(INSIDE_YADE, reason="checks the behaviour without yade")
def test_yadeview_raises_clear_error_without_yade():
    net = yadefiber.FiberNetwork.random(2, 4, 0.01, seed=0)
    for f in (yadeview.mirror, yadeview.addPlotData, yadeview.bodyIds):
        with pytest.raises(RuntimeError, match="needs a yade session"):
            f(net)
    with pytest.raises(RuntimeError, match="attach needs a yade session"):
        yadeview.attach(net, yadefiber.FireIntegrator())


# ---- YADE's Vector3 / Matrix3 ---------------------------------------------------------------------
def test_cell_takes_and_returns_yade_vector3_matrix3(yade, O):
    from yade.minieigenHP import Matrix3, Vector3
    pos = [Vector3(*p) for p in straight(4)]
    h = Matrix3(10, 1, 0, 0, 11, 0, 0, 0, 12)
    net = yadefiber.FiberNetwork(pos, [0, 4], hSize=h)
    assert isinstance(net.hSize, Matrix3) and net.hSize == h
    assert isinstance(net.cellSize, Vector3)
    net.cellSize = Vector3(13, 14, 15)
    assert isinstance(net.cellSize, Vector3) and net.cellSize == Vector3(13, 14, 15)
    assert net.hSize == Matrix3(13, 0, 0, 0, 14, 0, 0, 0, 15)
    net.deformCell(Matrix3(14, 0, 0, 0, 14, 0, 0, 0, 15), mode="none")
    assert net.hSize[0, 0] == 14
    net2 = yadefiber.FiberNetwork(pos, [0, 4], cellSize=Vector3(9, 9, 9))
    assert net2.hSize == Matrix3(9, 0, 0, 0, 9, 0, 0, 0, 9)
    assert isinstance(net.stress(), Matrix3) and isinstance(net.virial(), Matrix3)
    assert isinstance(net.fiberCentre(0), Vector3)
    assert net.fiberCentre(0) == Vector3(1.5, 0, 0)
    net.externalForces = [(0, Vector3(0, 0, 1))]
    node, f = net.externalForces[0]
    assert node == 0 and isinstance(f, Vector3) and f == Vector3(0, 0, 1)
    # the cell of a yade scene goes straight in
    O.periodic = True
    O.cell.hSize = Matrix3(8, 0, 0, 0, 9, 0, 0, 0, 10)
    net2.hSize = O.cell.hSize
    assert net2.hSize == O.cell.hSize


# ---- the mirror --------------------------------------------------------------------------------
def test_mirror_creates_one_sphere_per_node(yade, O):
    net = overlapping()
    ids = yadeview.mirror(net)
    assert len(O.bodies) == net.numNodes == 160
    assertMirrored(O, net, ids)
    assert yadeview.bodyIds(net) == ids
    for bid in ids:
        b = O.bodies[bid]
        assert not b.dynamic and not b.bounded


def test_second_mirror_updates_positions_without_adding_bodies(yade, O):
    from yade import utils
    net = overlapping()
    ids = yadeview.mirror(net)
    other = O.bodies.append(utils.sphere((1, 2, 3), 0.25))  # someone else's body in between
    net.pos[:] += np.array([0.3, -0.2, 0.1])
    net.pos[5, 2] += 0.4
    ids2 = yadeview.mirror(net)
    assert ids2 == ids and len(O.bodies) == net.numNodes + 1
    assertMirrored(O, net, ids)
    assert v2a(O.bodies[other].state.pos).tolist() == [1, 2, 3] and O.bodies[other].shape.radius == 0.25
    net.cellSize = (8.0, 8.5, 9.0)
    net.D = 0.9
    yadeview.mirror(net)
    assertMirrored(O, net, ids)


def test_mirror_after_reset_creates_new_bodies_and_leaves_others_alone(yade, O):
    from yade import utils
    net = overlapping()
    yadeview.mirror(net)
    O.reset()
    # someone else's spheres take the old ids 0 .. N-1 (and more) again
    foreign = [O.bodies.append(utils.sphere((0, 0, k), 0.5)) for k in range(net.numNodes + 3)]
    ids = yadeview.mirror(net)
    assert len(O.bodies) == 2 * net.numNodes + 3 and not set(ids) & set(foreign)
    assertMirrored(O, net, ids)
    for k, bid in enumerate(foreign):
        assert v2a(O.bodies[bid].state.pos).tolist() == [0, 0, k]


def test_two_networks_keep_their_own_bodies(yade, O):
    a, b = overlapping(2), yadefiber.FiberNetwork.random(3, 5, 0.05, seed=9)
    ida, idb = yadeview.mirror(a), yadeview.mirror(b)
    assert len(O.bodies) == a.numNodes + b.numNodes and not set(ida) & set(idb)
    a.pos[:, 0] += 1.0
    assert yadeview.mirror(a) == ida and len(O.bodies) == a.numNodes + b.numNodes
    assertMirrored(O, a, ida)


def test_default_engines_do_not_move_mirrored_bodies(yade, O):
    """YADE's usual engines (with gravity) leave the passive beads in place and make no interactions."""
    w = yade.wrapper
    net = overlapping()
    ids = yadeview.mirror(net)
    O.engines = [w.ForceResetter(), w.InsertionSortCollider([w.Bo1_Sphere_Aabb()]),
                 w.InteractionLoop([w.Ig2_Sphere_Sphere_ScGeom()], [w.Ip2_FrictMat_FrictMat_FrictPhys()],
                                   [w.Law2_ScGeom_FrictPhys_CundallStrack()]),
                 w.NewtonIntegrator(gravity=(0, 0, -9.81), damping=0.2)]
    O.dt = 1e-3
    O.run(5, True)
    assert O.iter == 5
    assertMirrored(O, net, ids)
    assert len(O.interactions) == 0


def test_vtk_exporter_writes_all_nodes(yade, O, tmp_path):
    from yade import export
    net = overlapping()
    yadeview.mirror(net)
    base = str(tmp_path / "fibers")
    export.VTKExporter(base).exportSpheres()
    files = [f for f in os.listdir(str(tmp_path)) if f.startswith("fibers-spheres") and f.endswith(".vtk")]
    assert len(files) == 1
    lines = open(os.path.join(str(tmp_path), files[0])).read().splitlines()
    header = [l for l in lines if l.startswith("POINTS")]
    assert header == ["POINTS %d double" % net.numNodes]
    start = lines.index(header[0]) + 1
    pts = np.array([[float(x) for x in l.split()] for l in lines[start:start + net.numNodes]])
    # the exporter writes O.cell.wrap(pos) with %g (6 digits): equal to the nodes modulo the cell vectors
    L = v2a(net.cellSize)
    d = pts - net.pos
    d -= L * np.round(d / L)
    assert np.max(np.abs(d)) < 1e-4 * np.max(L)  # bodies are appended in node order
    radii = lines[lines.index("LOOKUP_TABLE default") + 1:][:net.numNodes]
    assert [float(r) for r in radii] == [0.5 * net.D] * net.numNodes


def test_save_load_round_trips_the_bodies(yade, O, tmp_path):
    net = overlapping()
    ids = yadeview.mirror(net)
    fn = str(tmp_path / "scene.yade.gz")
    O.save(fn)
    O.reset()
    assert len(O.bodies) == 0
    O.load(fn)
    assert len(O.bodies) == net.numNodes
    assertMirrored(O, net, ids)
    assert all(not O.bodies[i].dynamic for i in ids)
    # the loaded bodies are still recognised as this network's: an update adds nothing
    net.pos[0] += 0.5
    assert yadeview.mirror(net) == ids and len(O.bodies) == net.numNodes
    assertMirrored(O, net, ids)


def test_mirror_rejects_bad_input(yade, O):
    with pytest.raises(TypeError, match="FiberNetwork"):
        yadeview.mirror([[0, 0, 0]])
    with pytest.raises(ValueError, match="color"):
        yadeview.mirror(overlapping(), color="red")


# ---- the engine in O.engines ------------------------------------------------------------------
def test_attach_lets_o_run_relax_the_network(yade, O):
    from yade import plot
    plot.reset()
    net = overlapping()
    e0 = net.energy()["total"]
    runner = yadeview.attach(net, yadefiber.FireIntegrator(tolerance=1e-9), stepsPerIteration=40, plotEvery=1,
                             label="fiberRunner")
    assert runner in O.engines or any(getattr(e, "label", "") == "fiberRunner" for e in O.engines)
    ids = yadeview.bodyIds(net)
    start = net.pos.copy()
    O.run(4, True)
    d = yadeview.driver(runner)
    assert O.iter == 4 and d.iterations == 4 and d.fiberSteps == 160
    assert net.energy()["total"] < 0.5 * e0
    assert np.max(np.abs(net.pos - start)) > 1e-3
    assertMirrored(O, net, ids)  # the bodies followed
    assert len(O.bodies) == net.numNodes
    assert len(plot.data["energy"]) == 4
    assert plot.data["energy"][-1] == net.energy()["total"]
    assert plot.data["iter"] == [0, 1, 2, 3]
    assert plot.data["energy"][0] < e0 and plot.data["energy"][-1] < plot.data["energy"][0]
    assert plot.data["z"][-1] == net.contacts()["perFiber"]
    assert plot.data["pressure"][-1] == net.pressure()
    yadeview.detach(runner)
    assert not any("advance(%d)" % d.key in getattr(e, "command", "") for e in O.engines)
    with pytest.raises(KeyError, match="not a fiber engine"):
        yadeview.driver(d.key)


def test_attach_with_mirror_every_and_done_hook(yade, O):
    import __main__
    __main__.fiberDone = 0
    net = yadefiber.FiberNetwork([[0, 0, 0], [1.2, 0, 0], [2.0, 0.3, 0]], [0, 3], cellSize=(12, 12, 12))
    ids = yadeview.mirror(net)
    before = net.pos.copy()
    yadeview.attach(net, yadefiber.FireIntegrator(tolerance=1e-4), stepsPerIteration=2000, mirrorEvery=0,
                    doneHook="fiberDone += 1")
    O.run(3, True)
    assert net.energy()["total"] < 1e-6
    assert __main__.fiberDone == 1  # once, at the first converged iteration
    np.testing.assert_array_equal(np.array([v2a(O.bodies[i].state.pos) for i in ids]), before)  # never mirrored
    yadeview.mirror(net)
    assertMirrored(O, net, ids)


@pytest.mark.parametrize("kw, match", [
    (dict(stepsPerIteration=0), "stepsPerIteration"),
    (dict(stepsPerIteration=2.5), "stepsPerIteration"),
    (dict(mirrorEvery=-1), "mirrorEvery"),
    (dict(plotEvery=True), "plotEvery"),
])
def test_attach_rejects_bad_schedule(yade, O, kw, match):
    with pytest.raises(ValueError, match=match):
        yadeview.attach(overlapping(), yadefiber.FireIntegrator(), **kw)
    assert len(O.engines) == 0


def test_attach_rejects_non_integrator(yade, O):
    with pytest.raises(TypeError, match="integrator"):
        yadeview.attach(overlapping(), "fire")


@pytest.mark.parametrize("field, value", [("pos", float("nan")), ("vel", float("inf"))])
def test_mirror_refuses_a_non_finite_state(yade, O, field, value):
    """A NaN or inf written through the pos/vel views never becomes a body: ValueError naming the node,
    first mirror and update alike (the bodies keep their last good positions)."""
    net = overlapping()
    bad = yadefiber.FiberNetwork.random(20, 8, 0.3, seed=2)
    getattr(bad, field)[17, 1] = value
    with pytest.raises(ValueError, match=r"node 17 has a non-finite %s" % field):
        yadeview.mirror(bad)
    assert len(O.bodies) == 0
    ids = yadeview.mirror(net)
    good = np.array(getattr(net, field)[5])
    getattr(net, field)[5, 0] = value
    with pytest.raises(ValueError, match=r"node 5 has a non-finite %s" % field):
        yadeview.mirror(net)
    getattr(net, field)[5] = good
    assertMirrored(O, net, ids)
