"""The pore space of a fiber network: largest empty spheres, pore-size function, porosity.

The solid is the union of the beads (spheres of diameter D about the nodes). Three measures:

- **Largest empty spheres** from CGAL's periodic 3D Delaunay triangulation of the node centres
  (``yadefiber._pores``): the circumsphere of a Delaunay tetrahedron holds no centre, so the
  largest sphere about its circumcentre that misses every bead has radius R_circ - D/2. The
  distribution of these radii over the tetrahedra (weighted by tetrahedron volume or not) is
  the distribution of maximal inscribed spheres; its maximum is the largest pore.
- **Torquato's pore-size function** P(delta): the density of delta, the distance from a random
  point of the pore space to the nearest solid surface (nearest centre distance - D/2), sampled
  at uniform random points (Torquato, *Random Heterogeneous Materials*, 2002, ch. 2).
- **Porosity**: the fraction of random points outside every bead, with its binomial error.

``availableFraction(net, r)`` is the fraction of the volume open to the centre of a sphere of
radius r (points farther than r + D/2 from every centre): Ogston's quantity, which for long
straight fibers of diameter D at volume fraction phi placed at random is
exp(-phi (1 + 2 r/D)^2). For chains of beads placed independently at random it is exactly
exp(-N_F v_ex / V) in the limit of many fibers (a Boolean model), v_ex the volume of the union of
the alpha spheres of radius r + D/2 about one chain's nodes (:func:`chainExcludedVolume`).

Restriction: the periodic triangulation needs a cubic cell (CGAL's periodic triangulations
take a cube as their domain); other cells are refused.

Usage::

    import yadefiber
    from yadefiber import pores
    net = yadefiber.FiberNetwork.random(nFibers=100, alpha=20, density=0.1, seed=1)
    p = pores.poreSpace(net, samples=20000, seed=1)
    print(p["porosity"], p["largest"], p["inscribed"].mean())
"""
import math

import numpy as np

from ._yadefiber import FiberNetwork
from . import _pores


def cubeEdge(net):
    """The edge of net's cell, which must be a cube (ValueError otherwise)."""
    h = np.array([[float(net.hSize[i][j]) for j in range(3)] for i in range(3)])
    L = h[0, 0]
    if not (np.allclose(h, np.diag([L, L, L]), rtol=0, atol=1e-12 * abs(L)) and L > 0):
        raise ValueError("invalid cell for the pore space: CGAL's periodic triangulation needs a cube, and hSize is "
                         "%s" % h.tolist())
    return L


def triangulate(net):
    """The periodic Delaunay triangulation of net's node centres (a yadefiber._pores.PoreSpace)."""
    if not isinstance(net, FiberNetwork):
        raise TypeError("net must be a yadefiber.FiberNetwork, not %s" % type(net).__name__)
    return _pores.PoreSpace(np.asarray(net.pos, dtype=float), cubeEdge(net))


def _samples(name, n):
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError("invalid %s = %r: must be an integer >= 1" % (name, n))
    if n > 10 ** 8:
        raise ValueError("invalid %s = %r: at most 10^8 random points" % (name, n))
    return int(n)


def surfaceDistances(net, samples=20000, seed=0, space=None):
    """Distance from each of ``samples`` uniform random points of the cell to the nearest bead
    surface (nearest centre distance - D/2; negative inside a bead). seed: of numpy's
    default_rng. space: a triangulation to reuse."""
    samples = _samples("samples", samples)
    space = space or triangulate(net)
    rng = np.random.default_rng(seed)
    pts = rng.random((samples, 3)) * space.edge
    return space.nearestCentreDistance(pts) - 0.5 * net.D


def poreSpace(net, samples=20000, seed=0):
    """The pore-space measures of net's current state (cubic cell). Returns a dict:

    inscribed: radii of the largest empty spheres of the Delaunay tetrahedra (R_circ - D/2),
        those > 0 (length); volumes: the volumes of those tetrahedra (for a volume-weighted
        distribution); largest: the largest of them; tetrahedra: how many tetrahedra in all;
    poreSizes: delta of the random points in the pore space (Torquato's P(delta) is their
        density); meanPoreSize: their mean;
    porosity, porosityError: fraction of random points outside every bead, and its standard
        error sqrt(p (1 - p) / samples);
    samples, seed."""
    space = triangulate(net)
    _, radii, vols = space.tetrahedra()
    ins = radii - 0.5 * net.D
    keep = ins > 0
    delta = surfaceDistances(net, samples, seed, space)
    pore = delta[delta > 0]
    p = float(len(pore)) / len(delta)
    return {"inscribed": ins[keep], "volumes": vols[keep], "largest": float(ins.max()) if len(ins) else 0.0,
            "tetrahedra": int(len(ins)), "poreSizes": pore, "meanPoreSize": float(pore.mean()) if len(pore) else 0.0,
            "porosity": p, "porosityError": math.sqrt(p * (1 - p) / len(delta)), "samples": len(delta), "seed": seed}


def availableFraction(net, r, samples=20000, seed=0, space=None):
    """The fraction of the cell open to the centre of a sphere of radius r >= 0: random points
    farther than r from every bead surface (Ogston's quantity). Returns (fraction, standard
    error)."""
    if not (isinstance(r, (int, float, np.floating)) and math.isfinite(r) and r >= 0):
        raise ValueError("invalid r = %r: must be a radius >= 0" % (r,))
    d = surfaceDistances(net, samples, seed, space)
    f = float(np.mean(d > r))
    return f, math.sqrt(f * (1 - f) / len(d))


def chainExcludedVolume(alpha, R, D=1.0):
    """The volume of the union of alpha spheres of radius R whose centres lie on a line, D apart:
    v = (4/3) pi R^3 + (alpha - 1) (4/3 pi R^3 - lens(R, D)), lens(R, d) = pi (4R + d)(2R - d)^2 / 12
    the overlap of two spheres of radius R at distance d < 2R. Exact for D/2 <= R <= D (then only
    consecutive spheres overlap, and no three share a point off the line's consecutive pairs);
    ValueError outside that range."""
    if not (0.5 * D <= R <= D):
        raise ValueError("invalid R = %r: the formula holds for D/2 <= R <= D (D = %r)" % (R, D))
    sphere = 4.0 / 3.0 * math.pi * R ** 3
    lens = math.pi * (4 * R + D) * (2 * R - D) ** 2 / 12.0
    return sphere + (alpha - 1) * (sphere - lens)


def ogston(phi, r, D=1.0):
    """Ogston's available fraction exp(-phi (1 + 2 r/D)^2) for long straight fibers."""
    return math.exp(-phi * (1 + 2 * r / D) ** 2)


def observer(samples=20000, seed=0):
    """An observer for FiberIsoCompressor.observers: of every increment's state, the porosity;
    the largest empty spheres of the Delaunay tetrahedra (those with a positive one): the largest
    (largest_pore), their mean (mean_inscribed) and their 10 %, 50 % and 90 % quantiles by number
    (pore_p10, pore_median, pore_p90); and Torquato's mean pore size, the mean distance of a
    random point of the pore space to the nearest bead surface (mean_pore_size). Lengths in D."""
    _samples("samples", samples)

    def observe(net, row):
        p = poreSpace(net, samples, seed)
        ins = p["inscribed"]
        q = np.quantile(ins, (0.1, 0.5, 0.9)) if len(ins) else (0.0, 0.0, 0.0)
        return {"porosity": p["porosity"], "largest_pore": p["largest"],
                "mean_inscribed": float(ins.mean()) if len(ins) else 0.0,
                "pore_p10": float(q[0]), "pore_median": float(q[1]), "pore_p90": float(q[2]),
                "mean_pore_size": p["meanPoreSize"]}
    return observe
