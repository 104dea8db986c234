#include "QuenchedVerletIntegrator.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>

namespace yadefiber {

void QuenchedVerletIntegrator::validate() const {
  requirePositive("dtFactor", dtFactor);
  requireNonNegative("dt", dt);
  requireNonNegative("tolerance", tolerance);
}

Real QuenchedVerletIntegrator::timeStep(const FiberNetwork& net) const {
  return dt > 0 ? dt : defaultTimeStep(net.params(), dtFactor);
}

RelaxResult QuenchedVerletIntegrator::run(FiberNetwork& net, Index maxSteps) const {
  validate();
  if (maxSteps < 0) throwBadParameter("maxSteps", std::to_string(maxSteps), "must be >= 0");
  const auto t0 = std::chrono::steady_clock::now();
  const Real h = timeStep(net);
  const Real half = 0.5 * h / net.params().mass;
  const Real jump2 = 0.25 * net.params().D * net.params().D;  // (D/2)^2
  const Index n = net.numNodes();
  Vec3* x = net.pos.data();
  Vec3* v = net.vel.data();
  Vec3* F = net.force.data();
  RelaxResult res;

  net.requireFiniteState();
  net.computeForces();
  // Node i may take the coming drift h (v + h/(2m) F): finite force, jump <= D/2.
  auto driftOk = [&](Index i) {
    const Vec3 d = h * (v[i] + half * F[i]);
    return F[i].allFinite() && d.squaredNorm() <= jump2;
  };
  // The first node that may not (the offending node), or -1.
  auto check = [&]() -> Index {
    Index bad = std::numeric_limits<Index>::max();
#pragma omp parallel for schedule(static) reduction(min : bad) if (n >= kParallelMinNodes)
    for (Index i = 0; i < n; ++i)
      if (!driftOk(i)) bad = std::min(bad, i);
    return bad == std::numeric_limits<Index>::max() ? -1 : bad;
  };
  auto failIfBad = [&](Index step) {
    const Index bad = check();
    if (bad < 0) return;
    if (!F[bad].allFinite()) throwInstability(net, step, bad, "has a non-finite force", h);
    const Real jump = (h * (v[bad] + half * F[bad])).norm() / net.params().D;
    throwInstability(net, step, bad, "would move " + formatReal(jump) + " D in one time step (limit 0.5 D)", h);
  };
  failIfBad(0);
  res.residual = forceResidual(net, residualNorm);
  if (tolerance > 0 && res.residual <= tolerance) res.converged = true;

  const Real scale = net.params().D / net.params().forceScaleK();
  // With a fixed budget (tolerance 0) nothing but an instability stops the loop early, so the
  // second half kick of a step and the first half kick and drift of the next one are fused into
  // one pass over the nodes (one read of x, v, F per step less; the arithmetic, hence every
  // bit of the trajectory, is that of the separate passes). An instability found in the fused
  // pass undoes the drifts already made (to round-off) before it is reported.
  const bool fused = tolerance <= 0;
  bool drifted = false;  // fused: x and v already advanced by the next step's kick and drift
  while (!res.converged && res.steps < maxSteps) {
    if (!drifted) {
      // half kick + drift
#pragma omp parallel for schedule(static) if (n >= kParallelMinNodes)
      for (Index i = 0; i < n; ++i) {
        v[i] += half * F[i];
        x[i] += h * v[i];
      }
    }
    net.computeForces();
    const bool next = fused && res.steps + 1 < maxSteps;
    // half kick + quench, fused with the instability check of the coming drift and the
    // max-norm residual (max is exact in any order: deterministic), and with a fixed budget
    // the next step's half kick + drift
    Index bad = std::numeric_limits<Index>::max();
    Real maxF2 = 0;
    std::vector<Index> stuck;  // fused: the nodes that did not drift (instability only)
#pragma omp parallel for schedule(static) reduction(min : bad) reduction(max : maxF2) if (n >= kParallelMinNodes)
    for (Index i = 0; i < n; ++i) {
      v[i] += half * F[i];
      if (quench && F[i].dot(v[i]) < 0) v[i].setZero();
      const bool ok = driftOk(i);
      if (!ok) {
        bad = std::min(bad, i);
        if (next) {
#pragma omp critical(qvStuck)
          stuck.push_back(i);
        }
      }
      maxF2 = std::max(maxF2, F[i].squaredNorm());
      if (next && ok) {
        v[i] += half * F[i];
        x[i] += h * v[i];
      }
    }
    drifted = next;
    ++res.steps;
    if (bad != std::numeric_limits<Index>::max()) {
      if (next) {
        std::sort(stuck.begin(), stuck.end());
#pragma omp parallel for schedule(static) if (n >= kParallelMinNodes)
        for (Index i = 0; i < n; ++i) {
          if (std::binary_search(stuck.begin(), stuck.end(), i)) continue;
          x[i] -= h * v[i];
          v[i] -= half * F[i];
        }
      }
      failIfBad(res.steps);
    }
    if (tolerance > 0) {
      res.residual = residualNorm == ResidualNorm::Max ? std::sqrt(maxF2) * scale : forceResidual(net, residualNorm);
      res.converged = res.residual <= tolerance;
    }
  }
  if (tolerance <= 0) res.residual = forceResidual(net, residualNorm);
  res.wallTime = std::chrono::duration<Real>(std::chrono::steady_clock::now() - t0).count();
  return res;
}

}  // namespace yadefiber
