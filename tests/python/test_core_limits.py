"""The core's limits on its input and its own resources (issue 28): a state that would give
silent garbage is refused by every entry point that reads it, the cell list's memory follows
the nodes and not the cell volume, oversized networks are refused up front, and wrong
arguments to FiberNetwork / FiberNetwork.random name the parameter. Runs in /usr/bin/python3
and inside yade (tests/python/run_in_yade.py)."""
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import yadefiber as yf

NAN, INF = float("nan"), float("inf")


def small():
    return yf.FiberNetwork.random(6, 5, 0.1, seed=2)


# every public entry point that reads the state, called once
READERS = {
    "energy": lambda n: n.energy(),
    "fiberEnergies": lambda n: n.fiberEnergies(),
    "forces": lambda n: n.forces(),
    "stress": lambda n: n.stress(),
    "virial": lambda n: n.virial(),
    "pressure": lambda n: n.pressure(),
    "kineticEnergy": lambda n: n.kineticEnergy(),
    "contacts": lambda n: n.contacts(),
    "maxStretchStrain": lambda n: n.maxStretchStrain(),
    "fiberCentre": lambda n: n.fiberCentre(1),
    "scaleCell": lambda n: n.scaleCell(0.99),
    "scaleCell_nodes": lambda n: n.scaleCell(0.99, "nodes"),
    "deformCell": lambda n: n.deformCell(np.diag(n.cellSize) * 1.01),
    "neighborPairs": lambda n: n.neighborPairs(),
    "updateNeighbors": lambda n: n.updateNeighbors(True),
    "sortFibers": lambda n: n.sortFibers(),
    "copy": lambda n: n.copy(),
    "checkState": lambda n: n.checkState(),
    "QuenchedVerlet.run": lambda n: yf.QuenchedVerletIntegrator().run(n, 3),
    "Fire.run": lambda n: yf.FireIntegrator().run(n, 3),
}


@pytest.mark.parametrize("reader", sorted(READERS))
@pytest.mark.parametrize("value", [NAN, INF, 1e155, -1e30])
def test_a_bad_position_written_through_the_view_is_refused_naming_the_node(reader, value):
    net = small()
    before = np.array(net.pos)
    net.pos[7, 1] = value  # node 7 is on fiber 1 (5 nodes per fiber)
    with pytest.raises(ValueError, match=r"pos.*row 7 \(fiber 1\)"):
        READERS[reader](net)
    # nothing spread: only the edited entry differs
    after = np.array(net.pos)
    after[7, 1] = before[7, 1]
    assert np.array_equal(after, before)


@pytest.mark.parametrize("reader", sorted(set(READERS) - {"fiberCentre"}))
def test_a_nan_velocity_written_through_the_view_is_refused_naming_the_node(reader):
    """(Also by the entry points that do not use velocities: the state is checked whole.)"""
    net = small()
    net.energy()  # (a fresh neighbour list: nothing rebuilds it, whose build would check positions)
    net.vel[12, 2] = NAN
    with pytest.raises(ValueError, match=r"vel.*row 12 \(fiber 2\)"):
        READERS[reader](net)


def test_fiber_centre_checks_the_nodes_it_reads():
    net = small()
    net.pos[7, 0] = NAN  # fiber 1
    assert np.all(np.isfinite(np.asarray(net.fiberCentre(0))))
    with pytest.raises(ValueError, match=r"row 7 \(fiber 1\)"):
        net.fiberCentre(1)


def test_the_bound_is_2_to_the_20_cell_images():
    net = small()
    L = float(net.cellSize[0])
    x0 = float(net.pos[0, 0])
    net.pos[0, 0] = x0 + 2.0 ** 20 * L * 0.999  # within: finite results
    e = net.energy()["total"]
    assert np.isfinite(e)
    net.pos[0, 0] = 2.0 ** 20 * L * 1.001
    with pytest.raises(ValueError, match=r"2\^20 = 1048576 cell images"):
        net.energy()
    with pytest.raises(ValueError, match=r"2\^20"):
        yf.FiberNetwork(np.array(net.pos), list(net.fiberOffsets), cellSize=net.cellSize)


def test_results_that_overflow_are_refused():
    net = small()
    net.vel[3] = [1e200, 0, 0]  # finite, but 1/2 m v^2 overflows
    with pytest.raises(ValueError, match="kinetic energy.*not finite"):
        net.kineticEnergy()
    net = small()
    net.KS = 1e308
    net.pos[1, 0] += 3.0  # a stretch of 3 D: KS/2 (3)^2 overflows
    for f in (net.energy, net.forces, net.pressure, net.stress, net.virial):
        with pytest.raises(ValueError, match="not finite"):
            f()


def test_a_cell_too_large_for_double_precision_is_refused():
    with pytest.raises(ValueError, match="hSize.*finite volume"):
        yf.FiberNetwork([[0, 0, 0], [1, 0, 0]], [0, 2], cellSize=[1e120, 1e120, 1e120])
    net = yf.FiberNetwork([[0, 0, 0], [1, 0, 0], [2, 0.2, 0]], [0, 3], cellSize=[1e100, 1e100, 1e100])
    assert np.allclose(np.asarray(net.cellSize), 1e100)
    assert np.isfinite(net.energy()["total"])


# --- memory: the cell list follows the nodes --------------------------------------------------

RSS_SCRIPT = textwrap.dedent("""
    import resource, sys
    import numpy as np
    import yadefiber as yf
    L = float(sys.argv[1])
    pos = np.array([[0, 0, 0], [1, 0, 0], [2, 0.1, 0], [0.5, 0.6, 0.3], [1.5, 0.6, 0.3]], dtype=float)
    net = yf.FiberNetwork(pos, [0, 3, 5], cellSize=[L, L, L])
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    e = net.energy()["total"]
    net.forces(); net.neighborPairs()
    after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(after - before, e)
""")


@pytest.mark.parametrize("edge", [1e3, 1e6, 1e30])
def test_a_few_nodes_in_a_huge_cell_take_kilobytes(edge):
    """5 nodes in a cube of edge `edge` D: the peak RSS grows by less than 4 MB during the first
    energy, forces and neighbour list (the cell list holds at most max(4096, 16 N) bins: 16 kB
    here; before, 1.8 GB at 1000 D)."""
    env = dict(os.environ)
    out = subprocess.run([sys.executable, "-c", RSS_SCRIPT, repr(edge)], capture_output=True, text=True, env=env,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    grown_kb, energy = out.stdout.split()
    assert int(grown_kb) < 4096, "peak RSS grew by %s kB" % grown_kb
    # nodes 0-1-2 and 3-4: the pairs (0, 3) at 0.67 D and (1, 3), (1, 4) at 0.81 D overlap
    assert float(energy) > 0


def brute_pairs(net, rc):
    pos = np.asarray(net.pos)
    h = np.asarray(net.hSize, dtype=float)
    hinv = np.linalg.inv(h)
    off = list(net.fiberOffsets)
    fib = np.searchsorted(off, np.arange(len(pos)), side="right") - 1
    pairs = set()
    for i in range(len(pos)):
        for j in range(i + 1, len(pos)):
            if fib[i] == fib[j] and j == i + 1:
                continue
            s = hinv @ (pos[j] - pos[i])
            d = h @ (s - np.round(s))
            if d @ d < rc * rc:
                pairs.add((i, j))
    return pairs


def brute_energy(net):
    """Eq. 1 by brute force (KS = KB = KI = 1, D = 1 defaults of small networks here)."""
    pos = np.asarray(net.pos)
    off = list(net.fiberOffsets)
    e = 0.0
    for f in range(len(off) - 1):
        for i in range(off[f], off[f + 1] - 1):
            r = np.linalg.norm(pos[i + 1] - pos[i])
            e += 0.5 * net.KS * (1 - r / net.D) ** 2
        for i in range(off[f] + 1, off[f + 1] - 1):
            a, b = pos[i - 1] - pos[i], pos[i + 1] - pos[i]
            c = np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1)
            e += 0.5 * net.KB * (np.arccos(c) - np.pi) ** 2
    for i, j in brute_pairs(net, net.D):
        h = np.asarray(net.hSize, dtype=float)
        s = np.linalg.solve(h, pos[j] - pos[i])
        r = np.linalg.norm(h @ (s - np.round(s)))
        e += 0.5 * net.KI * (1 - r / net.D) ** 2.5
    return e


@pytest.mark.parametrize("scale", [1.0, 30.0, 1e4])
def test_capped_bins_list_the_pairs_of_brute_force(scale):
    """A network in its own cell, and the same nodes in a cell `scale` times wider (without the
    cap, far more than 16 bins per node): the pairs of brute force and its energy."""
    base = yf.FiberNetwork.random(30, 6, 0.3, seed=4)
    pos = np.array(base.pos)
    h = np.asarray(base.hSize, dtype=float) * scale
    net = yf.FiberNetwork(pos, list(base.fiberOffsets), hSize=h.tolist())
    got = {tuple(p) for p in np.asarray(net.neighborPairs())}
    rl = net.D + net.listSkin
    assert got == brute_pairs(net, rl)
    assert np.isclose(net.energy()["total"], brute_energy(net), rtol=1e-12, atol=1e-14)


def test_a_dilute_random_network_is_placed_without_a_box_sized_grid():
    """overlap=False in a box of edge ~1100 D: the placement grid follows the nodes (before:
    1.3e9 bins)."""
    script = ("import resource, yadefiber as yf\n"
              "n = yf.FiberNetwork.random(nFibers=1, alpha=2, density=1e-9, overlap=False)\n"
              "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, n.cellSize[0])\n")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    rss_kb, edge = out.stdout.split()
    assert float(edge) > 1000
    assert int(rss_kb) < 400 * 1024


# --- sizes refused up front -------------------------------------------------------------------

def test_an_oversized_random_network_is_refused_naming_nFibers_and_the_memory():
    with pytest.raises(ValueError, match=r"nFibers = 1000000000000.*nodes.*GB"):
        yf.FiberNetwork.random(nFibers=10 ** 12, alpha=20, density=0.1)
    with pytest.raises(ValueError, match=r"nFibers.*need at least .* GB"):
        yf.FiberNetwork.random(nFibers=10 ** 8, alpha=40, density=0.1)  # 4e9 nodes: 484 GB
    with pytest.raises(ValueError, match=r"nFibers.*nodes"):
        yf.FiberNetwork.random(nFibers=2 ** 62, alpha=8, density=0.1)  # nFibers x alpha overflows 64 bits


# --- arguments named ---------------------------------------------------------------------------

POS = [[0, 0, 0], [1, 0, 0]]


@pytest.mark.parametrize("kw,pattern", [
    (dict(KS="1"), r"invalid KS of Python type str: must be a number"),
    (dict(D=None), r"invalid D of Python type NoneType"),
    (dict(mass=[1]), r"invalid mass of Python type list"),
    (dict(foo=1), r"unexpected keyword argument 'foo'.*FiberNetwork\(pos, fiberOffsets, hSize=None"),
    (dict(pos=POS), r"multiple values for argument 'pos'"),
])
def test_constructor_arguments_are_named(kw, pattern):
    with pytest.raises(TypeError, match=pattern):
        yf.FiberNetwork(POS, [0, 2], cellSize=[5, 5, 5], **kw)


def test_constructor_missing_or_extra_arguments_are_named():
    with pytest.raises(TypeError, match=r"missing the required argument 'fiberOffsets'"):
        yf.FiberNetwork(POS, cellSize=[5, 5, 5])
    with pytest.raises(TypeError, match=r"takes at most 9 arguments \(10 given\)"):
        yf.FiberNetwork(POS, [0, 2], None, [5, 5, 5], 1, 1, 1, 1, 1, 1)
    # positional and keyword forms and the defaults are those of before
    a = yf.FiberNetwork(POS, [0, 2], None, [5, 5, 5], 1.0, 2.0)
    b = yf.FiberNetwork(pos=POS, fiberOffsets=[0, 2], cellSize=[5, 5, 5], KS=2)
    assert a.KS == b.KS == 2 and a.KB == b.KB == 1 and a.mass == 1 and a.D == 1


@pytest.mark.parametrize("kw,exc,pattern", [
    (dict(KB="x"), TypeError, r"invalid KB of Python type str"),
    (dict(overlap="yes"), TypeError, r"invalid overlap of Python type str: must be True or False"),
    (dict(seed=1.5), ValueError, r"invalid seed = 1.5"),
    (dict(bar=2), TypeError, r"FiberNetwork.random\(\) got an unexpected keyword argument 'bar'"),
    (dict(density="0.1"), TypeError, r"invalid density of Python type str"),
])
def test_random_arguments_are_named(kw, exc, pattern):
    args = dict(nFibers=4, alpha=5, density=0.1)
    args.update(kw)
    with pytest.raises(exc, match=pattern):
        yf.FiberNetwork.random(**args)


def test_random_keeps_its_signature():
    a = yf.FiberNetwork.random(4, 5, 0.1, 3)
    b = yf.FiberNetwork.random(nFibers=4, alpha=5, density=0.1, seed=3, overlap=True)
    assert np.array_equal(np.asarray(a.pos), np.asarray(b.pos))
    c = yf.FiberNetwork.random(4, 5, 0.1, seed=3, overlap=np.bool_(False), KS=2)
    assert c.KS == 2 and c.energy()["contact"] == 0


@pytest.mark.parametrize("call,pattern", [
    (lambda n: n.scaleCell("2"), r"invalid factor of Python type str"),
    (lambda n: n.scaleCell(1.0, 3), r"invalid mode of Python type int"),
    (lambda n: n.deformCell(np.eye(3) * 20, mode=None), r"invalid mode of Python type NoneType"),
    (lambda n: n.fiberCentre(1.5), r"invalid fiber = 1.5"),
    (lambda n: n.updateNeighbors("no"), r"invalid force of Python type str"),
])
def test_method_arguments_are_named(call, pattern):
    with pytest.raises((TypeError, ValueError), match=pattern):
        call(small())
