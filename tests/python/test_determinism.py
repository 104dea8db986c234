"""Determinism: the same seed and thread count give bitwise identical results, and one and two
threads agree bitwise (parallel over fibers, full neighbour list, per-fiber sums added in fiber
order). The network (200 fibers x 20 nodes) is large enough that both threads get fibers."""
import numpy as np
import pytest

import yadefiber as yf


@pytest.fixture
def threads():
    old = yf.numThreads()
    yield yf.setNumThreads
    yf.setNumThreads(old)


def trajectory(numThreads, fireSteps=1000, verletSteps=1000):
    """FIRE then quenched Verlet on a compressed random network; everything that must agree."""
    yf.setNumThreads(numThreads)
    net = yf.FiberNetwork.random(200, 20, 0.2, seed=42)
    net.scaleCell(0.9, mode="fibers")
    out = {}
    r = yf.FireIntegrator(tolerance=1e-12).run(net, fireSteps)
    out["fire.steps"], out["fire.residual"] = r.steps, r.residual
    out["fire.pos"] = net.pos.copy()
    r = yf.QuenchedVerletIntegrator().run(net, verletSteps)
    out["verlet.residual"] = r.residual
    out["verlet.pos"], out["verlet.vel"] = net.pos.copy(), net.vel.copy()
    out["forces"] = net.forces()
    out["energy"] = net.energy()
    out["fiberEnergies"] = net.fiberEnergies()
    out["stress"] = np.asarray(net.stress(), dtype=float)
    out["contacts"] = net.contacts()
    out["pairs"] = net.neighborPairs()
    return out


def assert_bitwise(a, b):
    assert a.keys() == b.keys()
    for k in a:
        x, y = a[k], b[k]
        if isinstance(x, np.ndarray):
            assert x.shape == y.shape and x.tobytes() == y.tobytes(), k
        else:
            assert x == y, k  # floats compared with ==, dicts and lists element-wise


def test_same_seed_same_threads_bitwise(threads):
    a = trajectory(2, 200, 200)
    b = trajectory(2, 200, 200)
    assert_bitwise(a, b)


def test_one_and_two_threads_bitwise(threads):
    one = trajectory(1)
    two = trajectory(2)
    assert one["contacts"]["numContacts"] > 100  # a compressed, entangled network
    assert one["fire.steps"] == 1000
    assert_bitwise(one, two)


def test_different_seed_differs():
    # the comparison above can fail: another seed gives other positions
    a = yf.FiberNetwork.random(10, 5, 0.1, seed=1).pos
    b = yf.FiberNetwork.random(10, 5, 0.1, seed=2).pos
    assert a.tobytes() != b.tobytes()
    assert yf.FiberNetwork.random(10, 5, 0.1, seed=1).pos.tobytes() == a.tobytes()


def test_split_steps_same_bits_as_shared_arrays(threads):
    # fixed budget on two threads: the split run (private position copies per thread) and the
    # shared arrays give the same trajectory; the network is large enough for the split
    def run(split):
        yf.setNumThreads(2)
        net = yf.FiberNetwork.random(200, 20, 0.2, seed=7)
        q = yf.QuenchedVerletIntegrator(tolerance=0.0)
        q.splitSteps = split
        r = q.run(net, 400)
        return net.pos.copy(), net.vel.copy(), r.residual, net.numNeighborBuilds

    a, b = run(True), run(False)
    assert a[3] > 1  # the list was rebuilt during the run
    assert a[0].tobytes() == b[0].tobytes() and a[1].tobytes() == b[1].tobytes()
    assert a[2] == b[2] and a[3] == b[3]
