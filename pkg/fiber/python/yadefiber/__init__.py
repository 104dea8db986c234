"""yade-fiber: entangled semiflexible fibers as bead chains, for YADE.

The model (Rodney, Fivel & Dendievel, PRL 95, 108004 (2005), Eq. 1)::

    E = sum_(i,i+1) KS/2 (1 - r/D)^2
      + sum_(i-1,i,i+1) KB/2 (theta - pi)^2
      + sum_(i,j) non-consecutive KI/2 H(D - r) (1 - r/D)^(5/2)

and, once made (``FiberNetwork.crossLink``), permanent cross-links between touching fibers,
``sum_(cross-links) KX/2 ((r - r0)/D)^2`` with r0 the distance at creation.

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


def _signature(e):
    """The C++ signature(s) quoted in a Boost.Python ArgumentError's message."""
    return " ".join(str(e).split("did not match C++ signature:")[-1].split())


def _namedArguments(cls):
    """Boost.Python's type errors ('Python argument types in None.None(...) did not match C++
    signature') for the class's attribute setters and methods become TypeErrors naming the
    attribute or method, the Python types given and the accepted signature."""
    for name, attr in list(vars(cls).items()):
        if name.startswith("__"):
            continue
        if isinstance(attr, property) and attr.fset is not None:
            def fset(self, value, _set=attr.fset, _name=name):
                try:
                    _set(self, value)
                except TypeError as e:
                    if type(e).__name__ != "ArgumentError":
                        raise
                    wanted = _signature(e).rsplit(",", 1)[-1].rstrip(")").strip()
                    raise TypeError("invalid %s.%s = %r of Python type %s: must be a %s" % (
                        cls.__name__, _name, value, type(value).__name__, wanted)) from None
            setattr(cls, name, property(attr.fget, fset, attr.fdel, attr.__doc__))
        elif type(attr).__name__ == "function" and type(attr).__module__ == "Boost.Python":
            def method(*args, _f=attr, _name=name, **kw):
                try:
                    return _f(*args, **kw)
                except TypeError as e:
                    if type(e).__name__ != "ArgumentError":
                        raise
                    given = ", ".join([type(a).__name__ for a in args[1:]] + ["%s=%s" % (k, type(v).__name__)
                                                                             for k, v in kw.items()])
                    raise TypeError("invalid arguments to %s.%s(%s): the accepted signature is %s" % (
                        cls.__name__, _name, given, _signature(e))) from None
            method.__name__, method.__qualname__, method.__doc__ = name, cls.__name__ + "." + name, attr.__doc__
            setattr(cls, name, method)
    return cls


for _cls in (FiberNetwork, QuenchedVerletIntegrator, FireIntegrator):
    _namedArguments(_cls)
_keywordInit(QuenchedVerletIntegrator)
_keywordInit(FireIntegrator)

from . import state as _state  # noqa: E402 (needs the classes above)

_state.enablePickle()

from . import polydisperse as _poly  # noqa: E402


def _random(*args, **kw):
    alpha = kw.get("alpha", args[1] if len(args) > 1 else None)
    if isinstance(alpha, bool) or not isinstance(alpha, (list, tuple, dict)):
        return _poly._monodisperse(*args, **kw)  # the core names bad or unknown arguments
    return _polydisperse(*args, **kw)


def _polydisperse(nFibers, alpha, density, seed=0, D=1.0, KS=1.0, KB=1.0, KI=1.0, mass=1.0, overlap=True):
    if not overlap:
        raise ValueError("invalid overlap = False: the non-overlapping start is for monodisperse networks (an "
                         "integer alpha)")
    return _poly.random(nFibers=nFibers, lengths=alpha, density=density, seed=seed, D=D, KS=KS, KB=KB, KI=KI,
                        mass=mass, _name="alpha")


_polydisperse.__qualname__ = "FiberNetwork.random"
_random.__doc__ = (_poly._monodisperse.__doc__ or "") + (
    "\nalpha may also be a length distribution: a list of (alpha, weight) pairs or a dict\n"
    "{'name': 'uniform'|'lognormal', ...} (yadefiber.polydisperse); the density then sums each\n"
    "fiber's own capped cylinder.")
FiberNetwork.random = staticmethod(_random)

__all__ = ["FiberNetwork", "QuenchedVerletIntegrator", "FireIntegrator", "RelaxResult", "InstabilityError",
           "setNumThreads", "numThreads", "__version__"]
