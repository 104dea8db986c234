"""The whole state of a network and of an integrator: checkpoints and pickle (seconds)."""
import copy
import pickle

import numpy as np
import pytest

import yadefiber
from yadefiber import compress as C
from yadefiber import state as S


def decorated():
    net = yadefiber.FiberNetwork.random(nFibers=20, alpha=10, density=0.25, seed=4)
    net.fixedNodes = [0, 7]
    net.externalForces = [(3, (0.1, -0.2, 0.3)), (11, (0.0, 0.0, 1e-3))]
    net.adaptiveSkin = False
    net.skin = 0.45
    net.vel[:] = 0.01
    return net


def assertSame(a, b):
    assert np.array_equal(np.asarray(a.pos), np.asarray(b.pos))
    assert np.array_equal(np.asarray(a.vel), np.asarray(b.vel))
    assert list(a.fiberOffsets) == list(b.fiberOffsets)
    assert np.array_equal(S.networkState(a)["hSize"], S.networkState(b)["hSize"])
    assert list(a.fixedNodes) == list(b.fixedNodes)
    assert [(i, list(f)) for i, f in a.externalForces] == [(i, list(f)) for i, f in b.externalForces]
    for k in S.NETWORK_PARAMS + S.NETWORK_SETTINGS:
        assert getattr(a, k) == getattr(b, k), k


@pytest.mark.parametrize("how", ["checkpoint", "pickle", "deepcopy"])
def test_round_trip_keeps_everything_that_defines_the_network(how, tmp_path):
    net = decorated()
    if how == "checkpoint":
        C.saveCheckpoint(str(tmp_path / "c.npz"), net)
        back, _ = C.loadCheckpoint(str(tmp_path / "c.npz"))
    elif how == "pickle":
        back = pickle.loads(pickle.dumps(net))
    else:
        back = copy.deepcopy(net)
    assertSame(net, back)
    # the fixed nodes and loads act: same forces
    assert np.array_equal(np.asarray(net.forces()), np.asarray(back.forces()))


def test_a_run_continued_from_a_pickled_state_follows_the_same_trajectory():
    net = decorated()
    qv = yadefiber.QuenchedVerletIntegrator(tolerance=0.0)
    qv.run(net, 200)
    back = pickle.loads(pickle.dumps(net))
    qv2 = pickle.loads(pickle.dumps(qv))
    qv.run(net, 300)
    qv2.run(back, 300)
    assert np.array_equal(np.asarray(net.pos), np.asarray(back.pos))


def test_integrator_settings_round_trip():
    f = yadefiber.FireIntegrator(tolerance=3e-6, dtFactor=0.7, nDelay=7)
    g = pickle.loads(pickle.dumps(f))
    assert (g.tolerance, g.dtFactor, g.nDelay) == (3e-6, 0.7, 7)
    q = pickle.loads(pickle.dumps(yadefiber.QuenchedVerletIntegrator(quench=False, dtFactor=0.5)))
    assert (q.quench, q.dtFactor) == (False, 0.5)


def test_bad_states_are_refused_by_name():
    with pytest.raises(S.StateError, match="pos"):
        S.networkFromState({"vel": [], "fiberOffsets": [], "hSize": [], "params": {}})
    with pytest.raises(S.StateError, match="unknown setting 'colour'"):
        d = S.networkState(decorated())
        d["settings"]["colour"] = 1
        S.networkFromState(d)
    with pytest.raises(S.StateError, match="no known integrator"):
        S.integratorFromState({"type": "Leapfrog"})


def test_the_quench_rule_survives_a_pickle():
    q = yadefiber.QuenchedVerletIntegrator(quenchRule="component")
    assert pickle.loads(pickle.dumps(q)).quenchRule == "component"
    assert pickle.loads(pickle.dumps(yadefiber.QuenchedVerletIntegrator())).quenchRule == "node"
