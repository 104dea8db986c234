"""The pore space (yadefiber.pores, CGAL's periodic Delaunay triangulation; seconds)."""
import math

import numpy as np
import pytest

import yadefiber
from yadefiber import pores


def lattice(n=4, a=1.5, D=1.0):
    """A simple cubic lattice of n^3 beads, spacing a, as n^2 straight fibers of n nodes along x."""
    pos = [[(i + 0.5) * a, (j + 0.5) * a, (k + 0.5) * a] for j in range(n) for k in range(n) for i in range(n)]
    return yadefiber.FiberNetwork(pos=pos, fiberOffsets=list(range(0, n ** 3 + 1, n)), cellSize=(n * a,) * 3, D=D,
                                  KS=1.0)


def test_a_cubic_lattice_has_the_closed_form_largest_sphere_and_porosity():
    a, D = 1.5, 1.0
    net = lattice(4, a, D)
    p = pores.poreSpace(net, samples=40000, seed=3)
    # every Delaunay tetrahedron of the lattice lies in a lattice cube and shares its
    # circumsphere: the largest empty sphere is the cube's half-diagonal minus D/2
    assert p["largest"] == pytest.approx(a * math.sqrt(3) / 2 - D / 2, rel=1e-9)
    assert np.allclose(p["inscribed"], a * math.sqrt(3) / 2 - D / 2, rtol=1e-9)
    # the tetrahedra tile the cell
    _, _, vols = pores.triangulate(net).tetrahedra()
    assert vols.sum() == pytest.approx(net.volume, rel=1e-9)
    # porosity 1 - (pi/6) (D/a)^3, within 4 standard errors of the sampling
    exact = 1 - math.pi / 6 * (D / a) ** 3
    assert abs(p["porosity"] - exact) < 4 * p["porosityError"]
    # no point of the pore space is farther from the solid than the largest empty sphere
    assert p["poreSizes"].max() <= p["largest"] + 1e-12


def test_distances_and_empty_spheres_against_brute_force():
    net = yadefiber.FiberNetwork.random(nFibers=12, alpha=6, density=0.08, seed=5)
    L = pores.cubeEdge(net)
    x = np.asarray(net.pos) % L
    space = pores.triangulate(net)
    q = np.random.default_rng(1).random((500, 3)) * L
    d = q[:, None, :] - x[None, :, :]
    d -= L * np.round(d / L)
    brute = np.sqrt((d ** 2).sum(axis=2)).min(axis=1)
    assert np.allclose(space.nearestCentreDistance(q), brute, rtol=0, atol=1e-12)
    # the empty-sphere property: no centre (or image) strictly inside a circumsphere
    c, r, v = space.tetrahedra()
    dc = c[:, None, :] - x[None, :, :]
    dc -= L * np.round(dc / L)
    nearest = np.sqrt((dc ** 2).sum(axis=2)).min(axis=1)
    assert np.all(nearest >= r * (1 - 1e-9))
    assert np.allclose(nearest, r, rtol=1e-9)  # and the four vertices lie on it
    assert v.sum() == pytest.approx(net.volume, rel=1e-9)


def test_random_bead_chains_follow_the_boolean_model_and_approach_ogston():
    # independent random straight chains: the fraction open to a sphere of radius r is
    # (1 - v_ex/V)^N_F, v_ex the union of the alpha spheres of radius R = r + D/2 about one
    # chain. Ogston's exp(-phi (1 + 2r/D)^2) is the same with v_ex = pi R^2 L (a cylinder of
    # length L = alpha D, phi = N_F pi D^2 L / (4V)): the bead chain's correction is the ratio
    # v_ex / (pi R^2 L), 2/3 at r = 0 (beads against a cylinder), 0.92 at r = D/2.
    alpha, nf, rho = 40, 150, 0.03
    net = yadefiber.FiberNetwork.random(nFibers=nf, alpha=alpha, density=rho, seed=7)
    space = pores.triangulate(net)
    phi = nf * math.pi / 4 * alpha / net.volume
    ratios = []
    for r in (0.0, 0.25, 0.5):
        f, err = pores.availableFraction(net, r, samples=100000, seed=11, space=space)
        vex = pores.chainExcludedVolume(alpha, r + 0.5)
        boolean = (1 - vex / net.volume) ** nf
        assert abs(f - boolean) < 4 * err + 2e-3, (r, f, boolean)
        measured = math.log(f) / math.log(pores.ogston(phi, r))
        correction = vex / (math.pi * (r + 0.5) ** 2 * alpha)
        assert measured == pytest.approx(correction, rel=0.1), (r, measured, correction)
        ratios.append(measured)
    assert ratios[0] < ratios[1] < ratios[2] < 1  # the bumps matter less for larger spheres


def test_the_excluded_volume_formula():
    # touching spheres (R = D/2) do not overlap: alpha bead volumes
    assert pores.chainExcludedVolume(10, 0.5) == pytest.approx(10 * math.pi / 6)
    # Monte Carlo of the union of 3 spheres of radius 0.8 on a line, 1 apart
    rng = np.random.default_rng(2)
    pts = rng.uniform([-0.8, -0.8, -0.8], [2.8, 0.8, 0.8], size=(400000, 3))
    inside = np.zeros(len(pts), bool)
    for k in range(3):
        inside |= ((pts - [k, 0, 0]) ** 2).sum(axis=1) < 0.64
    mc = inside.mean() * 3.6 * 1.6 * 1.6
    assert pores.chainExcludedVolume(3, 0.8) == pytest.approx(mc, rel=0.01)
    with pytest.raises(ValueError, match="invalid R"):
        pores.chainExcludedVolume(3, 1.2)


def test_bad_input_is_refused_by_name():
    net = yadefiber.FiberNetwork.random(nFibers=5, alpha=5, density=0.05, seed=1)
    net2 = net.copy()
    net2.cellSize = (net.cellSize[0], net.cellSize[1] * 1.1, net.cellSize[2])
    with pytest.raises(ValueError, match="needs a cube"):
        pores.poreSpace(net2)
    with pytest.raises(ValueError, match="invalid samples"):
        pores.poreSpace(net, samples=0)
    with pytest.raises(ValueError, match="invalid r"):
        pores.availableFraction(net, -1.0)
    with pytest.raises(TypeError, match="FiberNetwork"):
        pores.poreSpace("net")


def test_the_observer_reports_the_distribution_of_the_empty_spheres():
    net = yadefiber.FiberNetwork.random(40, 10, 0.1, seed=5)
    got = pores.observer(samples=4000, seed=2)(net, {})
    p = pores.poreSpace(net, samples=4000, seed=2)
    ins = np.sort(p["inscribed"])
    # (two triangulations of the same points: radii equal to round-off)
    assert got["largest_pore"] == pytest.approx(ins[-1], rel=1e-12)
    assert got["mean_inscribed"] == pytest.approx(ins.mean(), rel=1e-12)
    for key, q in (("pore_p10", 0.1), ("pore_median", 0.5), ("pore_p90", 0.9)):
        # the quantile by number: that fraction of the spheres is no larger (to one sphere)
        v, n = got[key], len(ins)
        assert np.mean(ins <= v * (1 + 1e-12)) >= q - 1 / n and np.mean(ins < v * (1 - 1e-12)) <= q + 1 / n, key
    assert got["mean_pore_size"] == pytest.approx(p["poreSizes"].mean(), rel=1e-12)
