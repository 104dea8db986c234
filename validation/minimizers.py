"""Does the relaxed state near the onset depend on the minimiser? The default scene's network
(alpha = 20, N_F = 400, seed 1, random start at 0.115) is compressed with FIRE (tol 1e-5) in 4 %
density steps; from alpha rho = 4.7 on, each increment's affinely compressed start state is also
relaxed by quenched Verlet (tol 1e-5, at most 4e5 steps) and by FIRE without velocity mixing
(alphaStart 0) at dtMaxRatio 0.3, and the three contact numbers are printed.

    /usr/bin/python3 validation/minimizers.py [rho1]      (default rho1 = 0.30; one thread)

(This is the experiment quoted in docs/VALIDATION.md; it prints numbers, it is not a test.)
"""
import sys

import yadefiber
from yadefiber import compress as C

yadefiber.setNumThreads(1)
rho1 = float(sys.argv[1]) if len(sys.argv) > 1 else 0.30
net = yadefiber.FiberNetwork.random(nFibers=400, alpha=20, density=0.115, seed=1)
comp = C.FiberIsoCompressor(net)
comp.relaxHere()
for rho in C.densitySchedule(0.115, rho1, 0.04):
    net.scaleCell((net.density / rho) ** (1 / 3), "fibers")
    z0 = net.contacts()["perFiber"]
    out = []
    if rho * 20 > 4.7:
        for name, integ in (("qv", yadefiber.QuenchedVerletIntegrator(tolerance=1e-5)),
                            ("fire-dtmax0.3", yadefiber.FireIntegrator(tolerance=1e-5, dtMaxRatio=0.3, alphaStart=0.0))):
            m = net.copy()
            r = integ.run(m, 400000)
            out.append("%s z=%.2f conv=%d steps=%d" % (name, m.contacts()["perFiber"], r.converged, r.steps))
    comp.relaxHere()
    print("ra=%.2f z0=%.2f fire z=%.2f | %s" % (rho * 20, z0, net.contacts()["perFiber"], " | ".join(out)), flush=True)
