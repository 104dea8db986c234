"""The shear modulus probe (yadefiber.mechanics; seconds)."""
import math

import numpy as np
import pytest

import yadefiber
from yadefiber import compress as C
from yadefiber.mechanics import ShearProbe, shearedCell, shearStress

_cache = {}


def entangled(seed, nf=80, alpha=10, rho=0.55):
    """A relaxed entangled state: a random network compressed in 5 % steps with FIRE to 1e-6."""
    key = (seed, nf, alpha, rho)
    if key not in _cache:
        net = yadefiber.FiberNetwork.random(nFibers=nf, alpha=alpha, density=0.3, seed=seed)
        comp = C.FiberIsoCompressor(net, relax="fire", tolerance=1e-6, maxSteps=200000)
        for _ in comp.compress(C.densitySchedule(0.3, rho, 0.05)):
            pass
        _cache[key] = net
    return _cache[key].copy()


def test_the_affine_modulus_is_the_second_derivative_of_the_energy():
    # for the node-affine simple shear dE/dgamma = V sigma_xy exactly, so (1/V) d2E/dgamma2 by
    # central differences equals d sigma_xy/dgamma to O(gamma^2) (both errors ~1e-6 here)
    net = entangled(1)
    m = ShearProbe().measure(net, gamma=1e-3, relaxed=False)
    assert m["G_affine"] > 0
    assert m["G_energy"] == pytest.approx(m["G_affine"], rel=1e-4)
    # and the first derivative: (E(+g) - E(-g)) / (2 g V) is the shear stress before shearing
    e = m["energy_affine"]
    assert (e["+"] - e["-"]) / (2e-3 * net.volume) == pytest.approx(m["sigma0"], rel=1e-3, abs=1e-9)


def test_relaxation_lowers_the_modulus_and_the_energies():
    net = entangled(1)
    m = ShearProbe(tolerance=1e-7).measure(net, gamma=1e-4)
    assert m["converged"]
    assert 0 < m["G"] <= m["G_affine"]
    assert 0 < m["nonaffine"] < 1
    for side in "+-":
        assert m["energy_relaxed"][side] <= m["energy_start"][side]
    # the probe worked on copies
    assert net.density == entangled(1).density and np.array_equal(np.asarray(net.pos), np.asarray(entangled(1).pos))


def test_the_linear_regime_halving_gamma():
    a, b, diff = ShearProbe(tolerance=1e-8).linearity(entangled(1), gamma=2e-4)
    assert diff < 0.1, (a["G"], b["G"])


def test_shear_in_the_three_planes_agrees_over_configurations():
    # isotropy in the ensemble: for 4 random configurations, the mean of G over configurations
    # in each plane agrees with the other planes' within 3 combined standard errors (the
    # configuration-to-configuration scatter sets the tolerance; a single small network is
    # not isotropic to better than that scatter)
    planes = ("xy", "yz", "zx")
    G = {p: [] for p in planes}
    Ga = {p: [] for p in planes}
    for seed in (1, 2, 3, 4):
        net = entangled(seed)
        for p in planes:
            m = ShearProbe(tolerance=1e-7, plane=p).measure(net, gamma=1e-4)
            G[p].append(m["G"])
            Ga[p].append(m["G_affine"])
    for data in (G, Ga):
        mean = {p: np.mean(v) for p, v in data.items()}
        se = {p: np.std(v, ddof=1) / math.sqrt(len(v)) for p, v in data.items()}
        for i, p in enumerate(planes):
            for q in planes[i + 1:]:
                assert abs(mean[p] - mean[q]) <= 3 * math.hypot(se[p], se[q]), (p, q, data)


def test_sheared_cell_and_stress_component():
    h = np.diag([2.0, 3.0, 4.0])
    s = shearedCell(h, 0.1, "zx")
    assert s[2, 0] == pytest.approx(0.2) and s[0, 2] == 0 and np.linalg.det(s) == pytest.approx(24.0)
    net = entangled(2)
    sig = net.stress()
    assert shearStress(net, "yz") == pytest.approx(0.5 * (sig[1][2] + sig[2][1]))


@pytest.mark.parametrize("kw,name", [({"gamma": 0.0}, "gamma"), ({"gamma": float("nan")}, "gamma"),
                                     ({"gamma": -1e-3}, "gamma"), ({"gamma": 0.7}, "gamma"),
                                     ({"gamma": "1e-3"}, "gamma")])
def test_bad_shear_is_refused_by_name(kw, name):
    with pytest.raises(ValueError, match="invalid %s" % name):
        ShearProbe().measure(entangled(2), **kw)


def test_bad_probe_settings_are_refused_by_name():
    with pytest.raises(ValueError, match="invalid plane"):
        ShearProbe(plane="xx")
    with pytest.raises(ValueError, match="invalid tolerance"):
        ShearProbe(tolerance=0.0)
    with pytest.raises(ValueError, match="invalid maxSteps"):
        ShearProbe(maxSteps=0)
    with pytest.raises(ValueError, match="invalid relax"):
        ShearProbe(relax="newton")
    with pytest.raises(TypeError, match="FiberNetwork"):
        ShearProbe().measure("net")


# ---- uniaxial compression ----------------------------------------------------------------------
from yadefiber.mechanics import FiberUniaxialCompressor  # noqa: E402


def cellOf(net):
    return np.array([[float(net.hSize[i][j]) for j in range(3)] for i in range(3)])


def test_oedometric_compression_keeps_the_lateral_cell_to_the_last_bit():
    net = entangled(3)
    h0 = cellOf(net)
    s0 = [-net.stress()[k][k] for k in range(3)]
    comp = FiberUniaxialCompressor(net, axis="y", relax="fire", tolerance=1e-6, maxSteps=200000)
    rows = list(comp.compress(C.densitySchedule(net.density, net.density * 1.3, 0.05)))
    h = cellOf(net)
    assert np.array_equal(h[:, 0], h0[:, 0]) and np.array_equal(h[:, 2], h0[:, 2])
    assert h[1, 1] == pytest.approx(h0[1, 1] / 1.3, rel=1e-12)
    # compressed along y: every stress grows (the fibers slide, so the lateral ones nearly as
    # much), the axial one most
    last = rows[-1]
    assert last["stress_axial"] - s0[1] > max(last["stress_lateral1"] - s0[0], last["stress_lateral2"] - s0[2]) > 0
    assert all(b["stress_axial"] > a["stress_axial"] for a, b in zip(rows, rows[1:]))


def test_triaxial_compression_holds_the_lateral_stress():
    net = entangled(3)
    target = 0.5 * np.mean([normal for normal in (-net.stress()[0][0], -net.stress()[1][1])])
    comp = FiberUniaxialCompressor(net, axis="z", lateralStress=target, lateralTolerance=0.05, relax="fire",
                                   tolerance=1e-6, maxSteps=200000)
    rows = list(comp.compress(C.densitySchedule(net.density, net.density * 1.1, 0.05)))
    for r in rows:
        lat = 0.5 * (r["stress_lateral1"] + r["stress_lateral2"])
        assert abs(lat - target) <= 0.05 * target, (lat, target)
        assert r["stress_axial"] > lat
    assert rows[0]["lateral_iterations"] >= 1


def test_bad_uniaxial_input_is_refused_by_name():
    net = entangled(3)
    with pytest.raises(ValueError, match="invalid axis"):
        FiberUniaxialCompressor(net, axis="w")
    with pytest.raises(ValueError, match="invalid lateralStress"):
        FiberUniaxialCompressor(net, lateralStress=-1.0)
    with pytest.raises(ValueError, match="invalid lateralStress"):
        FiberUniaxialCompressor(net, lateralStress=float("inf"))
    with pytest.raises(ValueError, match="invalid maxLateralIterations"):
        FiberUniaxialCompressor(net, lateralStress=1e-3, maxLateralIterations=0)


def test_a_state_relaxed_less_deeply_than_the_probe_gives_a_linear_positive_modulus():
    # the probe relaxes its copy of the state first: a state handed over at a coarse tolerance
    # near the transition (alpha rho = 5.5) still gives one G, the same for gamma = 1e-3, 5e-4
    # and 1e-4 and between 0 and G_affine. Without that first relaxation the two sheared states
    # each carry the state's own further relaxation into their stress difference: G then came
    # out -0.015, -0.007 and 0.031 for the three amplitudes.
    net = yadefiber.FiberNetwork.random(nFibers=80, alpha=10, density=0.3, seed=1)
    comp = C.FiberIsoCompressor(net, relax="fire", tolerance=1e-3, maxSteps=200000)
    for _ in comp.compress(C.densitySchedule(0.3, 0.55, 0.05)):
        pass
    probe = ShearProbe(tolerance=1e-8)
    m = [probe.measure(net, gamma=g) for g in (1e-3, 5e-4, 1e-4)]
    assert m[0]["base_steps"] > 0
    for x in m:
        assert 0 < x["G"] < x["G_affine"]
        assert x["G"] == pytest.approx(m[0]["G"], rel=0.02)
