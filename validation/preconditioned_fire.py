"""Fewer steps by preconditioning? FIRE with a mass matrix built from the chain topology.

    /usr/bin/python3 validation/preconditioned_fire.py [--alphas 20,50,100] [--tols 1e-5,1e-6]
                                                       [--max-steps 60000] [--mu 0.3]

The problem is that of validation/speed_vs_error.py: one compression increment at 1.3 rho_c
(N_F = 400, the fibers placed with each of --seeds; the unrelaxed start states are shared with
that script's cache). FIRE's step counts to a tolerance move by up to 2x between nearly equal
problems (different details of the same algorithm, or the same start taken by another round-off
path), hence several starts. The slow
modes of long fibers are their lowest bending modes, whose stiffness falls as alpha^-4. A
preconditioned FIRE (Packwood et al., J. Chem. Phys. 144, 164109 (2016)) takes the steps
v += dt P^-1 F with an SPD matrix P close to the Hessian, so that all modes that P captures
relax at one rate. Here, per fiber and per coordinate (the same matrix for every fiber),

    P = K_B/D^2 D2'D2 + K_S/D^2 D1'D1 + mu K_B/D^2 I

(D1, D2: first and second differences along the chain: the Hessians of stretch and bending of
a straight fiber; mu K_B/D^2 I the stiffness given to the rigid motions of a fiber, which only
contacts resist). With --contacts, the Laplacian of the touching pairs with weight
--mu-contacts K_I/D^2 is added (a global sparse matrix, factorised every 100 steps: needs
python3-scipy).

Methods, each from the same start:
- module: yadefiber.FireIntegrator (the product's FIRE) at the tolerance;
- script, no preconditioner: the FIRE below with P = K_B/D^2 I (the like-for-like baseline:
  the script's FIRE is simpler than the module's);
- script, chain: the same FIRE with the chain preconditioner;
- script, chain + contacts (with --contacts).
The script's FIRE: dt grows by 1.1 after 5 downhill steps (F.v > 0) up to dtmax, the mixing
v = (1 - a) v + a |v| f/|f| with f = P^-1 F, a from 0.1 down by 0.99; uphill: half a step back,
v = 0, dt and a reset; drifts capped at 0.1 D. Its dt is in units of sqrt(m D^2/K_B) without
a preconditioner (0.35: 70 % of the bending stencil's limit 0.5) and dimensionless with one.

Printed: steps to max |F| D/K_B < tol, the contacts per fiber z and E/N_F reached, and their
errors against the module's FIRE converged to 1e-9. The steps are what this measures: the
script's CPU time is numpy's, not the module's. A script that prints numbers, not a test.
"""
import argparse
import os
import sys
import time

import numpy as np

import yadefiber

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import speed_vs_error as SVE  # noqa: E402  (the start state and its cache)


def chainMatrix(alpha, KB, KS, D, mu):
    """P of one fiber (alpha x alpha), per coordinate."""
    eye = np.eye(alpha)
    D1, D2 = np.diff(eye, axis=0), np.diff(eye, n=2, axis=0)
    return KB / D**2 * D2.T @ D2 + KS / D**2 * D1.T @ D1 + mu * KB / D**2 * eye


class ChainPrecon:
    """f = P^-1 F fiber by fiber (one matrix for all fibers: its inverse, applied at once)."""

    def __init__(self, net, alpha, mu):
        self.nf, self.alpha = net.numFibers, alpha
        self.Pinv = np.linalg.inv(chainMatrix(alpha, net.KB, net.KS, net.D, mu))

    def __call__(self, net, F, step):
        f = np.einsum("ij,fjc->fic", self.Pinv, F.reshape(self.nf, self.alpha, 3))
        return f.reshape(F.shape)


class ContactPrecon:
    """The chain matrix plus the Laplacian of the touching pairs, refactorised every 100 steps."""

    def __init__(self, net, alpha, mu, muc):
        import scipy.sparse as sp
        import scipy.sparse.linalg as spl
        self.sp, self.spl = sp, spl
        chain = sp.csr_matrix(chainMatrix(alpha, net.KB, net.KS, net.D, 0.0))
        n = net.numNodes
        self.P0 = sp.block_diag([chain] * net.numFibers, format="csr") + mu * net.KB / net.D**2 * sp.identity(n)
        self.w = muc * net.KI / net.D**2
        self.lu = None

    def __call__(self, net, F, step):
        if step % 100 == 0:
            sp = self.sp
            pairs = net.neighborPairs()
            d = net.pos[pairs[:, 1]] - net.pos[pairs[:, 0]]
            cell = np.asarray(net.cellSize)
            d -= cell * np.round(d / cell)
            touching = pairs[np.linalg.norm(d, axis=1) < net.D]
            i, j = touching[:, 0], touching[:, 1]
            w = np.full(len(i), -self.w)
            A = sp.coo_matrix((np.r_[w, w], (np.r_[i, j], np.r_[j, i])), shape=self.P0.shape).tocsr()
            A = A - sp.diags(np.asarray(A.sum(axis=1)).ravel())
            self.lu = self.spl.splu((self.P0 + A).tocsc())
        return self.lu.solve(F)


def unpreconditioned(net, F, step):
    """P = K_B/D^2 I: FIRE without a preconditioner (dt in units of sqrt(m D^2 / K_B))."""
    return F * (net.D**2 / net.KB)


def scriptFire(net, precon, dt0, dtMax, tol, maxSteps):
    """The FIRE of the module doc on net (in place): steps, final residual."""
    D, KB = net.D, net.KB
    x = net.pos
    v = np.zeros_like(x)
    net.vel[:] = 0.0
    dt, a, downhill = dt0, 0.1, 0
    for step in range(maxSteps + 1):
        F = net.forces()
        res = float(np.abs(F).max()) * D / KB
        if res < tol or step == maxSteps:
            return step, res
        f = precon(net, F, step)
        power = float(np.vdot(F, v))
        if power > 0:
            downhill += 1
            if downhill > 5:
                dt, a = min(1.1 * dt, dtMax), 0.99 * a
        else:
            x -= 0.5 * dt * v
            v[:] = 0.0
            dt, a, downhill = 0.5 * dt, 0.1, 0
        v += dt * f
        if power > 0:
            v = (1 - a) * v + a * np.linalg.norm(v) / np.linalg.norm(f) * f
        dx = dt * v
        biggest = float(np.abs(dx).max())
        if biggest > 0.1 * D:
            dx *= 0.1 * D / biggest
        x += dx


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--alphas", default="20,50,100")
    ap.add_argument("--tols", default="1e-5,1e-6")
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--max-steps", type=int, default=60000)
    ap.add_argument("--mu", type=float, default=0.3, help="rigid-motion stiffness, units K_B/D^2")
    ap.add_argument("--dt", type=float, default=0.5, help="dt0 with a preconditioner (dtmax 4 dt0)")
    ap.add_argument("--contacts", action="store_true", help="also the chain + contact preconditioner")
    ap.add_argument("--mu-contacts", type=float, default=0.2, help="units K_I/D^2")
    args = ap.parse_args()

    def listOf(name, text, kind, ok, what):
        try:
            values = [kind(s) for s in text.split(",")]
        except ValueError:
            values = []
        if not values or not all(ok(v) for v in values):
            ap.error("invalid --%s = %r: must be comma-separated %s" % (name, text, what))
        return values
    alphas = listOf("alphas", args.alphas, int, lambda v: v >= 3, "integers >= 3")
    seeds = listOf("seeds", args.seeds, int, lambda v: v >= 0, "integers >= 0")
    tols = listOf("tols", args.tols, float, lambda v: 0 < v < 1, "numbers in (0, 1)")
    for name, v in (("max-steps", args.max_steps), ("mu", args.mu), ("dt", args.dt), ("mu-contacts", args.mu_contacts)):
        if not v > 0:
            ap.error("invalid --%s = %r: must be positive" % (name, v))
    yadefiber.setNumThreads(1)
    for alpha, seed in [(a, s) for a in alphas for s in seeds]:
        rho = 1.3 * 4.6 / alpha
        start = SVE.startState(alpha, rho, seed=seed)
        ref = start.copy()
        r = yadefiber.FireIntegrator(tolerance=1e-9).run(ref, 2000000)
        refObs = SVE.measure(ref)
        zRef, eRef = refObs["z"], refObs["E"]
        print("alpha = %d, rho = %.4f (%d nodes), seed %d; reference: module FIRE to 1e-9 in %d steps (residual "
              "%.1e), z = %.3f, E/N_F = %.4g" % (alpha, rho, start.numNodes, seed, r.steps, r.residual, zRef, eRef),
              flush=True)
        print("%-28s %-7s %7s %9s %7s %9s %8s %8s %7s" % ("method", "tol", "steps", "residual", "z", "E/N_F",
                                                           "err z", "err E", "CPU s"))
        for tol in tols:
            runs = [("module FIRE", None)]
            runs.append(("script, no preconditioner", (unpreconditioned, 0.35, 0.35)))
            runs.append(("script, chain mu=%g" % args.mu, (ChainPrecon(start, alpha, args.mu), args.dt, 4 * args.dt)))
            if args.contacts:
                runs.append(("script, chain+contacts", (ContactPrecon(start, alpha, 0.01, args.mu_contacts),
                                                        args.dt, 4 * args.dt)))
            for name, spec in runs:
                net = start.copy()
                t0 = time.process_time()
                if spec is None:
                    rr = yadefiber.FireIntegrator(tolerance=tol).run(net, args.max_steps)
                    steps, res = rr.steps, rr.residual
                else:
                    precon, dt0, dtMax = spec
                    steps, res = scriptFire(net, precon, dt0, dtMax, tol, args.max_steps)
                obs = SVE.measure(net)
                err = SVE.errors(obs, refObs)
                print("%-28s %-7g %7d %9.2e %7.3f %9.4g %8.1e %8.1e %7.1f" % (
                    name, tol, steps, res, obs["z"], obs["E"], err["err_z"], err["err_E"],
                    time.process_time() - t0), flush=True)
        print(flush=True)


if __name__ == "__main__":
    main()
