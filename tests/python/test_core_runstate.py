"""An integrator's running state (issue 29 item 3): FireIntegrator.runState holds what run()
carries from one call to the next, so that a minimisation saved and restored into a fresh
integrator on a copied network continues bit for bit. Runs in /usr/bin/python3 and inside yade
(tests/python/run_in_yade.py)."""
import json
import pickle

import numpy as np
import pytest

import yadefiber as yf
from yadefiber import state


def compressed():
    """2200 nodes (split runs on two threads), overlapping fibers: FIRE backs off and adapts
    dt and alpha within its first hundreds of steps."""
    net = yf.FiberNetwork.random(110, 20, 0.35, seed=11)
    return net


def test_fire_continues_bit_for_bit_from_its_run_state(threads):
    net = compressed()
    a = yf.FireIntegrator(tolerance=1e-12)
    a.run(net, 200)
    s = a.runState
    assert s["numNodes"] == net.numNodes and s["steps"] == 200
    assert s["dt"] != a.timeStep(net) or s["alpha"] != a.alphaStart  # it moved on from the start
    net2 = net.copy()
    b = yf.FireIntegrator(tolerance=1e-12)
    b.runState = json.loads(json.dumps(s))  # plain data, as a checkpoint holds it
    ra, rb = a.run(net, 200), b.run(net2, 200)
    assert ra.steps == rb.steps == 200
    assert np.array_equal(np.asarray(net.pos), np.asarray(net2.pos))
    assert np.array_equal(np.asarray(net.vel), np.asarray(net2.vel))
    assert a.runState == b.runState
    # without the state the continuation differs (the test can fail)
    net3 = yf.FiberNetwork.random(110, 20, 0.35, seed=11)
    c = yf.FireIntegrator(tolerance=1e-12)
    c.run(net3, 200)
    net4 = net3.copy()
    c.run(net3, 200)
    yf.FireIntegrator(tolerance=1e-12).run(net4, 200)
    assert not np.array_equal(np.asarray(net3.pos), np.asarray(net4.pos))


def test_fire_run_state_goes_through_the_saved_integrator_state():
    net = compressed()
    a = yf.FireIntegrator(tolerance=1e-12, dmax=0.05)
    a.run(net, 200)
    b = state.integratorFromState(state.integratorState(a))
    c = pickle.loads(pickle.dumps(a))
    assert b.runState == c.runState == a.runState and b.dmax == 0.05
    n2, n3 = net.copy(), net.copy()
    a.run(net, 100), b.run(n2, 100), c.run(n3, 100)
    assert np.array_equal(np.asarray(net.pos), np.asarray(n2.pos))
    assert np.array_equal(np.asarray(net.pos), np.asarray(n3.pos))


def test_fire_run_state_none_restarts_and_bad_states_are_named():
    net = yf.FiberNetwork.random(10, 5, 0.2, seed=1)
    f = yf.FireIntegrator()
    assert f.runState is None
    f.run(net, 20)
    assert f.runState is not None
    f.runState = None
    assert f.runState is None
    f.run(net, 5)
    f.restart()
    assert f.runState is None
    good = dict(numNodes=net.numNodes, dt=0.3, alpha=0.1, nPos=2, steps=7, lastDrift=0.3)
    f.runState = good
    assert f.runState == good
    for bad, pattern in [(dict(good, dt=-1), "runState dt"), (dict(good, alpha=2), "runState alpha"),
                         (dict(good, nPos=-1), "runState nPos"), (dict(good, extra=1), "key 'extra'"),
                         ({k: v for k, v in good.items() if k != "steps"}, "without the key 'steps'"),
                         (dict(good, steps=1.5), "runState steps")]:
        with pytest.raises(ValueError, match=pattern):
            f.runState = bad
    with pytest.raises(TypeError, match="runState"):
        f.runState = (1, 2)
    f.runState = dict(good, numNodes=net.numNodes + 1)
    with pytest.raises(ValueError, match="runState.*nodes"):
        f.run(net, 5)


def test_quenched_verlet_carries_no_state_between_runs(threads):
    """Its velocities are in the network: a fresh integrator on a copy continues bit for bit."""
    net = compressed()
    a = yf.QuenchedVerletIntegrator()
    a.run(net, 300)
    net2 = net.copy()
    a.run(net, 300)
    yf.QuenchedVerletIntegrator().run(net2, 300)
    assert np.array_equal(np.asarray(net.pos), np.asarray(net2.pos))
    assert np.array_equal(np.asarray(net.vel), np.asarray(net2.vel))
