"""Polydisperse networks (yadefiber.polydisperse, FiberNetwork.random with a distribution)."""
import math

import numpy as np
import pytest

import yadefiber
from yadefiber import polydisperse as P


def test_the_density_sums_each_fibers_capped_cylinder():
    net = yadefiber.FiberNetwork.random(nFibers=300, alpha=[(20, 1), (50, 1)], density=0.08, seed=3)
    a = P.aspectRatios(net)
    assert set(a) == {20, 50}
    expected = math.pi * (3 * a - 1).sum() / 12.0 / net.volume
    assert net.density == pytest.approx(expected, rel=1e-12)
    assert net.density == pytest.approx(0.08, rel=1e-12)
    avg = P.averages(net)
    assert avg["number"] == pytest.approx(a.mean())
    assert avg["length_weighted"] == pytest.approx((a ** 2).sum() / a.sum())


@pytest.mark.parametrize("spec", [[(10, 1), (20, 2), (40, 1)], {"name": "uniform", "min": 5, "max": 14}])
def test_the_length_histogram_follows_the_requested_distribution(spec):
    # chi-square goodness of fit of 4000 fibers' lengths; the critical value at the 0.1 %
    # level (Wilson-Hilferty) is not exceeded for this seed, and a wrong distribution exceeds it
    net = yadefiber.FiberNetwork.random(nFibers=4000, alpha=spec, density=0.02, seed=5)
    values, probs = P.LengthDistribution(spec).pmf()
    counts = np.array([(P.aspectRatios(net) == v).sum() for v in values])
    assert counts.sum() == 4000
    expected = probs * 4000
    chi2 = ((counts - expected) ** 2 / expected).sum()
    k = len(values) - 1
    z = 3.090  # one-sided 0.1 %
    critical = k * (1 - 2 / (9 * k) + z * math.sqrt(2 / (9 * k))) ** 3
    assert chi2 < critical, (chi2, critical)
    # the same counts against a distribution shifted by one class fail the test
    wrong = np.roll(probs, 1) * 4000
    assert ((counts - wrong) ** 2 / wrong).sum() > critical or np.allclose(np.roll(probs, 1), probs)


def test_a_lognormal_distribution_is_truncated_and_seeded():
    spec = {"name": "lognormal", "median": 20, "sigma": 0.4, "min": 5, "max": 60}
    a = P.aspectRatios(yadefiber.FiberNetwork.random(nFibers=2000, alpha=spec, density=0.02, seed=2))
    b = P.aspectRatios(yadefiber.FiberNetwork.random(nFibers=2000, alpha=spec, density=0.02, seed=2))
    assert np.array_equal(a, b) and a.min() >= 5 and a.max() <= 60
    assert np.median(a) == pytest.approx(20, abs=1.5)
    assert np.std(np.log(a)) == pytest.approx(0.4, abs=0.04)


def bruteEnergyAndContacts(net, dEff):
    """Energies and the contact count by an all-pairs numpy sum with the minimum image (an
    oracle independent of the core's lists and passes)."""
    x = np.asarray(net.pos)
    off = np.asarray(net.fiberOffsets)
    L = np.array([float(net.cellSize[k]) for k in range(3)])
    D, KS, KB, KI = net.D, net.KS, net.KB, net.KI
    fib = np.repeat(np.arange(len(off) - 1), np.diff(off))
    es = eb = 0.0
    for f in range(len(off) - 1):
        p = x[off[f]:off[f + 1]]
        b = np.diff(p, axis=0)
        r = np.linalg.norm(b, axis=1)
        es += (KS / 2 * (1 - r / D) ** 2).sum()
        u, v = -b[:-1], b[1:]
        cos = (u * v).sum(axis=1) / (np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1))
        theta = np.arccos(np.clip(cos, -1, 1))
        eb += (KB / 2 * (theta - math.pi) ** 2).sum()
    d = x[:, None, :] - x[None, :, :]
    d -= L * np.round(d / L)
    r = np.sqrt((d ** 2).sum(axis=2))
    i, j = np.triu_indices(len(x), 1)
    bonded = (fib[i] == fib[j]) & (j - i == 1)
    rij = r[i, j]
    touch = (~bonded) & (rij < D)
    ec = (KI / 2 * (1 - rij[touch] / D) ** 2.5).sum()
    # contacts: pairs closer than dEff, adjacent pairs of the same two fibers merged
    close = [(a, b) for a, b in zip(i[(~bonded) & (rij < dEff)], j[(~bonded) & (rij < dEff)])]
    parent = list(range(len(close)))

    def find(k):
        while parent[k] != k:
            parent[k] = parent[parent[k]]
            k = parent[k]
        return k
    for m in range(len(close)):
        for n in range(m):
            (a, b), (c, e) = close[m], close[n]
            if fib[a] == fib[c] and fib[b] == fib[e] and abs(a - c) <= 1 and abs(b - e) <= 1:
                parent[find(m)] = find(n)
    return es, eb, ec, len({find(k) for k in range(len(close))})


def test_contacts_and_energies_of_a_mixed_network_against_brute_force():
    net = yadefiber.FiberNetwork.random(nFibers=30, alpha=[(4, 1), (9, 1), (15, 1)], density=0.25, seed=9)
    yadefiber.FireIntegrator(tolerance=1e-3).run(net, 300)  # bent fibers, some contacts left
    es, eb, ec, nc = bruteEnergyAndContacts(net, 0.996 * net.D)
    e = net.energy()
    assert e["stretch"] == pytest.approx(es, rel=1e-10, abs=1e-14)
    assert e["bend"] == pytest.approx(eb, rel=1e-8, abs=1e-14)
    assert e["contact"] == pytest.approx(ec, rel=1e-10, abs=1e-14)
    assert ec > 0 and nc > 0
    assert net.contacts()["numContacts"] == nc


@pytest.mark.parametrize("spec,match", [([], "at least one"), ([(1, 1)], "alpha"), ([(10, -1)], "weight"),
                                        ({"name": "pareto"}, "name"), ({"name": "uniform", "min": 9, "max": 3}, "max"),
                                        ("20", "alpha"), ([(10,)], "pair")])
def test_bad_distributions_are_refused_by_name(spec, match):
    with pytest.raises(ValueError, match=match):
        yadefiber.FiberNetwork.random(nFibers=10, alpha=spec, density=0.1, seed=1)


@pytest.mark.parametrize("spec", [[], [(10, -1)], {"name": "pareto"}, {"name": "uniform", "min": 9, "max": 3},
                                  {"name": "lognormal", "median": -1, "sigma": 1}, [(10,)]])
def test_the_message_names_the_parameter_the_caller_gave(spec):
    """FiberNetwork.random's parameter is alpha, polydisperse.random's lengths."""
    with pytest.raises(ValueError, match=r"^invalid alpha\b"):
        yadefiber.FiberNetwork.random(nFibers=10, alpha=spec, density=0.1, seed=1)
    with pytest.raises(ValueError, match=r"^invalid lengths\b"):
        P.random(nFibers=10, lengths=spec, density=0.1, seed=1)


def test_overlap_free_start_is_for_monodisperse_networks_only():
    with pytest.raises(ValueError, match="overlap"):
        yadefiber.FiberNetwork.random(nFibers=10, alpha=[(5, 1), (8, 1)], density=0.1, seed=1, overlap=False)
