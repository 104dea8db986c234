"""Fiber engines for ``O.engines``: relaxation and isotropic compression of a :class:`FiberNetwork` as YADE engines.

Two factories return engines that a YADE user orders, labels and switches off as YADE's own:

* :func:`FiberRelaxer` advances the static relaxation of a network (a
  :class:`yadefiber.QuenchedVerletIntegrator` or :class:`yadefiber.FireIntegrator`) by ``stepsPerIteration``
  fiber steps per YADE iteration;
* :func:`FiberPeriIsoCompressor` runs the reference's isostatic compression
  (:class:`yadefiber.compress.FiberIsoCompressor`), one compression increment (affine map of the fiber
  centres, then a full relaxation) per YADE iteration, to a target density (``goal``) or through a list of
  target stresses (``stresses``, as :yref:`PeriIsoCompressor`).

Debian's YADE ships no C++ headers, so these engines are :yref:`PyRunner` engines underneath (a Python
subclass whose command calls back into this module). They take YADE's vocabulary: ``label``, ``dead``,
``iterPeriod`` (the PyRunner's own attributes), ``doneHook`` (Python source run in ``__main__`` once, when the
relaxation converged or the last target was reached), and for the compressor ``stresses``, ``goal``,
``maxUnbalanced`` and ``keepProportions``.

What an engine does at each of its iterations, in this order:

1. YADE's time steppers (:yref:`GlobalStiffnessTimeStepper` of the default engines) are switched off
   (``dead = True``, ``O.dynDt = False``): nothing but the fiber engine sets ``O.dt``.
2. ``O.cell`` is a control: if ``O.cell.hSize`` differs from what the engine last showed (a user's change,
   or YADE's :yref:`NewtonIntegrator` integrating ``O.cell.velGrad``), the network follows with the
   reference's per-fiber affine map, ``net.deformCell(O.cell.hSize, 'fibers')`` (each fiber translated
   rigidly with its centre of mass on the affine map, its shape kept).
3. The fiber work: a relaxation chunk, or a compression increment.
4. The clock: ``O.dt`` is set to the fiber time of this iteration (fiber steps done times the integrator's
   base time step ``integrator.timeStep(net)``, in units of sqrt(m D^2 / K); FIRE's adaptive step is a
   minimisation device, its base step dt0 is used), divided by ``iterPeriod``. YADE adds ``O.dt`` to
   ``O.time`` at the end of every iteration, so ``O.time`` is the fiber time and ``O.iter`` counts the
   engine's iterations (chunks, or increments); ``engine.fiberSteps`` counts fiber steps.
5. Without a live NewtonIntegrator in ``O.engines`` (which would do it, as in YADE), a non-zero
   ``O.cell.velGrad`` is integrated by the engine over this iteration's fiber time t:
   ``hSize += t velGrad hSize``, the network following as in 2.
6. ``O.cell.hSize = net.hSize``; the bodies of :func:`yadefiber.yadeview.mirror` are refreshed every
   ``mirrorEvery`` iterations and :func:`yadefiber.yadeview.addPlotData` is called every ``plotEvery``.

Waiting: once an engine exists, ``O.wait`` and ``O.run(n, True)`` are wrapped to return only when
YADE's simulation thread has left its engine loop, not as soon as ``O.pause()`` (a ``doneHook``) drops
the loop's flag with the iteration's later engines still to run; Ctrl-C there pauses the loop at the end
of the current iteration and raises KeyboardInterrupt once the thread is out (docs/YADE.md).

Save and load: the engines' state (network, integrator, compressor record, counters, the mirrored body
ids) is written into ``O.tags`` (key ``'yadefiber:'`` + the engine's key, JSON with the arrays' raw bytes
in base64) whenever ``O.save`` or ``O.saveTmp`` is called (this module wraps these two methods of
``yade.wrapper.Omega`` once an engine exists; :func:`sync` does the same by hand). In a new session,
``O.load(file)`` then :func:`restore` rebuilds the engines in place in ``O.engines`` (also in the same
session: ``O.load`` is wrapped too, so that a loaded engine never runs on from the session's later state), and ``O.run``
continues bit for bit as the saved session would have (same positions, velocities, parameters, integrator
settings, compressor record). Two limits: FIRE's running state (its adaptive dt, mixing factor and
counters) is saved only if the integrator exposes it as writable attributes, so a FIRE relaxation is
continued exactly only at a restart point (the compressor restarts FIRE at every increment, so it
continues exactly); the stress-controlled compressor restarts the bracketing of its current target.

Usage, in a script run by ``yade -n -x script.py``::

    import yadefiber
    from yadefiber import engines
    net = yadefiber.FiberNetwork.random(nFibers=20, alpha=8, density=0.05, seed=1)
    O.engines = [engines.FiberPeriIsoCompressor(net, goal=0.08, increment=0.1, maxSteps=2000,
                                                plotEvery=1, label='fiberComp', doneHook='O.pause()')]
    O.run(100, True)
    print(O.iter, fiberComp.done, fiberComp.rows[-1]['density'])
    O.save('fibers.yade.gz')   # later, in a new session:
    O.load('fibers.yade.gz'); engines.restore()

Importing this module does not import yade; the factories raise :class:`RuntimeError` outside a yade session.
"""
import base64
import inspect
import json
import math
import uuid

import numpy as np

from . import state as _state
from . import yadeview as _view

__all__ = ["FiberRelaxer", "FiberPeriIsoCompressor", "restore", "sync", "engine", "fiberEngines", "detach",
           "TAG_PREFIX"]

#: Prefix of the ``O.tags`` keys that hold the saved state of the engines.
TAG_PREFIX = "yadefiber:"
_engines = {}  # key -> engine object of this session
_classes = {}  # the engine classes, made once yade is there
_PYRUNNER_ATTRS = ("iterPeriod", "iterLast", "nDo", "nDone", "initRun", "firstIterRun", "virtPeriod", "virtLast",
                   "realPeriod", "realLast", "dead", "label", "ignoreErrors", "updateGlobals", "ompThreads")


def _command(key):
    # no name bound in __main__, where PyRunner executes its command
    return "__import__('yadefiber.engines', fromlist=['_tick'])._tick(%r)" % key


def _keyOf(e):
    cmd = getattr(e, "command", None)
    if isinstance(cmd, str) and "yadefiber.engines" in cmd and "_tick(" in cmd:
        try:
            return cmd.rsplit("_tick(", 1)[1].split(")")[0].strip("'\"")
        except IndexError:
            return None
    return None


def _tick(key):
    """One iteration of the engine ``key`` (the PyRunner's command calls this)."""
    e = _engines.get(key)
    if e is None:
        raise KeyError("yadefiber.engines: the fiber engine %r is not in this session: after O.load call "
                       "yadefiber.engines.restore() (it rebuilds the engines from the state O.save kept)" % key)
    e._iteration()


def _mat(m):
    """3x3 numpy array of a Matrix3, nested list or array."""
    try:
        return np.array([[float(m[i, j]) for j in range(3)] for i in range(3)])
    except (TypeError, IndexError):
        return np.array(m, dtype=float).reshape(3, 3)


def _positiveInt(name, value, minimum=0):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError("yadefiber.engines: %s=%r; allowed: an integer >= %d" % (name, value, minimum))
    return int(value)


def _baseTimeStep(integ, net):
    ts = getattr(integ, "timeStep", None)
    return float(ts(net)) if callable(ts) else 0.0


# ---- the engine classes ---------------------------------------------------------------------------
def _engineClasses():
    if _classes:
        return _classes["relaxer"], _classes["compressor"]
    O, w = _view._yade("engines")

    class _FiberEngine(w.PyRunner):
        """Common part of the fiber engines (a PyRunner; see the module doc for one iteration)."""
        kind = None

        def _setup(self, key, net, stepsPerIteration, mirrorEvery, plotEvery, doneHook, label, dead, iterPeriod,
                   initRun):
            kw = dict(command=_command(key), iterPeriod=_positiveInt("iterPeriod", iterPeriod, 1), initRun=bool(initRun),
                      dead=bool(dead))
            if label is not None:
                if not isinstance(label, str):
                    raise TypeError("yadefiber.engines: label must be a string, not %r" % (label,))
                kw["label"] = label
            w.PyRunner.__init__(self, **kw)
            if doneHook is not None and not isinstance(doneHook, str):
                raise TypeError("yadefiber.engines: doneHook must be a string of Python source or None, not %r"
                                % (doneHook,))
            #: key of this engine in the module's registry (a string in the PyRunner command)
            self.key = key
            #: the FiberNetwork driven
            self.net = net
            #: fiber steps per YADE iteration (relaxer) or per half increment budget (not used by the compressor)
            self.stepsPerIteration = stepsPerIteration
            #: refresh the mirrored bodies every this many iterations of the engine (0 = never)
            self.mirrorEvery = _positiveInt("mirrorEvery", mirrorEvery)
            #: call yadeview.addPlotData every this many iterations of the engine (0 = never)
            self.plotEvery = _positiveInt("plotEvery", plotEvery)
            #: Python source run in __main__ once when done (None = nothing)
            self.doneHook = doneHook
            #: iterations of this engine so far
            self.iterations = 0
            #: fiber steps so far
            self.fiberSteps = 0
            #: fiber time so far (fiber steps times the integrator's base time step)
            self.fiberTime = 0.0
            #: True once the relaxation converged (relaxer) or the last target was reached (compressor)
            self.done = False
            self._hookDone = False
            self._hShown = None

        @property
        def runner(self):
            """The engine itself (it is the PyRunner; kept for yadeview.driver(...).runner)."""
            return self

        def _show(self, O, forceMirror=False):
            if forceMirror or (self.mirrorEvery and self.iterations % self.mirrorEvery == 0):
                _view.mirror(self.net)
            O.periodic = True
            O.cell.hSize = self.net.hSize
            self._hShown = _mat(O.cell.hSize)

        def _muteTimeSteppers(self, O, w):
            for e in O.engines:
                if isinstance(e, w.TimeStepper) and not e.dead:
                    e.dead = True
            if O.dynDt:
                O.dynDt = False

        def _followCell(self, O):
            if not O.periodic or self._hShown is None:
                return
            h = _mat(O.cell.hSize)
            if not np.array_equal(h, self._hShown):
                self.net.deformCell(h.tolist(), "fibers")

        def _integrateVelGrad(self, O, w, t):
            # YADE's NewtonIntegrator integrates O.cell.velGrad; without one, the engine does it over its own
            # fiber time t, with YADE's first-order update hSize += t velGrad hSize
            if not O.periodic or t == 0 or any(isinstance(e, w.NewtonIntegrator) and not e.dead for e in O.engines):
                return
            # the Python setter of O.cell.velGrad writes Cell.nextVelGrad, which NewtonIntegrator would take over
            L = _mat(getattr(O.cell, "nextVelGrad", O.cell.velGrad))
            if L.any():
                h = _mat(self.net.hSize)
                self.net.deformCell((h + t * (L @ h)).tolist(), "fibers")

        def _iteration(self):
            O, w = _view._yade("engine")
            self._muteTimeSteppers(O, w)
            self._followCell(O)
            steps, t, finished = self._advance()
            self.iterations += 1
            self.fiberSteps += steps
            self.fiberTime += t
            O.dt = t / self.iterPeriod
            self._integrateVelGrad(O, w, t)
            self._show(O)
            if self.plotEvery and self.iterations % self.plotEvery == 0:
                self._plot()
            if finished:
                self.done = True
            if self.done and self.doneHook and not self._hookDone:
                self._hookDone = True
                import __main__
                exec(self.doneHook, __main__.__dict__)

        def _plot(self):
            _view.addPlotData(self.net, result=getattr(self, "lastResult", None), fiberSteps=self.fiberSteps,
                              fiberTime=self.fiberTime)

        # -- state for O.save -------------------------------------------------------------------
        def _commonState(self):
            return {"kind": self.kind, "key": self.key, "net": _state.networkState(self.net),
                    "bodyIds": _view._storedIds(self.net), "hShown": self._hShown,
                    "settings": {"stepsPerIteration": self.stepsPerIteration, "mirrorEvery": self.mirrorEvery,
                                 "plotEvery": self.plotEvery, "doneHook": self.doneHook},
                    "counters": {"iterations": self.iterations, "fiberSteps": self.fiberSteps,
                                 "fiberTime": self.fiberTime, "done": self.done, "hookDone": self._hookDone}}

        def _setCommon(self, d):
            c = d["counters"]
            self.iterations, self.fiberSteps, self.fiberTime = int(c["iterations"]), int(c["fiberSteps"]), float(c["fiberTime"])
            self.done, self._hookDone = bool(c["done"]), bool(c["hookDone"])
            self._hShown = None if d["hShown"] is None else np.asarray(d["hShown"], dtype=float)
            if d.get("bodyIds"):
                _view._adopt(self.net, [int(i) for i in d["bodyIds"]])

        def __repr__(self):
            return "<%s label=%r key=%s iterations=%d fiberSteps=%d done=%s>" % (
                type(self).__name__, self.label, self.key, self.iterations, self.fiberSteps, self.done)

    class FiberRelaxerEngine(_FiberEngine):
        """A fiber relaxation in O.engines (made by :func:`FiberRelaxer`; attributes documented there)."""
        kind = "relaxer"

        def _advance(self):
            r = self.integrator.run(self.net, self.stepsPerIteration)
            self.lastResult = r
            return r.steps, r.steps * _baseTimeStep(self.integrator, self.net), bool(r.converged)

        def _state(self):
            d = self._commonState()
            d["integrator"] = _state.integratorState(self.integrator)
            return d

    class FiberPeriIsoCompressorEngine(_FiberEngine):
        """An isostatic fiber compression in O.engines (made by :func:`FiberPeriIsoCompressor`)."""
        kind = "compressor"

        @property
        def rows(self):
            """The compressor's record: one dict per increment (see yadefiber.compress)."""
            return self.compressor.rows

        @property
        def lastResult(self):
            return None

        def _advance(self):
            comp = self.compressor
            if self.done:
                return 0, 0.0, True
            if self.goal is not None:
                if self.index >= len(self.schedule):
                    return 0, 0.0, True
                phase = "load" if self.schedule[-1] >= self.schedule0 else "unload"
                row = comp.step(self.schedule[self.index], phase)
                self.index += 1
                finished = self.index >= len(self.schedule)
            else:
                row = None
                while self.index < len(self.stresses):
                    if self._gen is None:
                        self._newTarget()
                    try:
                        row = next(self._gen)
                        break
                    except StopIteration:  # this target is reached: the next one
                        self._gen = None
                        self.index += 1
                if row is None:  # the last target is reached
                    return 0, 0.0, True
                finished = False
            steps = int(row["steps"])
            return steps, steps * _baseTimeStep(comp.relaxer, self.net), finished

        def _newTarget(self, replay=()):
            """The stress control of the current target: compressToStress on a stand-in of the compressor
            that first replays the rows ``replay`` already recorded for this target (rebuilding the
            generator's bracket exactly, after a restore), then runs the real compressor."""
            if not replay:
                self.genStart = len(self.compressor.rows)
                self.genStartState = [float(self.net.density), float(self.net.pressure())]
            stand = _Replay(self.compressor, self.genStartState, list(replay))
            self._gen = stand.compressToStress([-self.stresses[self.index]], increment=self.increment,
                                               stressTolerance=self.stressTolerance)
            for _ in replay:
                next(self._gen)
            stand.live = True

        def _plot(self):
            r = self.compressor.rows[-1] if self.compressor.rows else {}
            _view.addPlotData(self.net, fiberSteps=self.fiberSteps, fiberTime=self.fiberTime,
                              increment=r.get("increment", 0), stable=r.get("stable"))

        def _state(self):
            c = self.compressor
            d = self._commonState()
            d["compressor"] = {"relax": c.relax if isinstance(c.relax, str) else None, "tolerance": c.tolerance,
                               "maxSteps": c.maxSteps, "effectiveDiameter": c.effectiveDiameter,
                               "stabilityTolerance": c.stabilityTolerance, "retainFraction": c.retainFraction,
                               "trace": c.trace, "freeStop": c.freeStop, "checkpoint": c.checkpoint,
                               "checkpointEvery": c.checkpointEvery, "rows": c.rows, "traces": c.traces,
                               "partial": c.partial, "wallTotal": c.wallTotal,
                               "relaxer": _state.integratorState(c.relaxer)}
            d["control"] = {"goal": self.goal, "stresses": self.stresses, "increment": self.increment,
                            "stressTolerance": self.stressTolerance, "schedule": self.schedule,
                            "schedule0": self.schedule0, "index": self.index,
                            "genStart": self.genStart if self._gen is not None else None,
                            "genStartState": self.genStartState if self._gen is not None else None}
            return d

    _classes["relaxer"] = FiberRelaxerEngine
    _classes["compressor"] = FiberPeriIsoCompressorEngine
    return FiberRelaxerEngine, FiberPeriIsoCompressorEngine


def _register(e):
    _engines[e.key] = e
    _installOmegaHooks()
    return e


class _Replay(object):
    """Stands for a FiberIsoCompressor inside its compressToStress generator. While ``live`` is False it
    plays back recorded rows: ``net`` reports the density and pressure of the recorded states (the start
    state, then each row's), ``step`` returns the next recorded row; the generator so rebuilds its own
    bracket from the record. Once ``live``, everything is the real compressor's."""

    def __init__(self, comp, start, rows):
        self.comp, self.rows, self.k, self.live = comp, rows, 0, False
        self.states = [tuple(start)] + [(r["density"], r["pressure"]) for r in rows]

    @property
    def net(self):
        if self.live:
            return self.comp.net
        density, pressure = self.states[self.k]
        return _RecordedState(density, pressure)

    def step(self, targetDensity, phase="load"):
        if self.live:
            return self.comp.step(targetDensity, phase)
        row = self.rows[self.k]
        self.k += 1
        return row

    def compressToStress(self, *args, **kw):
        from .compress import FiberIsoCompressor
        return FiberIsoCompressor.compressToStress(self, *args, **kw)

    def __getattr__(self, name):
        return getattr(self.comp, name)


class _RecordedState(object):
    """density and pressure() of a recorded state (for _Replay)."""

    def __init__(self, density, pressure):
        self.density, self._p = density, pressure

    def pressure(self):
        return self._p


# ---- factories ------------------------------------------------------------------------------------
def _makeRelaxer(net, integrator=None, stepsPerIteration=100, mirrorEvery=1, plotEvery=0, doneHook=None, label=None,
                 dead=False, iterPeriod=1, initRun=True):
    """An engine for ``O.engines`` that relaxes ``net`` by ``stepsPerIteration`` fiber steps per YADE iteration.

    :param FiberNetwork net: the network (mirrored at once into ``O.bodies``, :func:`yadeview.mirror`).
    :param integrator: a :class:`yadefiber.QuenchedVerletIntegrator` or :class:`yadefiber.FireIntegrator`
        (default: ``FireIntegrator(tolerance=1e-5)``).
    :param int stepsPerIteration: fiber steps per iteration of the engine (>= 1, default 100).
    :param int mirrorEvery: refresh the bodies every this many iterations (>= 0, default 1, 0 = never).
    :param int plotEvery: record :func:`yadeview.addPlotData` every this many iterations (>= 0, default 0).
    :param str doneHook: Python source run in ``__main__`` once, at the first iteration whose relaxation
        converged (e.g. ``'O.pause()'``); None (default) = nothing.
    :param str label: YADE label (bound as a variable in ``__main__`` when put into ``O.engines``).
    :param bool dead: YADE's switch (default False).
    :param int iterPeriod: run every this many YADE iterations (>= 1, default 1).
    :param bool initRun: run at the first iteration too (default True, unlike a plain PyRunner).
    :returns: the engine, a PyRunner subclass with attributes ``net``, ``integrator``, ``key``, ``iterations``,
        ``fiberSteps``, ``fiberTime``, ``lastResult`` (the last :class:`yadefiber.RelaxResult`), ``done``, and the
        parameters above (writable).
    """
    import yadefiber
    R, _ = _engineClasses()
    _view._checkNetwork("FiberRelaxer", net)
    if integrator is None:
        integrator = yadefiber.FireIntegrator(tolerance=1e-5)
    if not callable(getattr(integrator, "run", None)):
        raise TypeError("yadefiber.engines.FiberRelaxer: integrator must have run(net, maxSteps) "
                        "(QuenchedVerletIntegrator or FireIntegrator), not %s" % type(integrator).__name__)
    _positiveInt("stepsPerIteration", stepsPerIteration, 1)
    e = R()
    e._setup(uuid.uuid4().hex[:12], net, int(stepsPerIteration), mirrorEvery, plotEvery, doneHook, label, dead,
             iterPeriod, initRun)
    e.integrator = integrator
    e.lastResult = None
    O, _ = _view._yade("FiberRelaxer")
    e._show(O, forceMirror=True)
    O.dt = stepsPerIteration * _baseTimeStep(integrator, net) / e.iterPeriod
    return _register(e)


def _makeCompressor(net, goal=None, stresses=None, increment=0.05, relax="fire", tolerance=1e-5,
                           maxUnbalanced=None, maxSteps=100000, keepProportions=True, stressTolerance=0.02,
                           mirrorEvery=1, plotEvery=0, doneHook=None, label=None, dead=False, iterPeriod=1,
                           initRun=True, **compressorOptions):
    """An engine for ``O.engines``: isostatic compression of ``net``, one increment per YADE iteration.

    Drives :class:`yadefiber.compress.FiberIsoCompressor` (``engine.compressor``): each iteration maps the
    fiber centres affinely to the next density, zeroes the velocities and relaxes (FIRE restarted, or
    quenched Verlet) with a budget of ``maxSteps`` steps, and appends a row to ``engine.rows``.

    :param FiberNetwork net: the network (mirrored at once).
    :param float goal: strain control: target relative density in (0, 1), reached in increments of relative
        size ``increment`` (the schedule of :func:`yadefiber.compress.densitySchedule`; a goal below the
        current density unloads).
    :param stresses: stress control, as :yref:`PeriIsoCompressor.stresses`: target mean stresses, one after
        the other, in YADE's sign convention (compression negative; units K_B / D^3); the target pressure is
        ``-stress``, reached within ``stressTolerance`` (relative) by
        :meth:`FiberIsoCompressor.compressToStress`. Exactly one of ``goal`` and ``stresses``.
    :param float increment: relative density step (default 0.05).
    :param str relax: ``'fire'`` (default) or ``'quench'`` (the reference's quenched Verlet).
    :param float tolerance: residual max|F_i| D/K_B at which a relaxation counts as converged (default 1e-5).
    :param float maxUnbalanced: YADE's name for ``tolerance`` (the residual above; YADE's own unbalanced force
        is normalised differently); overrides ``tolerance`` when given.
    :param int maxSteps: step budget per increment (default 100000).
    :param bool keepProportions: True (the only value): the cell is scaled isotropically, keeping its shape.
    :param float stressTolerance: relative tolerance on the target pressures (default 0.02).
    :param mirrorEvery, plotEvery, doneHook, label, dead, iterPeriod, initRun: as :func:`FiberRelaxer`;
        ``doneHook`` runs once after the last target was reached.
    :param compressorOptions: further keywords of FiberIsoCompressor (effectiveDiameter, stabilityTolerance,
        retainFraction, trace, freeStop, checkpoint, checkpointEvery).
    :returns: the engine, a PyRunner subclass with ``compressor``, ``rows``, ``done``, ``iterations``,
        ``fiberSteps``, ``fiberTime``, ``goal``, ``stresses``, ``index`` (next target / schedule position).
    """
    from .compress import FiberIsoCompressor, densitySchedule
    _, C = _engineClasses()
    _view._checkNetwork("FiberPeriIsoCompressor", net)
    if (goal is None) == (stresses is None):
        raise ValueError("yadefiber.engines.FiberPeriIsoCompressor: give exactly one of goal (target density, strain "
                         "control) and stresses (target stresses, stress control); got goal=%r, stresses=%r"
                         % (goal, stresses))
    if keepProportions is not True:
        raise ValueError("yadefiber.engines.FiberPeriIsoCompressor: keepProportions=%r; allowed: True (the fiber "
                         "compressor scales the cell isotropically, keeping its proportions)" % (keepProportions,))

    def number(name, v, ok, allowed):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not ok(v):
            raise ValueError("yadefiber.engines.FiberPeriIsoCompressor: %s=%r; allowed: %s" % (name, v, allowed))
        return float(v)
    number("increment", increment, lambda v: 0 < v < 1, "a relative density step in (0, 1)")
    if goal is not None:
        goal = number("goal", goal, lambda v: 0 < v < 1, "a relative density in (0, 1)")
    if maxUnbalanced is not None:
        tolerance = number("maxUnbalanced", maxUnbalanced, lambda v: v >= 0, "finite and >= 0 (the residual "
                           "max|F_i| D/K_B of a converged relaxation)")
    number("stressTolerance", stressTolerance, lambda v: 0 < v < 1, "a relative tolerance in (0, 1)")
    if stresses is not None:
        entries = list(stresses) if isinstance(stresses, (list, tuple)) else [stresses]
        stresses = []
        for s in entries:
            try:
                stresses.append(float(s))
            except (TypeError, ValueError):
                raise ValueError("yadefiber.engines.FiberPeriIsoCompressor: stresses entry %r; allowed: finite "
                                 "numbers < 0 (compression is negative, as in YADE)" % (s,)) from None
        for s in stresses:
            if not (math.isfinite(s) and s < 0):
                raise ValueError("yadefiber.engines.FiberPeriIsoCompressor: stresses entry %r; allowed: finite and "
                                 "< 0 (compression is negative, as in YADE)" % (s,))
        if not stresses:
            raise ValueError("yadefiber.engines.FiberPeriIsoCompressor: stresses=[]; allowed: at least one target")
    schedule = []
    if goal is not None:
        schedule = densitySchedule(net.density, goal, increment)
    comp = FiberIsoCompressor(net, relax=relax, tolerance=tolerance, maxSteps=maxSteps, **compressorOptions)
    e = C()
    e._setup(uuid.uuid4().hex[:12], net, None, mirrorEvery, plotEvery, doneHook, label, dead, iterPeriod, initRun)
    e.compressor = comp
    e.goal = None if goal is None else float(goal)
    e.stresses = stresses
    e.increment = float(increment)
    e.stressTolerance = float(stressTolerance)
    e.schedule = schedule
    e.schedule0 = float(net.density)
    e.index = 0
    e._gen = None
    e.genStart = None
    e.genStartState = None
    O, _ = _view._yade("FiberPeriIsoCompressor")
    e._show(O, forceMirror=True)
    return _register(e)


class _EngineFactory(type):
    """Metaclass of the engine factories. Calling FiberRelaxer(...) makes a PyRunner subclass instance (the class
    exists only inside yade, so the factory is a class of its own); isinstance(engine, FiberRelaxer) tells the
    engine's kind."""

    def __instancecheck__(cls, obj):
        return getattr(obj, "kind", None) == cls._kind and getattr(obj, "key", None) in _engines


class FiberRelaxer(metaclass=_EngineFactory):
    _kind = "relaxer"
    __doc__ = _makeRelaxer.__doc__
    __signature__ = inspect.signature(_makeRelaxer)

    def __new__(cls, *args, **kw):
        return _makeRelaxer(*args, **kw)


class FiberPeriIsoCompressor(metaclass=_EngineFactory):
    _kind = "compressor"
    __doc__ = _makeCompressor.__doc__
    __signature__ = inspect.signature(_makeCompressor)

    def __new__(cls, *args, **kw):
        return _makeCompressor(*args, **kw)


# ---- registry, save and restore -------------------------------------------------------------------
def engine(what):
    """The fiber engine of this session named by its key, its label, or itself (KeyError otherwise)."""
    if isinstance(what, str) and what in _engines:
        return _engines[what]
    key = _keyOf(what)
    if key in _engines:
        return _engines[key]
    for e in _engines.values():
        if isinstance(what, str) and e.label == what:
            return e
    raise KeyError("yadefiber.engines: %r is not a fiber engine of this session (keys: %s); after O.load call "
                   "yadefiber.engines.restore()" % (what, sorted(_engines)))


def fiberEngines():
    """The fiber engines of ``O.engines``, in their order."""
    O, _ = _view._yade("fiberEngines")
    return [_engines[k] for k in (_keyOf(e) for e in O.engines) if k in _engines]


def detach(what):
    """Remove a fiber engine (object, key or label) from ``O.engines`` and from this module's registry."""
    O, _ = _view._yade("detach")
    e = engine(what)
    O.engines = [x for x in O.engines if _keyOf(x) != e.key]
    del _engines[e.key]


def _encode(obj):
    def conv(o):
        if isinstance(o, np.ndarray):
            a = np.ascontiguousarray(o)
            return {"__ndarray__": base64.b64encode(a.tobytes()).decode("ascii"), "dtype": a.dtype.str,
                    "shape": list(a.shape)}
        if isinstance(o, np.generic):
            return o.item()
        raise TypeError("yadefiber.engines: cannot save a %s in O.tags" % type(o).__name__)
    return json.dumps(obj, default=conv)


def _decode(text):
    def hook(d):
        if "__ndarray__" in d:
            return np.frombuffer(base64.b64decode(d["__ndarray__"]), dtype=np.dtype(d["dtype"])).reshape(d["shape"]).copy()
        return d
    return json.loads(text, object_hook=hook)


def sync():
    """Write the state of every fiber engine of ``O.engines`` into ``O.tags`` (what ``O.save`` then keeps).

    Called by ``O.save`` and ``O.saveTmp`` themselves (wrapped by this module); returns the keys written.
    Tags of fiber engines no longer in ``O.engines`` are emptied."""
    O, _ = _view._yade("sync")
    present = [k for k in (_keyOf(e) for e in O.engines) if k in _engines]
    for k in list(O.tags.keys()):
        if k.startswith(TAG_PREFIX) and k[len(TAG_PREFIX):] not in present and O.tags[k]:
            O.tags[k] = ""
    for k in present:
        O.tags[TAG_PREFIX + k] = _encode(_engines[k]._state())
    return present


_omegaHooks = {}


def _forgetLoaded():
    """After a scene was loaded: the fiber engines of this session whose keys the loaded O.engines holds are
    the saved ones' ancestors, in a later state; drop them so that their PyRunners ask for restore() instead
    of running on from the in-memory state."""
    import builtins
    O = getattr(builtins, "O", None)
    if O is None:
        return
    for k in (_keyOf(e) for e in O.engines):
        _engines.pop(k, None)


def _settle(O):
    """Return once YADE's simulation thread is out of its engine loop. ``O.wait()`` returns as soon as the
    loop's running flag drops, and ``O.pause()`` called by an engine (a ``doneHook``) drops it at once, while
    the engines after it in that iteration still run. Until they end, the script's next line (``O.save``, a
    read of the network, the end of the script, which finalizes Python under a thread still in a PyRunner
    and aborts the process) would race them. ``O.subStep`` is -1 outside the loop (with ``O.subStepping``
    off, which this leaves alone). A Ctrl-C meanwhile is kept and raised once the thread is out."""
    import time
    interrupted = None
    while O.subStep != -1 and not O.subStepping and not O.running:
        try:
            time.sleep(0.005)
        except KeyboardInterrupt as e:
            interrupted = e
    if interrupted is not None:
        raise interrupted


def _wait(O, origWait):
    """YADE's ``O.wait()``, made to end cleanly on Ctrl-C and to return only outside the engine loop.

    YADE's wait polls the running flag in C++ with the interpreter's lock released, so Ctrl-C is seen only
    when the run ends. Here it runs in a helper thread while the main thread waits interruptibly. On Ctrl-C
    the simulation is paused, which takes effect at the end of the current iteration (for a fiber compressor,
    its increment); once the thread is out of the loop KeyboardInterrupt is raised, with the scene at an
    iteration's end (O.save then saves a state that restore() continues). Otherwise the helper's result is
    returned or its exception (an engine's error) raised, as YADE's own wait does."""
    import sys
    import threading
    out = {}

    def helper():
        try:
            origWait(O)
        except BaseException as e:  # handed to the main thread
            out["error"] = e
    t = threading.Thread(target=helper, name="yadefiber-wait", daemon=True)
    t.start()
    try:
        while t.is_alive():
            t.join(0.05)
    except KeyboardInterrupt:
        sys.stderr.write("yadefiber.engines: Ctrl-C: the simulation stops at the end of its current iteration "
                         "(iteration %d)\n" % O.iter)
        O.pause()
        while t.is_alive():
            try:
                t.join(0.05)
            except KeyboardInterrupt:
                pass
        _settle(O)
        raise
    if "error" in out:
        raise out["error"]
    _settle(O)


def _pauseAtExit():
    """At the interpreter's exit with the loop still running (a script that ended after ``O.run(n)``
    without waiting): pause it and let the iteration end, so that Python is not finalized under the
    simulation thread in a PyRunner (which aborts the process, as with YADE's own engines)."""
    import builtins
    import sys
    O = getattr(builtins, "O", None)
    if O is None or not O.running:
        return
    sys.stderr.write("yadefiber.engines: the script ended with the simulation running: it stops at the end of "
                     "its current iteration (iteration %d)\n" % O.iter)
    O.pause()
    _settle(O)


def _installOmegaHooks():
    if _omegaHooks:
        return
    import atexit
    import yade.wrapper
    Om = yade.wrapper.Omega
    origWait, origRun = Om.wait, Om.run
    atexit.register(_pauseAtExit)

    def wait(self, _orig=origWait):
        _wait(self, _orig)

    def run(self, nSteps=-1, wait=False, _orig=origRun):
        _orig(self, nSteps, False)
        if wait:
            self.wait()
    wait.__doc__ = (origWait.__doc__ or "") + ("\n(yadefiber: also waits until the iteration in progress, "
                                               "paused from within by an engine, has run its last engine; "
                                               "Ctrl-C pauses at the end of the current iteration and raises "
                                               "KeyboardInterrupt.)")
    run.__doc__ = (origRun.__doc__ or "") + "\n(yadefiber: with wait, as O.wait().)"
    _omegaHooks["wait"], _omegaHooks["run"] = origWait, origRun
    Om.wait, Om.run = wait, run
    for name in ("save", "saveTmp"):
        orig = getattr(Om, name)

        def wrapped(self, *args, _orig=orig, **kw):
            if _engines:
                sync()
            return _orig(self, *args, **kw)
        wrapped.__doc__ = (orig.__doc__ or "") + "\n(yadefiber: writes the fiber engines' state into O.tags first.)"
        _omegaHooks[name] = orig
        setattr(Om, name, wrapped)
    for name in ("load", "loadTmp", "reload"):
        orig = getattr(Om, name)

        def wrappedLoad(self, *args, _orig=orig, **kw):
            r = _orig(self, *args, **kw)
            _forgetLoaded()
            return r
        wrappedLoad.__doc__ = (orig.__doc__ or "") + ("\n(yadefiber: the fiber engines of the loaded scene then need "
                                                      "yadefiber.engines.restore().)")
        _omegaHooks[name] = orig
        setattr(Om, name, wrappedLoad)


def _rebuild(d):
    from .compress import FiberIsoCompressor
    R, C = _engineClasses()
    net = _state.networkFromState(d["net"])
    s = d["settings"]
    if d["kind"] == "relaxer":
        e = R()
        e._setup(d["key"], net, int(s["stepsPerIteration"]), s["mirrorEvery"], s["plotEvery"], s["doneHook"], None,
                 False, 1, True)
        e.integrator = _state.integratorFromState(d["integrator"])
        e.lastResult = None
    elif d["kind"] == "compressor":
        c = d["compressor"]
        relaxer = _state.integratorFromState(c["relaxer"])
        opts = {k: c[k] for k in ("effectiveDiameter", "stabilityTolerance", "retainFraction", "trace", "freeStop",
                                  "checkpoint", "checkpointEvery")}
        comp = FiberIsoCompressor(net, relax=c["relax"] or "fire", tolerance=c["tolerance"], maxSteps=c["maxSteps"],
                                  relaxer=relaxer, **opts)
        comp.rows, comp.traces, comp.partial, comp.wallTotal = c["rows"], c["traces"], c["partial"], c["wallTotal"]
        e = C()
        e._setup(d["key"], net, None, s["mirrorEvery"], s["plotEvery"], s["doneHook"], None, False, 1, True)
        e.compressor = comp
        ctl = d["control"]
        e.goal, e.stresses, e.increment = ctl["goal"], ctl["stresses"], ctl["increment"]
        e.stressTolerance, e.schedule, e.schedule0, e.index = (ctl["stressTolerance"], list(ctl["schedule"]),
                                                                ctl["schedule0"], int(ctl["index"]))
        e._gen = None
        e.genStart = e.genStartState = None
        if ctl.get("genStart") is not None:  # in the middle of a stress target: rebuild its bracket
            e.genStartState = [float(v) for v in ctl["genStartState"]]
            e._newTarget(replay=comp.rows[int(ctl["genStart"]):])
            e.genStart = int(ctl["genStart"])
    else:
        raise _state.StateError("yadefiber.engines: saved engine of unknown kind %r" % (d.get("kind"),))
    e._setCommon(d)
    return e


def restore():
    """After ``O.load`` (in any session): rebuild the fiber engines from the state ``O.save`` kept in ``O.tags``.

    Each plain PyRunner of ``O.engines`` that was a fiber engine is replaced, at its place and with its
    PyRunner attributes (label, dead, iterPeriod, iterLast, ...), by the rebuilt engine; the mirrored bodies
    are recognised as the new network's. ``O.run`` then continues where the saved scene stopped. Returns the
    restored engines, in ``O.engines`` order. Raises :class:`yadefiber.state.StateError` for a fiber engine in
    ``O.engines`` without saved state (a scene saved without this module's ``O.save`` hook)."""
    O, _ = _view._yade("restore")
    _installOmegaHooks()
    engs = list(O.engines)
    out = []
    for i, old in enumerate(engs):
        key = _keyOf(old)
        if key is None:
            continue
        tag = TAG_PREFIX + key
        text = O.tags[tag] if O.tags.has_key(tag) else ""
        if not text:
            raise _state.StateError("yadefiber.engines.restore: O.engines[%d] is the fiber engine %s, but O.tags has "
                                    "no saved state for it (%r); was the scene saved with O.save after import "
                                    "yadefiber.engines?" % (i, key, tag))
        e = _rebuild(_decode(text))
        for a in _PYRUNNER_ATTRS:
            setattr(e, a, getattr(old, a))
        _engines[key] = e
        engs[i] = e
        out.append(e)
    O.engines = engs
    return out
