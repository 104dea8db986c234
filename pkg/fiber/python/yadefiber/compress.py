"""Isostatic compression of fiber networks: the reference protocol as a controller.

:class:`FiberIsoCompressor` plays the part of YADE's ``PeriIsoCompressor`` for a
:class:`yadefiber.FiberNetwork`: the cell is changed in increments; at the start of each
increment every fiber is translated rigidly so that its centre of mass follows the affine map
(the fiber keeps its shape), velocities are zeroed, and the network is relaxed statically
(FIRE or the reference quenched Verlet). After every increment the observables are recorded
(:func:`observe`) and, when a checkpoint directory is given, the state is saved atomically.

Usage (a doctest: ``tests/python/test_cli_docs.py`` runs it)::

    >>> import yadefiber
    >>> from yadefiber.compress import FiberIsoCompressor, densitySchedule, detectTransition
    >>> net = yadefiber.FiberNetwork.random(nFibers=30, alpha=6, density=0.3, seed=1)
    >>> comp = FiberIsoCompressor(net, relax="fire", maxSteps=5000)
    >>> for row in comp.compress(densitySchedule(0.3, 0.45, 0.2)):
    ...     print("%.3f %s" % (row["density"], row["contacts_per_fiber"] >= 0))
    0.360 True
    0.432 True
    0.450 True
    >>> sorted(detectTransition(comp.rows))
    ['energy', 'pressure', 'primary', 'reference']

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
import errno
import io
import json
import math
import numbers
import os
import time

import numpy as np

from ._yadefiber import FireIntegrator, QuenchedVerletIntegrator, FiberNetwork, InstabilityError
from ._version import __version__
from . import state as _state

CSV_COLUMNS = ["increment", "density", "contacts_per_fiber", "contacts_start", "contacts_mid", "energy_per_fiber", "e_stretch",
               "e_bend", "e_contact", "pressure", "bulk_modulus", "max_stretch_strain", "residual", "steps",
               "converged", "stable", "wall_s", "early_stop", "contacts_change"] + \
    ["contacts_d%04d" % round(1000 * d) for d in (0.99, 0.999)] + \
    ["contacts_overlap", "pairs_per_fiber", "self_contacts", "image_contacts"] + \
    ["stress_axial", "stress_lateral1", "stress_lateral2", "lateral_iterations",  # mechanics.FiberUniaxialCompressor
     "shear_modulus", "shear_modulus_affine",  # mechanics.ShearProbe, as an observer
     "porosity", "largest_pore", "mean_inscribed",  # pores, as an observer
     "pore_p10", "pore_median", "pore_p90", "mean_pore_size",
     "e_crosslink", "crosslinks"]  # cross-link energy per fiber and number of cross-links

#: Columns of a trace (``FiberIsoCompressor(trace=True)``): the state at log-spaced steps inside
#: every increment (see :func:`traceSteps`).
TRACE_COLUMNS = ["increment", "phase", "density", "step", "contacts_per_fiber", "energy_per_fiber", "e_contact",
                 "pressure", "residual"]

#: The trace points of one decade of steps, times 10^k: the R10 preferred numbers, which hold
#: the reference's 1, 2 and 5 x 10^k.
TRACE_MANTISSAS = (1.0, 1.25, 1.6, 2.0, 2.5, 3.2, 4.0, 5.0, 6.3, 8.0)


#: Default residual max|F_i| D/K_B ending an increment's relaxation, for the compressor and
#: scripts/compress.py alike. Ten times tighter than FireIntegrator's own default (1e-4, a
#: generic minimiser setting): the budget study of validation/REPORT.md finds rho_c unchanged
#: when 1e-5 is tightened to 1e-6 and moved by two increments when it is loosened to 1e-4.
TOLERANCE = 1e-5
#: Default step budget per increment (compressor and scripts/compress.py).
MAX_STEPS = 100000
#: Default stabilityTolerance (compressor and scripts/compress.py): relative change of the
#: contact number between the middle and the end of an unconverged increment's budget below
#: which it still counts as stable. 2 %: the setting of every validation run.
STABILITY_TOLERANCE = 0.02
#: Default retainFraction (compressor and scripts/compress.py), see the module doc.
RETAIN_FRACTION = 0.9
#: Longest density schedule :func:`densitySchedule` builds (increments); a longer one is refused
#: before any work, naming the parameter that makes it long.
MAX_SCHEDULE = 100000
#: Largest step budget per increment accepted (a limit of the bookkeeping, far beyond any run:
#: the reference protocol spends 2e6 steps per increment).
MAX_STEP_BUDGET = 10 ** 12
#: Density bounds of stress control (compressToStress's default rhoMin and rhoMax).
STRESS_RHO_MIN = 0.01
STRESS_RHO_MAX = 0.99


class CheckpointError(ValueError):
    """A checkpoint file is missing, truncated, corrupted or of another format."""


class StressControlError(RuntimeError):
    """Stress control cannot reach a target pressure: the target lies outside the pressures of
    the allowed density range, or inside a jump of P(rho), or was not reached in the allowed
    number of increments. The message names the target and the last state."""


class DirectoryLocked(RuntimeError):
    """An output directory is locked by another running process (see :class:`DirectoryLock`)."""


def _real(name, v, lo=None, hi=None, loOpen=False, hiOpen=False, allowed=None):
    """v as a float when it is a finite real number (Python or numpy, not bool) within the bounds;
    else ValueError (TypeError for a non-number) naming the parameter, its value and what is
    allowed."""
    if allowed is None:
        lo_ = "" if lo is None else ("%s%r" % ("(" if loOpen else "[", lo))
        hi_ = "" if hi is None else ("%r%s" % (hi, ")" if hiOpen else "]"))
        allowed = ("must be a finite number in %s, %s" % (lo_, hi_) if lo is not None and hi is not None else
                   "must be a finite number %s %r" % (">" if loOpen else ">=", lo) if lo is not None else
                   "must be a finite number")
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real):
        raise TypeError("invalid %s = %r (of type %s): %s" % (name, v, type(v).__name__, allowed))
    f = float(v)
    ok = math.isfinite(f)
    if ok and lo is not None:
        ok = f > lo if loOpen else f >= lo
    if ok and hi is not None:
        ok = f < hi if hiOpen else f <= hi
    if not ok:
        raise ValueError("invalid %s = %r: %s" % (name, v, allowed))
    return f


def _count(name, v, lo=1, hi=None):
    """v as an int when it is an integer (Python or numpy, not bool) in [lo, hi]; else ValueError
    (TypeError for a non-number) naming the parameter and its value."""
    allowed = "must be an integer >= %d" % lo + ("" if hi is None else " and <= %d" % hi)
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Integral):
        if isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_)):
            raise ValueError("invalid %s = %r: %s" % (name, v, allowed))
        raise TypeError("invalid %s = %r (of type %s): %s" % (name, v, type(v).__name__, allowed))
    if v < lo or (hi is not None and v > hi):
        raise ValueError("invalid %s = %r: %s" % (name, v, allowed))
    return int(v)


def scheduleLength(rho0, rho1, increment):
    """Number of increments of densitySchedule(rho0, rho1, increment), computed without building
    it (the arguments are validated as there)."""
    rho0 = _real("rho0", rho0, 0, 1, True, True, "must be a relative density in (0, 1)")
    rho1 = _real("rho1", rho1, 0, 1, True, True, "must be a relative density in (0, 1)")
    increment = _real("increment", increment, 0, 1, True, True, "must be a relative density step in (0, 1)")
    if rho0 == rho1:
        raise ValueError("invalid rho1 = %r: must differ from rho0 = %r" % (rho1, rho0))
    return max(1, int(math.ceil(abs(math.log(rho1 / rho0)) / math.log1p(increment) - 1e-9)))


def densitySchedule(rho0, rho1, increment):
    """Densities rho0 (1+increment)^k, k = 1, 2, ..., ending exactly at rho1.

    rho0, rho1 in (0, 1); increment > 0 is the relative density step. rho1 < rho0 gives an
    unloading (decompression) schedule with factors (1+increment)^-k. rho0 itself is not part
    of the schedule (it is the starting state). Numbers of any real type (numpy's too) are
    accepted. A schedule longer than MAX_SCHEDULE increments is refused (ValueError naming
    increment) before it is built."""
    n = scheduleLength(rho0, rho1, increment)
    rho0, rho1, increment = float(rho0), float(rho1), float(increment)
    if n > MAX_SCHEDULE:
        raise ValueError("invalid increment = %r: the schedule from rho0 = %r to rho1 = %r would have %d increments, "
                         "more than the limit of %d (yadefiber.compress.MAX_SCHEDULE); use a larger increment"
                         % (increment, rho0, rho1, n, MAX_SCHEDULE))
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
    fiber (energy_per_fiber, e_stretch, e_bend, e_contact, e_crosslink), pressure,
    max_stretch_strain, crosslinks (FiberNetwork.numCrossLinks)."""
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
        "e_crosslink": e["crosslink"] / nf,  # cross-link
        "crosslinks": net.numCrossLinks,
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


def criteriaText(retainFraction, stabilityTolerance):
    """The transition criteria in words, as the summaries of the main job and of the LAMMPS
    driver record them (a run's own values of the two settings)."""
    return {"reference": "first stable increment with >= 1 contact per fiber: its relaxation kept >= %g %% of the "
                         "contacts present after the affine map, and it converged or its contacts changed by <= %g %% "
                         "between the middle and the end of the budget" % (100 * retainFraction,
                                                                          100 * stabilityTolerance),
            "trace": "(traced runs) first increment with >= 1 contact per fiber whose contacts changed by <= %g %% "
                     "over the last decade of its steps (least-squares line through z against log10 step), or that "
                     "converged" % (100 * TRACE_TOLERANCE),
            "trace_retain": "(traced runs) the trace criterion, and the relaxation kept >= %g %% of the contacts "
                            "present after the affine map" % (100 * retainFraction),
            "primary": "the trace criterion on a traced run, else the reference criterion (headline packing density "
                       "and caging number)",
            "pressure": "first relaxed increment with contacts and pressure > 1e-6 K_B/D^3 (relaxed: converged, or on "
                        "a traced run settled by the trace criterion)",
            "energy": "zero of a line through sqrt(E/N_F) vs rho over the first 6 relaxed increments with >= 1 "
                      "contact per fiber (E ~ (rho - rho_c)^2; relaxed as for pressure)",
            "none": "a criterion is null when it is not met in the range run, or would give a caging number of 0"}


def transitionSummary(rows):
    """The transition part of a run's summary: packing_density, caging_number and transition, by
    every criterion of detectTransition."""
    tr = detectTransition(rows)
    return {"packing_density": {k: (v["packing_density"] if v else None) for k, v in tr.items()},
            "caging_number": {k: (v["caging_number"] if v else None) for k, v in tr.items()},
            "transition": tr}


def completeRow(row, previous, zMid, zStart, converged, stabilityTolerance, retainFraction, numFibers):
    """Add an increment's derived columns to its row (which has the observables): contacts_mid,
    contacts_start, stable (see the module doc) and bulk_modulus, the backward difference with
    the previous row (None for the first)."""
    row["contacts_mid"] = zMid
    row["contacts_start"] = zStart
    z = row["contacts_per_fiber"]
    settled = converged or abs(z - zMid) <= stabilityTolerance * max(z, zMid, 2.0 / numFibers)
    row["stable"] = bool(settled and z >= retainFraction * zStart)
    row["bulk_modulus"] = None
    if previous:
        dl = math.log(row["density"] / previous["density"])
        if dl != 0:
            row["bulk_modulus"] = (row["pressure"] - previous["pressure"]) / dl
    return row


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
    pressure: the first relaxed increment with contacts (z > 0) whose pressure exceeds
        pressureThreshold (in K_B / D^3); relaxed = converged, or settled by the trace criterion
        on a traced run (a fixed-budget run converges only where it stopped early).
    energy: the zero of the E/N_F ~ (rho - rho_c)^2 fit over relaxed increments (as for
        pressure; see energyScalingTransition).
    Only loading rows count (rows with a 'phase' other than 'load' are ignored). No criterion
    reports a transition with a caging number of 0 (a state without contacts is not entangled):
    such a result, like a criterion never met, is None ("no transition in range").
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
    out["pressure"] = pick(lambda r: settled(r) and r["contacts_per_fiber"] > 0 and r["pressure"] > pressureThreshold)
    out["energy"] = energyScalingTransition(rows, zMin, relaxed=settled)
    return {k: (v if v is not None and v["caging_number"] > 0 else None) for k, v in out.items()}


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
    tolerance: residual max|F_i| D/K_B at which an increment counts as relaxed (default
        TOLERANCE = 1e-5, see there; 0 with 'quench' runs the whole budget, as the reference's
        fixed 2e6 steps).
    maxSteps: step budget per increment (default MAX_STEPS = 100000, at most MAX_STEP_BUDGET).
        The budget is spent in two halves; the contact number after the first half is recorded
        as contacts_mid.
    effectiveDiameter: contact distance (default 0.996 D).
    stabilityTolerance: relative change of the contact number between the two halves below
        which an unconverged increment still counts as stable (default STABILITY_TOLERANCE =
        0.02).
    retainFraction: fraction of the contacts present after the affine map that the relaxation
        must keep for the increment to count as stable (default RETAIN_FRACTION = 0.9; see the
        module doc).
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

    def __init__(self, net, relax="fire", tolerance=TOLERANCE, maxSteps=MAX_STEPS, effectiveDiameter=None,
                 stabilityTolerance=STABILITY_TOLERANCE, checkpoint=None, onIncrement=None, relaxer=None,
                 retainFraction=RETAIN_FRACTION, trace=False, freeStop=None, checkpointEvery=60.0):
        """See the class doc; relaxer (optional) replaces the integrator made from relax and
        tolerance. Raises ValueError (TypeError for a value that is not a number) naming a bad
        parameter; numbers of any real type (numpy's too) are accepted."""
        if not isinstance(net, FiberNetwork):
            raise TypeError("net must be a yadefiber.FiberNetwork, not %s" % type(net).__name__)
        maxSteps = _count("maxSteps", maxSteps, 1, MAX_STEP_BUDGET)
        tolerance = _real("tolerance", tolerance, 0, allowed="must be finite and >= 0")
        if effectiveDiameter is not None:
            effectiveDiameter = _real("effectiveDiameter", effectiveDiameter, 0, net.D, loOpen=True,
                                      allowed="must be in (0, D] with D = %r" % net.D)
        stabilityTolerance = _real("stabilityTolerance", stabilityTolerance, 0, 1, hiOpen=True)
        retainFraction = _real("retainFraction", retainFraction, 0, 1)
        self.net = net
        self.relax = relax
        self.tolerance = tolerance
        self.relaxer = relaxer if relaxer is not None else makeRelaxer(relax, tolerance)
        self.maxSteps = maxSteps
        self.effectiveDiameter = effectiveDiameter
        self.stabilityTolerance = stabilityTolerance
        self.retainFraction = retainFraction
        self.checkpoint = checkpoint
        self.onIncrement = onIncrement
        #: callables (net, row) -> dict of further observables, merged into every row after the
        #: relaxation (e.g. yadefiber.mechanics.shearObserver, yadefiber.pores.observer)
        self.observers = []
        if freeStop is not None:
            freeStop = _real("freeStop", freeStop, 0, loOpen=True, allowed="must be a residual > 0, or None")
        if freeStop is not None and not trace:
            raise ValueError("invalid freeStop = %r: needs trace=True (it is checked at the trace points)" % (freeStop,))
        checkpointEvery = _real("checkpointEvery", checkpointEvery, 0, allowed="must be a number of seconds >= 0")
        self.trace = bool(trace)
        self.freeStop = freeStop
        self.checkpointEvery = float(checkpointEvery)
        self.rows = []
        self.traces = []
        #: the increment in progress, as checkpointed inside it (None between increments)
        self.partial = None
        #: the stress controller's state (:meth:`compressToStress`): targets, index of the
        #: current one, bracket lo/hi, increments spent on it; None before stress control
        self.stressControl = None
        self.wallTotal = 0.0

    # ---- one increment -------------------------------------------------------------------
    def relaxHere(self):
        """Relax the current state with the step budget in two halves; returns
        (steps, residual, converged, contacts_mid). A traced increment is relaxed by
        :meth:`relaxTraced` instead (step() chooses)."""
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
        targetDensity = _real("targetDensity", targetDensity, 0, 1, True, True, "must be in (0, 1)")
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
        bad = [k for k in ("residual", "energy_per_fiber", "pressure", "max_stretch_strain")
               if not math.isfinite(res if k == "residual" else row[k])]
        if bad:
            # an overflow (e.g. KS = 1e308) leaves positions finite but forces or energies not:
            # never a data row; the last checkpoint (the state before this increment) stands
            err = InstabilityError("increment %d (%s, density %r) ended with a non-finite %s (residual %r, E/N_F %r, "
                                   "pressure %r): the model is numerically unstable, e.g. stiffnesses KS = %r, "
                                   "KB = %r, KI = %r too large for double precision"
                                   % (row["increment"], phase, row["density"], " and ".join(bad), res,
                                      row["energy_per_fiber"], row["pressure"], net.KS, net.KB, net.KI))
            err.step, err.node = steps, None
            raise err
        completeRow(row, self.rows[-1] if self.rows else None, zMid, zStart, conv, self.stabilityTolerance,
                    self.retainFraction, net.numFibers)
        row.update({"residual": res, "steps": steps, "converged": bool(conv), "early_stop": bool(early)})
        row["contacts_change"] = traceChange(part["trace"]) if self.trace else None
        row.update(contactDefinitions(net))
        row.update(self.extraObservables())
        for observe_ in self.observers:
            row.update(observe_(net, row))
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

    def compressToStress(self, stresses, increment=0.05, stressTolerance=0.02, maxIncrements=200,
                         rhoMin=STRESS_RHO_MIN, rhoMax=STRESS_RHO_MAX):
        """Stress control, as PeriIsoCompressor's ``stresses``: for each target pressure P* of
        the list (K_B/D^3, > 0), compress (or decompress) until the relaxed pressure is within
        stressTolerance (relative) of P*. Steps of relative size ``increment`` in density until
        the target is bracketed, then secant steps in (ln rho, ln P). Yields the rows.

        The density stays in [rhoMin, rhoMax] (defaults STRESS_RHO_MIN = 0.01 and STRESS_RHO_MAX =
        0.99; scripts/compress.py passes its rho0 as rhoMin). A target that is not
        bracketed at a bound (the pressure there is still on the wrong side), or not reached in
        maxIncrements increments, or that sits in a jump of P(rho) (its bracket collapses three
        times) raises StressControlError. So the
        work is bounded: at most maxIncrements increments per target.

        The controller's state (the targets, the current one, its bracket, the increments spent)
        is ``self.stressControl`` and goes into every checkpoint: a compressor restored from a
        checkpoint and called again with the same arguments continues exactly where it was.
        Arguments are validated before any increment (ValueError/TypeError naming them)."""
        if isinstance(stresses, (str, bytes)) or not hasattr(stresses, "__iter__"):
            raise TypeError("invalid stresses = %r: must be a list of target pressures" % (stresses,))
        targets = [_real("stresses entry", P, 0, loOpen=True, allowed="target pressures must be finite and > 0")
                   for P in stresses]
        increment = _real("increment", increment, 0, 1, True, True)
        stressTolerance = _real("stressTolerance", stressTolerance, 0, 1, True, True)
        maxIncrements = _count("maxIncrements", maxIncrements, 1)
        rhoMax = _real("rhoMax", rhoMax, 0, 1, True, True)
        rhoMin = _real("rhoMin", rhoMin, 0, rhoMax, True, True, "must be in (0, rhoMax = %r)" % rhoMax)
        sc = self.stressControl
        if sc is None or sc.get("targets") != targets:
            sc = {"targets": targets, "index": 0, "lo": None, "hi": None, "count": 0, "collapses": 0}
        self.stressControl = sc
        while sc["index"] < len(targets):
            target = targets[sc["index"]]
            part = self.partial
            if part is not None and part["phase"] == "stress":
                # a checkpoint inside a stress increment: its target was chosen before the kill
                yield self.step(part["target"], "stress")
                continue
            P = self.net.pressure()
            rho = self.net.density
            if abs(P - target) <= stressTolerance * target:
                sc.update(index=sc["index"] + 1, lo=None, hi=None, count=0, collapses=0)
                continue
            if sc["count"] >= maxIncrements:
                raise StressControlError("stress target %g not reached in %d increments (maxIncrements); last state: "
                                         "rho = %r, P = %r" % (target, maxIncrements, rho, P))
            lo, hi = sc["lo"], sc["hi"]  # (ln rho, ln P) on each side of the target
            pt = [math.log(rho), math.log(max(P, 1e-300))]
            if P < target:
                lo = pt
            else:
                hi = pt
            if lo and hi and abs(hi[0] - lo[0]) < 1e-4:
                # the bracket collapsed on unrelaxed states: bracket again; a third collapse means
                # that P jumps across the target (e.g. at the first contact)
                if sc.get("collapses", 0) >= 2:
                    raise StressControlError("stress target %g lies in a jump of the pressure: the bracket collapsed 3 "
                                             "times at rho = %r, where P goes from %r to %r" % (
                                                 target, rho, math.exp(lo[1]) if lo[1] > -690 else 0.0,
                                                 math.exp(hi[1])))
                sc["collapses"] = sc.get("collapses", 0) + 1
                lo = hi = None
            if lo and hi and lo[1] > math.log(1e-290):
                # secant in log-log between the bracketing states
                s = (hi[1] - lo[1]) / (hi[0] - lo[0]) if hi[0] != lo[0] else 0
                ln = lo[0] + (math.log(target) - lo[1]) / s if s > 0 else 0.5 * (lo[0] + hi[0])
                # stay inside the bracket, away from its ends (a secant landing on an end
                # would not move, relaxation history makes P(rho) slightly path dependent)
                a, b = min(lo[0], hi[0]), max(lo[0], hi[0])
                ln = min(max(ln, a + 0.1 * (b - a)), b - 0.1 * (b - a))
                nxt = math.exp(ln)
            elif lo and hi:
                nxt = math.exp(0.5 * (lo[0] + hi[0]))  # no pressure on the low side: bisect
            else:
                nxt = rho * (1 + increment) if P < target else rho / (1 + increment)
            if nxt > rhoMax or nxt < rhoMin:
                bound = rhoMax if nxt > rhoMax else rhoMin
                if math.isclose(rho, bound, rel_tol=1e-12):
                    raise StressControlError("stress target %g cannot be bracketed within the density bounds [%r, %r]: "
                                             "at rho = %r the pressure is %r, still %s the target"
                                             % (target, rhoMin, rhoMax, rho, P, "below" if P < target else "above"))
                nxt = bound
            sc.update(lo=lo, hi=hi, count=sc["count"] + 1)
            yield self.step(nxt, "stress")


# ---- checkpoints ---------------------------------------------------------------------------
CHECKPOINT_FORMAT = "yadefiber-checkpoint-1"
#: The arrays of a checkpoint (yadefiber.state.networkState); the first four are in every one.
NETWORK_ARRAYS = ("pos", "vel", "fiberOffsets", "hSize", "fixedNodes", "externalNodes", "externalForces",
                  "crossLinks", "crossLinkRestLengths")  # (cross-link bonds: absent from older checkpoints)
REQUIRED_ARRAYS = ("pos", "vel", "fiberOffsets", "hSize", "state")


def writeAtomically(path, fill, binary=False):
    """Write the file ``path`` atomically: ``fill(f)`` writes into a temporary file
    ``path.tmp.PID`` in the same directory, which is flushed, fsync'ed and renamed over path.
    On any failure (a full disk, an interrupt) the temporary file is removed and the old ``path``
    stands; an OSError is raised again with ``filename`` = path, so that its message names the
    file meant and the reason."""
    tmp = "%s.tmp.%d" % (path, os.getpid())
    try:
        with open(tmp, "wb" if binary else "w") as f:
            fill(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as e:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(e, OSError) and e.errno is not None:
            raise OSError(e.errno, e.strerror or os.strerror(e.errno), path) from None
        raise


def removeStaleTemporaries(directory, names):
    """Remove the temporary files that an interrupted :func:`writeAtomically` of the files
    ``names`` in ``directory`` left behind (``NAME.tmp.*``, and the ``NAME.tmp`` of older
    versions). Call it only while holding the directory's lock (:class:`DirectoryLock`): any
    such file then belongs to a dead process. Returns the paths removed."""
    removed = []
    try:
        entries = os.listdir(directory)
    except OSError:
        return removed
    for e in sorted(entries):
        if any(e == n + ".tmp" or e.startswith(n + ".tmp.") for n in names):
            p = os.path.join(directory, e)
            try:
                os.unlink(p)
                removed.append(p)
            except OSError:
                pass
    return removed


def saveCheckpoint(path, net, compressor=None, extra=None):
    """Write the network (and the compressor's record) to path atomically
    (:func:`writeAtomically`: a full disk leaves the old checkpoint and no temporary file). The
    file is a numpy .npz (a zip archive whose members carry CRC-32 checksums) holding the arrays
    of :func:`yadefiber.state.networkState` and a JSON member 'state': format, version, the
    network's params and settings, and the compressor's rows, traces, partial (the increment in
    progress), stressControl (the stress controller's state) and wallTotal, and ``extra``."""
    net_ = _state.networkState(net)
    state = {"format": CHECKPOINT_FORMAT, "version": __version__,
             "params": net_["params"], "settings": net_["settings"],
             "rows": compressor.rows if compressor else [],
             "traces": compressor.traces if compressor else [],
             "partial": compressor.partial if compressor else None,
             "stressControl": compressor.stressControl if compressor else None,
             "wallTotal": compressor.wallTotal if compressor else 0.0,
             "extra": extra or {}}
    blob = np.frombuffer(json.dumps(state).encode(), dtype=np.uint8)
    # the archive is built in memory, then written: a write error then cannot leave numpy's zip
    # writer half-closed on a closed file
    buf = io.BytesIO()
    np.savez(buf, **{k: net_[k] for k in NETWORK_ARRAYS}, state=blob)
    writeAtomically(path, lambda f: f.write(buf.getbuffer()), binary=True)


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
    state.setdefault("stressControl", None)
    return net, state


class DirectoryLock:
    """An advisory lock on an output directory, so that one process at a time writes into it.

    The lock is an exclusive ``fcntl.flock`` on the file ``DIR/compress.lock``, which holds the
    holder's PID (flock rather than a POSIX record lock, which any close of another descriptor
    of the file in the same process would drop). The kernel releases it when its holder exits in
    any way (SIGKILL included); the descriptor is not inherited by child processes.
    :meth:`release` also removes the file. A lock file left by a dead process (its PID is
    written in it) is stale: the next :meth:`acquire` takes it over and records the old PID in
    ``stalePid``. On a filesystem without flock the PID alone decides: a lock file whose
    PID names a running process other than this one is taken as held.

    Usage::

        with DirectoryLock("out/run"):     # DirectoryLocked if another process holds it
            ...                            # write the run's files
    """
    #: the lock file's name inside the directory
    fileName = "compress.lock"

    def __init__(self, directory):
        """A lock on ``directory`` (not taken until acquire())."""
        self.directory = directory
        self.path = os.path.join(directory, self.fileName)
        self.fd = None
        #: the PID of a dead previous holder whose lock was taken over, or None
        self.stalePid = None

    @staticmethod
    def _pid(fd):
        try:
            return int(os.pread(fd, 64, 0).split()[0])
        except (OSError, ValueError, IndexError):
            return None

    @staticmethod
    def _alive(pid):
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            return True
        return True

    def _locked(self, pid):
        return DirectoryLocked("%s is in use by another run (PID %s holds %s); wait for it to end or use another "
                               "directory" % (self.directory, pid if pid else "unknown", self.path))

    def acquire(self):
        """Take the lock; DirectoryLocked if another live process holds it, OSError naming the
        lock file if it cannot be created."""
        import fcntl
        while True:
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as e:
                raise OSError(e.errno, e.strerror, self.path) from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as e:
                pid = self._pid(fd)
                if e.errno in (errno.EACCES, errno.EAGAIN, errno.EWOULDBLOCK):
                    os.close(fd)
                    raise self._locked(pid) from None
                if e.errno not in (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL):
                    os.close(fd)
                    raise OSError(e.errno, e.strerror, self.path) from None
                if pid is not None and pid != os.getpid() and self._alive(pid):
                    os.close(fd)
                    raise self._locked(pid) from None
            # the previous holder may have removed the file between our open and our lock:
            # the lock counts only on the file that is at the path now
            try:
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if not same:
                os.close(fd)
                continue
            old = self._pid(fd)
            self.stalePid = old if old is not None and old != os.getpid() else None
            os.ftruncate(fd, 0)
            os.pwrite(fd, b"%d\n" % os.getpid(), 0)
            self.fd = fd
            return self

    def release(self):
        """Remove the lock file and release the lock (nothing if not held)."""
        if self.fd is None:
            return
        try:
            os.unlink(self.path)
        except OSError:
            pass
        os.close(self.fd)
        self.fd = None

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()


# ---- the figure -----------------------------------------------------------------------------
#: The relaxation states of an increment as :func:`relaxationState` names them, with what each
#: means (the legend of :func:`plotCompression`).
RELAXATION_STATES = {
    "converged": "converged: relaxed to the tolerance",
    "stable": "stable: budget spent, >= 1 contact per fiber, contacts settled and kept",
    "unsettled": "unsettled: budget spent, contacts still changing or lost (transition)",
    "free": "free: budget spent, < 1 contact per fiber",
}
#: Linear range of the symlog axes of :func:`plotCompression` (energy per fiber in K_B,
#: pressure in K_B/D^3): below these the axes are linear, above logarithmic.
PLOT_LINTHRESH = {"energy": 1e-6, "pressure": 1e-7}


def relaxationState(row, zMin=1.0):
    """What the relaxation of one increment (a row) reached: 'converged' (residual below the
    tolerance), else 'free' (fewer than zMin contacts per fiber), 'stable' (the row's stable
    flag: the contacts settled and the relaxation kept them) or 'unsettled'. See
    RELAXATION_STATES."""
    if row.get("converged"):
        return "converged"
    if row["contacts_per_fiber"] < zMin:
        return "free"
    return "stable" if row.get("stable") else "unsettled"


def plotCompression(path, rows, summary):
    """Draw a compression record as a PNG at path (atomically): three panels against the
    relative density, contacts per fiber (linear), energy per fiber and pressure (symlog, the
    linear range PLOT_LINTHRESH stated on the axis). Each increment is marked by its
    :func:`relaxationState` (marker shape) and its phase (colour: load, stress, unload, each its
    own line in increment order). Every criterion of ``summary['transition']`` (as written by
    scripts/compress.py; 'primary' is the headline one) is drawn as a named vertical line, or
    named with 'no transition in range'. Returns what was drawn: {'states': {state: count},
    'phases': {phase: count}, 'criteria': {criterion: rho_c or None}}."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    phases = {"load": "tab:blue", "stress": "tab:green", "unload": "tab:orange"}
    markers = {"converged": dict(marker="o", fillstyle="full"), "stable": dict(marker="s", fillstyle="full"),
               "unsettled": dict(marker="o", fillstyle="none"), "free": dict(marker="^", fillstyle="none")}
    tr = summary.get("transition", {})
    primary = tr.get("primary")
    crit = [k for k in tr if k != "primary"]
    styles = ["--", "-.", ":", (0, (5, 1, 1, 1)), (0, (3, 3)), (0, (1, 3))]
    colours = ["tab:red", "tab:purple", "tab:brown", "tab:olive", "tab:cyan", "tab:pink"]
    alpha = summary.get("alpha")
    fig, axes = plt.subplots(1, 3, figsize=(15, 5.6))
    quantities = (("contacts_per_fiber", "contacts per fiber z (linear)"),
                  ("energy_per_fiber", "energy per fiber E/N_F [K_B] (symlog: linear below %g)"
                   % PLOT_LINTHRESH["energy"]),
                  ("pressure", "pressure P [K_B/D^3] (symlog: linear below %g)" % PLOT_LINTHRESH["pressure"]))
    drawn = {"states": {}, "phases": {}, "criteria": {}}
    for r in rows:
        s = relaxationState(r)
        drawn["states"][s] = drawn["states"].get(s, 0) + 1
        ph = r.get("phase", "load")
        drawn["phases"][ph] = drawn["phases"].get(ph, 0) + 1
    for ax, (key, label) in zip(axes, quantities):
        for ph, colour in phases.items():
            pr = [r for r in rows if r.get("phase", "load") == ph]
            if not pr:
                continue
            ax.plot([r["density"] for r in pr], [r[key] for r in pr], "-" if ph != "stress" else ":", color=colour,
                    lw=0.8, alpha=0.6)
            for st, m in markers.items():
                sr = [r for r in pr if relaxationState(r) == st]
                if sr:
                    ax.plot([r["density"] for r in sr], [r[key] for r in sr], ls="none", color=colour, ms=5,
                            markeredgecolor=colour, **m)
        for i, k in enumerate(crit):
            v = tr[k]
            if v:
                ax.axvline(v["packing_density"], ls=styles[i % len(styles)], color=colours[i % len(colours)], lw=1.2)
        if key != "contacts_per_fiber":
            lt = PLOT_LINTHRESH["energy" if key == "energy_per_fiber" else "pressure"]
            ax.set_yscale("symlog", linthresh=lt)
            vals = [r[key] for r in rows if math.isfinite(r[key])]
            if vals:  # from 0 (or -linthresh when some values are negative) to above the largest
                top = max(max(vals), lt)
                neg = min(vals) < 0
                ax.set_ylim(-lt if neg else 0, top * 2 if top > lt else lt * 1.5)
                k0, k1 = int(round(math.log10(lt))), int(math.ceil(math.log10(top * 2)))
                ax.set_yticks(([-lt] if neg else []) + [0.0] + [10.0 ** k for k in range(k0, k1)])
        ax.set_xlabel("relative density rho (linear)")
        ax.set_ylabel(label)
    # legends: what the markers and colours mean (first panel), the criteria (second panel)
    used = set(drawn["states"])
    handles = [Line2D([], [], ls="none", color="0.25", ms=6, **markers[s], label=RELAXATION_STATES[s])
               for s in RELAXATION_STATES if s in used]
    handles += [Line2D([], [], color=c, lw=1.5, label="%s phase" % ph) for ph, c in phases.items()
                if ph in drawn["phases"]]
    fig.legend(handles=handles, fontsize=7, loc="lower left", bbox_to_anchor=(0.01, 0.0), ncol=2,
               title="markers: relaxation state; colours: phase", title_fontsize=7)
    chandles = []
    for i, k in enumerate(crit):
        v = tr[k]
        head = " (headline)" if primary is not None and v == primary else ""
        if v:
            drawn["criteria"][k] = v["packing_density"]
            lab = "%s%s: rho_c = %.4f%s, caging number %.2f" % (
                k, head, v["packing_density"], "" if alpha is None else " (alpha rho_c = %.2f)" % (
                    alpha * v["packing_density"]), v["caging_number"])
            chandles.append(Line2D([], [], ls=styles[i % len(styles)], color=colours[i % len(colours)], label=lab))
        else:
            drawn["criteria"][k] = None
            chandles.append(Line2D([], [], ls="none", label="%s: no transition in range" % k))
    if chandles:
        fig.legend(handles=chandles, fontsize=7, loc="lower right", bbox_to_anchor=(0.99, 0.0), ncol=1,
                   title="transition criteria (vertical lines)", title_fontsize=7)
    p = summary.get("parameters", {})
    kb = p.get("KB") or 1.0
    fig.suptitle("alpha = %s, N_F = %s, K_S/K_B = %g, K_I/K_B = %g" % (
        alpha, summary.get("n_fibers"), p.get("KS", 1.0) / kb, p.get("KI", 1.0) / kb), fontsize=10)
    fig.tight_layout(rect=(0, 0.16, 1, 1))
    try:
        writeAtomically(path, lambda f: fig.savefig(f, format="png", dpi=110), binary=True)
    finally:
        plt.close(fig)
    return drawn
