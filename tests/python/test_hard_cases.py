"""Hard cases through the Python API: instability detection by both integrators (the error
names the step and the node, the network keeps the last good state) and deep compression of
a small random network to rho = 0.6 with the default time step. The force-law hard cases
(folded, straight, coincident, wrapping, sheared) are C++ tests in tests/cpp/test_hard_cases.cpp."""
import math

import numpy as np
import pytest

import yadefiber as yf


def network():
    return yf.FiberNetwork.random(20, 10, 0.3, seed=1)


def pulled(net, force):
    net.externalForces = [(7, (force, 0.0, 0.0))]
    return net


def overflowing():
    """Two loads of 1e308 on node 7: finite each, their sum overflows to inf."""
    net = network()
    net.externalForces = [(7, (1e308, 0, 0)), (7, (1e308, 0, 0))]
    return net


# (id, integrator factory, network factory, expected node or None, words in the message)
CASES = [
    ("verlet absurd dt", lambda: yf.QuenchedVerletIntegrator(dt=5.0), network, None, ["would move", "dt = 5"]),
    ("verlet huge force", lambda: yf.QuenchedVerletIntegrator(), lambda: pulled(network(), 1e6), 7,
     ["would move", "external forces"]),
    ("verlet overflowing force", lambda: yf.QuenchedVerletIntegrator(), overflowing, 7, ["non-finite force"]),
    ("fire overflowing force", lambda: yf.FireIntegrator(), overflowing, 7, ["non-finite force"]),
    ("verlet runaway (later step)", lambda: yf.QuenchedVerletIntegrator(quench=False), lambda: pulled(network(), 1.0),
     None, ["would move", "limit 0.5 D"]),
    ("fire absurd dt", lambda: yf.FireIntegrator(dt=5.0, dmax=10.0), network, None, ["would move", "dt = 5"]),
    ("fire huge force", lambda: yf.FireIntegrator(), lambda: pulled(network(), 1e300), 7,
     ["non-finite velocity", "external forces"]),
    ("fire runaway (later step)", lambda: yf.FireIntegrator(dmax=10.0, tolerance=1e-12), lambda: pulled(network(), 1.0),
     None, ["would move", "limit 0.5 D"]),
]


@pytest.mark.parametrize("makeInteg,makeNet,node,words", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_instability_is_detected_and_last_good_state_kept(makeInteg, makeNet, node, words):
    net = makeNet()
    reference = net.copy()
    assert len(reference.externalForces) == len(net.externalForces)  # copy() keeps the loads
    with pytest.raises(yf.InstabilityError) as info:
        makeInteg().run(net, 5000)
    e = info.value
    msg = str(e)
    assert isinstance(e, RuntimeError)
    assert e.step >= 0 and 0 <= e.node < net.numNodes
    assert "step %d" % e.step in msg and "node %d" % e.node in msg
    assert "fiber %d" % net.fiberOf(e.node) in msg
    assert "Likely cause" in msg and "last good state" in msg
    for w in words:
        assert w in msg, msg
    if node is not None:
        assert e.node == node
    assert np.isfinite(net.pos).all() and np.isfinite(net.vel).all()
    # the kept positions are those after e.step good steps: replay them on the copy
    # (the quenched Verlet check looks ahead, so its replay raises the same error again)
    try:
        makeInteg().run(reference, e.step)
    except yf.InstabilityError as again:
        assert (again.step, again.node) == (e.step, e.node)
    assert np.allclose(net.pos, reference.pos, rtol=0, atol=1e-12 * (1 + np.abs(reference.pos).max()))
    assert math.isfinite(net.energy()["total"])


def test_runaway_fails_after_some_good_steps():
    # the later-step cases really fail later (the replay above then checks a non-trivial state)
    for integ in (yf.QuenchedVerletIntegrator(quench=False), yf.FireIntegrator(dmax=10.0, tolerance=1e-12)):
        net = pulled(network(), 1.0)
        with pytest.raises(yf.InstabilityError) as info:
            integ.run(net, 5000)
        assert info.value.step > 0


def test_no_false_alarm_at_default_time_step():
    net = network()
    for integ in (yf.QuenchedVerletIntegrator(), yf.FireIntegrator(tolerance=1e-6)):
        r = integ.run(net, 3000)
        assert math.isfinite(r.residual)


def test_deep_compression_to_rho_06():
    """20 fibers x 10 nodes from rho = 0.05 to 0.6 in volume steps of 10 %, quenched Verlet
    with the default time step (500 steps per increment), then FIRE at the end."""
    net = yf.FiberNetwork.random(20, 10, 0.05, seed=4)
    integ = yf.QuenchedVerletIntegrator()
    target = 0.6
    energies = []
    while net.density < target:
        factor = max(0.9, net.density / target) ** (1.0 / 3.0)  # last step lands on the target
        net.scaleCell(factor, mode="fibers")
        r = integ.run(net, 500)  # raises InstabilityError on any blow-up
        e = net.energy()
        assert math.isfinite(r.residual) and all(math.isfinite(v) for v in e.values())
        assert np.isfinite(net.pos).all() and np.isfinite(net.vel).all()
        energies.append(e["total"])
    assert net.density == pytest.approx(target, rel=1e-9)
    r = yf.FireIntegrator(tolerance=1e-4).run(net, 20000)
    e = net.energy()
    assert math.isfinite(r.residual)
    assert e["contact"] > 0 and e["total"] > energies[0]
    assert net.maxStretchStrain() < 0.5
    c = net.contacts()
    assert c["perFiber"] > 1
    assert np.isfinite(net.forces()).all()
    assert np.isfinite(np.asarray(net.stress(), dtype=float)).all() and net.pressure() > 0
