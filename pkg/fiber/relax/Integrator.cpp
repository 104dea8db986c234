#include "relax/Integrator.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>

namespace yadefiber {

Real forceResidual(FiberNetwork& net, ResidualNorm norm) {
  const Index n = net.numNodes();
  const Real scale = net.params().D / net.params().forceScaleK();
  if (norm == ResidualNorm::Max) {
    Real m = 0;
#pragma omp parallel for schedule(static) reduction(max : m) if (n >= kParallelMinNodes)
    for (Index i = 0; i < n; ++i) m = std::max(m, net.force[i].squaredNorm());
    return std::sqrt(m) * scale;
  }
  const Index block = 1024;
  std::vector<Real> scratch;
  const Real s = deterministicSum((n + block - 1) / block, scratch, [&](Index b) {
    Real e = 0;
    for (Index i = b * block; i < std::min(n, (b + 1) * block); ++i) e += net.force[i].squaredNorm();
    return e;
  });
  return std::sqrt(s / static_cast<Real>(n)) * scale;
}

RunPacer::RunPacer(const RunHooks* hooks)
    : hooks_(hooks && (hooks->stop || hooks->progress) ? hooks : nullptr),
      next_(hooks_ ? 0 : std::numeric_limits<Index>::max()),
      lastCheck_(Clock::now()),
      lastProgress_(lastCheck_) {}

RunPacer::Verdict RunPacer::check(Index steps) {
  Verdict v;
  if (!hooks_) return v;
  const auto now = Clock::now();
  const double dt = std::chrono::duration<double>(now - lastCheck_).count();
  const Index ds = steps - lastSteps_;
  const double quantum = std::max(1e-3, hooks_->pollSeconds);
  // the stride that takes about `quantum` at the measured rate, at most twice the last one
  Index stride = 2 * stride_;
  if (ds > 0 && dt > 0) stride = static_cast<Index>(std::min<double>(static_cast<double>(stride), quantum * ds / dt));
  stride_ = std::max<Index>(1, stride);
  next_ = steps + stride_;
  lastCheck_ = now;
  lastSteps_ = steps;
  if (hooks_->stop) v.stop = hooks_->stop();
  v.progress = hooks_->progress && std::chrono::duration<double>(now - lastProgress_).count() >= hooks_->progressSeconds;
  return v;
}

bool RunPacer::report(Index steps, Real residual) {
  lastProgress_ = Clock::now();
  return hooks_ && hooks_->progress && hooks_->progress(steps, residual);
}

Real defaultTimeStep(const FiberParams& p, Real dtFactor) {
  requirePositive("dtFactor", dtFactor);
  const Real k = std::max({p.KB, 0.25 * p.KS, 0.25 * p.KI});
  return std::sqrt(dtFactor * p.mass * p.D * p.D / k);
}

void throwInstability(const FiberNetwork& net, Index step, Index node, const std::string& what, Real dt) {
  const FiberParams& p = net.params();
  std::ostringstream o;
  o << "instability at step " << step << ": node " << node << " (fiber " << net.fiberOf(node) << ") " << what
    << ". Likely cause: the time step dt = " << dt << " is too large for the stiffnesses (KS = " << p.KS
    << ", KB = " << p.KB << ", KI = " << p.KI << ", mass = " << p.mass
    << "), or nodes overlap deeply; reduce dt or dtFactor.";
  Real fext = 0;
  for (const auto& ext : net.externalForces()) fext = std::max(fext, ext.second.stableNorm());
  if (fext > 0) o << " Or the external forces are too large (largest |F| = " << fext << ").";
  o << " The network keeps the last good state.";
  throw InstabilityError(o.str(), step, node);
}

}  // namespace yadefiber
