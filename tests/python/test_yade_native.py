"""Mapping K_S, K_B, K_I -> native YADE parameters (validation/yade_native.py), checked on tiny cases
against yadefiber's forces. Runs inside yade only:

    PYTHONPATH=build-h5/python yade -n -x tests/python/run_in_yade.py -q tests/python/test_yade_native.py

Stretch and Hertz are checked at a prescribed geometry (exact laws, rel. tol 1e-9). Bending needs
YADE's sphere rotations: the beads are moved kinematically from the straight (bonded) shape into
the bent one, translations blocked, rotations free and relaxed with damping; the remaining
difference is of second order in the small deflections used (measured ~5e-5 relative), the
tolerance is 2e-3 relative to the largest force."""
import os
import sys

import numpy as np
import pytest


@pytest.fixture
def yn(yade, source_dir):
    sys.path.insert(0, os.path.join(source_dir, "validation"))
    import yade_native
    return yade_native


def _net(pos, offsets, KS=1.0, KB=1.0, KI=1.0, D=1.0):
    return dict(pos=np.asarray(pos, dtype=float), fiberOffsets=np.asarray(offsets), cellSize=np.array([20.0, 12, 12]) * D,
                D=D, KS=KS, KB=KB, KI=KI, mass=1.0)


def _ours(net):
    import yadefiber
    f = yadefiber.FiberNetwork(pos=net["pos"], fiberOffsets=net["fiberOffsets"], cellSize=net["cellSize"], D=net["D"],
                               KS=net["KS"], KB=net["KB"], KI=net["KI"])
    return np.asarray(f.forces())


def _staticForces(yn, net):
    from yade import O
    yn.buildScene(net)
    for b in O.bodies:
        b.state.blockedDOFs = "xyzXYZ"
    O.step()
    O.step()  # non-bonded contacts are created by the collider in the first step
    return yn.forces()


# law, K's, D, geometry (two beads at distance r along x), fibers
STATIC_CASES = [
    ("stretch", dict(KS=1.0), 1.0, 1.01, [0, 2]),
    ("compress bond", dict(KS=3.0), 1.0, 0.97, [0, 2]),
    ("stretch D=2", dict(KS=2.0), 2.0, 2.05, [0, 2]),
    ("hertz", dict(KI=1.0), 1.0, 0.99, [0, 1, 2]),
    ("hertz deep", dict(KI=5.0), 1.0, 0.9, [0, 1, 2]),
    ("hertz D=2", dict(KI=2.0), 2.0, 1.9, [0, 1, 2]),
    ("no contact", dict(KI=1.0), 1.0, 1.001, [0, 1, 2]),
]


@pytest.mark.parametrize("name,ks,D,r,offsets", STATIC_CASES, ids=[c[0] for c in STATIC_CASES])
def test_two_bead_forces_match(yn, name, ks, D, r, offsets):
    net = _net([[5 * D, 6 * D, 6 * D], [5 * D + r, 6 * D, 6 * D]], offsets, D=D, **ks)
    ours = _ours(net)
    native = _staticForces(yn, net)
    assert np.allclose(native, ours, rtol=1e-9, atol=1e-14 * max(1.0, np.abs(ours).max())), (native, ours)


def _bent(yn, profile, KB=1.0, KS=1.0):
    from yade import O, Vector3
    n = len(profile)
    pos = np.array([[3.0 + i, 6.0, 6.0] for i in range(n)])
    yn.buildScene(_net(pos, [0, n], KB=KB, KS=KS), damping=0.5)
    for b in O.bodies:
        b.state.blockedDOFs = "xyz"
    moveSteps = 2000
    for b, dy in zip(O.bodies, profile):
        b.state.vel = Vector3(0, dy / (moveSteps * O.dt), 0)
    O.run(moveSteps, True)
    for b in O.bodies:
        b.state.vel = Vector3(0, 0, 0)
    O.run(8000, True)
    net = _net(yn.positions(), [0, n], KB=KB, KS=KS)
    return yn.forces(), _ours(net), max(O.forces.t(i).norm() for i in range(n))


BEND_CASES = [
    ("three beads, end deflected", [0.0, 0.0, 0.02], 1.0),
    ("five beads, symmetric bow", [0.0, 0.005, 0.02, 0.005, 0.0], 1.0),
    ("five beads, S shape, KB=2", [0.0, 0.01, 0.0, -0.01, 0.0], 2.0),
]


@pytest.mark.parametrize("name,profile,KB", BEND_CASES, ids=[c[0] for c in BEND_CASES])
def test_bending_small_angles_match(yn, name, profile, KB):
    native, ours, torque = _bent(yn, profile, KB=KB)
    assert torque < 1e-8  # rotations relaxed
    assert np.abs(ours).max() > 1e-3  # the case bends something
    assert np.abs(native - ours).max() < 2e-3 * np.abs(ours).max(), (native, ours)


def test_mapping_formulas(yn):
    p = yn.mapParameters(D=2.0, KS=3.0, KB=5.0, KI=7.0, mass=2.0)
    assert p["kn"] == pytest.approx(3.0 / 4.0)
    assert p["kr"] == pytest.approx(5.0) and p["ks"] == pytest.approx(5.0)
    # 4/3 E* sqrt(R*) with R* = D/4 equals 5/4 K_I / D^(5/2)
    assert 4.0 / 3.0 * p["eStar"] * np.sqrt(0.5) == pytest.approx(1.25 * 7.0 / 2.0 ** 2.5)
    assert p["density"] * np.pi * 8.0 / 6.0 == pytest.approx(2.0)
    with pytest.raises(ValueError, match="KB"):
        yn.mapParameters(KB=0.0)
