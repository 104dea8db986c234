"""Isostatic compression of fiber networks: the reference protocol as a controller.

:class:`FiberIsoCompressor` plays the part of YADE's ``PeriIsoCompressor`` for a
:class:`yadefiber.FiberNetwork`: the cell is changed in increments; at the start of each
increment every fiber is translated rigidly so that its centre of mass follows the affine map
(the fiber keeps its shape), velocities are zeroed, and the network is relaxed statically
(FIRE or the reference quenched Verlet). After every increment the observables are recorded
(:func:`observe`) and, when a checkpoint directory is given, the state is saved atomically.

Usage::

    import yadefiber
    from yadefiber.compress import FiberIsoCompressor, densitySchedule
    net = yadefiber.FiberNetwork.random(nFibers=400, alpha=20, density=0.1, seed=1, overlap=False)
    comp = FiberIsoCompressor(net, relax="fire", tolerance=1e-5, maxSteps=100000)
    for row in comp.compress(densitySchedule(0.1, 0.5, 0.05)):
        print(row["density"], row["contacts_per_fiber"])
    print(detectTransition(comp.rows))

Definitions (also in the CSV written by ``scripts/compress.py``):

- contacts per fiber z = 2 C / N_F, C counted by :meth:`FiberNetwork.contacts` (node pairs
  closer than ``effectiveDiameter``, default 0.996 D; pairs adjacent along both fibers are one
  contact);
- energies per fiber, split into stretch, bend and contact;
- pressure P = tr(W)/(3V) from the virial, positive in compression (YADE's stress sign is the
  opposite: ``net.stress()`` is negative in compression);
- bulk modulus B = V d^2E/dV^2 = -V dP/dV = dP/d(ln rho), taken from the relaxed P(rho) curve as
  the backward difference (P_k - P_{k-1}) / ln(rho_k / rho_{k-1}), i.e. B at the geometric mean
  density of increments k-1 and k (empty for the first increment);
- contacts_start: z right after the affine map of the increment, before its relaxation;
- stable: the contact number "stabilizes within the increment" (the reference's end of the
  transition), read on the relaxation itself: the relaxation keeps at least ``retainFraction``
  (default 0.9) of the contacts present at the start of the increment, z >= retainFraction *
  contacts_start, and the increment converged or its z changed by at most
  ``stabilityTolerance`` (relative) between the middle and the end of its step budget. In the
  free-fiber state the relaxation removes the contacts the affine step made (z_end / z_start ~ 0);
  in the entangled state it keeps them (ratio ~ 1); in the transition region it removes part.
  Converged relaxations make the middle/end test void, which is why the start/end one exists.
"""
import json
import math
import os
import time

import numpy as np

from ._yadefiber import FireIntegrator, QuenchedVerletIntegrator, FiberNetwork
from ._version import __version__
from . import state as _state

CSV_COLUMNS = ["increment", "density", "contacts_per_fiber", "contacts_start", "contacts_mid", "energy_per_fiber", "e_stretch",
               "e_bend", "e_contact", "pressure", "bulk_modulus", "max_stretch_strain", "residual", "steps",
               "converged", "stable", "wall_s", "early_stop", "contacts_change"] + \
    ["contacts_d%04d" % round(1000 * d) for d in (0.99, 0.999)] + \
    ["contacts_overlap", "pairs_per_fiber", "self_contacts", "image_contacts"]

#: Columns of a trace (``FiberIsoCompressor(trace=True)``): the state at log-spaced steps inside
#: every increment (see :func:`traceSteps`).
TRACE_COLUMNS = ["increment", "phase", "density", "step", "contacts_per_fiber", "energy_per_fiber", "e_contact",
                 "pressure", "residual"]

#: The trace points of one decade of steps, times 10^k: the R10 preferred numbers, which hold
#: the reference's 1, 2 and 5 x 10^k.
TRACE_MANTISSAS = (1.0, 1.25, 1.6, 2.0, 2.5, 3.2, 4.0, 5.0, 6.3, 8.0)


class CheckpointError(ValueError):
    """A checkpoint file is missing, truncated, corrupted or of another format."""


def densitySchedule(rho0, rho1, increment):
    """Densities rho0 (1+increment)^k, k = 1, 2, ..., ending exactly at rho1.

    rho0, rho1 in (0, 1); increment > 0 is the relative density step. rho1 < rho0 gives an
    unloading (decompression) schedule with factors (1+increment)^-k. rho0 itself is not part
    of the schedule (it is the starting state)."""
    for name, v in (("rho0", rho0), ("rho1", rho1)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and 0 < v < 1):
            raise ValueError("invalid %s = %r: must be a relative density in (0, 1)" % (name, v))
    if not (isinstance(increment, (int, float)) and math.isfinite(increment) and 0 < increment < 1):
        raise ValueError("invalid increment = %r: must be a relative density step in (0, 1)" % (increment,))
    if rho0 == rho1:
        raise ValueError("invalid rho1 = %r: must differ from rho0 = %r" % (rho1, rho0))
    n = int(math.ceil(abs(math.log(rho1 / rho0)) / math.log1p(increment) - 1e-9))
    f = (1 + increment) if rho1 > rho0 else 1 / (1 + increment)
    out = [rho0 * f ** k for k in range(1, n)]
    out.append(rho1)
    return out


def traceSteps(maxSteps):
    """The steps inside an increment at which a trace records the state: m x 10^k for the
    mantissas of TRACE_MANTISSAS (1, 1.25, 1.6, 2, ..., 8), up to maxSteps, and maxSteps // 2 and
    maxSteps themselves (the budget's middle, where contacts_mid is read, and its end). Sorted,
    without repeats."""
    if isinstance(maxSteps, bool) or not isinstance(maxSteps, (int, np.integer)) or maxSteps < 1:
        raise ValueError("invalid maxSteps = %r: must be an integer >= 1" % (maxSteps,))
    pts = {int(maxSteps), int(maxSteps) // 2}
    k = 0
    while 10 ** k <= maxSteps:
        pts.update(int(round(m * 10 ** k)) for m in TRACE_MANTISSAS if round(m * 10 ** k) <= maxSteps)
        k += 1
    return sorted(p for p in pts if p >= 1)


def traceChange(trace, decades=1.0):
    """Relative change of the contact number over the last ``decades`` of steps of one
    increment's trace (rows with 'step' and 'contacts_per_fiber', in step order): the slope of a
    least-squares line through z against log10(step) over the trace points in
    [s_end 10^-decades, s_end], times ``decades``, divided by the mean z there (by 2/N_F-like
    floor 1e-12 when z is 0 throughout: a change of 0). A line rather than the two end points, so
    that noise around a plateau does not read as a trend. None with fewer than 2 such points."""
    pts = [(r["step"], r["contacts_per_fiber"]) for r in trace if r["step"] > 0]
    if not pts:
        return None
    end = pts[-1][0]
    last = [(math.log10(s), z) for s, z in pts if s >= end * 10 ** (-decades) * (1 - 1e-12)]
    if len(last) < 2:
        return None
    x = np.array([p[0] for p in last])
    y = np.array([p[1] for p in last])
    if np.ptp(x) == 0:
        return None
    slope = np.polyfit(x, y, 1)[0]
    mean = float(np.mean(y))
    if mean <= 0:
        return 0.0
    return abs(slope) * decades / mean


def traceStable(trace, f, decades=1.0):
    """The reference's criterion on one increment's trace: its contact number "stabilizes within
    the increment", i.e. traceChange(trace, decades) <= f. False when the trace is too short to
    tell."""
    c = traceChange(trace, decades)
    return c is not None and c <= f


def makeRelaxer(relax, tolerance, **kw):
    """'fire' -> FireIntegrator, 'quench' -> QuenchedVerletIntegrator (tolerance 0 = full budget)."""
    if relax == "fire":
        if not tolerance or tolerance <= 0:
            raise ValueError("invalid tolerance = %r: FIRE needs a tolerance > 0" % (tolerance,))
        return FireIntegrator(tolerance=tolerance, **kw)
    if relax == "quench":
        return QuenchedVerletIntegrator(tolerance=tolerance or 0.0, **kw)
    raise ValueError("invalid relax = %r: must be 'fire' or 'quench'" % (relax,))


def observe(net, effectiveDiameter=None):
    """Observables of the current state: dict with density, contacts_per_fiber, energies per
    fiber (energy_per_fiber, e_stretch, e_bend, e_contact), pressure, max_stretch_strain."""
    nf = net.numFibers
    e = net.energy()
    c = net.contacts(effectiveDiameter)
    return {
        "density": net.density,
        "contacts_per_fiber": c["perFiber"],
        "energy_per_fiber": e["total"] / nf,
        "e_stretch": e["stretch"] / nf,
        "e_bend": e["bend"] / nf,
        "e_contact": e["contact"] / nf,
        "pressure": net.pressure(),
        "max_stretch_strain": net.maxStretchStrain(),
    }


#: The trace criterion's default tolerance: z changes by at most 1 % over the last decade of the
#: step budget (fixed before any run of the reference protocol was made; report.py shows how
#: the result moves with it).
TRACE_TOLERANCE = 0.01


def traceSettled(row, f=TRACE_TOLERANCE):
    """True when the row's relaxation ended exactly relaxed (converged) or its contact number
    changed by at most f over the last decade of its steps (the row's contacts_change, from its
    trace); False without a trace."""
    c = row.get("contacts_change")
    return bool(row.get("converged")) or (c is not None and c <= f)


def contactDefinitions(net):
    """The contact number under other definitions than the default rule (for the study of how
    the caging number depends on it): z = 2C/N_F with effective diameters 0.99 D and 0.999 D
    (contacts_d0990, contacts_d0999) and D itself, every overlapping pair, i.e. every pair that
    carries a Hertz force (contacts_overlap); node pairs closer than 0.996 D counted without
    merging adjacent ones, per fiber (pairs_per_fiber = 2 x pairs / N_F); and, under the default
    rule, the number of contacts of a fiber with itself (self_contacts) and of those the ones
    with its own periodic image (image_contacts: the pair's nodes are at least D apart along
    the unwrapped fiber, so they touch only across the cell)."""
    D, nf = net.D, net.numFibers
    out = {"contacts_d%04d" % round(1000 * d): net.contacts(d * D)["perFiber"] for d in (0.99, 0.999)}
    out["contacts_overlap"] = net.contacts(D)["perFiber"]
    c = net.contacts(0.996 * D)
    out["pairs_per_fiber"] = 2.0 * c["numClosePairs"] / nf
    own = [(i, j) for i, j, fi, fj, _ in c["contacts"] if fi == fj]
    pos = np.asarray(net.pos)
    out["self_contacts"] = len(own)
    out["image_contacts"] = sum(1 for i, j in own if np.linalg.norm(pos[i] - pos[j]) >= D)
    return out


def detectTransition(rows, zMin=1.0, pressureThreshold=1e-6, traceTolerance=TRACE_TOLERANCE, retainFraction=0.9):
    """Packing density rho_c and caging number from a compression record, by several criteria.

    reference: the first increment that is ``stable`` (see module doc) with at least zMin
        contacts per fiber: the end of the transition region, where "the number of contacts
        stabilizes within the increment" (Rodney et al. 2005), read with this project's
        start/end retain condition.
    trace: the first increment with at least zMin contacts per fiber whose contact number
        changed by at most traceTolerance over the last decade of its steps (the row's
        contacts_change, recorded by a traced run; :func:`traceStable`): the reference's
        criterion and nothing else. None for a run without traces.
    trace_retain: trace, and the relaxation kept at least retainFraction of the contacts present
        right after the affine map (the reference criterion's extra condition, as a variant).
    primary: the criterion of the headline packing density and caging number: trace for a
        traced run, reference otherwise.
    pressure: the first relaxed increment whose pressure exceeds pressureThreshold (in
        K_B / D^3); relaxed = converged, or settled by the trace criterion on a traced run
        (a fixed-budget run converges only where it stopped early).
    energy: the zero of the E/N_F ~ (rho - rho_c)^2 fit over relaxed increments (as for
        pressure; see energyScalingTransition).
    Returns a dict {criterion: {"packing_density", "caging_number", "increment"} or None}."""
    def pick(pred):
        for r in rows:
            if pred(r):
                return {"packing_density": r["density"], "caging_number": r["contacts_per_fiber"],
                        "increment": r["increment"]}
        return None
    rows = [r for r in rows if r.get("phase", "load") == "load"]
    traced = any(r.get("contacts_change") is not None for r in rows)
    ref = pick(lambda r: r["stable"] and r["contacts_per_fiber"] >= zMin)
    settled = (lambda r: traceSettled(r, traceTolerance)) if traced else (lambda r: bool(r["converged"]))
    out = {"reference": ref}
    if traced:
        out["trace"] = pick(lambda r: r["contacts_per_fiber"] >= zMin and traceSettled(r, traceTolerance))
        out["trace_retain"] = pick(lambda r: r["contacts_per_fiber"] >= zMin and traceSettled(r, traceTolerance)
                                   and r["contacts_per_fiber"] >= retainFraction * r["contacts_start"])
    out["primary"] = out["trace"] if traced else ref
    out["pressure"] = pick(lambda r: settled(r) and r["pressure"] > pressureThreshold)
    out["energy"] = energyScalingTransition(rows, zMin, relaxed=settled)
    return out


def energyScalingTransition(rows, zMin=1.0, points=6, relaxed=None):
    """rho_c from the reference's scaling E/N_F ~ (rho - rho_c)^2: a least-squares line through
    sqrt(E/N_F) against rho over the first ``points`` relaxed increments (``relaxed(row)``,
    default: converged) with at least zMin contacts per fiber, extrapolated to zero; the caging
    number is z interpolated linearly at that rho_c (increments in density order). None when
    fewer than 3 such increments exist."""
    relaxed = relaxed or (lambda r: bool(r["converged"]))
    ent = [r for r in rows if relaxed(r) and r["contacts_per_fiber"] >= zMin and r.get("energy_per_fiber", 0) > 0]
    ent = ent[:points]
    if len(ent) < 3:
        return None
    x = np.array([r["density"] for r in ent])
    y = np.sqrt(np.array([r["energy_per_fiber"] for r in ent]))
    a, b = np.polyfit(x, y, 1)
    if not a > 0:
        return None
    rhoc = -b / a
    ordered = sorted(rows, key=lambda r: r["density"])
    z = float(np.interp(rhoc, [r["density"] for r in ordered], [r["contacts_per_fiber"] for r in ordered]))
    return {"packing_density": float(rhoc), "caging_number": z, "increment": None, "points": len(ent)}


class FiberIsoCompressor:
    """Strain- or stress-controlled isostatic compression of a FiberNetwork.

    net: the FiberNetwork (changed in place).
    relax: 'fire' (default) or 'quench' (the reference quenched Verlet), or an integrator.
    tolerance: residual max|F_i| D/K_B at which an increment counts as relaxed (default 1e-5;
        0 with 'quench' runs the whole budget, as the reference's fixed 2e6 steps).
    maxSteps: step budget per increment (default 100000). The budget is spent in two halves;
        the contact number after the first half is recorded as contacts_mid.
    effectiveDiameter: contact distance (default 0.996 D).
    stabilityTolerance: relative change of the contact number between the two halves below
        which an unconverged increment still counts as stable (default 0.01).
    retainFraction: fraction of the contacts present after the affine map that the relaxation
        must keep for the increment to count as stable (default 0.9; see the module doc).
    checkpoint: path of a checkpoint file written atomically after every increment, or None.
    onIncrement: callable(row) after every increment (progress, YADE view refresh, plots).
    trace: record the state at the steps of :func:`traceSteps` inside every increment, in
        ``traces`` (rows of TRACE_COLUMNS). The relaxation is then run in chunks between those
        steps; for quenched Verlet this gives the same trajectory, bit for bit, as one run.
    freeStop: with trace, end an increment early at a trace point where it is exactly relaxed:
        no contact (effectiveDiameter rule) and a residual max|F| D/K_B below freeStop (the
        reference protocol's 1e-10); such an increment is recorded with converged and
        early_stop true. None (default): never.
    checkpointEvery: with trace and quenched Verlet, also checkpoint inside an increment, at the
        first trace point at least this many seconds after the last checkpoint (default 60), so
        that a killed run loses at most that much; --resume continues the increment exactly
        (quenched Verlet's state is the positions and velocities).
    """

    def __init__(self, net, relax="fire", tolerance=1e-5, maxSteps=100000, effectiveDiameter=None,
                 stabilityTolerance=0.01, checkpoint=None, onIncrement=None, relaxer=None, retainFraction=0.9,
                 trace=False, freeStop=None, checkpointEvery=60.0):
        """See the class doc; relaxer (optional) replaces the integrator made from relax and
        tolerance. Raises ValueError naming a bad parameter."""
        if not isinstance(net, FiberNetwork):
            raise TypeError("net must be a yadefiber.FiberNetwork, not %s" % type(net).__name__)
        if isinstance(maxSteps, bool) or not isinstance(maxSteps, (int, np.integer)) or maxSteps < 1:
            raise ValueError("invalid maxSteps = %r: must be an integer >= 1 (steps per increment)" % (maxSteps,))
        if not (isinstance(tolerance, (int, float)) and math.isfinite(tolerance) and tolerance >= 0):
            raise ValueError("invalid tolerance = %r: must be finite and >= 0" % (tolerance,))
        if effectiveDiameter is not None and not (0 < effectiveDiameter <= net.D):
            raise ValueError("invalid effectiveDiameter = %r: must be in (0, D] with D = %r" % (effectiveDiameter, net.D))
        if not (0 <= stabilityTolerance < 1):
            raise ValueError("invalid stabilityTolerance = %r: must be in [0, 1)" % (stabilityTolerance,))
        if isinstance(retainFraction, bool) or not (isinstance(retainFraction, (int, float)) and 0 <= retainFraction <= 1):
            raise ValueError("invalid retainFraction = %r: must be in [0, 1]" % (retainFraction,))
        self.net = net
        self.relax = relax
        self.tolerance = float(tolerance)
        self.relaxer = relaxer if relaxer is not None else makeRelaxer(relax, tolerance)
        self.maxSteps = int(maxSteps)
        self.effectiveDiameter = effectiveDiameter
        self.stabilityTolerance = stabilityTolerance
        self.retainFraction = float(retainFraction)
        self.checkpoint = checkpoint
        self.onIncrement = onIncrement
        if freeStop is not None and not (isinstance(freeStop, (int, float)) and math.isfinite(freeStop)
                                         and freeStop > 0):
            raise ValueError("invalid freeStop = %r: must be a residual > 0, or None" % (freeStop,))
        if freeStop is not None and not trace:
            raise ValueError("invalid freeStop = %r: needs trace=True (it is checked at the trace points)" % (freeStop,))
        if not (isinstance(checkpointEvery, (int, float)) and checkpointEvery >= 0):
            raise ValueError("invalid checkpointEvery = %r: must be a number of seconds >= 0" % (checkpointEvery,))
        self.trace = bool(trace)
        self.freeStop = freeStop
        self.checkpointEvery = float(checkpointEvery)
        self.rows = []
        self.traces = []
        #: the increment in progress, as checkpointed inside it (None between increments)
        self.partial = None
        self.wallTotal = 0.0

    # ---- one increment -------------------------------------------------------------------
    def relaxHere(self):
        """Relax the current state with the step budget in two halves; returns
        (steps, residual, converged, contacts_mid). With trace, in chunks between the trace
        points instead (see :meth:`relaxTraced`)."""
        net = self.net
        net.vel[:] = 0.0
        if hasattr(self.relaxer, "restart"):
            self.relaxer.restart()  # a fresh minimisation per increment; the two halves continue it
        half = self.maxSteps // 2
        r1 = self.relaxer.run(net, half)
        zMid = net.contacts(self.effectiveDiameter)["perFiber"]
        steps, res, conv = r1.steps, r1.residual, r1.converged
        if not conv:
            r2 = self.relaxer.run(net, self.maxSteps - half)
            steps, res, conv = steps + r2.steps, r2.residual, r2.converged
        return steps, res, conv, zMid

    def _traceRow(self, part, step, residual):
        net = self.net
        nf = net.numFibers
        e = net.energy()
        row = {"increment": part["increment"], "phase": part["phase"], "density": net.density, "step": int(step),
               "contacts_per_fiber": net.contacts(self.effectiveDiameter)["perFiber"],
               "energy_per_fiber": e["total"] / nf, "e_contact": e["contact"] / nf, "pressure": net.pressure(),
               "residual": residual}
        part["trace"].append(row)
        return row

    def relaxTraced(self, part):
        """Relax the increment ``part`` (a dict: increment, phase, target, zStart, steps done,
        trace so far, zMid, wall) in chunks that end at the trace points, recording each; a
        partial checkpoint is written inside the increment (see checkpointEvery). Returns
        (steps, residual, converged, contacts_mid, early_stop)."""
        net = self.net
        fresh = part["steps"] == 0
        if fresh:
            net.vel[:] = 0.0
            if hasattr(self.relaxer, "restart"):
                self.relaxer.restart()
            self._traceRow(part, 0, self.relaxer.run(net, 0).residual)
        quench = isinstance(self.relaxer, QuenchedVerletIntegrator)
        lastSave = time.perf_counter()
        res, conv, early = part["trace"][-1]["residual"], False, False
        half = self.maxSteps // 2
        for target in traceSteps(self.maxSteps):
            if target <= part["steps"]:
                continue
            t0 = time.perf_counter()
            r = self.relaxer.run(net, target - part["steps"])
            part["steps"] += r.steps
            res, conv = r.residual, r.converged
            tr = self._traceRow(part, part["steps"], res)
            if target == half:
                part["zMid"] = tr["contacts_per_fiber"]
            part["wall"] += time.perf_counter() - t0
            if conv:
                break
            if self.freeStop is not None and tr["contacts_per_fiber"] == 0 and res < self.freeStop:
                conv = early = True
                break
            if (quench and self.checkpoint and part["steps"] < self.maxSteps
                    and time.perf_counter() - lastSave >= self.checkpointEvery):
                self.partial = part
                saveCheckpoint(self.checkpoint, net, self)
                lastSave = time.perf_counter()
        zMid = part["zMid"] if part["zMid"] is not None else part["trace"][-1]["contacts_per_fiber"]
        return part["steps"], res, conv, zMid, early

    def deform(self, targetDensity):
        """The cell change of one increment: isostatic, every cell vector scaled by
        (rho / targetDensity)^(1/3), each fiber translated rigidly with its centre on the affine
        map. Subclasses (yadefiber.mechanics.FiberUniaxialCompressor) change one axis only."""
        self.net.scaleCell((self.net.density / targetDensity) ** (1.0 / 3.0), "fibers")

    def extraObservables(self):
        """Observables a subclass adds to every row (a dict; none here)."""
        return {}

    def step(self, targetDensity, phase="load"):
        """Move to targetDensity (fibers translated rigidly with their centres on the affine
        map), relax, record and checkpoint; returns the row (dict)."""
        if not (0 < targetDensity < 1):
            raise ValueError("invalid targetDensity = %r: must be in (0, 1)" % (targetDensity,))
        t0 = time.perf_counter()
        net = self.net
        early = False
        part = self.partial
        if part is not None and (part["phase"] != phase or not math.isclose(part["target"], targetDensity,
                                                                            rel_tol=1e-12)):
            raise ValueError("the increment in progress (phase %s, density %r) is not the one asked for (phase %s, "
                             "density %r)" % (part["phase"], part["target"], phase, targetDensity))
        if part is None:
            self.deform(targetDensity)
            zStart = net.contacts(self.effectiveDiameter)["perFiber"]
        else:
            zStart = part["zStart"]
            t0 -= part["wall"]
        if self.trace:
            if part is None:
                part = {"increment": len(self.rows) + 1, "phase": phase, "target": targetDensity, "zStart": zStart,
                        "steps": 0, "trace": [], "zMid": None, "wall": 0.0}
            steps, res, conv, zMid, early = self.relaxTraced(part)
        else:
            steps, res, conv, zMid = self.relaxHere()
        row = {"increment": len(self.rows) + 1, "phase": phase}
        row.update(observe(net, self.effectiveDiameter))
        row["contacts_mid"] = zMid
        row["contacts_start"] = zStart
        z = row["contacts_per_fiber"]
        settled = conv or abs(z - zMid) <= self.stabilityTolerance * max(z, zMid, 2.0 / net.numFibers)
        row["stable"] = bool(settled and z >= self.retainFraction * zStart)
        row["bulk_modulus"] = None
        if self.rows:
            prev = self.rows[-1]
            dl = math.log(row["density"] / prev["density"])
            if dl != 0:
                row["bulk_modulus"] = (row["pressure"] - prev["pressure"]) / dl
        row.update({"residual": res, "steps": steps, "converged": bool(conv), "early_stop": bool(early)})
        row["contacts_change"] = traceChange(part["trace"]) if self.trace else None
        row.update(contactDefinitions(net))
        row.update(self.extraObservables())
        row["wall_s"] = time.perf_counter() - t0
        self.wallTotal += row["wall_s"]
        self.rows.append(row)
        if self.trace:
            self.traces.extend(part["trace"])
        self.partial = None
        if self.checkpoint:
            saveCheckpoint(self.checkpoint, net, self)
        if self.onIncrement:
            self.onIncrement(row)
        return row

    # ---- protocols -----------------------------------------------------------------------
    def compress(self, densities, phase="load"):
        """Strain control: one increment per target density (a generator of rows)."""
        for rho in densities:
            yield self.step(rho, phase)

    def compressToStress(self, stresses, increment=0.05, stressTolerance=0.02, maxIncrements=200):
        """Stress control, as PeriIsoCompressor's ``stresses``: for each target pressure P* of
        the list (K_B/D^3, > 0), compress (or decompress) until the relaxed pressure is within
        stressTolerance (relative) of P*. Steps of relative size ``increment`` in density until
        the target is bracketed, then secant steps in (ln rho, ln P). Yields the rows."""
        for P in stresses:
            if not (isinstance(P, (int, float)) and math.isfinite(P) and P > 0):
                raise ValueError("invalid stresses entry %r: target pressures must be finite and > 0" % (P,))
        for target in stresses:
            lo = hi = None  # (ln rho, ln P) on each side of the target
            for _ in range(maxIncrements):
                P = self.net.pressure()
                rho = self.net.density
                if abs(P - target) <= stressTolerance * target:
                    break
                pt = (math.log(rho), math.log(max(P, 1e-300)))
                if P < target:
                    lo = pt
                else:
                    hi = pt
                if lo and hi and abs(hi[0] - lo[0]) < 1e-4:
                    lo = hi = None  # bracket collapsed on unrelaxed states: bracket again
                if lo and hi and lo[1] > math.log(1e-290):
                    # secant in log-log between the bracketing states
                    s = (hi[1] - lo[1]) / (hi[0] - lo[0]) if hi[0] != lo[0] else 0
                    ln = lo[0] + (math.log(target) - lo[1]) / s if s > 0 else 0.5 * (lo[0] + hi[0])
                    # stay inside the bracket, away from its ends (a secant landing on an end
                    # would not move, relaxation history makes P(rho) slightly path dependent)
                    a, b = min(lo[0], hi[0]), max(lo[0], hi[0])
                    ln = min(max(ln, a + 0.1 * (b - a)), b - 0.1 * (b - a))
                    nxt = math.exp(ln)
                else:
                    nxt = rho * (1 + increment) if P < target else rho / (1 + increment)
                yield self.step(min(nxt, 0.99), "stress")
            else:
                raise RuntimeError("stress target %g not reached in %d increments" % (target, maxIncrements))


# ---- checkpoints ---------------------------------------------------------------------------
CHECKPOINT_FORMAT = "yadefiber-checkpoint-1"
#: The arrays of a checkpoint (yadefiber.state.networkState); the first four are in every one.
NETWORK_ARRAYS = ("pos", "vel", "fiberOffsets", "hSize", "fixedNodes", "externalNodes", "externalForces")
REQUIRED_ARRAYS = ("pos", "vel", "fiberOffsets", "hSize", "state")


def saveCheckpoint(path, net, compressor=None, extra=None):
    """Write the network (and the compressor's record) to path atomically: a temporary file in
    the same directory, flushed and fsync'ed, then renamed over path. The file is a numpy .npz
    (a zip archive whose members carry CRC-32 checksums)."""
    net_ = _state.networkState(net)
    state = {"format": CHECKPOINT_FORMAT, "version": __version__,
             "params": net_["params"], "settings": net_["settings"],
             "rows": compressor.rows if compressor else [],
             "traces": compressor.traces if compressor else [],
             "partial": compressor.partial if compressor else None,
             "wallTotal": compressor.wallTotal if compressor else 0.0,
             "extra": extra or {}}
    tmp = "%s.tmp.%d" % (path, os.getpid())
    try:
        with open(tmp, "wb") as f:
            np.savez(f, **{k: net_[k] for k in NETWORK_ARRAYS},
                     state=np.frombuffer(json.dumps(state).encode(), dtype=np.uint8))
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        # a full disk, an interrupt: leave no temporary file behind (the old checkpoint stands)
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def loadCheckpoint(path):
    """Read a checkpoint: returns (net, state) where state holds 'rows', 'traces', 'partial' (the
    increment in progress, or None), 'wallTotal', 'extra'.
    Raises CheckpointError naming the file for a missing, truncated or corrupted one."""
    if not os.path.exists(path):
        raise CheckpointError("checkpoint %s does not exist" % path)
    try:
        with np.load(path, allow_pickle=False) as z:
            # the fixed nodes and external forces were added to the format later: empty if absent
            arrays = {k: np.array(z[k]) for k in NETWORK_ARRAYS + ("state",) if k in z.files or k in REQUIRED_ARRAYS}
        state = json.loads(arrays["state"].tobytes().decode())
    except CheckpointError:
        raise
    except Exception as e:  # zipfile.BadZipFile, KeyError, ValueError, EOFError, zlib/CRC errors, JSON
        raise CheckpointError("checkpoint %s is truncated or corrupted (%s: %s); restart the run or use an "
                              "older copy" % (path, type(e).__name__, e)) from None
    if state.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError("checkpoint %s has format %r, expected %r" % (path, state.get("format"), CHECKPOINT_FORMAT))
    d = {k: v for k, v in arrays.items() if k != "state"}
    d["params"] = {k: state["params"][k] for k in _state.NETWORK_PARAMS}
    d["settings"] = state["settings"] if "settings" in state else {"skin": state["params"]["skin"]}
    net = _state.networkFromState(d)
    state.setdefault("traces", [])
    state.setdefault("partial", None)
    return net, state
