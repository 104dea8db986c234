"""The fiber network built from YADE's own classes (the closest existing YADE model).

A fiber of yadefiber (a chain of beads of diameter D, Eq. (1) of the reference paper) becomes a
chain of YADE spheres of radius R = D/2:

- consecutive beads: one cohesive bond each (``CohFrictMat``, ``CohFrictPhys``,
  ``Law2_ScGeom6D_CohFrictPhys_CohesionMoment``): a normal spring k_n (our stretch law), a shear
  spring k_s and a bending spring k_r on the relative rotation of the two spheres (YADE's
  rotational degrees of freedom stand in for our three-node angle);
- every other pair that overlaps (including (i, i+2) of the same fiber, as in our model):
  frictionless Hertz (``Ip2_FrictMat_FrictMat_MindlinPhys``, ``Law2_ScGeom_MindlinPhys_Mindlin``).

Mapping (derived in docs/YADE_COMPARISON.md), with R = D/2:

    k_n = K_S / D^2                       (E = K_S/2 (1 - r/D)^2 -> F = K_S/D^2 (D - r))
    k_r = K_B,  k_s = 4 K_B / D^2, k_tw = 0 (a bent chain's sphere rotations relax to the angle)
    E*  = 15/8 K_I / D^3   (F = 4/3 E* sqrt(D/4) delta^1.5 = 5/4 K_I/D (delta/D)^1.5)
          with E* = young / (2 (1 - poisson^2)) for two identical spheres
    sphere density = mass / (pi D^3 / 6) so that a YADE sphere weighs `mass`.

Bonds take the configuration they are created in as their rest state (YADE's cohesive law is
incremental in shear and bending): build from straight fibers, as FiberNetwork.random gives.

Use inside yade:

    import yade_native as yn
    scene = yn.buildScene(yn.loadNetwork('net.npz'))   # or yn.fromRandom(400, 20, 0.05)
    O.run(1000, True); print(yn.pressure(), yn.positions())

CLI (one JSON line, used by the benchmark):

    yade -j2 -n -x validation/yade_native.py --input net.npz --time-steps 200
"""
import argparse
import json
import math
import sys
import time

import numpy as np

from yade import O, utils
from yade.wrapper import (Bo1_Sphere_Aabb, CohFrictMat, ForceResetter, Ig2_Sphere_Sphere_ScGeom6D,
                          InsertionSortCollider, InteractionLoop, Ip2_CohFrictMat_CohFrictMat_CohFrictPhys,
                          Ip2_FrictMat_FrictMat_MindlinPhys, Law2_ScGeom6D_CohFrictPhys_CohesionMoment,
                          Law2_ScGeom_MindlinPhys_Mindlin, NewtonIntegrator)

from yade import Matrix3, Vector3

# Poisson ratio of the Hertz material: only E* = young/(2(1-nu^2)) enters a frictionless Hertz
# contact, so nu is arbitrary; 0 keeps young = 2 E*.
HERTZ_POISSON = 0.0


def mapParameters(D=1.0, KS=1.0, KB=1.0, KI=1.0, mass=1.0):
    """YADE parameters reproducing Eq. (1) with K_S, K_B, K_I (energies) and bead diameter D.

    Returns a dict: radius, kn, ks, kr, ktw (bonds, set on each CohFrictPhys), young, poisson,
    density (the sphere material, used by Hertz-Mindlin for non-bonded pairs), eStar."""
    for name, value in (("D", D), ("KS", KS), ("KB", KB), ("KI", KI), ("mass", mass)):
        if not value > 0:
            raise ValueError("mapParameters: %s = %r must be > 0" % (name, value))
    eStar = 15.0 / 8.0 * KI / D ** 3
    return dict(radius=0.5 * D, kn=KS / D ** 2, ks=4.0 * KB / D ** 2, kr=float(KB), ktw=0.0,
                young=2.0 * (1.0 - HERTZ_POISSON ** 2) * eStar, poisson=HERTZ_POISSON,
                density=mass / (math.pi * D ** 3 / 6.0), eStar=eStar)


def loadNetwork(path):
    """Read an npz with pos (N,3), fiberOffsets (N_F+1), cellSize (3), D, KS, KB, KI (mass optional)."""
    data = np.load(path)
    net = dict(pos=np.asarray(data["pos"], dtype=float), fiberOffsets=np.asarray(data["fiberOffsets"], dtype=int),
               cellSize=np.asarray(data["cellSize"], dtype=float))
    for key in ("D", "KS", "KB", "KI", "mass"):
        net[key] = float(data[key]) if key in data else 1.0
    return net


def fromFiberNetwork(fnet):
    """The same dict from a yadefiber.FiberNetwork (positions copied)."""
    return dict(pos=np.array(fnet.pos, dtype=float), fiberOffsets=np.array(fnet.fiberOffsets, dtype=int),
                cellSize=np.array([fnet.cellSize[k] for k in range(3)], dtype=float),
                D=fnet.D, KS=fnet.KS, KB=fnet.KB, KI=fnet.KI, mass=fnet.mass)


def fromRandom(nFibers, alpha, density, seed=0, **params):
    """yadefiber.FiberNetwork.random(...) as a dict for buildScene."""
    import yadefiber
    return fromFiberNetwork(yadefiber.FiberNetwork.random(nFibers, alpha, density, seed=seed, **params))


def saveNetwork(path, net):
    np.savez(path, **net)


def criticalTimeStep(params, mass=1.0, inertiaScale=1.0):
    """Rough stability limit of the explicit scheme: fastest translational (chain, 4 k_n/m) and
    rotational (alternating rotations, (8 k_r + 2 k_s R^2)/I) modes, dt_c = 2/omega."""
    R = params["radius"]
    inertia = 0.4 * mass * R ** 2 * inertiaScale
    omegaT = math.sqrt(4.0 * params["kn"] / mass)
    omegaR = math.sqrt((8.0 * params["kr"] + 2.0 * params["ks"] * R ** 2) / inertia)
    return 2.0 / max(omegaT, omegaR)


def buildScene(net, damping=0.2, dtFactor=0.5, periodic=True, verletDist=None, inertiaScale=1.0):
    """Reset O and build the native scene from a network dict (see loadNetwork).

    damping: NewtonIntegrator's (Cundall's non-viscous) damping. dtFactor: O.dt as a fraction of
    criticalTimeStep. inertiaScale: multiplies the spheres' rotational inertia 2/5 m R^2
    (rotational inertia scaling, a usual quasi-static trick: the fastest mode of the chain is
    rotational; statics do not depend on it).

    Bodies are numbered like the nodes. Returns a dict with the parameters, the bonds
    (list of (i, i+1)) and the time step used."""
    D = net["D"]
    p = mapParameters(D, net["KS"], net["KB"], net["KI"], net["mass"])
    O.reset()
    if periodic:
        O.periodic = True
        c = net["cellSize"]
        O.cell.hSize = Matrix3(c[0], 0, 0, 0, c[1], 0, 0, 0, c[2])
    mat = O.materials.append(CohFrictMat(young=p["young"], poisson=p["poisson"], density=p["density"],
                                         frictionAngle=0.0, isCohesive=True, momentRotationLaw=True,
                                         normalCohesion=1e30, shearCohesion=1e30, fragile=False,
                                         alphaKr=0.0, alphaKtw=0.0, label="fiber"))
    for x in net["pos"]:
        b = utils.sphere(Vector3(*x), p["radius"], material=mat, color=(0.3, 0.5, 0.9))
        b.state.inertia = b.state.inertia * inertiaScale
        O.bodies.append(b)
    cohesive = Ip2_CohFrictMat_CohFrictMat_CohFrictPhys(setCohesionNow=True, setCohesionOnNewContacts=False)
    loop = InteractionLoop([Ig2_Sphere_Sphere_ScGeom6D()], [cohesive],
                           [Law2_ScGeom6D_CohFrictPhys_CohesionMoment(always_use_moment_law=True, neverErase=True),
                            Law2_ScGeom_MindlinPhys_Mindlin(includeMoment=False)], label="loop")
    collider = InsertionSortCollider([Bo1_Sphere_Aabb()], label="collider")
    if verletDist is not None:
        collider.verletDist = verletDist
    O.engines = [ForceResetter(), collider, loop, NewtonIntegrator(damping=damping, label="newton")]
    # Bonds between consecutive beads: created explicitly (whatever their distance) and given the
    # mapped stiffnesses; then the physics dispatcher is switched to Hertz-Mindlin so that every
    # contact created later (non-bonded pairs) is frictionless Hertz.
    offsets = net["fiberOffsets"]
    bonds = []
    for f in range(len(offsets) - 1):
        for i in range(int(offsets[f]), int(offsets[f + 1]) - 1):
            inter = utils.createInteraction(i, i + 1)
            inter.phys.kn, inter.phys.ks = p["kn"], p["ks"]
            inter.phys.kr, inter.phys.ktw = p["kr"], p["ktw"]
            inter.phys.tangensOfFrictionAngle = 0.0
            bonds.append((i, i + 1))
    loop.physDispatcher.functors = [Ip2_FrictMat_FrictMat_MindlinPhys(frictAngle=0.0)]
    O.dt = dtFactor * criticalTimeStep(p, net["mass"], inertiaScale)
    return dict(params=p, bonds=bonds, dt=O.dt)


def positions():
    """Sphere centres (N,3), unwrapped (YADE keeps periodic positions unwrapped)."""
    return np.array([[b.state.pos[k] for k in range(3)] for b in O.bodies])


def setPositions(pos):
    for b, x in zip(O.bodies, pos):
        b.state.pos = Vector3(*x)


def forces():
    """Total force on each sphere after the last step (N,3)."""
    return np.array([[O.forces.f(i)[k] for k in range(3)] for i in range(len(O.bodies))])


def residual(KB, D):
    """max |F_i| D / K_B over the spheres (the same residual as yadefiber's, forces only)."""
    return D / KB * max(O.forces.f(i).norm() for i in range(len(O.bodies)))


def cellSize():
    h = O.cell.hSize
    return np.array([h[0, 0], h[1, 1], h[2, 2]])


def pressure():
    """Mean pressure from YADE's Love-Weber stress (utils.getStress), positive in compression."""
    s = utils.getStress()
    return -(s[0, 0] + s[1, 1] + s[2, 2]) / 3.0


def toFiberNetwork(net):
    """A yadefiber.FiberNetwork at YADE's current positions and cell (for contacts(), energy())."""
    import yadefiber
    return yadefiber.FiberNetwork(pos=positions(), fiberOffsets=np.asarray(net["fiberOffsets"]),
                                  cellSize=cellSize(), D=net["D"], KS=net["KS"], KB=net["KB"],
                                  KI=net["KI"], mass=net["mass"])


def timeSteps(steps, warmup):
    """ns per body per step of O.run(steps) after O.run(warmup)."""
    O.run(warmup, True)
    t0 = time.perf_counter()
    O.run(steps, True)
    wall = time.perf_counter() - t0
    return dict(ns_per_body_step=1e9 * wall / (steps * len(O.bodies)), bodies=len(O.bodies),
                interactions=sum(1 for i in O.interactions if i.isReal), steps=steps, warmup=warmup,
                wall_s=wall, dt=O.dt)


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--input", help="npz network (pos, fiberOffsets, cellSize, D, KS, KB, KI)")
    ap.add_argument("--random", nargs=3, type=float, metavar=("NF", "ALPHA", "RHO"),
                    help="build FiberNetwork.random(NF, ALPHA, RHO) instead of --input")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--time-steps", type=int, default=200, help="timed O.run steps")
    ap.add_argument("--warmup", type=int, default=50, help="untimed O.run steps before timing")
    ap.add_argument("--damping", type=float, default=0.2)
    ap.add_argument("--inertia-scale", type=float, default=1.0)
    args = ap.parse_args(argv)
    if args.input:
        net = loadNetwork(args.input)
    elif args.random:
        net = fromRandom(int(args.random[0]), int(args.random[1]), args.random[2], seed=args.seed)
    else:
        ap.error("give --input or --random")
    buildScene(net, damping=args.damping, inertiaScale=args.inertia_scale)
    print(json.dumps(timeSteps(args.time_steps, args.warmup)), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
    import os
    sys.stdout.flush()
    os._exit(0)
