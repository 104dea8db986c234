#include "FireIntegrator.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>

namespace yadefiber {

void FireIntegrator::validate() const {
  requirePositive("dtFactor", dtFactor);
  requireNonNegative("dt", dt);
  requirePositive("dtMaxRatio", dtMaxRatio);
  requirePositive("dtMinRatio", dtMinRatio);
  if (dtMinRatio > dtMaxRatio)
    throwBadParameter("dtMinRatio", formatReal(dtMinRatio), "must not exceed dtMaxRatio = " + formatReal(dtMaxRatio));
  if (nDelay < 0) throwBadParameter("nDelay", std::to_string(nDelay), "must be >= 0");
  if (!(std::isfinite(fInc) && fInc >= 1)) throwBadParameter("fInc", formatReal(fInc), "must be >= 1");
  if (!(fDec > 0 && fDec < 1)) throwBadParameter("fDec", formatReal(fDec), "must be in (0, 1)");
  if (!(alphaStart >= 0 && alphaStart <= 1)) throwBadParameter("alphaStart", formatReal(alphaStart), "must be in [0, 1]");
  if (!(fAlpha > 0 && fAlpha <= 1)) throwBadParameter("fAlpha", formatReal(fAlpha), "must be in (0, 1]");
  requirePositive("dmax", dmax);
  requirePositive("tolerance", tolerance);
}

Real FireIntegrator::initialTimeStep(const FiberNetwork& net) const {
  return dt > 0 ? dt : defaultTimeStep(net.params(), dtFactor);
}

void FireIntegrator::restart() { state_ = State{}; }

RelaxResult FireIntegrator::run(FiberNetwork& net, Index maxSteps) {
  validate();
  if (maxSteps < 0) throwBadParameter("maxSteps", std::to_string(maxSteps), "must be >= 0");
  const auto t0 = std::chrono::steady_clock::now();
  const Real dt0 = initialTimeStep(net), dtMax = dtMaxRatio * dt0, dtMin = dtMinRatio * dt0;
  const Real invM = 1.0 / net.params().mass;
  const Real D = net.params().D, stepCap = dmax * D, jump2 = 0.25 * D * D;  // jump limit (D/2)^2
  const Index n = net.numNodes();
  Vec3* x = net.pos.data();
  Vec3* v = net.vel.data();
  Vec3* F = net.force.data();
  const Index block = 1024, nBlocks = (n + block - 1) / block;
  std::vector<Real> scratch(2 * nBlocks);
  RelaxResult res;

  // After every force evaluation, one pass gives what the next step needs: P = F.v and
  // |F|^2 (block sums in block order: deterministic), max |F|^2 (the residual) and the first
  // node with a non-finite force.
  std::vector<Real> post(4 * nBlocks);
  Real P = 0, F2 = 0, maxF2 = 0;
  const Real scale = D / net.params().forceScaleK();
  auto afterForces = [&](Index step, Real dtNow) {
#pragma omp parallel for schedule(static) if (n >= kParallelMinNodes)
    for (Index b = 0; b < nBlocks; ++b) {
      Real p = 0, f2 = 0, m2 = 0, badI = -1;
      for (Index i = b * block; i < std::min(n, (b + 1) * block); ++i) {
        const Real fi2 = F[i].squaredNorm();
        if (badI < 0 && !F[i].allFinite()) badI = static_cast<Real>(i);
        p += F[i].dot(v[i]);
        f2 += fi2;
        m2 = std::max(m2, fi2);
      }
      post[4 * b] = p;
      post[4 * b + 1] = f2;
      post[4 * b + 2] = m2;
      post[4 * b + 3] = badI;
    }
    P = F2 = maxF2 = 0;
    for (Index b = 0; b < nBlocks; ++b) {
      if (post[4 * b + 3] >= 0)
        throwInstability(net, step, static_cast<Index>(post[4 * b + 3]), "has a non-finite force", dtNow);
      P += post[4 * b];
      F2 += post[4 * b + 1];
      maxF2 = std::max(maxF2, post[4 * b + 2]);
    }
    res.residual = residualNorm == ResidualNorm::Max ? std::sqrt(maxF2) * scale : std::sqrt(F2 / n) * scale;
    res.converged = res.residual <= tolerance;
  };

  net.requireFiniteState();
  net.computeForces();
  afterForces(0, dt0);

  // FIRE state: carried over from the previous call on the same network (so that repeated
  // short calls, e.g. from YADE's loop, behave as one long minimisation), fresh otherwise
  if (state_.net != &net || state_.numNodes != n) restart();
  if (state_.net == nullptr) {
    state_ = State{&net, n, dt0, alphaStart, 0, 0};
  }
  Real& h = state_.dt;
  Real& alpha = state_.alpha;
  Index& nPos = state_.nPos;
  // velocities before this step's uphill back-off (allocated on the first one), so that a
  // failing step can restore the positions it started from
  std::vector<Vec3> vBack;
  Real hBack = 0;
  while (!res.converged && res.steps < maxSteps) {
    const Index step = res.steps;
    bool backedOff = false;
    if (P > 0) {
      // downhill: after nDelay steps, accelerate and mix less
      if (++nPos > nDelay) {
        h = std::min(h * fInc, dtMax);
        alpha *= fAlpha;
      }
    } else {
      // uphill: shrink dt (not during the initial delay), restart mixing, step back half a
      // step and stop (FIRE 2.0 correction)
      nPos = 0;
      if (!(initialDelay && state_.steps < nDelay)) {
        if (h * fDec >= dtMin) h *= fDec;
        alpha = alphaStart;
      }
      if (vBack.empty()) vBack.resize(n);
      backedOff = true;
      // undo half of the last drift, which moved x by lastDrift * v (lastDrift < h when the
      // dmax cap was active: backing off by 0.5 h v would then throw nodes far away)
      hBack = state_.lastDrift;
#pragma omp parallel for schedule(static) if (n >= kParallelMinNodes)
      for (Index i = 0; i < n; ++i) {
        vBack[i] = v[i];
        x[i] -= 0.5 * hBack * v[i];
        v[i].setZero();
      }
    }
    // semi-implicit Euler: velocity update first ...
    // with block sums of |v|^2 (added in block order: deterministic) and the block maxima
#pragma omp parallel for schedule(static) if (n >= kParallelMinNodes)
    for (Index b = 0; b < nBlocks; ++b) {
      Real sum = 0, mx = 0;
      for (Index i = b * block; i < std::min(n, (b + 1) * block); ++i) {
        v[i] += h * invM * F[i];
        const Real vi2 = v[i].squaredNorm();
        sum += vi2;
        mx = std::max(mx, vi2);
      }
      scratch[2 * b] = sum;
      scratch[2 * b + 1] = mx;
    }
    Real v2 = 0, vmax2 = 0;
    for (Index b = 0; b < nBlocks; ++b) {
      v2 += scratch[2 * b];
      vmax2 = std::max(vmax2, scratch[2 * b + 1]);
    }
    // ... then mixing v = (1 - alpha) v + alpha |v| F^, with the global norms ...
    const Real Fn = std::sqrt(F2), vn = std::sqrt(v2);
    const Real mixF = (Fn > 0) ? alpha * vn / Fn : 0;
    // ... and the drift, its step length capped at dmax D.
    const Real vmax = std::sqrt(vmax2) * (1 - alpha) + alpha * vn;  // bound on |v_i| after mixing
    Real hx = h;
    if (vmax * hx > stepCap) hx = stepCap / vmax;
    state_.lastDrift = hx;
    // a drift must be finite and shorter than D/2 (only reachable with dmax > 0.5)
    const auto driftOk = [jump2](const Vec3& d) { return d.squaredNorm() <= jump2; };  // false for NaN
    Index bad = std::numeric_limits<Index>::max();
#pragma omp parallel for schedule(static) reduction(min : bad) if (n >= kParallelMinNodes)
    for (Index i = 0; i < n; ++i) {
      v[i] = (1 - alpha) * v[i] + mixF * F[i];
      const Vec3 d = hx * v[i];
      if (!driftOk(d)) bad = std::min(bad, i);
      else x[i] += d;
    }
    if (bad != std::numeric_limits<Index>::max()) {
      // undo the partial drift so the last good positions remain (to round-off)
      const Vec3 dBad = hx * v[bad];
#pragma omp parallel for schedule(static) if (n >= kParallelMinNodes)
      for (Index i = 0; i < n; ++i) {
        const Vec3 d = hx * v[i];
        if (driftOk(d)) x[i] -= d;
        if (backedOff) x[i] += 0.5 * hBack * vBack[i];
        v[i].setZero();
      }
      if (dBad.allFinite())
        throwInstability(net, step, bad, "would move " + formatReal(dBad.norm() / D) + " D in one time step (limit 0.5 D)", h);
      // overflowing global norms poison every velocity: name the node with the largest force
      if (!(std::isfinite(F2) && std::isfinite(v2))) {
        Real fmax = -1;
        for (Index i = 0; i < n; ++i)
          if (F[i].lpNorm<Eigen::Infinity>() > fmax) fmax = F[(bad = i)].lpNorm<Eigen::Infinity>();
      }
      throwInstability(net, step, bad, "has a non-finite velocity", h);
    }
    net.computeForces();
    ++res.steps;
    ++state_.steps;
    afterForces(res.steps, h);
  }
  res.wallTime = std::chrono::duration<Real>(std::chrono::steady_clock::now() - t0).count();
  return res;
}

}  // namespace yadefiber
