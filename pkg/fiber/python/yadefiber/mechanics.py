"""Elastic moduli of a fiber network beyond the reference's isostatic compression.

:class:`ShearProbe` measures the shear modulus G of a state by a small simple shear, the
experiment behind the plateau modulus of F-actin solutions that the reference compares its bulk
modulus with (Rodney, Fivel & Dendievel, PRL 95, 108004 (2005): "the plateau modulus is related
to the shear modulus, and ... different elastic moduli may have different scaling exponents").

Simple shear of amount gamma in the plane (i, j) maps x -> x + gamma x_j e_i: the cell matrix
becomes (I + gamma e_i e_j^T) hSize (the volume does not change). As in the reference's
compression, each fiber is translated rigidly so that its centre of mass follows this map (the
fibers keep their shapes), and the state is then relaxed. With YADE's stress sign (tension
positive, :meth:`FiberNetwork.stress`)

    G = d sigma_ij / d gamma  ~  (sigma_ij(+gamma) - sigma_ij(-gamma)) / (2 gamma),

sigma_ij the symmetrised shear component of the virial stress. The affine modulus G_affine is the
same difference with every node on the affine map and no relaxation: for that deformation
dE/dgamma = V sigma_ij exactly, so G_affine = (1/V) d^2E/dgamma^2, and relaxation can only lower
the energy of the sheared states, G <= G_affine (up to the relaxation tolerance). 1 - G/G_affine
is the non-affine part of the response.

The state is first relaxed (on a copy) to the probe's own tolerance, and both shears start from
that minimum: G is a difference of two stresses divided by 2 gamma, and a state relaxed less
deeply than the sheared ones would add its own further relaxation to that difference (with the
compression's 1e-5 and a probe at 1e-6, gamma = 1e-4 gave G of either sign, larger than G_affine).

Usage::

    import yadefiber
    from yadefiber.mechanics import ShearProbe
    net = yadefiber.FiberNetwork.random(nFibers=60, alpha=10, density=0.45, seed=1)
    yadefiber.FireIntegrator(tolerance=1e-6).run(net, 200000)
    g = ShearProbe(tolerance=1e-6).measure(net, gamma=1e-3)
    print(g["G"], g["G_affine"], g["nonaffine"])

The probe works on copies: the network passed in is not changed.
"""
import math

import numpy as np

from ._yadefiber import FiberNetwork
from . import state as _state
from .compress import FiberIsoCompressor, makeRelaxer

PLANES = {"xy": (0, 1), "yz": (1, 2), "zx": (2, 0), "yx": (1, 0), "zy": (2, 1), "xz": (0, 2)}


def _finite(name, v, positive=False):
    if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) or not math.isfinite(v) \
            or (positive and not v > 0):
        raise ValueError("invalid %s = %r: must be a finite number%s" % (name, v, " > 0" if positive else ""))
    return float(v)


def shearedCell(hSize, gamma, plane="xy"):
    """(I + gamma e_i e_j^T) hSize for the plane 'ij' (numpy 3x3)."""
    i, j = planeAxes(plane)
    F = np.eye(3)
    F[i, j] += gamma
    return F @ np.asarray(hSize, dtype=float)


def planeAxes(plane):
    """(i, j) of a shear plane name: 'xy' shears x along y (x -> x + gamma y)."""
    try:
        return PLANES[plane]
    except (KeyError, TypeError):
        raise ValueError("invalid plane = %r: must be one of %s" % (plane, ", ".join(sorted(PLANES)))) from None


def shearStress(net, plane="xy"):
    """The symmetrised shear component (sigma_ij + sigma_ji)/2 of net.stress() (YADE's sign)."""
    i, j = planeAxes(plane)
    s = net.stress()
    return 0.5 * (float(s[i][j]) + float(s[j][i]))


class ShearProbe:
    """Shear modulus of a state by simple shear +-gamma, relaxed and affine.

    relax: 'fire' (default) or 'quench', as FiberIsoCompressor; tolerance: residual max|F|
        D/K_B of the relaxations, the state's own first and then the sheared ones' (default
        1e-7: G is a difference of two stresses, so they are relaxed two decades deeper than the
        compression's 1e-5); maxSteps: step budget of each relaxation (default 200000).
    plane: the shear plane, 'xy' (x -> x + gamma y, default), 'yz' or 'zx' (or their reverses).
    """

    def __init__(self, relax="fire", tolerance=1e-7, maxSteps=200000, plane="xy"):
        """See the class doc; ValueError naming a bad parameter."""
        self.tolerance = _finite("tolerance", tolerance, positive=relax == "fire")
        if isinstance(maxSteps, bool) or not isinstance(maxSteps, (int, np.integer)) or maxSteps < 1:
            raise ValueError("invalid maxSteps = %r: must be an integer >= 1" % (maxSteps,))
        self.maxSteps = int(maxSteps)
        planeAxes(plane)
        self.plane = plane
        self.relax = relax
        self._make = lambda: makeRelaxer(relax, self.tolerance)
        self._make()  # validates relax

    def sheared(self, net, gamma, mode):
        """A copy of net sheared by gamma (mode 'fibers': centres on the affine map; 'nodes':
        every node), relaxed when mode is 'fibers'. Returns (copy, relaxation result or None,
        energy before the relaxation)."""
        d = _state.networkState(net)
        c = _state.networkFromState(d)
        c.vel[:] = 0.0
        c.deformCell(shearedCell(d["hSize"], gamma, self.plane).tolist(), mode)
        e = c.energy()["total"]
        if mode == "nodes":
            return c, None, e
        return c, self._make().run(c, self.maxSteps), e

    def measure(self, net, gamma=1e-3, relaxed=True):
        """Shear modulus of ``net``'s state (a FiberNetwork; a copy is relaxed to the probe's
        tolerance first when relaxed is true) by shears of +-gamma (> 0, finite, < 0.5). Returns
        a dict:

        G: (sigma(+gamma) - sigma(-gamma)) / (2 gamma) after relaxation (None if relaxed=False);
        G_affine: the same with every node on the affine map, unrelaxed;
        G_energy: (E(+gamma) - 2 E(0) + E(-gamma)) / (gamma^2 V), affine (equals G_affine to
            O(gamma^2));
        nonaffine: 1 - G / G_affine; sigma0: the shear stress before shearing; base_steps: the
            steps that relaxed the state itself;
        energy_affine, energy_start, energy_relaxed: E per side ('+', '-') right after the affine
            shear, right after the per-fiber shear (where the relaxation starts) and after it;
        converged: both relaxations reached the tolerance; steps: their steps; gamma, plane."""
        if not isinstance(net, FiberNetwork):
            raise TypeError("net must be a yadefiber.FiberNetwork, not %s" % type(net).__name__)
        gamma = _finite("gamma", gamma, positive=True)
        if gamma >= 0.5:
            raise ValueError("invalid gamma = %r: must be a small shear in (0, 0.5)" % (gamma,))
        out = {"base_steps": 0}
        if relaxed:
            net = _state.networkFromState(_state.networkState(net))
            net.vel[:] = 0.0
            out["base_steps"] = self._make().run(net, self.maxSteps).steps
        V = net.volume
        e0 = net.energy()["total"]
        out.update({"gamma": gamma, "plane": self.plane, "sigma0": shearStress(net, self.plane)})
        aff = {s: self.sheared(net, s * gamma, "nodes")[0] for s in (1, -1)}
        sa = {s: shearStress(aff[s], self.plane) for s in aff}
        ea = {s: aff[s].energy()["total"] for s in aff}
        out["G_affine"] = (sa[1] - sa[-1]) / (2 * gamma)
        out["G_energy"] = (ea[1] - 2 * e0 + ea[-1]) / (gamma * gamma * V)
        out["energy_affine"] = {"+": ea[1], "-": ea[-1]}
        out["G"] = out["nonaffine"] = None
        if relaxed:
            res = {s: self.sheared(net, s * gamma, "fibers") for s in (1, -1)}
            sr = {s: shearStress(res[s][0], self.plane) for s in res}
            out["G"] = (sr[1] - sr[-1]) / (2 * gamma)
            out["energy_relaxed"] = {"+": res[1][0].energy()["total"], "-": res[-1][0].energy()["total"]}
            out["energy_start"] = {"+": res[1][2], "-": res[-1][2]}
            out["converged"] = all(r.converged for _, r, _ in res.values())
            out["steps"] = {"+": res[1][1].steps, "-": res[-1][1].steps}
            out["nonaffine"] = 1.0 - out["G"] / out["G_affine"] if out["G_affine"] else None
        return out

    def linearity(self, net, gamma=1e-3):
        """measure() at gamma and gamma/2: returns (result at gamma, result at gamma/2, relative
        difference of their G). In the linear regime the difference is small."""
        a = self.measure(net, gamma)
        b = self.measure(net, gamma / 2)
        diff = abs(a["G"] - b["G"]) / max(abs(a["G"]), abs(b["G"]), 1e-300)
        return a, b, diff


def shearObserver(gamma=1e-3, tolerance=1e-7, relax="fire", maxSteps=200000, zMin=1.0, plane="xy"):
    """An observer for FiberIsoCompressor.observers: the shear modulus (shear_modulus, relaxed,
    and shear_modulus_affine) of every increment's relaxed state with at least zMin contacts
    per fiber (the free-fiber state has no modulus to measure); empty columns before."""
    probe = ShearProbe(relax=relax, tolerance=tolerance, maxSteps=maxSteps, plane=plane)
    gamma = _finite("gamma", gamma, positive=True)

    def observe(net, row):
        if row["contacts_per_fiber"] < zMin:
            return {}
        m = probe.measure(net, gamma)
        return {"shear_modulus": m["G"], "shear_modulus_affine": m["G_affine"]}
    return observe


# ---- uniaxial compression ----------------------------------------------------------------------
AXES = {"x": 0, "y": 1, "z": 2}


def axisIndex(axis):
    """0, 1, 2 for 'x', 'y', 'z' (ValueError otherwise)."""
    try:
        return AXES[axis]
    except (KeyError, TypeError):
        raise ValueError("invalid axis = %r: must be 'x', 'y' or 'z'" % (axis,)) from None


def normalStresses(net):
    """The three normal stresses, positive in compression (-diag(net.stress()), like pressure)."""
    s = net.stress()
    return [-float(s[k][k]) for k in range(3)]


class FiberUniaxialCompressor(FiberIsoCompressor):
    """Uniaxial compression: the cell shrinks along one axis only, in density increments.

    axis: 'x', 'y' or 'z' (default 'z'). Each increment multiplies the cell's vector along
    the axis by rho/rho_target, the fibers translated rigidly with their centres on that
    affine map, then relaxes (as FiberIsoCompressor; every other parameter is its).
    lateralStress: None (default) for oedometric compression, the lateral cell vectors fixed
        to the last bit; or a target lateral stress > 0 (K_B/D^3, positive in compression)
        for a triaxial test: after the relaxation the two lateral cell vectors are scaled
        together (secant steps in log-length against log-stress, each relaxed) until the
        mean of the two lateral stresses is within lateralTolerance (relative) of it; a
        target not reached in maxLateralIterations raises RuntimeError naming it.
    Rows gain stress_axial and stress_lateral1/2 (positive in compression) and, for the
    triaxial test, lateral_iterations.

    Usage::

        comp = FiberUniaxialCompressor(net, axis="z", relax="fire", tolerance=1e-5)
        for row in comp.compress(densitySchedule(0.3, 0.5, 0.05)):
            print(row["density"], row["stress_axial"], row["stress_lateral1"])
    """

    def __init__(self, net, axis="z", lateralStress=None, lateralTolerance=0.05, maxLateralIterations=30,
                 **kw):
        """See the class doc; the other keywords are FiberIsoCompressor's."""
        self.axis = axisIndex(axis)
        if lateralStress is not None:
            lateralStress = _finite("lateralStress", lateralStress, positive=True)
        self.lateralStress = lateralStress
        self.lateralTolerance = _finite("lateralTolerance", lateralTolerance, positive=True)
        if isinstance(maxLateralIterations, bool) or not isinstance(maxLateralIterations, (int, np.integer)) \
                or maxLateralIterations < 1:
            raise ValueError("invalid maxLateralIterations = %r: must be an integer >= 1" % (maxLateralIterations,))
        self.maxLateralIterations = int(maxLateralIterations)
        if kw.get("trace") and lateralStress is not None:
            raise ValueError("invalid trace = True: a triaxial test relaxes several times per increment; "
                             "trace only oedometric compression")
        super().__init__(net, **kw)
        self.lateralIterations = 0

    def lateral(self):
        """The two lateral axes (indices)."""
        return [k for k in range(3) if k != self.axis]

    def deform(self, targetDensity):
        """The cell vector along the axis scaled by rho / targetDensity, fibers on the map."""
        h = np.array([[float(self.net.hSize[i][j]) for j in range(3)] for i in range(3)])
        h[:, self.axis] *= self.net.density / targetDensity
        self.net.deformCell(h.tolist(), "fibers")

    def relaxHere(self):
        """FiberIsoCompressor's relaxation, then, for a triaxial test, the lateral control."""
        steps, res, conv, zMid = super().relaxHere()
        self.lateralIterations = 0
        if self.lateralStress is None:
            return steps, res, conv, zMid
        target = self.lateralStress
        a, b = self.lateral()
        prev = None
        for it in range(self.maxLateralIterations):
            s = normalStresses(self.net)
            lat = 0.5 * (s[a] + s[b])
            if abs(lat - target) <= self.lateralTolerance * target:
                return steps, res, conv, zMid
            h = np.array([[float(self.net.hSize[i][j]) for j in range(3)] for i in range(3)])
            lnL = math.log(np.linalg.norm(h[:, a]))
            # sigma ~ rho^beta with rho ~ 1/(L_a L_b L_axis): d ln sigma / d ln L_lat = -2 beta;
            # beta = 3 (the reference's) to start, then the secant of the last two states
            slope = -6.0
            if prev is not None and lat > 0 and prev[1] > 0 and lnL != prev[0]:
                sec = (math.log(lat) - math.log(prev[1])) / (lnL - prev[0])
                if sec < 0:
                    slope = sec
            step = (math.log(target) - math.log(lat)) / slope if lat > 0 else -0.02
            step = max(-0.05, min(0.05, step))
            prev = (lnL, lat)
            h[:, a] *= math.exp(step)
            h[:, b] *= math.exp(step)
            self.net.deformCell(h.tolist(), "fibers")
            self.lateralIterations += 1
            s2, r2, c2, zMid = super().relaxHere()
            steps, res, conv = steps + s2, r2, c2
        s = normalStresses(self.net)
        lat = 0.5 * (s[a] + s[b])
        if abs(lat - target) <= self.lateralTolerance * target:
            return steps, res, conv, zMid
        raise RuntimeError("invalid lateralStress = %r: the lateral stress is %r after %d lateral adjustments "
                           "(tolerance %g); the network may not carry that stress at this density"
                           % (target, lat, self.maxLateralIterations, self.lateralTolerance))

    def extraObservables(self):
        """stress_axial, stress_lateral1/2 (positive in compression), lateral_iterations."""
        s = normalStresses(self.net)
        a, b = self.lateral()
        out = {"stress_axial": s[self.axis], "stress_lateral1": s[a], "stress_lateral2": s[b]}
        if self.lateralStress is not None:
            out["lateral_iterations"] = self.lateralIterations
        return out
