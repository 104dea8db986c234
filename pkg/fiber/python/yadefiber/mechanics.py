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
        D/K_B of the relaxations (default 1e-6: G is a difference of two stresses, so the
        sheared states are relaxed one decade deeper than the compression's 1e-5); maxSteps:
        step budget of each relaxation (default 200000).
    plane: the shear plane, 'xy' (x -> x + gamma y, default), 'yz' or 'zx' (or their reverses).
    """

    def __init__(self, relax="fire", tolerance=1e-6, maxSteps=200000, plane="xy"):
        from .compress import makeRelaxer  # the compressor's factory: one place for both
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
        """Shear modulus of ``net``'s state (a FiberNetwork, relaxed by the caller) by shears of
        +-gamma (> 0, finite, < 0.5). Returns a dict:

        G: (sigma(+gamma) - sigma(-gamma)) / (2 gamma) after relaxation (None if relaxed=False);
        G_affine: the same with every node on the affine map, unrelaxed;
        G_energy: (E(+gamma) - 2 E(0) + E(-gamma)) / (gamma^2 V), affine (equals G_affine to
            O(gamma^2));
        nonaffine: 1 - G / G_affine; sigma0: the shear stress before shearing;
        energy_affine, energy_start, energy_relaxed: E per side ('+', '-') right after the affine
            shear, right after the per-fiber shear (where the relaxation starts) and after it;
        converged: both relaxations reached the tolerance; steps: their steps; gamma, plane."""
        if not isinstance(net, FiberNetwork):
            raise TypeError("net must be a yadefiber.FiberNetwork, not %s" % type(net).__name__)
        gamma = _finite("gamma", gamma, positive=True)
        if gamma >= 0.5:
            raise ValueError("invalid gamma = %r: must be a small shear in (0, 0.5)" % (gamma,))
        V = net.volume
        e0 = net.energy()["total"]
        out = {"gamma": gamma, "plane": self.plane, "sigma0": shearStress(net, self.plane)}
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
