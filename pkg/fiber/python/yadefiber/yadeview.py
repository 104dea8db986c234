"""YADE front end of yade-fiber: mirror a :class:`FiberNetwork` into ``O.bodies`` and drive it from ``O.engines``.

The fiber engine (:class:`yadefiber.FiberNetwork` with a :class:`yadefiber.QuenchedVerletIntegrator` or
:class:`yadefiber.FireIntegrator`) owns the nodes and their motion. This module only *shows* the network to
YADE, so that YADE's 3D view, :yref:`yade.export.VTKExporter`, :yref:`VTKRecorder`, ``O.save`` and
``yade.plot`` work on fiber networks:

* :func:`mirror` creates (first call) or updates (later calls) one :yref:`Sphere` body per node, radius
  ``D/2`` (length), centre at the node position (unwrapped, the same numbers as ``net.pos``), and sets
  ``O.periodic = True`` and ``O.cell.hSize = net.hSize``.
* :func:`attach` appends a :func:`yadefiber.engines.FiberRelaxer` to ``O.engines``: it advances the fiber
  relaxation by ``stepsPerIteration`` fiber steps per YADE iteration and refreshes the mirror, so that
  ``O.run(n, True)`` and the GUI's play button relax the network (engines for compression, the clock,
  ``O.cell`` as a control and ``O.save``/``O.load``: :mod:`yadefiber.engines`).
* :func:`addPlotData` records energy, pressure, stress and contacts per fiber with ``yade.plot.addData``;
  :func:`getStress` is the network's stress tensor where a YADE user looks for it.

The mirrored bodies are passive: non-dynamic (:yref:`Body.dynamic` = False, zero velocity, so YADE's
:yref:`NewtonIntegrator` leaves them where they are) and unbounded (:yref:`Body.bounded` = False: no
:yref:`Aabb`, so the default :yref:`InsertionSortCollider` never creates interactions between overlapping
beads and :yref:`InteractionLoop` never computes forces on them). A new yade session starts with the
default engines ForceResetter, InsertionSortCollider, InteractionLoop, GlobalStiffnessTimeStepper and
NewtonIntegrator; with these settings they neither move nor slow down the mirror. All mirrored bodies share
one :yref:`FrictMat` labelled ``'yadefiber'`` (its values do not matter, fiber physics is in the network).

Body ids of each network are remembered here (per network object), so :func:`mirror` updates the same
bodies even when other bodies were added in between; after ``O.reset()`` (bodies gone) it creates them
again. ``O.save``/``O.load`` keep the bodies and their ids; the network and its engine are kept in
``O.tags`` by the fiber engines and rebuilt by :func:`yadefiber.engines.restore` after ``O.load``.

Usage, in a script run by ``yade -x script.py``::

    import yadefiber
    from yadefiber import yadeview
    net = yadefiber.FiberNetwork.random(nFibers=50, alpha=10, density=0.2, seed=1)
    O.engines = []   # the fiber engine owns the motion
    yadeview.attach(net, yadefiber.FireIntegrator(tolerance=1e-5), stepsPerIteration=100, plotEvery=1)
    O.run(20, True)
    from yade import plot; plot.plots = {'iter': ('energy',)}   # then plot.plot() draws it

In plain ``python3`` (no yade) every function raises :class:`RuntimeError` saying it needs a yade session;
importing this module itself does not import yade.
"""
import builtins
import colorsys
import sys
import weakref

__all__ = ["mirror", "bodyIds", "crossLinkIds", "attach", "detach", "driver", "advance", "addPlotData", "getStress"]

MATERIAL_LABEL = "yadefiber"
"""Label of the :yref:`FrictMat` shared by all mirrored bodies (the marker that tells them from others)."""

_mirrors = {}  # id(net) -> (weakref to net, [body ids]); the weakref tells a reused id() from the same net


def _yade(caller):
    """(O, yade.wrapper) of the running yade session, else RuntimeError naming `caller`."""
    O = getattr(builtins, "O", None)
    if "yade" not in sys.modules or O is None:
        raise RuntimeError("yadefiber.yadeview.%s needs a yade session: run the script as `yade -n -x script.py` "
                           "(in plain python3 use yadefiber.FiberNetwork and its integrators directly)" % caller)
    import yade.wrapper
    return O, yade.wrapper


def _checkNetwork(caller, net):
    import yadefiber
    if not isinstance(net, yadefiber.FiberNetwork):
        raise TypeError("yadefiber.yadeview.%s: net must be a yadefiber.FiberNetwork, not %s" % (caller, type(net).__name__))


def _checkFinite(caller, net):
    """ValueError naming the first node whose position or velocity is not finite (NaN or inf)."""
    import numpy as np
    for name in ("pos", "vel"):
        a = np.asarray(getattr(net, name))
        bad = ~np.isfinite(a).all(axis=1)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError("yadefiber.yadeview.%s: node %d has a non-finite %s %s (%d such nodes); the network's "
                             "state is broken, nothing was put into O.bodies" % (caller, i, name, a[i].tolist(), int(bad.sum())))


def _material(O, w):
    """The shared 'yadefiber' material of the current scene (appended to O.materials when missing)."""
    for m in O.materials:
        if m.label == MATERIAL_LABEL:
            return m
    m = w.FrictMat(label=MATERIAL_LABEL, density=1.0, young=1.0, poisson=0.3, frictionAngle=0.0)
    O.materials.append(m)
    return m


def _fiberColors(net):
    """One colour per fiber, hues spread by the golden ratio (neighbouring fibers differ)."""
    off = net.fiberOffsets
    col = [None] * net.numNodes
    for f in range(net.numFibers):
        c = colorsys.hsv_to_rgb((0.618033988749895 * f) % 1.0, 0.75, 0.95)
        for i in range(off[f], off[f + 1]):
            col[i] = c
    return col


def _validIds(O, ids):
    """True if every stored id still names a mirrored sphere (same radius, 'yadefiber' material)."""
    n = len(O.bodies)
    for i in ids:
        if i >= n:
            return False
        b = O.bodies[i]
        if b is None or b.shape is None or b.shape.__class__.__name__ != "Sphere" or b.material.label != MATERIAL_LABEL:
            return False
    return True


def mirror(net, color="fiber"):
    """Create or update the YADE view of ``net``: one :yref:`Sphere` body per node, and the periodic cell.

    :param FiberNetwork net: the network to show.
    :param color: ``'fiber'`` (default): one colour per fiber; a 3-tuple of RGB in [0, 1]: every body that
        colour. Used only when the bodies are created.
    :returns: list of the body ids, ``ids[i]`` is node ``i`` (same as :func:`bodyIds`).

    First call: appends ``net.numNodes`` non-dynamic, unbounded spheres of radius ``net.D/2`` (length) at
    ``net.pos`` (unwrapped coordinates, like YADE's own body positions in a periodic cell) to ``O.bodies``.
    Later calls with the same network: set positions (velocities zero) and radius of the same bodies, no
    bodies added; other bodies added in between are not touched. When the stored bodies are gone (after
    ``O.reset()`` or erasing them), new ones are created. Every call sets ``O.periodic = True`` and
    ``O.cell.hSize = net.hSize`` (cell vectors as columns, length). Raises ValueError naming the first node
    whose position or velocity is not finite (NaN or inf), before any body is created or changed.
    """
    O, w = _yade("mirror")
    _checkNetwork("mirror", net)
    if not (color == "fiber" or (isinstance(color, (tuple, list)) and len(color) == 3)):
        raise ValueError("yadefiber.yadeview.mirror: color=%r; allowed: 'fiber' or an (r, g, b) tuple in [0, 1]" % (color,))
    from yade.minieigenHP import Vector3
    pos = net.pos
    _checkFinite("mirror", net)
    radius = 0.5 * net.D
    ids = _storedIds(net)
    if ids is not None and len(ids) == net.numNodes and _validIds(O, ids):
        zero = Vector3(0, 0, 0)
        for i, bid in enumerate(ids):
            b = O.bodies[bid]
            b.state.pos = Vector3(*pos[i])
            b.state.vel = zero
            b.shape.radius = radius
    else:
        mat = _material(O, w)
        colors = _fiberColors(net) if color == "fiber" else [tuple(color)] * net.numNodes
        bodies = []
        for i in range(net.numNodes):
            b = w.Body()
            b.shape = w.Sphere(radius=radius, color=Vector3(*colors[i]))
            b.material = mat
            b.state.pos = Vector3(*pos[i])
            b.state.mass = net.mass
            b.dynamic = False
            b.bounded = False
            bodies.append(b)
        ids = list(O.bodies.append(bodies))
        for k in [k for k, (ref, _) in _mirrors.items() if ref() is None]:
            del _mirrors[k]  # networks that no longer exist
        _mirrors[id(net)] = (weakref.ref(net), ids)
    O.periodic = True
    O.cell.hSize = net.hSize
    return list(ids)


def _storedIds(net):
    """Body ids remembered for this very network object, or None."""
    entry = _mirrors.get(id(net))
    return entry[1] if entry is not None and entry[0]() is net else None


def bodyIds(net):
    """Body ids of the spheres mirroring ``net`` (``ids[i]`` is node ``i``), [] if never mirrored."""
    _yade("bodyIds")
    return list(_storedIds(net) or [])


def crossLinkIds(net):
    """The cross-links of ``net`` (:meth:`FiberNetwork.crossLink`) as pairs of mirrored body ids
    ``[(id1, id2), ...]``, in bond order (``net.crossLinks`` in node numbers), [] if ``net`` was never
    mirrored or has no cross-link.

    The mirror does not make YADE interactions of them: the mirrored bodies are unbounded and
    their physics is the network's, and an interaction would need the scene's IGeom/IPhys functors
    to exist and would be computed by YADE's InteractionLoop. Use the pairs to draw, colour or export
    the bonded beads, e.g. ``for a, b in yadeview.crossLinkIds(net): O.bodies[a].shape.color = (1, 0, 0)``."""
    _yade("crossLinkIds")
    ids = _storedIds(net)
    if not ids or len(ids) != net.numNodes:
        return []
    return [(ids[int(i)], ids[int(j)]) for i, j in net.crossLinks]


def _adopt(net, ids):
    """Remember ``ids`` as the bodies of ``net`` (a network rebuilt from a saved scene whose bodies survived)."""
    for k in [k for k, (ref, _) in _mirrors.items() if ref() is None]:
        del _mirrors[k]
    _mirrors[id(net)] = (weakref.ref(net), list(ids))


def attach(net, integrator, stepsPerIteration=100, mirrorEvery=1, plotEvery=0, doneHook=None, label=None,
           append=True):
    """Let YADE's loop drive the fiber relaxation: append a :func:`yadefiber.engines.FiberRelaxer` to ``O.engines``.

    :param FiberNetwork net: the network; it is mirrored at once (:func:`mirror`).
    :param integrator: a :class:`yadefiber.QuenchedVerletIntegrator` or :class:`yadefiber.FireIntegrator`
        (anything with ``run(net, maxSteps)``).
    :param int stepsPerIteration: fiber time steps per YADE iteration (>= 1, default 100); the engine runs at
        every iteration including the first, so ``O.run(k, True)`` advances ``k * stepsPerIteration`` fiber
        steps at most.
    :param int mirrorEvery: refresh the bodies every this many YADE iterations (>= 0, default 1; 0 = never).
    :param int plotEvery: call :func:`addPlotData` every this many YADE iterations (>= 0, default 0 = never).
    :param str doneHook: Python source executed in ``__main__`` once, at the first iteration whose relaxation
        converged (as YADE's ``doneHook``), e.g. ``'O.pause()'``; None (default) = nothing.
    :param str label: :yref:`Engine.label` of the engine (YADE then binds it as a variable in ``__main__``).
    :param bool append: append the engine to ``O.engines`` (default True); False only returns it.
    :returns: the engine (a PyRunner; see :mod:`yadefiber.engines` for what one iteration does: the clock
        ``O.dt``/``O.time``, ``O.cell`` as a control, YADE's time steppers switched off, O.save/O.load).

    Exceptions of the relaxation (e.g. :class:`yadefiber.InstabilityError`) propagate and stop the YADE loop.
    """
    O, w = _yade("attach")
    from . import engines
    _checkNetwork("attach", net)
    if not callable(getattr(integrator, "run", None)):
        raise TypeError("yadefiber.yadeview.attach: integrator must have run(net, maxSteps) (QuenchedVerletIntegrator "
                        "or FireIntegrator), not %s" % type(integrator).__name__)
    _nonNegativeInt("attach", "stepsPerIteration", stepsPerIteration, 1)
    _nonNegativeInt("attach", "mirrorEvery", mirrorEvery)
    _nonNegativeInt("attach", "plotEvery", plotEvery)
    if doneHook is not None and not isinstance(doneHook, str):
        raise TypeError("yadefiber.yadeview.attach: doneHook must be a string of Python source or None, not %r" % (doneHook,))
    e = engines.FiberRelaxer(net, integrator, stepsPerIteration=stepsPerIteration, mirrorEvery=mirrorEvery,
                             plotEvery=plotEvery, doneHook=doneHook, label=label)
    if append:
        O.engines = O.engines + [e]
    return e


def _nonNegativeInt(caller, name, value, minimum=0):
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError("yadefiber.yadeview.%s: %s=%r; allowed: an integer >= %d" % (caller, name, value, minimum))
    return value


def driver(what):
    """The fiber engine of :func:`attach` (or of :mod:`yadefiber.engines`) named by itself, its key or label.

    It carries ``net``, ``integrator``, ``key``, ``stepsPerIteration``, ``mirrorEvery``, ``plotEvery``,
    ``doneHook``, ``iterations`` (its iterations so far), ``fiberSteps``, ``fiberTime`` and ``lastResult``
    (the :class:`yadefiber.RelaxResult` of its last iteration). KeyError if it is not a fiber engine of this
    session."""
    _yade("driver")
    from . import engines
    return engines.engine(what)


def detach(what):
    """Remove a fiber engine (itself, its key or its label) from ``O.engines`` and from the registry."""
    _yade("detach")
    from . import engines
    engines.detach(what)


def advance(what):
    """One iteration of a fiber engine by hand (what its PyRunner does each YADE iteration); returns the
    engine's ``lastResult``."""
    _yade("advance")
    from . import engines
    e = engines.engine(what)
    e._iteration()
    return e.lastResult


def getStress(net=None):
    """The network's stress, as ``yade.utils.getStress()`` gives a YADE scene's: a Matrix3 in YADE's sign
    convention (compression negative), ``net.stress()`` (virial, energy/length^3, in units of K/D^3).

    :param net: the network; None (default): the network of the only fiber engine in ``O.engines`` (or the
        only mirrored network); ValueError when there is none or more than one.
    Use it in ``yade.plot`` data as YADE's own: ``plot.addData(sxx=yadeview.getStress()[0, 0])``."""
    O, w = _yade("getStress")
    if net is None:
        from . import engines
        nets = [e.net for e in engines.fiberEngines()]
        if not nets:
            nets = [ref() for ref, _ in _mirrors.values() if ref() is not None]
        if len(nets) != 1:
            raise ValueError("yadefiber.yadeview.getStress: net=None needs exactly one fiber network in the scene, "
                             "found %d; pass net=" % len(nets))
        net = nets[0]
    _checkNetwork("getStress", net)
    return net.stress()


def addPlotData(net, result=None, **extra):
    """Record the state of ``net`` with ``yade.plot.addData``; returns the dict of recorded values.

    Keys: ``iter`` (O.iter), ``time`` (O.time, the fiber engines' clock), ``energy`` (total), ``stretch``, ``bend``, ``contact``,
    ``crosslink`` (energies, in units of the stiffnesses K; crosslink 0 without cross-links), ``pressure`` (positive in compression, energy/length^3), ``sxx``, ``syy``, ``szz`` (the diagonal of
    :func:`getStress`, YADE's sign: compression negative), ``density`` (relative density
    rho), ``z`` (contacts per fiber, 2 C/N_F, :meth:`FiberNetwork.contacts` with its default effective
    diameter 0.996 D), ``maxStrain`` (largest stretch strain); with ``result`` (a RelaxResult) also
    ``residual``; any ``extra`` keywords are recorded too (e.g. ``fiberSteps=...``).
    """
    O, w = _yade("addPlotData")
    _checkNetwork("addPlotData", net)
    from yade import plot
    e = net.energy()
    s = net.stress()
    data = dict(iter=O.iter, time=O.time, energy=e["total"], stretch=e["stretch"], bend=e["bend"], contact=e["contact"],
                crosslink=e["crosslink"],
                pressure=net.pressure(), sxx=s[0, 0], syy=s[1, 1], szz=s[2, 2], density=net.density,
                z=net.contacts()["perFiber"], maxStrain=net.maxStretchStrain())
    if result is not None:
        data["residual"] = result.residual
    data.update(extra)
    plot.addData(**data)
    return data
