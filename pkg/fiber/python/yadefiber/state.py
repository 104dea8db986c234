"""The whole state of a network or an integrator as plain data, in one place.

Checkpoints (:mod:`yadefiber.compress`), ``pickle`` and YADE's ``O.save`` all go through these
functions, so that what defines a network is written down once:

- a network: node positions and velocities, fiber offsets, the cell matrix, the model's
  parameters (D, KS, KB, KI, mass), the neighbour list's settings (skin, adaptiveSkin),
  fixedNodes and externalForces, and the cross-links (node pairs, rest lengths, and their
  stiffness KX among the settings);
- an integrator: its class and every writable attribute (its settings; an integrator that
  exposes its running state as a writable attribute has that saved too).

The neighbour list itself is not state: forces do not depend on it, and a restored network
builds its own at the first force evaluation (a run continued from a restored state follows
the same trajectory, bit for bit, as one never saved).

Usage::

    from yadefiber import state
    d = state.networkState(net)          # dict of numpy arrays and plain numbers
    net2 = state.networkFromState(d)     # an equal, independent FiberNetwork
"""
import numpy as np

from ._yadefiber import FiberNetwork, FireIntegrator, QuenchedVerletIntegrator

#: Scalar settings of a network, restored through their attribute setters (which validate them).
NETWORK_SETTINGS = ("skin", "adaptiveSkin", "KX")  # (KX: the cross-links' stiffness)
#: The model's parameters, passed to the constructor.
NETWORK_PARAMS = ("D", "KS", "KB", "KI", "mass")
#: Integrator classes that can be saved, by name.
INTEGRATORS = {c.__name__: c for c in (QuenchedVerletIntegrator, FireIntegrator)}


class StateError(ValueError):
    """A saved state is incomplete or of another kind (the message names what is wrong)."""


def _matrix(m):
    return np.array([[float(m[i][j]) for j in range(3)] for i in range(3)])


def networkState(net):
    """Everything that defines ``net`` (a FiberNetwork): a dict of numpy arrays (pos, vel,
    fiberOffsets, hSize, fixedNodes, externalNodes, externalForces, crossLinks (M, 2),
    crossLinkRestLengths (M,)) and plain values (params, settings). Independent of ``net``
    (copies)."""
    if not isinstance(net, FiberNetwork):
        raise TypeError("net must be a yadefiber.FiberNetwork, not %s" % type(net).__name__)
    ext = list(net.externalForces)
    return {
        "pos": np.array(net.pos, dtype=float),
        "vel": np.array(net.vel, dtype=float),
        "fiberOffsets": np.asarray(net.fiberOffsets, dtype=np.int64).copy(),
        "hSize": _matrix(net.hSize),
        "fixedNodes": np.asarray(list(net.fixedNodes), dtype=np.int64),
        "externalNodes": np.asarray([int(i) for i, _ in ext], dtype=np.int64),
        "externalForces": np.asarray([[float(f[k]) for k in range(3)] for _, f in ext], dtype=float).reshape(-1, 3),
        "crossLinks": np.asarray(net.crossLinks, dtype=np.int64).reshape(-1, 2),
        "crossLinkRestLengths": np.asarray(net.crossLinkRestLengths, dtype=float),
        "params": {k: float(getattr(net, k)) for k in NETWORK_PARAMS},
        "settings": {k: getattr(net, k) for k in NETWORK_SETTINGS},
    }


def networkFromState(d):
    """The FiberNetwork that ``networkState`` described. Raises StateError naming a missing
    entry; the network's own checks (ValueError) refuse values out of range. A state without
    cross-links (crossLinks absent: written before they existed) gives a network without."""
    missing = [k for k in ("pos", "vel", "fiberOffsets", "hSize", "params") if k not in d]
    if missing:
        raise StateError("network state lacks %s" % ", ".join(missing))
    p = d["params"]
    net = FiberNetwork(pos=np.asarray(d["pos"], dtype=float), fiberOffsets=[int(v) for v in d["fiberOffsets"]],
                       hSize=[[float(v) for v in row] for row in np.asarray(d["hSize"], dtype=float)],
                       **{k: float(p[k]) for k in NETWORK_PARAMS})
    for k, v in d.get("settings", {}).items():
        if k not in NETWORK_SETTINGS:
            raise StateError("network state has an unknown setting %r (known: %s)" % (k, ", ".join(NETWORK_SETTINGS)))
        setattr(net, k, v)
    fixed = d.get("fixedNodes")
    if fixed is not None and len(fixed):
        net.fixedNodes = [int(i) for i in fixed]
    nodes, forces = d.get("externalNodes"), d.get("externalForces")
    if nodes is not None and len(nodes):
        net.externalForces = [(int(i), [float(v) for v in f]) for i, f in zip(nodes, np.asarray(forces))]
    links = d.get("crossLinks")
    if links is not None and len(links):
        if d.get("crossLinkRestLengths") is None:
            raise StateError("network state has crossLinks but lacks crossLinkRestLengths")
        net.setCrossLinks(np.asarray(links, dtype=np.int64).reshape(-1, 2).tolist(),
                          [float(r) for r in np.asarray(d["crossLinkRestLengths"], dtype=float)])
    net.vel = np.asarray(d["vel"], dtype=float)  # after fixedNodes, which zero their nodes' velocities
    return net


def integratorState(integ):
    """{"type": class name, "attributes": {name: value}} of a QuenchedVerletIntegrator or
    FireIntegrator: every writable attribute."""
    name = type(integ).__name__
    if name not in INTEGRATORS:
        raise TypeError("cannot save a %s: known integrators are %s" % (name, ", ".join(INTEGRATORS)))
    cls = INTEGRATORS[name]
    attrs = sorted(k for k, v in vars(cls).items() if isinstance(v, property) and v.fset is not None)
    return {"type": name, "attributes": {k: getattr(integ, k) for k in attrs}}


def integratorFromState(d):
    """The integrator that ``integratorState`` described."""
    try:
        cls = INTEGRATORS[d["type"]]
    except (KeyError, TypeError):
        raise StateError("integrator state names no known integrator (%r; known: %s)"
                         % (d.get("type") if isinstance(d, dict) else d, ", ".join(INTEGRATORS))) from None
    integ = cls()
    for k, v in d.get("attributes", {}).items():
        setattr(integ, k, v)
    return integ


def _reduceNetwork(net):
    return networkFromState, (networkState(net),)


def _reduceIntegrator(integ):
    return integratorFromState, (integratorState(integ),)


def enablePickle():
    """Make FiberNetwork and the integrators picklable (and copy.deepcopy-able) through the
    functions above. Called once by ``import yadefiber``."""
    FiberNetwork.__reduce__ = _reduceNetwork
    for cls in INTEGRATORS.values():
        cls.__reduce__ = _reduceIntegrator
