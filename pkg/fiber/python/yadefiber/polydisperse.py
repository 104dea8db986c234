"""Random networks of fibers of different lengths (polydisperse), for real fibre materials.

A length distribution gives the aspect ratio alpha (nodes per fiber, an integer >= 2) of each
fiber, drawn independently with numpy's default_rng(seed) (PCG64: the same seed gives the same
network on every machine). Accepted forms (``lengths``):

- an integer: every fiber has that aspect ratio (FiberNetwork.random itself);
- ``[(alpha, weight), ...]``: a discrete mixture, weights > 0 (normalised), e.g.
  ``[(20, 1), (50, 1)]`` for a 50/50 number mixture;
- ``{"name": "uniform", "min": a, "max": b}``: integers uniform on [a, b];
- ``{"name": "lognormal", "median": m, "sigma": s, "min": a, "max": b}``: alpha = round(m e^(s N(0,1)))
  truncated to [a, b] by redrawing (min defaults to 2, max to 100 m).

The cell is the cube whose volume makes the relative density, summed over each fiber's own
capped cylinder, equal to ``density``: V = sum_f pi D^3 (3 alpha_f - 1)/12 / density (the
reference's formula with N_F alpha replaced by the sum). Fibers are straight, with uniform random
centres and isotropic directions, placed independently (overlaps allowed, as the reference's
start), then numbered in spatial order (FiberNetwork.sortFibers).

Usage::

    from yadefiber import polydisperse
    net = polydisperse.random(nFibers=400, lengths=[(20, 1), (50, 1)], density=0.1, seed=1)
    print(polydisperse.averages(net))   # number- and length-weighted aspect ratios
"""
import math

import numpy as np

from ._yadefiber import FiberNetwork

#: FiberNetwork.random of the C++ core, taken before yadefiber's __init__ extends it to
#: distributions (see yadefiber.__init__): the monodisperse generator.
_monodisperse = FiberNetwork.random

#: The largest number of nodes a generated network may have (a clear error beyond, instead of a
#: memory error deep inside).
MAX_NODES = 10 ** 8


def _int(name, v, lo):
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
        raise ValueError("invalid %s = %r: must be an integer >= %d" % (name, v, lo))
    return int(v)


def _pos(name, v):
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(v) or v <= 0:
        raise ValueError("invalid %s = %r: must be a finite number > 0" % (name, v))
    return float(v)


class LengthDistribution:
    """A distribution of aspect ratios (see the module doc for the accepted specifications).
    sample(n, rng) draws n integers; pmf() gives (values, probabilities) where it is finite
    (discrete and uniform), or None; describe() a JSON-friendly dict."""

    def __init__(self, spec, name="lengths"):
        """spec as in the module doc; ValueError naming what is wrong, the parameter as ``name``
        (FiberNetwork.random calls it alpha)."""
        self.spec, self.name = spec, name
        self.values = self.probs = None
        if isinstance(spec, (int, np.integer)) and not isinstance(spec, bool):
            self.kind = "monodisperse"
            self.values, self.probs = np.array([_int(name, spec, 2)]), np.array([1.0])
        elif isinstance(spec, (list, tuple)):
            if not spec:
                raise ValueError("invalid %s = []: a mixture needs at least one (alpha, weight) pair" % name)
            vals, w = [], []
            for k, item in enumerate(spec):
                if not (isinstance(item, (list, tuple)) and len(item) == 2):
                    raise ValueError("invalid %s entry %d = %r: must be an (alpha, weight) pair" % (name, k, item))
                vals.append(_int("%s entry %d alpha" % (name, k), item[0], 2))
                w.append(_pos("%s entry %d weight" % (name, k), item[1]))
            self.kind = "discrete"
            self.values, self.probs = np.array(vals), np.array(w) / sum(w)
        elif isinstance(spec, dict):
            law = spec.get("name")
            if law == "uniform":
                a, b = _int(name + " min", spec.get("min"), 2), _int(name + " max", spec.get("max"), 2)
                if b < a:
                    raise ValueError("invalid %s max = %r: must be >= min = %r" % (name, b, a))
                self.kind = "uniform"
                self.values = np.arange(a, b + 1)
                self.probs = np.full(len(self.values), 1.0 / len(self.values))
            elif law == "lognormal":
                self.kind = "lognormal"
                self.median = _pos(name + " median", spec.get("median"))
                self.sigma = _pos(name + " sigma", spec.get("sigma"))
                self.lo = _int(name + " min", spec.get("min", 2), 2)
                self.hi = _int(name + " max", spec.get("max", int(100 * self.median)), self.lo)
            else:
                raise ValueError("invalid %s name = %r: must be 'uniform' or 'lognormal'" % (name, law))
        else:
            raise ValueError("invalid %s = %r: an integer, a list of (alpha, weight) pairs or a dict with a "
                             "name ('uniform', 'lognormal')" % (name, spec))

    def sample(self, n, rng):
        """n aspect ratios (int array) drawn with the numpy Generator rng."""
        if self.values is not None:
            return rng.choice(self.values, size=n, p=self.probs)
        out = np.empty(n, dtype=np.int64)
        filled = 0
        for _ in range(1000):
            draw = np.rint(self.median * np.exp(self.sigma * rng.standard_normal(max(n - filled, 16) * 2)))
            draw = draw[(draw >= self.lo) & (draw <= self.hi)].astype(np.int64)[:n - filled]
            out[filled:filled + len(draw)] = draw
            filled += len(draw)
            if filled == n:
                return out
        raise ValueError("invalid %s: the lognormal's range [%d, %d] holds almost none of its mass"
                         % (self.name, self.lo, self.hi))

    def pmf(self):
        """(values, probabilities) of a discrete or uniform law, None for the lognormal."""
        return (self.values, self.probs) if self.values is not None else None

    def describe(self):
        """The distribution as a JSON-friendly dict (kind and its parameters)."""
        d = {"kind": self.kind}
        if self.values is not None:
            d.update(values=[int(v) for v in self.values], probabilities=[float(p) for p in self.probs])
        else:
            d.update(median=self.median, sigma=self.sigma, min=self.lo, max=self.hi)
        return d


def fiberVolume(alpha, D=1.0):
    """The capped-cylinder volume of a fiber of aspect ratio alpha: pi D^3 (3 alpha - 1) / 12."""
    return math.pi * D ** 3 * (3 * np.asarray(alpha, dtype=float) - 1) / 12.0


def random(nFibers, lengths, density, seed=0, D=1.0, KS=1.0, KB=1.0, KI=1.0, mass=1.0, _name="lengths"):
    """A random network of nFibers straight fibers whose aspect ratios follow ``lengths``, in a
    cube at relative density ``density`` (see the module doc). An integer ``lengths`` gives
    FiberNetwork.random's monodisperse network."""
    nFibers = _int("nFibers", nFibers, 1)
    density = _pos("density", density)
    if density >= 1:
        raise ValueError("invalid density = %r: must be a relative density in (0, 1)" % (density,))
    D = _pos("D", D)
    dist = LengthDistribution(lengths, _name)
    if dist.kind == "monodisperse":
        return _monodisperse(nFibers=nFibers, alpha=int(dist.values[0]), density=density, seed=seed, D=D,
                                   KS=KS, KB=KB, KI=KI, mass=mass)
    seed = _int("seed", seed, 0)
    rng = np.random.default_rng(seed)
    alphas = dist.sample(nFibers, rng)
    if alphas.sum() > MAX_NODES:
        raise ValueError("invalid nFibers = %d: the network would have %d nodes (at most %d)"
                         % (nFibers, alphas.sum(), MAX_NODES))
    L = (fiberVolume(alphas, D).sum() / density) ** (1.0 / 3.0)
    centres = rng.random((nFibers, 3)) * L
    u = rng.standard_normal((nFibers, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    offsets = np.concatenate([[0], np.cumsum(alphas)])
    pos = np.empty((offsets[-1], 3))
    for f in range(nFibers):
        k = np.arange(alphas[f]) - 0.5 * (alphas[f] - 1)
        pos[offsets[f]:offsets[f + 1]] = centres[f] + D * k[:, None] * u[f]
    net = FiberNetwork(pos=pos, fiberOffsets=[int(o) for o in offsets], cellSize=(L, L, L), D=D, KS=KS, KB=KB, KI=KI,
                       mass=mass)
    net.sortFibers()
    return net


def aspectRatios(net):
    """The aspect ratio (node count) of every fiber of net, as an int array."""
    return np.diff(np.asarray(net.fiberOffsets))


def averages(net):
    """Number-average and length-weighted (weight-average) aspect ratios of net's fibers:
    {"number": sum alpha_f / N_F, "length_weighted": sum alpha_f^2 / sum alpha_f}."""
    a = aspectRatios(net).astype(float)
    return {"number": float(a.mean()), "length_weighted": float((a * a).sum() / a.sum())}
