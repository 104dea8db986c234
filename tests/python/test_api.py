"""Python API of yadefiber: doc strings, naming, keyword constructors, numpy views, energies, stress, errors.

Runs in /usr/bin/python3 and inside yade (run_in_yade.py); tests that depend on which of the two
(numpy vs YADE's Vector3/Matrix3 returned) say so. Expected values come from the analytic stretch law,
finite differences and independently built networks, never from printed output.
"""
import inspect
import math
import pkgutil
import re
import subprocess
import sys

import numpy as np
import pytest

import yadefiber
from conftest import INSIDE_YADE

PYTHON = "/usr/bin/python3"


# ---- helpers --------------------------------------------------------------------------------------
def straight(nNodes, D=1.0, x0=0.0, y=0.0, z=0.0):
    """Positions of a straight fiber along x with rest spacing D."""
    return np.array([[x0 + k * D, y, z] for k in range(nNodes)], dtype=float)


def chain(nNodes=3, L=20.0, **kw):
    """One straight fiber of nNodes in a cubic cell of edge L (energy exactly 0)."""
    return yadefiber.FiberNetwork(straight(nNodes, kw.get("D", 1.0)), [0, nNodes], cellSize=(L, L, L), **kw)


def crossing(gap=0.8):
    """Two 5-node fibers crossing at right angles, centre distance `gap` (< D: Hertz overlap)."""
    a = straight(5, x0=-2.0)
    b = np.array([[0.0, -2.0 + k, gap] for k in range(5)])
    return yadefiber.FiberNetwork(np.vstack([a, b]), [0, 5, 10], cellSize=(12.0, 12.0, 12.0))


def asArray(m):
    """numpy array of a returned Vector3/Matrix3 (YADE) or numpy array (plain python)."""
    try:
        return np.array(m, dtype=float)
    except (TypeError, ValueError):
        return np.array([[m[i, j] for j in range(3)] for i in range(3)], dtype=float)


def mat(m):
    a = asArray(m)
    if a.shape == (3, 3):
        return a
    return np.array([[m[i, j] for j in range(3)] for i in range(3)], dtype=float)


# ---- documentation and naming --------------------------------------------------------------------
_BOOST_SIGNATURE = re.compile(r"^\s*\w+\(.*\)\s*(->\s*\S+\s*)?:\s*$")


def docText(obj):
    """The doc string without Boost.Python's generated signature lines ('name( (T)arg1) -> R :')."""
    doc = getattr(obj, "__doc__", None) or ""
    return "\n".join(l for l in doc.splitlines() if not _BOOST_SIGNATURE.match(l)).strip()


def publicModules():
    """yadefiber and every public submodule of the package (yadeview, and whatever others add)."""
    mods = [yadefiber]
    for info in pkgutil.iter_modules(yadefiber.__path__):
        if not info.name.startswith("_"):
            mods.append(__import__("yadefiber." + info.name, fromlist=["_"]))
    return mods


def publicItems():
    """(qualified name, object) of every public class, function, method and property of the package."""
    seen = set()
    for mod in publicModules():
        yield mod.__name__, mod
        names = getattr(mod, "__all__", None) or [n for n in vars(mod) if not n.startswith("_")]
        for name in names:
            obj = getattr(mod, name)
            if inspect.ismodule(obj) or name == "__version__" or id(obj) in seen:
                continue
            if not (inspect.isclass(obj) or callable(obj)):
                continue
            if getattr(obj, "__module__", "").split(".")[0] not in ("yadefiber", "Boost", "_yadefiber") and \
                    not str(type(obj)).startswith("<class 'Boost.Python"):
                continue  # re-exported from elsewhere (numpy, math, ...)
            seen.add(id(obj))
            yield "%s.%s" % (mod.__name__, name), obj
            if inspect.isclass(obj):
                for attr, raw in vars(obj).items():
                    if attr.startswith("_") and attr != "__init__":
                        continue
                    member = getattr(obj, attr) if not isinstance(raw, property) else raw
                    yield "%s.%s.%s" % (mod.__name__, name, attr), member


def test_every_public_item_has_a_doc_string():
    items = list(publicItems())
    names = {name for name, _ in items}
    assert len(items) > 60  # the walk really visited the classes' members
    assert {"yadefiber.FiberNetwork.pos", "yadefiber.FiberNetwork.random", "yadefiber.RelaxResult.steps",
            "yadefiber.FireIntegrator.__init__", "yadefiber.yadeview.mirror", "yadefiber.InstabilityError"} <= names
    missing = [name for name, obj in items if len(docText(obj)) < 8]
    assert missing == [], "missing or empty __doc__: %s" % missing


def test_doc_walk_detects_a_missing_doc():
    """The walker must see Boost.Python methods whose only doc is the generated signature."""
    assert docText(yadefiber.FiberNetwork.energy).startswith("energy() -> dict")
    sig = "\nenergy( (FiberNetwork)arg1) -> dict :\n"
    assert docText(type("X", (), {"__doc__": sig})) == ""


_PHYSICS_SYMBOLS = {"D", "KS", "KB", "KI", "KX"}  # the paper's symbols (and the cross-links' KX), kept as written


def test_names_are_lower_camel_case():
    bad = []
    for name, obj in publicItems():
        last = name.rsplit(".", 1)[-1]
        if last == "__init__" or last in _PHYSICS_SYMBOLS or inspect.ismodule(obj):
            continue
        pattern = r"^[A-Z][A-Za-z0-9]*$" if inspect.isclass(obj) else r"^[a-z][A-Za-z0-9]*$"
        if not re.match(pattern, last):
            bad.append(name)
    assert bad == []


def test_import_does_not_import_yade_and_yadeview_needs_a_session():
    code = ("import sys, yadefiber\n"
            "assert 'yade' not in sys.modules, 'import yadefiber imported yade'\n"
            "from yadefiber import yadeview\n"
            "assert 'yade' not in sys.modules, 'import yadeview imported yade'\n"
            "net = yadefiber.FiberNetwork.random(2, 4, 0.01, seed=0)\n"
            "for f in (lambda: yadeview.mirror(net), lambda: yadeview.attach(net, yadefiber.FireIntegrator()),\n"
            "          lambda: yadeview.addPlotData(net), lambda: yadeview.bodyIds(net)):\n"
            "    try:\n"
            "        f()\n"
            "    except RuntimeError as e:\n"
            "        assert 'yade session' in str(e), str(e)\n"
            "    else:\n"
            "        raise AssertionError('no error without yade')\n"
            "print('ok')\n")
    out = subprocess.run([PYTHON, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


# ---- keyword constructors ------------------------------------------------------------------------
@pytest.mark.parametrize("cls, kw", [
    (yadefiber.QuenchedVerletIntegrator, dict(dtFactor=0.1, tolerance=1e-7, quench=False, residualNorm="rms",
                                              quenchRule="component")),
    (yadefiber.FireIntegrator, dict(dtFactor=0.05, dmax=0.05, tolerance=1e-3, nDelay=5, residualNorm="rms")),
])
def test_keyword_constructors_set_attributes(cls, kw):
    obj = cls(**kw)
    for k, v in kw.items():
        assert getattr(obj, k) == v


def test_keyword_constructor_rejects_unknown_and_bad_values():
    with pytest.raises(TypeError, match="tolerence"):
        yadefiber.FireIntegrator(tolerence=1e-6)
    with pytest.raises(ValueError, match="dtFactor"):
        yadefiber.QuenchedVerletIntegrator(dtFactor=-1.0)
    with pytest.raises(ValueError, match="residualNorm"):
        yadefiber.FireIntegrator(residualNorm="l1")


def test_network_keyword_constructor():
    net = yadefiber.FiberNetwork(pos=straight(4, D=2.0), fiberOffsets=[0, 4], cellSize=(30, 31, 32), D=2.0, KS=3.0,
                                 KB=0.5, KI=7.0, mass=2.5)
    assert (net.D, net.KS, net.KB, net.KI, net.mass) == (2.0, 3.0, 0.5, 7.0, 2.5)
    assert net.numNodes == 4 and net.numFibers == 1
    np.testing.assert_allclose(asArray(net.cellSize), [30, 31, 32])
    assert net.volume == pytest.approx(30 * 31 * 32)


# ---- positions, velocities, forces ---------------------------------------------------------------
def test_pos_vel_forces_are_n3_float64_arrays():
    net = yadefiber.FiberNetwork.random(3, 5, 0.05, seed=4)
    for a in (net.pos, net.vel, net.forces()):
        assert isinstance(a, np.ndarray) and a.dtype == np.float64 and a.shape == (15, 3)


def test_in_place_pos_edit_changes_energy_and_forces():
    """Node 2 of a straight 3-node chain pulled by dx: stretch energy KS/2 (dx/D)^2, force -KS dx/D^2."""
    net = chain(3, KS=4.0)
    assert net.energy()["total"] == pytest.approx(0.0, abs=1e-14)
    dx = 0.1
    net.pos[2, 0] += dx  # in place on the view
    e = net.energy()
    assert e["stretch"] == pytest.approx(0.5 * 4.0 * dx**2, rel=1e-12)
    assert e["bend"] == pytest.approx(0.0, abs=1e-14)
    f = net.forces()
    np.testing.assert_allclose(f[2], [-4.0 * dx, 0, 0], atol=1e-12)
    np.testing.assert_allclose(f[1], [4.0 * dx, 0, 0], atol=1e-12)
    np.testing.assert_allclose(f[0], 0.0, atol=1e-12)


def test_pos_assignment_and_view_stays_valid():
    net = chain(3)
    view = net.pos
    new = straight(3, D=1.2)
    net.pos = new
    np.testing.assert_array_equal(net.pos, new)
    np.testing.assert_array_equal(view, new)  # assignment copies into the same memory
    assert net.energy()["stretch"] == pytest.approx(2 * 0.5 * 0.2**2, rel=1e-12)
    net.vel = np.ones((3, 3))
    assert net.kineticEnergy() == pytest.approx(0.5 * 1.0 * 9)


@pytest.mark.parametrize("value, match", [
    (np.zeros((2, 3)), r"pos.*\(3, 3\)"),
    (np.zeros((3, 2)), r"pos.*shape"),
    ([[0, 0, float("nan")]] * 3, r"pos.*finite"),
    ("abc", r"pos"),
])
def test_pos_assignment_rejects_bad_arrays(value, match):
    net = chain(3)
    before = net.pos.copy()
    with pytest.raises(ValueError, match=match):
        net.pos = value
    np.testing.assert_array_equal(net.pos, before)


def test_forces_equal_minus_gradient_of_energy():
    net = crossing(0.8)
    net.pos[3, 1] += 0.07
    net.pos[7, 2] -= 0.05  # bend and stretch too
    f = net.forces()
    h = 1e-6
    for i, k in [(2, 2), (3, 1), (7, 0), (7, 2), (6, 2)]:
        x0 = net.pos[i, k]
        net.pos[i, k] = x0 + h
        ep = net.energy()["total"]
        net.pos[i, k] = x0 - h
        em = net.energy()["total"]
        net.pos[i, k] = x0
        assert f[i, k] == pytest.approx(-(ep - em) / (2 * h), rel=1e-5, abs=1e-8)


# ---- fibers, energies, stress --------------------------------------------------------------------
def test_fiber_offsets_give_node_ranges():
    net = yadefiber.FiberNetwork.random(4, 6, 0.05, seed=3)
    np.testing.assert_array_equal(net.fiberOffsets, np.arange(0, 25, 6))
    for f in range(4):
        for i in range(net.fiberOffsets[f], net.fiberOffsets[f + 1]):
            assert net.fiberOf(i) == f
        seg = net.pos[net.fiberOffsets[f]:net.fiberOffsets[f + 1]]
        np.testing.assert_allclose(np.linalg.norm(np.diff(seg, axis=0), axis=1), net.D, rtol=1e-12)
    uneven = yadefiber.FiberNetwork(np.vstack([straight(3), straight(5, y=4)]), [0, 3, 8], cellSize=(15, 15, 15))
    np.testing.assert_array_equal(uneven.fiberOffsets, [0, 3, 8])
    np.testing.assert_allclose(asArray(uneven.fiberCentre(1)), [2, 4, 0])


def test_energy_terms_sum_and_match_fiber_energies():
    net = crossing(0.8)
    net.pos[3, 1] += 0.1
    e = net.energy()
    assert set(e) == {"stretch", "bend", "contact", "crosslink", "total"}
    assert min(e["stretch"], e["bend"], e["contact"]) > 0 and e["crosslink"] == 0  # (no cross-link)
    assert e["total"] == pytest.approx(e["stretch"] + e["bend"] + e["contact"], rel=1e-14)
    per = net.fiberEnergies()
    assert per.shape == (2, 4)
    np.testing.assert_allclose(per.sum(axis=0), [e["stretch"], e["bend"], e["contact"], 0], rtol=1e-12)
    # the crossing pair only: centre nodes 2 and 7 at distance 0.8, Hertz KI/2 (1 - r/D)^(5/2)
    flat = crossing(0.8)
    assert flat.energy()["contact"] == pytest.approx(0.5 * 0.2**2.5, rel=1e-12)


def test_stress_is_minus_virial_over_volume_and_pressure_is_minus_dEdV():
    net = crossing(0.85)
    net.pos[3, 1] += 0.05
    s, w = mat(net.stress()), mat(net.virial())
    assert s.shape == (3, 3)
    np.testing.assert_allclose(s, -w / net.volume, rtol=1e-12, atol=1e-15)
    assert net.pressure() == pytest.approx(-np.trace(s) / 3, rel=1e-12)
    # P = -dE/dV under an affine map of every node, by central differences in the scale factor
    eps = 1e-5
    plus, minus = net.copy(), net.copy()
    plus.scaleCell(1 + eps, mode="nodes")
    minus.scaleCell(1 - eps, mode="nodes")
    dE = plus.energy()["total"] - minus.energy()["total"]
    dV = plus.volume - minus.volume
    assert net.pressure() == pytest.approx(-dE / dV, rel=1e-5)


def test_copy_is_independent():
    net = crossing(0.8)
    c = net.copy()
    c.pos[0, 0] += 0.3
    assert net.pos[0, 0] == -2.0
    assert c.energy()["total"] != net.energy()["total"]


def test_sort_fibers_renumbers_in_place_keeping_views_and_physics():
    # two fibers far apart listed right-to-left: sorting puts the one at small x first
    right = straight(4, x0=12.0, y=2.0, z=2.0)
    left = straight(3, x0=1.0, y=2.0, z=2.0)
    net = yadefiber.FiberNetwork(pos=np.vstack([right, left]), fiberOffsets=[0, 4, 7], cellSize=(20, 20, 20))
    net.fixedNodes = [5]
    net.vel[:] = np.arange(21, dtype=float).reshape(7, 3)
    view = net.pos
    energy = net.energy()
    order = net.sortFibers()
    assert order == [1, 0]
    assert list(net.fiberOffsets) == [0, 3, 7]
    np.testing.assert_array_equal(view, np.vstack([left, right]))  # the old view sees the new order
    expected = np.arange(12, 21, dtype=float).reshape(3, 3)
    expected[1] = 0.0  # old node 5, fixed: energy() zeroed its velocity
    np.testing.assert_array_equal(net.vel[:3], expected)
    assert list(net.fixedNodes) == [1]
    assert net.energy() == pytest.approx(energy, rel=1e-12, abs=1e-15)


@pytest.mark.skipif(INSIDE_YADE, reason="plain python3 returns numpy; inside yade see test_yade_interop")
def test_cell_takes_sequences_and_returns_numpy_in_plain_python():
    h = [[10.0, 1.0, 0.0], [0.0, 11.0, 0.0], [0.0, 0.0, 12.0]]
    net = yadefiber.FiberNetwork(straight(3), [0, 3], hSize=h)
    assert isinstance(net.hSize, np.ndarray) and net.hSize.shape == (3, 3)
    np.testing.assert_array_equal(net.hSize, h)
    net.hSize = np.diag([13.0, 14.0, 15.0])
    np.testing.assert_array_equal(net.cellSize, [13, 14, 15])
    net.cellSize = (16, 17, 18)
    assert isinstance(net.cellSize, np.ndarray)
    np.testing.assert_array_equal(net.hSize, np.diag([16.0, 17.0, 18.0]))
    assert isinstance(net.stress(), np.ndarray) and net.stress().shape == (3, 3)


# ---- bad input -----------------------------------------------------------------------------------
@pytest.mark.parametrize("make, exc, match", [
    (lambda: yadefiber.FiberNetwork(straight(3), [0, 3], cellSize=(9, 9, 9), D=-1), ValueError, r"\bD\b"),
    (lambda: yadefiber.FiberNetwork(straight(3), [0, 3], cellSize=(9, 9, 9), KB=-2), ValueError, "KB"),
    (lambda: yadefiber.FiberNetwork(straight(3), [0, 3]), ValueError, "hSize"),
    (lambda: yadefiber.FiberNetwork(straight(3), [0, 3], cellSize=(9, -9, 9)), ValueError, "cellSize"),
    (lambda: yadefiber.FiberNetwork.random(3, 1, 0.1), ValueError, "alpha"),
    (lambda: yadefiber.FiberNetwork.random(0, 5, 0.1), ValueError, "nFibers"),
    (lambda: chain(3).scaleCell(1.1, mode="bogus"), ValueError, "mode"),
    (lambda: chain(3).scaleCell(-1.0), ValueError, "factor"),
    (lambda: yadefiber.FireIntegrator().run(chain(3), -5), ValueError, "maxSteps"),
    (lambda: yadefiber.setNumThreads(0), ValueError, "numThreads"),
    (lambda: setattr(chain(3), "mass", 0.0), ValueError, "mass"),
])
def test_bad_input_raises_naming_the_parameter(make, exc, match):
    with pytest.raises(exc, match=match):
        make()


def test_relax_result_reports_the_scratch_of_the_call():
    """scratchBytes, the most scratch a call held at once: one thread, a fixed-budget quenched
    Verlet holds a second position buffer (24 bytes per node); with a tolerance (separate
    passes, in place) it holds none, unless the call builds the neighbour list, whose bins
    (every node once: its index and x, y, z, 28 bytes) are held for the call only; two threads
    in split runs hold private position copies (two per thread: at least 48 bytes per node)."""
    before = yadefiber.numThreads()
    try:
        yadefiber.setNumThreads(1)
        net = yadefiber.FiberNetwork.random(150, 20, 0.2, seed=3)
        yadefiber.FireIntegrator().run(net, 300)  # (the list then lasts a step)
        net.vel[:] = 0
        n = len(net.pos)
        fresh = net.copy()
        assert fresh.numNeighborBuilds == 0  # (a copy has no list: its first call builds it)
        built = yadefiber.QuenchedVerletIntegrator(tolerance=1e-300).run(fresh, 1)
        assert fresh.numNeighborBuilds == 1
        assert built.scratchBytes >= 28 * n
        builds = net.numNeighborBuilds
        tol = yadefiber.QuenchedVerletIntegrator(tolerance=1e-300).run(net, 1)
        fixed = yadefiber.QuenchedVerletIntegrator().run(net, 1)
        assert net.numNeighborBuilds == builds, "a list build in the call: the next figures are not tested"
        assert 24 * n <= fixed.scratchBytes < 26 * n
        assert tol.scratchBytes < n
        yadefiber.setNumThreads(2)
        split = yadefiber.QuenchedVerletIntegrator().run(net.copy(), 20)
        assert split.scratchBytes >= 48 * n
    finally:
        yadefiber.setNumThreads(before)


def test_run_returns_relax_result_and_relaxes():
    net = crossing(0.7)
    e0 = net.energy()["total"]
    r = yadefiber.FireIntegrator(tolerance=1e-6).run(net, 20000)
    assert isinstance(r, yadefiber.RelaxResult)
    assert r.converged and 0 < r.steps <= 20000 and r.residual <= 1e-6 and r.wallTime >= 0
    assert net.energy()["total"] < 1e-3 * e0
    assert np.max(np.abs(net.forces())) * net.D / net.KB <= 1e-6 * (1 + 1e-9)
