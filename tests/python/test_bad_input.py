"""Bad input through the Python API: every row must raise a clear Python exception (ValueError
for bad values, TypeError for wrong types) whose message names the parameter and, where
sensible, the value; never a crash, a hang or a silent NaN. Runs in /usr/bin/python3 and
inside yade (tests/python/run_in_yade.py)."""
import math

import numpy as np
import pytest

import yadefiber as yf

NAN, INF = float("nan"), float("inf")


def small():
    """4 fibers x 5 nodes, cube edge ~9.7 D (rho = 0.05)."""
    return yf.FiberNetwork.random(4, 5, 0.05, seed=3)


def straight(**kw):
    pos = np.array([[1.0 + k, 2.0, 3.0] for k in range(4)])
    args = dict(cellSize=(10, 10, 10))
    args.update(kw)
    return yf.FiberNetwork(pos, [0, 4], **args)


def build(pos, off, **kw):
    kw.setdefault("cellSize", (10, 10, 10))
    return yf.FiberNetwork(np.asarray(pos, dtype=float), off, **kw)


POS4 = [[1.0 + k, 2.0, 3.0] for k in range(4)]


def setattr_(name, value):
    return lambda net: setattr(net, name, value)


def set_pos_nan_in_place_then(method):
    def f(net):
        net.pos[3, 1] = NAN
        return getattr(net, method)()
    return f


def set_vel_nan_in_place_then_run(net):
    net.vel[2, 0] = INF
    return yf.QuenchedVerletIntegrator().run(net, 10)


def rows():
    """(id, action on a fresh small network, exception type, substrings of the message)."""
    V, T = ValueError, TypeError
    qv, fire = yf.QuenchedVerletIntegrator, yf.FireIntegrator
    r = [
        # --- constructor: model parameters
        ("D=0", lambda n: straight(D=0), V, ["D", "0", "> 0"]),
        ("D<0", lambda n: straight(D=-1.5), V, ["D", "-1.5"]),
        ("D=nan", lambda n: straight(D=NAN), V, ["D", "nan"]),
        ("KS<0", lambda n: straight(KS=-1), V, ["KS", "-1", ">= 0"]),
        ("KB=inf", lambda n: straight(KB=INF), V, ["KB", "inf", "finite"]),
        ("KI=nan", lambda n: straight(KI=NAN), V, ["KI", "nan"]),
        ("mass=0", lambda n: straight(mass=0), V, ["mass", "0"]),
        ("all K zero", lambda n: straight(KS=0, KB=0, KI=0), V, ["KS", "KB", "KI"]),
        ("D wrong type", lambda n: straight(D="one"), T, ["D"]),
        # --- constructor: arrays and topology
        ("pos shape", lambda n: build(np.zeros((5, 2)), [0, 5]), V, ["pos", "(5, 2)", "(n, 3)"]),
        ("pos 1-d", lambda n: build(np.zeros(6), [0, 2]), V, ["pos", "(6,)"]),
        ("pos nan", lambda n: build([[0, 0, 0], [1, NAN, 0]], [0, 2]), V, ["pos", "row 1", "finite"]),
        ("pos inf", lambda n: build([[INF, 0, 0], [1, 0, 0]], [0, 2]), V, ["pos", "row 0"]),
        ("pos strings", lambda n: yf.FiberNetwork([["a", "b", "c"]], [0, 1], cellSize=(9, 9, 9)), V, ["pos"]),
        ("offsets end", lambda n: build(POS4, [0, 3]), V, ["fiberOffsets", "4"]),
        ("offsets start", lambda n: build(POS4, [1, 4]), V, ["fiberOffsets", "start at 0"]),
        ("offsets decreasing", lambda n: build(POS4, [0, 3, 2, 4]), V, ["fiberOffsets", "increasing"]),
        ("offsets empty fiber", lambda n: build(POS4, [0, 2, 2, 4]), V, ["fiberOffsets", "0 nodes"]),
        ("offsets too short", lambda n: build(POS4, [4]), V, ["fiberOffsets", "at least 2"]),
        ("offsets float", lambda n: build(POS4, [0, 1.5, 4]), V, ["fiberOffsets", "integer"]),
        ("offsets not a list", lambda n: build(POS4, 4), T, ["fiberOffsets"]),
        # --- constructor: cell
        ("hSize and cellSize", lambda n: straight(hSize=np.eye(3) * 10), V, ["hSize", "cellSize", "exactly one"]),
        ("no cell", lambda n: yf.FiberNetwork(np.array(POS4), [0, 4]), V, ["hSize", "cellSize"]),
        ("hSize det<0", lambda n: build(POS4, [0, 4], cellSize=None, hSize=np.diag([10.0, 10, -10])), V,
         ["hSize", "determinant"]),
        ("hSize singular", lambda n: build(POS4, [0, 4], cellSize=None,
                                           hSize=[[10, 10, 0], [0, 0, 0], [0, 0, 10]]), V, ["hSize", "determinant"]),
        ("hSize 2x2", lambda n: build(POS4, [0, 4], cellSize=None, hSize=[[10, 0], [0, 10]]), V, ["hSize", "3x3"]),
        ("hSize nan", lambda n: build(POS4, [0, 4], cellSize=None, hSize=np.diag([10.0, NAN, 10])), V,
         ["hSize", "finite"]),
        ("cellSize<0", lambda n: straight(cellSize=(10, -3, 10)), V, ["cellSize[1]", "-3"]),
        ("cellSize 2 numbers", lambda n: straight(cellSize=(10, 10)), V, ["cellSize", "3 numbers"]),
        ("cell < 2D", lambda n: straight(cellSize=(10, 1.9, 10)), V, ["cell", "1.9", "minimum-image"]),
        ("sheared cell too thin", lambda n: build(POS4, [0, 4], cellSize=None,
                                                  hSize=[[10, 9.9, 0], [0, 1.5, 0], [0, 0, 10]]), V,
         ["cell", "width", "minimum-image"]),
        # --- FiberNetwork.random
        ("nFibers=0", lambda n: yf.FiberNetwork.random(0, 5, 0.1), V, ["nFibers", "0", ">= 1"]),
        ("nFibers float", lambda n: yf.FiberNetwork.random(2.5, 5, 0.1), V, ["nFibers", "2.5", "integer"]),
        ("alpha=1", lambda n: yf.FiberNetwork.random(5, 1, 0.1), V, ["alpha", "1", ">= 2"]),
        ("alpha float", lambda n: yf.FiberNetwork.random(5, 3.0, 0.1), V, ["alpha", "3.0", "integer"]),
        ("alpha bool", lambda n: yf.FiberNetwork.random(5, True, 0.1), V, ["alpha", "True"]),
        ("density=0", lambda n: yf.FiberNetwork.random(5, 5, 0.0), V, ["density", "0", "(0, 1)"]),
        ("density=1", lambda n: yf.FiberNetwork.random(5, 5, 1.0), V, ["density", "1", "(0, 1)"]),
        ("density nan", lambda n: yf.FiberNetwork.random(5, 5, NAN), V, ["density", "nan"]),
        ("density str", lambda n: yf.FiberNetwork.random(5, 5, "dense"), T, ["density", "str"]),
        ("density too small cell", lambda n: yf.FiberNetwork.random(1, 2, 0.5), V, ["density", "0.5", "2 D"]),
        ("seed<0", lambda n: yf.FiberNetwork.random(5, 5, 0.1, seed=-1), V, ["seed", "-1"]),
        ("random D<0", lambda n: yf.FiberNetwork.random(5, 5, 0.1, D=-1), V, ["D", "-1"]),
        # --- attributes of a network
        ("set D=0", setattr_("D", 0.0), V, ["D", "0"]),
        ("set D too big for cell", setattr_("D", 6.0), V, ["cell", "minimum-image"]),
        ("set KS nan", setattr_("KS", NAN), V, ["KS", "nan"]),
        ("set KI<0", setattr_("KI", -2.0), V, ["KI", "-2"]),
        ("set mass str", setattr_("mass", "heavy"), T, ["mass", "str"]),
        ("set skin<0", setattr_("skin", -0.1), V, ["skin", "-0.1", ">= 0"]),
        ("set skin nan", setattr_("skin", NAN), V, ["skin", "nan"]),
        ("set pos shape", lambda n: setattr(n, "pos", np.zeros((n.numNodes + 1, 3))), V, ["pos", "21", "20"]),
        ("set pos nan", lambda n: setattr(n, "pos", np.full((n.numNodes, 3), NAN)), V, ["pos", "finite"]),
        ("set vel shape", lambda n: setattr(n, "vel", np.zeros((3, 3))), V, ["vel", "(3, 3)", "(20, 3)"]),
        ("set vel inf", lambda n: setattr(n, "vel", np.full((n.numNodes, 3), INF)), V, ["vel", "finite"]),
        ("set cellSize small", setattr_("cellSize", (1.5, 20, 20)), V, ["cell", "1.5"]),
        ("set cellSize 0", setattr_("cellSize", (0, 20, 20)), V, ["cellSize[0]", "0"]),
        ("set hSize det<0", setattr_("hSize", np.diag([10.0, -10, 10])), V, ["hSize", "determinant"]),
        ("set hSize 2x2", setattr_("hSize", [[1, 0], [0, 1]]), V, ["hSize", "3x3"]),
        ("set fixedNodes out of range", setattr_("fixedNodes", [0, 20]), V, ["fixedNodes", "20", "[0, 20)"]),
        ("set fixedNodes negative", setattr_("fixedNodes", [-1]), V, ["fixedNodes", "-1"]),
        ("set fixedNodes str", setattr_("fixedNodes", ["a"]), V, ["fixedNodes", "integer"]),
        ("set fixedNodes int", setattr_("fixedNodes", 3), T, ["fixedNodes"]),
        ("externalForces node", setattr_("externalForces", [(99, (1, 0, 0))]), V, ["externalForces", "99"]),
        ("externalForces nan", setattr_("externalForces", [(1, (0, NAN, 0))]), V, ["externalForces[1]", "finite"]),
        ("externalForces shape", setattr_("externalForces", [(1, (0, 1))]), V, ["externalForces", "3 numbers"]),
        ("externalForces int", setattr_("externalForces", 7), T, ["externalForces"]),
        # --- methods of a network
        ("scaleCell 0", lambda n: n.scaleCell(0.0), V, ["factor", "0", "> 0"]),
        ("scaleCell<0", lambda n: n.scaleCell(-0.9), V, ["factor", "-0.9"]),
        ("scaleCell nan", lambda n: n.scaleCell(NAN), V, ["factor", "nan"]),
        ("scaleCell too small", lambda n: n.scaleCell(0.1), V, ["cell", "minimum-image"]),
        ("scaleCell mode", lambda n: n.scaleCell(0.99, mode="affine"), V, ["mode", "'affine'", "'fibers'"]),
        ("deformCell mode", lambda n: n.deformCell(np.eye(3) * 10, mode="Nodes"), V, ["mode", "'Nodes'"]),
        ("deformCell det<0", lambda n: n.deformCell(-np.eye(3) * 10, mode="none"), V, ["hSize", "determinant"]),
        ("contacts 0", lambda n: n.contacts(0.0), V, ["effectiveDiameter", "0", "(0, D]"]),
        ("contacts > D", lambda n: n.contacts(1.5), V, ["effectiveDiameter", "1.5", "(0, D]"]),
        ("contacts nan", lambda n: n.contacts(NAN), V, ["effectiveDiameter", "nan"]),
        ("contacts str", lambda n: n.contacts("big"), T, ["effectiveDiameter", "str"]),
        ("fiberCentre range", lambda n: n.fiberCentre(4), V, ["fiber", "4", "[0, 4)"]),
        ("fiberOf range", lambda n: n.fiberOf(20), V, ["node", "20", "[0, 20)"]),
        ("fiberOf negative", lambda n: n.fiberOf(-1), V, ["node", "-1"]),
        ("pos nan in place, energy", set_pos_nan_in_place_then("energy"), V, ["pos", "row 3", "finite"]),
        ("pos nan in place, forces", set_pos_nan_in_place_then("forces"), V, ["pos", "row 3"]),
        ("pos nan in place, stress", set_pos_nan_in_place_then("stress"), V, ["pos", "row 3"]),
        ("vel inf in place, run", set_vel_nan_in_place_then_run, V, ["vel", "row 2", "finite"]),
        # --- integrators
        ("qv dt<0", lambda n: qv(dt=-1e-3), V, ["dt", "-0.001", ">= 0"]),
        ("qv dt nan", lambda n: qv(dt=NAN), V, ["dt", "nan"]),
        ("qv dt str", lambda n: qv(dt="small"), T, ["dt", "str"]),
        ("qv dtFactor 0", lambda n: qv(dtFactor=0.0), V, ["dtFactor", "0", "> 0"]),
        ("qv dtFactor inf", lambda n: qv(dtFactor=INF), V, ["dtFactor", "inf"]),
        ("qv tolerance<0", lambda n: qv(tolerance=-1e-6), V, ["tolerance", "-1e-06", ">= 0"]),
        ("qv residualNorm", lambda n: qv(residualNorm="l2"), V, ["residualNorm", "'l2'", "'max'"]),
        ("qv quenchRule", lambda n: qv(quenchRule="edge"), V, ["quenchRule", "'edge'", "'node' or 'component'"]),
        ("qv unknown keyword", lambda n: qv(timestep=0.1), T, ["timestep", "dt"]),
        ("qv maxSteps<0", lambda n: qv().run(n, -1), V, ["maxSteps", "-1", ">= 0"]),
        ("qv maxSteps float", lambda n: qv().run(n, 10.5), V, ["maxSteps", "10.5", "integer"]),
        ("qv maxSteps bool", lambda n: qv().run(n, True), V, ["maxSteps", "True"]),
        ("qv maxSteps huge", lambda n: qv().run(n, 2 ** 70), V, ["maxSteps"]),
        ("fire tolerance 0", lambda n: fire(tolerance=0.0), V, ["tolerance", "0", "> 0"]),
        ("fire dt<0", lambda n: fire(dt=-0.1), V, ["dt", "-0.1"]),
        ("fire dtFactor nan", lambda n: fire(dtFactor=NAN), V, ["dtFactor", "nan"]),
        ("fire dmax 0", lambda n: fire(dmax=0.0), V, ["dmax", "0"]),
        ("fire dtMaxRatio<0", lambda n: fire(dtMaxRatio=-1.0), V, ["dtMaxRatio", "-1"]),
        ("fire dtMinRatio>dtMaxRatio", lambda n: fire(dtMinRatio=3.0).run(n, 5), V, ["dtMinRatio", "3", "dtMaxRatio"]),
        ("fire fDec=1", lambda n: fire(fDec=1.0), V, ["fDec", "1", "(0, 1)"]),
        ("fire fInc<1", lambda n: fire(fInc=0.5), V, ["fInc", "0.5", ">= 1"]),
        ("fire alphaStart>1", lambda n: fire(alphaStart=1.5), V, ["alphaStart", "1.5", "[0, 1]"]),
        ("fire fAlpha=0", lambda n: fire(fAlpha=0.0), V, ["fAlpha", "0", "(0, 1]"]),
        ("fire nDelay<0", lambda n: fire(nDelay=-1), V, ["nDelay", "-1", ">= 0"]),
        ("fire nDelay float", lambda n: fire(nDelay=2.5), V, ["nDelay", "2.5", "integer"]),
        ("fire maxSteps<0", lambda n: fire().run(n, -5), V, ["maxSteps", "-5"]),
        ("fire residualNorm", lambda n: fire(residualNorm="mean"), V, ["residualNorm", "'mean'"]),
        ("setNumThreads 0", lambda n: yf.setNumThreads(0), V, ["numThreads", "0", ">= 1"]),
    ]
    return r


ROWS = rows()


def test_table_is_large():
    assert len(ROWS) >= 30
    assert len({r[0] for r in ROWS}) == len(ROWS)


@pytest.mark.parametrize("action,exc,needles", [r[1:] for r in ROWS], ids=[r[0] for r in ROWS])
def test_bad_input(action, exc, needles):
    net = small()
    before = net.pos.copy()
    with pytest.raises(exc) as info:
        action(net)
    msg = str(info.value)
    for s in needles:
        assert s in msg, "message %r lacks %r" % (msg, s)
    assert type(info.value) is not yf.InstabilityError
    # the network is still usable: a rejected value changed nothing else
    if np.isfinite(net.pos).all() and np.isfinite(net.vel).all():
        assert math.isfinite(net.energy()["total"])
        assert np.array_equal(net.pos, before) or "in place" in msg


def test_rejected_setter_keeps_old_value():
    net = small()
    for name, bad in [("D", -1.0), ("KS", NAN), ("mass", 0.0), ("skin", -1.0)]:
        old = getattr(net, name)
        with pytest.raises(ValueError):
            setattr(net, name, bad)
        assert getattr(net, name) == old
    integ = yf.FireIntegrator(tolerance=1e-3)
    with pytest.raises(ValueError):
        integ.fDec = 2.0
    assert integ.fDec == 0.5
    with pytest.raises(ValueError):
        integ.tolerance = -1.0
    assert integ.tolerance == 1e-3


def test_numpy_integers_are_accepted():
    net = yf.FiberNetwork.random(np.int64(3), np.int32(4), np.float64(0.05), seed=np.int64(2))
    assert net.numNodes == 12
    assert yf.QuenchedVerletIntegrator().run(net, np.int64(3)).steps == 3
    assert net.fiberOf(np.int64(5)) == 1
    assert yf.FireIntegrator(nDelay=np.int64(7)).nDelay == 7


def test_dt_zero_means_derived():
    net = small()
    q = yf.QuenchedVerletIntegrator(dt=0.0)
    assert q.timeStep(net) == pytest.approx(math.sqrt(0.16 * net.mass * net.D ** 2 / max(net.KB, net.KS / 4, net.KI / 4)))
    assert yf.QuenchedVerletIntegrator(dt=0.01).timeStep(net) == 0.01


def test_attribute_and_method_type_errors_name_the_attribute():
    import yadefiber
    q = yadefiber.QuenchedVerletIntegrator()
    with pytest.raises(TypeError, match=r"invalid QuenchedVerletIntegrator.quench = 'x' of Python type str: must be a bool"):
        q.quench = "x"
    with pytest.raises(TypeError, match=r"invalid QuenchedVerletIntegrator.quench = 'x'"):
        yadefiber.QuenchedVerletIntegrator(quench="x")
    with pytest.raises(TypeError, match=r"invalid arguments to FireIntegrator.timeStep\(str\)"):
        yadefiber.FireIntegrator().timeStep("net")
    net = yadefiber.FiberNetwork.random(nFibers=3, alpha=3, density=0.01, seed=1)
    with pytest.raises(TypeError, match=r"invalid FiberNetwork.adaptiveSkin = 'x'"):
        net.adaptiveSkin = "x"
    assert q.quench is True  # a refused value leaves the attribute as it was
