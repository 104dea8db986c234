"""Energy conservation of plain velocity Verlet (QuenchedVerletIntegrator(quench=False)) on a
compressed network with contacts and random initial velocities, and the dt^2 scaling of its
energy error, which a first-order or wrongly staggered integrator would fail."""
import numpy as np
import pytest

import yadefiber as yf


@pytest.fixture(autouse=True)
def one_thread():
    """36 nodes: threads would only wait on each other (the result is the same, see
    test_determinism.py)."""
    old = yf.numThreads()
    yf.setNumThreads(1)
    yield
    yf.setNumThreads(old)


def compressed_hot_network():
    """6 fibers x 6 nodes, rho 0.3 -> 0.5 (rigid fibers, centres affine), FIRE-relaxed a little
    (about 10 contacts), then Gaussian velocities of 0.05 D/time per component (KE ~ 0.1 K)."""
    net = yf.FiberNetwork.random(6, 6, 0.3, seed=5)
    net.scaleCell((0.3 / 0.5) ** (1.0 / 3.0), mode="fibers")
    yf.FireIntegrator(tolerance=1e-3).run(net, 300)
    rng = np.random.default_rng(1)
    net.vel[:] = 0.05 * rng.standard_normal(net.vel.shape)
    return net


def total_energy(net):
    return net.energy()["total"] + net.kineticEnergy()


def max_energy_error(dt, steps, chunk):
    """max over samples every `chunk` steps of |E(t) - E(0)| / E(0). Chunks do not perturb the
    trajectory: run() restarts from synchronised (x, v) and recomputes the same forces."""
    net = compressed_hot_network()
    assert net.contacts()["numContacts"] > 0 and net.energy()["contact"] > 0
    e0 = total_energy(net)
    integ = yf.QuenchedVerletIntegrator(quench=False, dt=dt)
    err, contactSeen = 0.0, False
    for _ in range(steps // chunk):
        integ.run(net, chunk)
        err = max(err, abs(total_energy(net) - e0))
        contactSeen = contactSeen or net.energy()["contact"] > 0
    assert contactSeen
    assert np.isfinite(net.pos).all()
    return err / e0


def test_energy_conserved_over_1e5_steps():
    # dt = 0.02 = dt_default / 20; measured 1.9e-4 relative over 1e5 steps (t = 2000)
    err = max_energy_error(0.02, 100000, 1000)
    assert err < 5e-4


def test_energy_error_scales_as_dt_squared():
    # same physical time t = 400; measured ratio 3.84
    e1 = max_energy_error(0.04, 10000, 100)
    e2 = max_energy_error(0.02, 20000, 100)
    assert 3.0 < e1 / e2 < 5.5, (e1, e2)


def test_quench_dissipates():
    # the same run with quenching must lose most of its kinetic energy: the check above can
    # tell a conservative integrator from a dissipative one
    net = compressed_hot_network()
    e0 = total_energy(net)
    yf.QuenchedVerletIntegrator(quench=True, dt=0.02).run(net, 5000)
    assert total_energy(net) < 0.5 * e0


def test_momentum_conserved():
    # no external force, no clamp: total momentum stays what it was (pair forces cancel)
    net = compressed_hot_network()
    p0 = net.vel.sum(axis=0).copy()
    yf.QuenchedVerletIntegrator(quench=False, dt=0.02).run(net, 2000)
    assert np.allclose(net.vel.sum(axis=0), p0, rtol=0, atol=1e-10)


def steps_by_hand(net, dt, rule, steps):
    """Velocity Verlet steps from net's (x, v) in numpy, the forces from net.forces() at each
    position, each step ending with the quench by `rule`: 'node' zeroes v_i where F_i . v_i < 0,
    'component' zeroes v_ic where F_ic v_ic < 0."""
    half = 0.5 * dt / net.mass
    probe = net.copy()
    v = net.vel.copy()
    for _ in range(steps):
        v = v + half * probe.forces()
        probe.pos[:] = probe.pos + dt * v
        f = probe.forces()
        v = v + half * f
        if rule == "node":
            v[(f * v).sum(axis=1) < 0] = 0
        else:
            v[f * v < 0] = 0
    return probe.pos.copy(), v


@pytest.mark.parametrize("rule", ["node", "component"])
@pytest.mark.parametrize("steps", [1, 3])
def test_quenched_steps_are_the_rule_by_hand(rule, steps):
    # a hot network with contacts: many nodes whose F . v and F_c v_c disagree in sign, so the
    # two rules give different velocities, each as the rule says (3 steps: the steps between
    # the first and the last take the fused update of a fixed budget)
    net = compressed_hot_network()
    dt = 0.05
    x1, v1 = steps_by_hand(net, dt, rule, steps)
    other = steps_by_hand(net, dt, "component" if rule == "node" else "node", steps)[1]
    assert np.abs(v1 - other).max() > 1e-3
    integ = yf.QuenchedVerletIntegrator(dt=dt, quenchRule=rule)
    assert integ.quenchRule == rule
    integ.run(net, steps)
    assert np.allclose(net.pos, x1, rtol=0, atol=1e-12)
    assert np.allclose(net.vel, v1, rtol=0, atol=1e-12)


def test_component_quench_dissipates_and_differs():
    # over many steps the component rule also relaxes the hot network, on another path
    a, b = compressed_hot_network(), compressed_hot_network()
    e0 = total_energy(a)
    yf.QuenchedVerletIntegrator(dt=0.02).run(a, 3000)
    yf.QuenchedVerletIntegrator(dt=0.02, quenchRule="component").run(b, 3000)
    assert total_energy(b) < 0.5 * e0
    assert np.abs(a.pos - b.pos).max() > 1e-6
