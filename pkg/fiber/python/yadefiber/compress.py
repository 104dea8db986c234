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

CSV_COLUMNS = ["increment", "density", "contacts_per_fiber", "contacts_start", "contacts_mid", "energy_per_fiber", "e_stretch",
               "e_bend", "e_contact", "pressure", "bulk_modulus", "max_stretch_strain", "residual", "steps",
               "converged", "stable", "wall_s"]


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


def detectTransition(rows, zMin=1.0, pressureThreshold=1e-6):
    """Packing density rho_c and caging number from a compression record, by two criteria.

    reference: the first increment that is ``stable`` (see module doc) with at least zMin
        contacts per fiber: the end of the transition region, where "the number of contacts
        stabilizes within the increment" (Rodney et al. 2005). Also returned as ``primary``,
        the criterion of the headline packing density and caging number.
    pressure: the first converged increment whose pressure exceeds pressureThreshold (in
        K_B / D^3), a criterion that does not depend on the contact count.
    energy: the zero of the E/N_F ~ (rho - rho_c)^2 fit (see energyScalingTransition).
    Returns a dict {criterion: {"packing_density", "caging_number", "increment"} or None}."""
    def pick(pred):
        for r in rows:
            if pred(r):
                return {"packing_density": r["density"], "caging_number": r["contacts_per_fiber"],
                        "increment": r["increment"]}
        return None
    rows = [r for r in rows if r.get("phase", "load") == "load"]
    ref = pick(lambda r: r["stable"] and r["contacts_per_fiber"] >= zMin)
    return {
        "primary": ref,
        "reference": ref,
        "pressure": pick(lambda r: r["converged"] and r["pressure"] > pressureThreshold),
        "energy": energyScalingTransition(rows, zMin),
    }


def energyScalingTransition(rows, zMin=1.0, points=6):
    """rho_c from the reference's scaling E/N_F ~ (rho - rho_c)^2: a least-squares line through
    sqrt(E/N_F) against rho over the first ``points`` converged increments with at least zMin
    contacts per fiber, extrapolated to zero; the caging number is z interpolated linearly at
    that rho_c (increments in density order). None when fewer than 3 such increments exist."""
    ent = [r for r in rows if r["converged"] and r["contacts_per_fiber"] >= zMin and r.get("energy_per_fiber", 0) > 0]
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
    """

    def __init__(self, net, relax="fire", tolerance=1e-5, maxSteps=100000, effectiveDiameter=None,
                 stabilityTolerance=0.01, checkpoint=None, onIncrement=None, relaxer=None, retainFraction=0.9):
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
        self.rows = []
        self.wallTotal = 0.0

    # ---- one increment -------------------------------------------------------------------
    def relaxHere(self):
        """Relax the current state with the step budget in two halves; returns
        (steps, residual, converged, contacts_mid)."""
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

    def step(self, targetDensity, phase="load"):
        """Move to targetDensity (fibers translated rigidly with their centres on the affine
        map), relax, record and checkpoint; returns the row (dict)."""
        if not (0 < targetDensity < 1):
            raise ValueError("invalid targetDensity = %r: must be in (0, 1)" % (targetDensity,))
        t0 = time.perf_counter()
        net = self.net
        net.scaleCell((net.density / targetDensity) ** (1.0 / 3.0), "fibers")
        zStart = net.contacts(self.effectiveDiameter)["perFiber"]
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
        row.update({"residual": res, "steps": steps, "converged": bool(conv)})
        row["wall_s"] = time.perf_counter() - t0
        self.wallTotal += row["wall_s"]
        self.rows.append(row)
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


def matrixToArray(m):
    """3x3 float64 numpy array from a YADE Matrix3 or any 3x3 nested sequence."""
    return np.array([[float(m[i][j]) for j in range(3)] for i in range(3)])


def saveCheckpoint(path, net, compressor=None, extra=None):
    """Write the network (and the compressor's record) to path atomically: a temporary file in
    the same directory, flushed and fsync'ed, then renamed over path. The file is a numpy .npz
    (a zip archive whose members carry CRC-32 checksums)."""
    state = {"format": CHECKPOINT_FORMAT, "version": __version__,
             "params": {k: getattr(net, k) for k in ("D", "KS", "KB", "KI", "mass", "skin")},
             "rows": compressor.rows if compressor else [],
             "wallTotal": compressor.wallTotal if compressor else 0.0,
             "extra": extra or {}}
    tmp = "%s.tmp.%d" % (path, os.getpid())
    with open(tmp, "wb") as f:
        np.savez(f, pos=np.array(net.pos), vel=np.array(net.vel), fiberOffsets=np.asarray(net.fiberOffsets),
                 hSize=matrixToArray(net.hSize),
                 state=np.frombuffer(json.dumps(state).encode(), dtype=np.uint8))
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def loadCheckpoint(path):
    """Read a checkpoint: returns (net, state) where state holds 'rows', 'wallTotal', 'extra'.
    Raises CheckpointError naming the file for a missing, truncated or corrupted one."""
    if not os.path.exists(path):
        raise CheckpointError("checkpoint %s does not exist" % path)
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: np.array(z[k]) for k in ("pos", "vel", "fiberOffsets", "hSize", "state")}
        state = json.loads(arrays["state"].tobytes().decode())
    except CheckpointError:
        raise
    except Exception as e:  # zipfile.BadZipFile, KeyError, ValueError, EOFError, zlib/CRC errors, JSON
        raise CheckpointError("checkpoint %s is truncated or corrupted (%s: %s); restart the run or use an "
                              "older copy" % (path, type(e).__name__, e)) from None
    if state.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError("checkpoint %s has format %r, expected %r" % (path, state.get("format"), CHECKPOINT_FORMAT))
    p = state["params"]
    net = FiberNetwork(pos=arrays["pos"], fiberOffsets=[int(v) for v in arrays["fiberOffsets"]],
                       hSize=[list(map(float, r)) for r in arrays["hSize"]],
                       D=p["D"], KS=p["KS"], KB=p["KB"], KI=p["KI"], mass=p["mass"])
    net.skin = p["skin"]
    net.vel = arrays["vel"]
    return net, state
