#include "relax/FireIntegrator.hpp"

#include "parallel/SplitRun.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>

namespace yadefiber {

namespace {
/// The real parameters' allowed values (Integrator.hpp: RealParameter).
const RealParameter<FireIntegrator> kParameters[] = {
    {"dtFactor", &FireIntegrator::dtFactor, kPositive},
    {"dt", &FireIntegrator::dt, kNonNegative},
    {"dtMaxRatio", &FireIntegrator::dtMaxRatio, kPositive},
    {"dtMinRatio", &FireIntegrator::dtMinRatio, kPositive},
    {"fInc", &FireIntegrator::fInc, kAtLeastOne},
    {"fDec", &FireIntegrator::fDec, kOpenUnit},
    {"alphaStart", &FireIntegrator::alphaStart, kUnit},
    {"fAlpha", &FireIntegrator::fAlpha, kHalfOpenUnit},
    {"dmax", &FireIntegrator::dmax, kPositive},
    {"tolerance", &FireIntegrator::tolerance, kPositive},
};
}  // namespace

void FireIntegrator::checkParameter(const std::string& name, Real v) { yadefiber::checkParameter(kParameters, name, v); }

void FireIntegrator::validate() const {
  checkParameters(*this, kParameters);
  if (dtMinRatio > dtMaxRatio)
    throwBadParameter("dtMinRatio", formatReal(dtMinRatio), "must not exceed dtMaxRatio = " + formatReal(dtMaxRatio));
  if (nDelay < 0) throwBadParameter("nDelay", std::to_string(nDelay), "must be an integer >= 0");
}

void FireIntegrator::restart() { state_ = State{}; }

bool FireIntegrator::runState(RunState& out) const {
  if (!state_.net && !state_.adopted) return false;
  out = state_;
  return true;
}

void FireIntegrator::setRunState(const RunState& s) {
  if (s.numNodes < 1) throwBadParameter("runState numNodes", std::to_string(s.numNodes), "must be >= 1");
  requirePositive("runState dt", s.dt);
  if (!(s.alpha >= 0 && s.alpha <= 1)) throwBadParameter("runState alpha", formatReal(s.alpha), "must be in [0, 1]");
  if (s.nPos < 0) throwBadParameter("runState nPos", std::to_string(s.nPos), "must be >= 0");
  if (s.steps < 0) throwBadParameter("runState steps", std::to_string(s.steps), "must be >= 0");
  requireNonNegative("runState lastDrift", s.lastDrift);
  state_ = State{};
  static_cast<RunState&>(state_) = s;
  state_.adopted = true;
}

namespace {

/// Nodes per block of the node passes. Block results are combined in block order, so nothing
/// depends on the thread count; a block's x, v and F (18 KB) stay in L1 within a pass.
constexpr Index kBlock = 256;

/// Lanes of the block sums. Node i of a block is added to lane i % kLanes, each lane in
/// ascending i, and the lanes are added in lane order at the end. The sum is thereby one
/// fixed expression of the data, which the compiler vectorizes (the lanes are one vector
/// register) without reassociating anything: it does not depend on the vector width, on the
/// alignment of the arrays or on loop peeling.
constexpr Index kLanes = 8;

/// What a FIRE step needs from the nodes after a force evaluation: the power P = sum F.v,
/// sum |F|^2 and max |F_i|^2 (residual, mixing), and the norms of the velocities that the
/// coming velocity update will give, w = v + c F with c = dt/m of that step: sum |w|^2 and
/// max |w_i|^2 (mixing, dmax cap). Knowing them before the update lets one pass do the
/// update, the mixing and the drift.
struct NodeSums {
  Real P = 0, F2 = 0, W2 = 0, maxF2 = 0, maxW2 = 0;
  /// Add the sums of other nodes (lanes, blocks: always combined in a fixed order).
  NodeSums& operator+=(const NodeSums& o) {
    P += o.P;
    F2 += o.F2;
    W2 += o.W2;
    maxF2 = std::max(maxF2, o.maxF2);
    maxW2 = std::max(maxW2, o.maxW2);
    return *this;
  }
};

/// The terms of NodeSums of node i (flat arrays: node i at 3i .. 3i+2) added to lane j.
struct SumLanes {
  Real p[kLanes] = {}, f2[kLanes] = {}, w2[kLanes] = {}, mF[kLanes] = {}, mW[kLanes] = {};
  void add(Index j, const Real* V, const Real* F, Real c, Index i) {
    const Real fx = F[3 * i], fy = F[3 * i + 1], fz = F[3 * i + 2];
    const Real vx = V[3 * i], vy = V[3 * i + 1], vz = V[3 * i + 2];
    const Real wx = vx + c * fx, wy = vy + c * fy, wz = vz + c * fz;
    const Real fi2 = fx * fx + fy * fy + fz * fz, wi2 = wx * wx + wy * wy + wz * wz;
    p[j] += fx * vx + fy * vy + fz * vz;
    f2[j] += fi2;
    w2[j] += wi2;
    mF[j] = std::max(mF[j], fi2);
    mW[j] = std::max(mW[j], wi2);
  }
};

/// NodeSums of the nodes [lo, hi). Branch-free: a non-finite force shows as a non-finite F2
/// (NaN and infinity propagate through a sum of squares), which the caller checks once.
NodeSums nodeSums(const Real* V, const Real* F, Real c, Index lo, Index hi) {
  SumLanes s;
  const Index full = lo + (hi - lo) / kLanes * kLanes;
  for (Index i = lo; i < full; i += kLanes) {
#pragma omp simd
    for (Index j = 0; j < kLanes; ++j) s.add(j, V, F, c, i + j);
  }
  for (Index i = full; i < hi; ++i) s.add(i - full, V, F, c, i);
  NodeSums r;
  for (Index j = 0; j < kLanes; ++j) r += NodeSums{s.p[j], s.f2[j], s.w2[j], s.mF[j], s.mW[j]};
  return r;
}

/// A drift d of a node is allowed if it is finite and not longer than sqrt(jump2) (false for
/// NaN and infinity).
inline bool driftOk(Real dx, Real dy, Real dz, Real jump2) { return dx * dx + dy * dy + dz * dz <= jump2; }

/// The FIRE 2.0 update of the m doubles of a block (X, V, F at its first), semi-implicit
/// Euler with mixing:
///   v <- v + c F                       velocity update, c = dt/m
///   v <- (1 - alpha) v + mixF F        mixing, mixF = alpha |v| / |F| with the global norms
///   x <- x + hx v                      drift, hx <= dt (dmax cap)
/// component by component, on contiguous doubles (no per-node shuffles, full-width loads and
/// stores). The per-node drift limit is checked conservatively here: the return value counts
/// the components beyond `safe`, and a node whose components are all within safe = 0.28 D has
/// |d|^2 <= 3 (0.28 D)^2 < (D/2)^2. A component beyond `guard` (= D > D/2 >= any component of
/// an allowed drift) or not finite is not added, so that the caller can undo the drifts
/// exactly as they were added if some node must not move.
Index kickMixDrift(Real* X, Real* V, const Real* F, Index m, Real c, Real keep, Real mixF, Real hx, Real safe,
                   Real guard) {
  Index beyondSafe = 0;
#pragma omp simd reduction(+ : beyondSafe)
  for (Index k = 0; k < m; ++k) {
    const Real f = F[k];
    const Real v = keep * (V[k] + c * f) + mixF * f;
    const Real d = hx * v;
    V[k] = v;
    X[k] += std::abs(d) <= guard ? d : 0;
    beyondSafe += std::abs(d) <= safe ? 0 : 1;
  }
  return beyondSafe;
}

/// Undo kickMixDrift on the m doubles of a block as its drifts were added (and the back-off
/// x -= back vBack, when vBack is given), and zero the velocities.
void undoDrift(Real* X, Real* V, const Real* vBack, Index m, Real hx, Real back, Real guard) {
#pragma omp simd
  for (Index k = 0; k < m; ++k) {
    const Real d = hx * V[k];
    X[k] -= std::abs(d) <= guard ? d : 0;
    if (vBack) X[k] += back * vBack[k];
    V[k] = 0;
  }
}

/// The uphill back-off on the m doubles of a block: vBack = v, x -= back v, v = 0.
void backOffBlock(Real* X, Real* V, Real* vBack, Index m, Real back) {
#pragma omp simd
  for (Index k = 0; k < m; ++k) {
    vBack[k] = V[k];
    X[k] -= back * V[k];
    V[k] = 0;
  }
}

/// What a FIRE step reads and changes besides the node arrays: the FIRE state, the sums of the
/// last force evaluation, this call's steps and residual, and the node a refused drift names.
/// Every thread of a split run keeps a copy: all make the same decisions from the same sums.
struct FireWalk {
  FireIntegrator::RunState st;
  NodeSums sums;
  Index done = 0;  // steps taken in this call
  Real residual = 0;
  Index bad = -1;  // a refused drift: the first node that must not take it, and its drift
  Vec3 dBad = Vec3::Zero();
};

/// How a step ended: done, or what stopped it (a refused drift, a stale neighbour list before
/// the force evaluation of a split run, non-finite force sums).
enum class StepEnd { Done, BadDrift, StaleList, BadForces };

/// One FIRE 2.0 step (Guenole et al. 2020, Algorithm 2 with semi-implicit Euler), written once
/// for the nodes it is given: the shared arrays (SharedNodes) or one thread's part of a split run
/// (SplitPart), which keep the same bits.
class FireStep {
 public:
  FireStep(const FireIntegrator& fire, FiberNetwork& net, Real dt0, std::vector<Real>& vBack)
      : fire_(fire),
        net_(net),
        n_(net.numNodes()),
        dtMax_(fire.dtMaxRatio * dt0),
        dtMin_(fire.dtMinRatio * dt0),
        invM_(1.0 / net.params().mass),
        stepCap_(fire.dmax * net.params().D),
        jump2_(0.25 * net.params().D * net.params().D),
        safe_(0.28 * net.params().D),
        guard_(net.params().D),
        scale_(net.params().D / net.params().forceScaleK()),
        V_(net.vel.data()->data()),
        F_(net.force.data()->data()),
        vBack_(vBack),
        blocks_((n_ + kBlock - 1) / kBlock),
        restBlocks_(blocks_.size()),
        beyondSafe_(blocks_.size()) {}

  /// The step, from the sums of the last force evaluation in w; fromForces: only its force
  /// evaluation (a split run that ended before it left the rest done).
  template <class Nodes>
  StepEnd operator()(Nodes& nodes, FireWalk& w, bool fromForces) {
    if (!fromForces) {
      // P = F.v > 0, downhill: after nDelay such steps in a row dt <- min(fInc dt, dtMax) and
      // alpha <- fAlpha alpha. P <= 0, uphill: dt <- fDec dt (not below dtMin, not during the
      // initial delay), alpha <- alphaStart, and back off half a step: x <- x - hx/2 v with the
      // drift's own time step hx (hx < dt under the dmax cap: backing off by dt/2 v would then
      // throw nodes far away), v <- 0. The coming velocity update then starts from rest: the
      // norms of its velocities anew.
      const bool backedOff = decide(w);
      const Real c = w.st.dt * invM_, back = backedOff ? 0.5 * w.st.lastDrift : 0;
      if (backedOff) {
        if (vBack_.empty()) vBack_.resize(3 * n_);  // (first back-off; split runs find it allocated)
        nodes.forBlocks(kBlock, [&](Index b, Index lo, Index hi, Real* X) {
          backOffBlock(X, V_ + 3 * lo, vBack_.data() + 3 * lo, 3 * (hi - lo), back);
          restBlocks_[b] = nodeSums(V_, F_, c, lo, hi);
        });
        nodes.join();
        NodeSums rest;
        for (const NodeSums& u : restBlocks_) rest += u;
        w.sums.W2 = rest.W2;
        w.sums.maxW2 = rest.maxW2;
      }
      // v <- v + (dt/m) F; v <- (1 - alpha) v + alpha |v| F/|F| (global norms, |v| after the
      // update: known from the sums); x <- x + hx v, hx = dt unless the fastest node would move
      // more than dmax D. One pass over the nodes.
      const DriftPlan dp = planDrift(w.sums, w.st.alpha, w.st.dt);
      w.st.lastDrift = dp.hx;
      const Real keep = 1 - w.st.alpha;
      nodes.forBlocks(kBlock, [&](Index b, Index lo, Index hi, Real* X) {
        beyondSafe_[b] = kickMixDrift(X, V_ + 3 * lo, F_ + 3 * lo, 3 * (hi - lo), c, keep, dp.mixF, dp.hx, safe_, guard_);
      });
      nodes.share();
      // No node may move more than D/2 (only reachable with dmax > 0.28 or non-finite values):
      // the first that would (block order) keeps the step from happening; the drifts are undone
      // as they were added, so that the last good positions remain (to round-off).
      w.bad = firstBadDrift(dp.hx);
      if (w.bad >= 0) {
        w.dBad = dp.hx * net_.vel[w.bad];
        nodes.join();  // (every thread read the velocities before they are zeroed)
        nodes.forBlocks(kBlock, [&](Index, Index lo, Index hi, Real* X) {
          undoDrift(X, V_ + 3 * lo, backedOff ? vBack_.data() + 3 * lo : nullptr, 3 * (hi - lo), dp.hx, back, guard_);
        });
        return StepEnd::BadDrift;
      }
      // the drift bound hx vmax (a back-off: unbounded, the next update checks the list)
      nodes.reportMove(backedOff ? std::numeric_limits<Real>::infinity() : dp.hx * dp.vmax);
      nodes.refresh();
      if (!nodes.checkNeighbors()) return StepEnd::StaleList;
    }
    // F = F(x), and the sums of the next step
    nodes.forces();
    ++w.done;
    ++w.st.steps;
    return evaluated(nodes, w) ? StepEnd::Done : StepEnd::BadForces;
  }

  /// After a force evaluation, one pass over the nodes (nodeSums) gives the residual, the power
  /// P and the global norms the coming step needs, its velocity update taken to be that of a
  /// downhill step (an uphill step takes its norms anew after the back-off). Blocks combined in
  /// block order (deterministic). False: sum |F|^2 is not finite (a non-finite force, or finite
  /// forces whose |F|^2 overflows: the velocities then become non-finite, which the drift check
  /// reports).
  template <class Nodes>
  bool evaluated(Nodes& nodes, FireWalk& w) {
    const Real c = downhillDt(w.st.dt, w.st.nPos) * invM_;
    nodes.forBlocks(kBlock, [&](Index b, Index lo, Index hi, Real*) { blocks_[b] = nodeSums(V_, F_, c, lo, hi); });
    nodes.join();
    NodeSums s;
    for (const NodeSums& u : blocks_) s += u;
    w.sums = s;
    w.residual = fire_.residualNorm == ResidualNorm::Max ? std::sqrt(s.maxF2) * scale_ : std::sqrt(s.F2 / n_) * scale_;
    return s.F2 <= std::numeric_limits<Real>::max();
  }

  std::size_t bytes() const {
    return (blocks_.capacity() + restBlocks_.capacity()) * sizeof(NodeSums) + beyondSafe_.capacity() * sizeof(Index);
  }

 private:
  /// dt of the coming step if it is downhill: it grows after nDelay downhill steps in a row.
  Real downhillDt(Real h, Index nPos) const { return nPos + 1 > fire_.nDelay ? std::min(h * fire_.fInc, dtMax_) : h; }
  /// The decisions from P (above); true: uphill, back off.
  bool decide(FireWalk& w) const {
    FireIntegrator::RunState& s = w.st;
    if (w.sums.P > 0) {
      s.dt = downhillDt(s.dt, s.nPos);
      if (++s.nPos > fire_.nDelay) s.alpha *= fire_.fAlpha;
      return false;
    }
    s.nPos = 0;
    if (!(fire_.initialDelay && s.steps < fire_.nDelay)) {
      if (s.dt * fire_.fDec >= dtMin_) s.dt *= fire_.fDec;
      s.alpha = fire_.alphaStart;
    }
    return true;
  }
  /// The mixing factor alpha |v| / |F|, the bound on |v_i| after mixing, and the drift's time
  /// step, its step length capped at dmax D.
  struct DriftPlan {
    Real mixF, vmax, hx;
  };
  DriftPlan planDrift(const NodeSums& s, Real alpha, Real dt) const {
    const Real Fn = std::sqrt(s.F2), vn = std::sqrt(s.W2);
    DriftPlan d{(Fn > 0) ? alpha * vn / Fn : 0, std::sqrt(s.maxW2) * (1 - alpha) + alpha * vn, dt};
    if (d.vmax * d.hx > stepCap_) d.hx = stepCap_ / d.vmax;
    return d;
  }
  /// The first node whose drift hx v_i is not allowed, or -1: node by node only in the blocks
  /// with components beyond `safe` (none unless dmax > 0.28 or something is not finite).
  Index firstBadDrift(Real hx) const {
    for (std::size_t b = 0; b < beyondSafe_.size(); ++b) {
      if (beyondSafe_[b] == 0) continue;
      const Index lo = static_cast<Index>(b) * kBlock, hi = std::min(n_, lo + kBlock);
      for (Index i = lo; i < hi; ++i)
        if (!driftOk(hx * V_[3 * i], hx * V_[3 * i + 1], hx * V_[3 * i + 2], jump2_)) return i;
    }
    return -1;
  }

  const FireIntegrator& fire_;
  FiberNetwork& net_;
  const Index n_;
  const Real dtMax_, dtMin_, invM_, stepCap_, jump2_, safe_, guard_, scale_;
  Real* const V_;
  const Real* const F_;
  std::vector<Real>& vBack_;             // v before this step's back-off (a refused drift restores x)
  std::vector<NodeSums> blocks_;         // per block: the sums after the force evaluation
  std::vector<NodeSums> restBlocks_;     // and after a back-off (its own array: a split run's threads
                                         // may still read the former when a fast one backs off)
  std::vector<Index> beyondSafe_;        // per block: drift components beyond `safe`
};

}  // namespace

RelaxResult FireIntegrator::run(FiberNetwork& net, Index maxSteps, const RunHooks* hooks) {
  validate();
  if (maxSteps < 0) throwBadParameter("maxSteps", std::to_string(maxSteps), "must be >= 0");
  const auto t0 = std::chrono::steady_clock::now();
  const Real dt0 = initialTimeStep(net);
  const Index n = net.numNodes();
  RelaxResult res;

  // FIRE state: carried over from the previous call on the same network (so that repeated
  // short calls, e.g. from YADE's loop, behave as one long minimisation), fresh otherwise.
  // Committed once the first force evaluation passed its checks.
  State start = state_;
  if (start.adopted) {
    if (start.numNodes != n)
      throwBadParameter("runState", "of a network of " + std::to_string(start.numNodes) + " nodes",
                        "the network given to run() has " + std::to_string(n) +
                            " nodes: set the state of the network it was saved from (or restart())");
    start.net = &net;
    start.adopted = false;
  } else if (start.net != &net || start.numNodes != n) {
    start = State{};
    start.net = &net;
    start.numNodes = n;
    start.dt = dt0;
    start.alpha = alphaStart;
  }

  net.requireValidState();
  // only this run moves the nodes: each step reports its drift bound, so that the neighbour
  // list's staleness pass is skipped while the drifts provably left it fresh
  DisplacementTracking tracking(net);
  // runs of steps in one parallel region on a split of the nodes into whole node-sum blocks,
  // one position copy per thread
  SplitRuns splitRuns(net, splitSteps, kBlock / kForceBlock, 1, threadShares);
  SharedNodes shared(net);
  std::vector<Real> vBack;
  FireStep step(*this, net, dt0, vBack);
  FireWalk walk;
  walk.st = start;

  // A step that ended early: a refused drift or a non-finite force is reported (naming the node,
  // the network at its last good state); a stale list leaves the step's force evaluation pending.
  bool pending = false;
  auto failIfBad = [&](StepEnd end, Real h) {
    if (end == StepEnd::BadDrift) {
      if (walk.dBad.allFinite())
        throwInstability(net, walk.done, walk.bad,
                         "would move " + formatReal(walk.dBad.norm() / net.params().D) + " D in one time step (limit 0.5 D)", h);
      // overflowing global norms poison every velocity: name the node with the largest force
      Index bad = walk.bad;
      if (!(std::isfinite(walk.sums.F2) && std::isfinite(walk.sums.W2))) {
        Real fmax = -1;
        for (Index i = 0; i < n; ++i)
          if (net.force[i].lpNorm<Eigen::Infinity>() > fmax) fmax = net.force[(bad = i)].lpNorm<Eigen::Infinity>();
      }
      throwInstability(net, walk.done, bad, "has a non-finite velocity", h);
    }
    if (end == StepEnd::BadForces)
      for (Index i = 0; i < n; ++i)
        if (!net.force[i].allFinite()) throwInstability(net, walk.done, i, "has a non-finite force", h);
    pending = end == StepEnd::StaleList;
  };

  shared.forces();
  if (!step.evaluated(shared, walk)) failIfBad(StepEnd::BadForces, dt0);
  state_ = start;
  struct Commit {  // the state reached, also when a step throws
    State& state;
    const FireWalk& walk;
    ~Commit() { static_cast<RunState&>(state) = walk.st; }
  } commit{state_, walk};

  // After a split run that ended on a stale list, the list was rebuilt for its pending force
  // evaluation (that build was its updateNeighbors) and the next split run starts with that
  // evaluation; without one, the shared arrays take it.
  bool rebuilt = false;
  // The hooks (RunPacer), between chunks of steps, at a completed step (forces evaluated, their
  // sums taken): not while a force evaluation is pending. The state is then the one a later
  // run() starts from: stopping there keeps the minimisation's bits.
  RunPacer pacer(hooks);
  while (!(walk.residual <= tolerance) && walk.done < maxSteps) {
    const bool resume = pending && rebuilt;
    rebuilt = false;
    if (pending && !(resume && splitRuns.ready())) {
      pending = false;
      failIfBad(step(shared, walk, true), walk.st.dt);
      continue;
    }
    if (!pending && pacer.due(walk.done)) {
      const RunPacer::Verdict v = pacer.check(walk.done);
      if (v.stop || (v.progress && pacer.report(walk.done, walk.residual))) {
        res.interrupted = true;
        break;
      }
    }
    if (splitRuns.ready()) {
      const Index chunkEnd = pacer.nextCheck();  // the split run ends at a completed step there
      if (vBack.empty()) vBack.resize(3 * n);
      const FireWalk from = walk;
      StepEnd end = StepEnd::Done;
      const bool ran = splitRuns.run([&](SplitPart& part) {
        FireWalk w = from;
        StepEnd e = StepEnd::Done;
        for (bool first = true;; first = false) {
          e = step(part, w, resume && first);
          if (e != StepEnd::Done || w.residual <= tolerance || w.done == maxSteps || w.done >= chunkEnd) break;
        }
        if (part.leader()) {
          walk = w;
          end = e;
        }
      });
      if (ran) {
        failIfBad(end, walk.st.dt);
        rebuilt = splitRuns.endedStale();
        continue;
      }
      if (pending) continue;  // (no team: the shared arrays take the pending evaluation)
    }
    failIfBad(step(shared, walk, false), walk.st.dt);
  }
  res.steps = walk.done;
  res.residual = walk.residual;
  res.converged = walk.residual <= tolerance;
  res.scratchBytes = step.bytes() + vBack.capacity() * sizeof(Real) + splitRuns.peakBytes();
  res.wallTime = std::chrono::duration<Real>(std::chrono::steady_clock::now() - t0).count();
  return res;
}

}  // namespace yadefiber
