"""yade-fiber: entangled semiflexible fibers as bead chains, for YADE.

The model (Rodney, Fivel & Dendievel, PRL 95, 108004 (2005), Eq. 1)::

    E = sum_(i,i+1) KS/2 (1 - r/D)^2
      + sum_(i-1,i,i+1) KB/2 (theta - pi)^2
      + sum_(i,j) non-consecutive KI/2 H(D - r) (1 - r/D)^(5/2)

Import it in a yade script (``import yadefiber``) or in plain ``/usr/bin/python3``.
Inside yade, vectors and matrices are YADE's own ``Vector3``/``Matrix3``; outside,
numpy arrays. Main classes: :class:`FiberNetwork`, :class:`QuenchedVerletIntegrator`,
:class:`FireIntegrator`; the compression controller lives in ``yadefiber.compress``,
the YADE view in ``yadefiber.yadeview``.
"""
from ._yadefiber import (FiberNetwork, QuenchedVerletIntegrator, FireIntegrator, RelaxResult,
                         InstabilityError, setNumThreads, numThreads)
from ._version import __version__


def _keywordInit(cls):
    """Give a Boost.Python class YADE-style keyword construction: Cls(attr=value, ...).

    Unknown names raise TypeError listing the allowed ones; values go through the
    attribute setters, which validate them (ValueError naming the attribute)."""
    base = cls.__init__
    allowed = sorted(k for k, v in vars(cls).items() if isinstance(v, property) and v.fset is not None)

    def __init__(self, **kw):
        base(self)
        for k, v in kw.items():
            if k not in allowed:
                raise TypeError("%s has no attribute %r; allowed keywords: %s" % (cls.__name__, k, ", ".join(allowed)))
            setattr(self, k, v)

    __init__.__doc__ = "%s(**attributes): keywords among %s" % (cls.__name__, ", ".join(allowed))
    cls.__init__ = __init__
    return cls


_keywordInit(QuenchedVerletIntegrator)
_keywordInit(FireIntegrator)

from . import state as _state  # noqa: E402 (needs the classes above)

_state.enablePickle()

from . import polydisperse as _poly  # noqa: E402


def _random(nFibers, alpha, density, seed=0, D=1.0, KS=1.0, KB=1.0, KI=1.0, mass=1.0, overlap=True):
    if isinstance(alpha, bool) or not isinstance(alpha, (list, tuple, dict)):
        return _poly._monodisperse(nFibers=nFibers, alpha=alpha, density=density, seed=seed, D=D, KS=KS, KB=KB,
                                   KI=KI, mass=mass, overlap=overlap)
    if not overlap:
        raise ValueError("invalid overlap = False: the non-overlapping start is for monodisperse networks (an "
                         "integer alpha)")
    return _poly.random(nFibers=nFibers, lengths=alpha, density=density, seed=seed, D=D, KS=KS, KB=KB, KI=KI,
                        mass=mass)


_random.__doc__ = (_poly._monodisperse.__doc__ or "") + (
    "\nalpha may also be a length distribution: a list of (alpha, weight) pairs or a dict\n"
    "{'name': 'uniform'|'lognormal', ...} (yadefiber.polydisperse); the density then sums each\n"
    "fiber's own capped cylinder.")
FiberNetwork.random = staticmethod(_random)

__all__ = ["FiberNetwork", "QuenchedVerletIntegrator", "FireIntegrator", "RelaxResult", "InstabilityError",
           "setNumThreads", "numThreads", "__version__"]
