"""YADE front end of yade-fiber: mirror a :class:`FiberNetwork` into ``O.bodies`` and drive it from ``O.engines``.

The fiber engine (:class:`yadefiber.FiberNetwork` with a :class:`yadefiber.QuenchedVerletIntegrator` or
:class:`yadefiber.FireIntegrator`) owns the nodes and their motion. This module only *shows* the network to
YADE, so that YADE's 3D view, :yref:`yade.export.VTKExporter`, :yref:`VTKRecorder`, ``O.save`` and
``yade.plot`` work on fiber networks:

* :func:`mirror` creates (first call) or updates (later calls) one :yref:`Sphere` body per node, radius
  ``D/2`` (length), centre at the node position (unwrapped, the same numbers as ``net.pos``), and sets
  ``O.periodic = True`` and ``O.cell.hSize = net.hSize``.
* :func:`attach` puts a :yref:`PyRunner` into ``O.engines`` that advances the fiber relaxation by
  ``stepsPerIteration`` fiber steps per YADE iteration and refreshes the mirror, so that ``O.run(n, True)``
  and the GUI's play button relax the network.
* :func:`addPlotData` records energy, pressure and contacts per fiber with ``yade.plot.addData``.

The mirrored bodies are passive: non-dynamic (:yref:`Body.dynamic` = False, zero velocity, so YADE's
:yref:`NewtonIntegrator` leaves them where they are) and unbounded (:yref:`Body.bounded` = False: no
:yref:`Aabb`, so the default :yref:`InsertionSortCollider` never creates interactions between overlapping
beads and :yref:`InteractionLoop` never computes forces on them). A new yade session starts with the
default engines ForceResetter, InsertionSortCollider, InteractionLoop, GlobalStiffnessTimeStepper and
NewtonIntegrator; with these settings they neither move nor slow down the mirror. All mirrored bodies share
one :yref:`FrictMat` labelled ``'yadefiber'`` (its values do not matter, fiber physics is in the network).

Body ids of each network are remembered here (per network object), so :func:`mirror` updates the same
bodies even when other bodies were added in between; after ``O.reset()`` (bodies gone) it creates them
again. ``O.save``/``O.load`` keep the bodies and their ids; the Python objects (network, integrator) do not
live in the saved scene: after loading in a new session rebuild the network and call :func:`attach` again.

Usage, in a script run by ``yade -x script.py``::

    import yadefiber
    from yadefiber import yadeview
    net = yadefiber.FiberNetwork.random(nFibers=50, alpha=10, density=0.2, seed=1)
    O.engines = []   # the fiber engine owns the motion
    yadeview.attach(net, yadefiber.FireIntegrator(tolerance=1e-5), stepsPerIteration=100, plotEvery=1)
    O.run(20, True)
    from yade import plot; plot.plots = {'iter': ('energy',)}; plot.plot()

In plain ``python3`` (no yade) every function raises :class:`RuntimeError` saying it needs a yade session;
importing this module itself does not import yade.
"""
import builtins
import colorsys
import itertools
import sys
import weakref

__all__ = ["mirror", "bodyIds", "attach", "detach", "driver", "advance", "addPlotData", "FiberDriver"]

MATERIAL_LABEL = "yadefiber"
"""Label of the :yref:`FrictMat` shared by all mirrored bodies (the marker that tells them from others)."""

_mirrors = {}  # id(net) -> (weakref to net, [body ids]); the weakref tells a reused id() from the same net
_drivers = {}  # integer key -> FiberDriver, looked up by the PyRunner command
_keys = itertools.count(1)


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
    ``O.cell.hSize = net.hSize`` (cell vectors as columns, length).
    """
    O, w = _yade("mirror")
    _checkNetwork("mirror", net)
    if not (color == "fiber" or (isinstance(color, (tuple, list)) and len(color) == 3)):
        raise ValueError("yadefiber.yadeview.mirror: color=%r; allowed: 'fiber' or an (r, g, b) tuple in [0, 1]" % (color,))
    from yade.minieigenHP import Vector3
    pos = net.pos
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


class FiberDriver(object):
    """What :func:`attach` registers: the network, the integrator and the schedule of one PyRunner.

    Attributes: ``key`` (int, the number in the PyRunner command), ``net``, ``integrator``,
    ``stepsPerIteration`` (fiber steps per YADE iteration), ``mirrorEvery`` and ``plotEvery`` (in YADE
    iterations, 0 = never), ``doneHook`` (Python source run in ``__main__`` once the relaxation converged,
    or None), ``iterations`` (YADE iterations driven so far), ``fiberSteps`` (fiber steps so far),
    ``lastResult`` (the :class:`yadefiber.RelaxResult` of the last iteration, None before the first),
    ``runner`` (the PyRunner).
    """

    def __init__(self, key, net, integrator, stepsPerIteration, mirrorEvery, plotEvery, doneHook):
        """Made by :func:`attach` (arguments as there, already validated); not meant to be called directly."""
        self.key = key
        self.net = net
        self.integrator = integrator
        self.stepsPerIteration = stepsPerIteration
        self.mirrorEvery = mirrorEvery
        self.plotEvery = plotEvery
        self.doneHook = doneHook
        self.iterations = 0
        self.fiberSteps = 0
        self.lastResult = None
        self.runner = None
        self._hookDone = False

    def __repr__(self):
        return "FiberDriver(key=%d, stepsPerIteration=%d, iterations=%d, fiberSteps=%d, lastResult=%r)" % (
            self.key, self.stepsPerIteration, self.iterations, self.fiberSteps, self.lastResult)


def _nonNegativeInt(caller, name, value, minimum=0):
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError("yadefiber.yadeview.%s: %s=%r; allowed: an integer >= %d" % (caller, name, value, minimum))
    return value


def attach(net, integrator, stepsPerIteration=100, mirrorEvery=1, plotEvery=0, doneHook=None, label=None,
           append=True):
    """Let YADE's loop drive the fiber relaxation: a :yref:`PyRunner` that advances ``net`` every iteration.

    :param FiberNetwork net: the network; it is mirrored at once (:func:`mirror`).
    :param integrator: a :class:`yadefiber.QuenchedVerletIntegrator` or :class:`yadefiber.FireIntegrator`
        (anything with ``run(net, maxSteps)``).
    :param int stepsPerIteration: fiber time steps per YADE iteration (>= 1, default 100). YADE's ``O.dt``
        and ``O.time`` are not used; the runner runs at every iteration including the first (``initRun``), so
        ``O.run(k, True)`` advances ``k * stepsPerIteration`` fiber steps at most.
    :param int mirrorEvery: refresh the bodies every this many YADE iterations (>= 0, default 1; 0 = never).
    :param int plotEvery: call :func:`addPlotData` every this many YADE iterations (>= 0, default 0 = never).
    :param str doneHook: Python source executed in ``__main__`` once, at the first iteration whose relaxation
        converged (as YADE's ``doneHook``), e.g. ``'O.pause()'``; None (default) = nothing.
    :param str label: :yref:`Engine.label` of the runner (YADE then binds it as a variable in ``__main__``).
    :param bool append: append the runner to ``O.engines`` (default True); False only returns it.
    :returns: the PyRunner; its :class:`FiberDriver` is ``yadeview.driver(runner)``.

    The runner's command is ``from yadefiber import yadeview; yadeview.advance(key)`` with an integer key
    into this module's registry, since PyRunner executes a string in ``__main__``. Exceptions of the
    relaxation (e.g. :class:`yadefiber.InstabilityError`) propagate and stop the YADE loop.
    """
    O, w = _yade("attach")
    _checkNetwork("attach", net)
    if not callable(getattr(integrator, "run", None)):
        raise TypeError("yadefiber.yadeview.attach: integrator must have run(net, maxSteps) (QuenchedVerletIntegrator "
                        "or FireIntegrator), not %s" % type(integrator).__name__)
    _nonNegativeInt("attach", "stepsPerIteration", stepsPerIteration, 1)
    _nonNegativeInt("attach", "mirrorEvery", mirrorEvery)
    _nonNegativeInt("attach", "plotEvery", plotEvery)
    if doneHook is not None and not isinstance(doneHook, str):
        raise TypeError("yadefiber.yadeview.attach: doneHook must be a string of Python source or None, not %r" % (doneHook,))
    key = next(_keys)
    d = FiberDriver(key, net, integrator, stepsPerIteration, mirrorEvery, plotEvery, doneHook)
    _drivers[key] = d
    mirror(net)
    kw = dict(command="from yadefiber import yadeview as _yadefiberView; _yadefiberView.advance(%d)" % key, iterPeriod=1,
              initRun=True)
    if label is not None:
        kw["label"] = label
    d.runner = w.PyRunner(**kw)
    if append:
        O.engines = O.engines + [d.runner]
    return d.runner


def _driverFor(caller, what):
    if isinstance(what, FiberDriver):
        return what
    if isinstance(what, int) and not isinstance(what, bool):
        key = what
    else:
        cmd = getattr(what, "command", None)
        key = None
        if isinstance(cmd, str) and "advance(" in cmd:
            try:
                key = int(cmd.rsplit("advance(", 1)[1].split(")")[0])
            except ValueError:
                key = None
    d = _drivers.get(key)
    if d is None:
        raise KeyError("yadefiber.yadeview.%s: %r is not a fiber driver of this session (keys: %s); drivers do not "
                       "survive a new session, call yadeview.attach again" % (caller, what, sorted(_drivers)))
    return d


def driver(what):
    """The :class:`FiberDriver` of a runner returned by :func:`attach`, or of its integer key."""
    _yade("driver")
    return _driverFor("driver", what)


def detach(what):
    """Remove a driver (runner, key or :class:`FiberDriver`) from the registry and its runner from ``O.engines``."""
    O, w = _yade("detach")
    d = _driverFor("detach", what)
    marker = "advance(%d)" % d.key
    O.engines = [e for e in O.engines if not (isinstance(getattr(e, "command", None), str) and e.command.endswith(marker))]
    del _drivers[d.key]


def advance(key):
    """One YADE iteration of driver ``key`` (called by the PyRunner of :func:`attach`; rarely by hand).

    Runs ``integrator.run(net, stepsPerIteration)``, then refreshes the mirror and records plot data when due,
    then runs ``doneHook`` once if the relaxation converged. Returns the :class:`yadefiber.RelaxResult`.
    """
    _yade("advance")
    d = _driverFor("advance", key)
    r = d.integrator.run(d.net, d.stepsPerIteration)
    d.iterations += 1
    d.fiberSteps += r.steps
    d.lastResult = r
    if d.mirrorEvery and d.iterations % d.mirrorEvery == 0:
        mirror(d.net)
    if d.plotEvery and d.iterations % d.plotEvery == 0:
        addPlotData(d.net, result=r, fiberSteps=d.fiberSteps)
    if d.doneHook and r.converged and not d._hookDone:
        d._hookDone = True
        import __main__
        exec(d.doneHook, __main__.__dict__)
    return r


def addPlotData(net, result=None, **extra):
    """Record the state of ``net`` with ``yade.plot.addData``; returns the dict of recorded values.

    Keys: ``iter`` (O.iter), ``energy`` (total), ``stretch``, ``bend``, ``contact`` (energies, in units of the
    stiffnesses K), ``pressure`` (positive in compression, energy/length^3), ``density`` (relative density
    rho), ``z`` (contacts per fiber, 2 C/N_F, :meth:`FiberNetwork.contacts` with its default effective
    diameter 0.996 D), ``maxStrain`` (largest stretch strain); with ``result`` (a RelaxResult) also
    ``residual``; any ``extra`` keywords are recorded too (e.g. ``fiberSteps=...``).
    """
    O, w = _yade("addPlotData")
    _checkNetwork("addPlotData", net)
    from yade import plot
    e = net.energy()
    data = dict(iter=O.iter, energy=e["total"], stretch=e["stretch"], bend=e["bend"], contact=e["contact"],
                pressure=net.pressure(), density=net.density, z=net.contacts()["perFiber"],
                maxStrain=net.maxStretchStrain())
    if result is not None:
        data["residual"] = result.residual
    data.update(extra)
    plot.addData(**data)
    return data
