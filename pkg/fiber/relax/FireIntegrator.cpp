#include "relax/FireIntegrator.hpp"

#include "parallel/ThreadDomains.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>

#ifdef _OPENMP
#include <omp.h>
#endif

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

/// The first node of lo .. hi-1 whose drift hx v_i is not allowed (driftOk), or -1.
Index firstBadDrift(const Real* V, Index lo, Index hi, Real hx, Real jump2) {
  for (Index i = lo; i < hi; ++i)
    if (!driftOk(hx * V[3 * i], hx * V[3 * i + 1], hx * V[3 * i + 2], jump2)) return i;
  return -1;
}

/// Per thread of a split run: its first bad node (or -1) with that node's drift, on a cache
/// line of its own.
struct alignas(64) FireSlot {
  Index bad = -1;
  Vec3 dBad = Vec3::Zero();
};

}  // namespace

RelaxResult FireIntegrator::run(FiberNetwork& net, Index maxSteps, const RunHooks* hooks) {
  validate();
  if (maxSteps < 0) throwBadParameter("maxSteps", std::to_string(maxSteps), "must be >= 0");
  const auto t0 = std::chrono::steady_clock::now();
  const Real dt0 = initialTimeStep(net), dtMax = dtMaxRatio * dt0, dtMin = dtMinRatio * dt0;
  const Real invM = 1.0 / net.params().mass;
  const Real D = net.params().D, stepCap = dmax * D, jump2 = 0.25 * D * D;  // jump limit (D/2)^2
  const Index n = net.numNodes(), nBlocks = (n + kBlock - 1) / kBlock;
  // flat views: node i's x, v, F are X[3i .. 3i+2], ...
  Real* X = net.pos.data()->data();
  Real* V = net.vel.data()->data();
  const Real* F = net.force.data()->data();
  const bool parallel = n >= kParallelMinNodes;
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
  // dt of the coming step if it is downhill (P > 0): it grows after nDelay such steps in a row
  const auto downhillDt = [&](Real h, Index nPos) { return nPos + 1 > nDelay ? std::min(h * fInc, dtMax) : h; };

  // After every force evaluation, one pass over the nodes (nodeSums) gives the residual, the
  // power P and the global norms the coming step needs, its velocity update taken to be that
  // of a downhill step (P > 0); an uphill step zeroes v in its back-off and takes the norms
  // of its update anew. Block results are combined in block order (deterministic). The
  // forces are checked through sum |F|^2 alone, node by node only when it is not finite.
  std::vector<NodeSums> blocks(nBlocks);
  auto sumNodes = [&](Real c) {
#pragma omp parallel for schedule(static) if (parallel)
    for (Index b = 0; b < nBlocks; ++b) blocks[b] = nodeSums(V, F, c, b * kBlock, std::min(n, (b + 1) * kBlock));
    NodeSums s;
    for (const NodeSums& t : blocks) s += t;
    return s;
  };
  NodeSums sums;
  const Real scale = D / net.params().forceScaleK();
  auto residualOf = [&](const NodeSums& s) {
    return residualNorm == ResidualNorm::Max ? std::sqrt(s.maxF2) * scale : std::sqrt(s.F2 / n) * scale;
  };
  auto afterForces = [&](Index step, Real dtNow, Real dtNext) {
    sums = sumNodes(dtNext * invM);
    if (!(sums.F2 <= std::numeric_limits<Real>::max())) {
      // a non-finite force, or only finite forces whose |F|^2 overflows (then the
      // velocities become non-finite, which the drift check reports)
      for (Index i = 0; i < n; ++i)
        if (!net.force[i].allFinite()) throwInstability(net, step, i, "has a non-finite force", dtNow);
    }
    res.residual = residualOf(sums);
    res.converged = res.residual <= tolerance;
  };

  // A node must not take its drift dBad (step `step`, time step hNow): the error naming it.
  auto reportBadDrift = [&](Index step, Index bad, const Vec3& dBad, Real hNow) {
    if (dBad.allFinite())
      throwInstability(net, step, bad, "would move " + formatReal(dBad.norm() / D) + " D in one time step (limit 0.5 D)", hNow);
    // overflowing global norms poison every velocity: name the node with the largest force
    if (!(std::isfinite(sums.F2) && std::isfinite(sums.W2))) {
      Real fmax = -1;
      for (Index i = 0; i < n; ++i)
        if (net.force[i].lpNorm<Eigen::Infinity>() > fmax) fmax = net.force[(bad = i)].lpNorm<Eigen::Infinity>();
    }
    throwInstability(net, step, bad, "has a non-finite velocity", hNow);
  };

  net.requireValidState();
  // only this run moves the nodes: each step reports its drift bound hx * vmax (a back-off,
  // unbounded here, makes the next update check), so that the neighbour list's staleness
  // pass is skipped while the drifts provably left it fresh
  DisplacementTracking tracking(net);
  // the list builds and the split runs borrow one block of scratch in turn, kept for the run
  RunScratch scratch(net);
  net.computeForces();
  afterForces(0, dt0, downhillDt(start.dt, start.nPos));
  state_ = start;
  Real& h = state_.dt;
  Real& alpha = state_.alpha;
  Index& nPos = state_.nPos;
  // velocities before this step's uphill back-off (allocated on the first one), so that a
  // failing step can restore the positions it started from
  std::vector<Real> vBack;
  Real back = 0;  // the back-off moved x by -back * vBack
  std::vector<Index> beyondSafe(nBlocks);

  // The step's decisions from its power P (the state dt, alpha, nPos and the steps taken so
  // far, those of the shared or a split run): downhill, accelerate and mix less after nDelay
  // steps; uphill, shrink dt (not during the initial delay) and restart mixing. True uphill:
  // the step then backs off (FIRE 2.0 correction).
  auto decide = [&](Real P, Real& dtNow, Real& alphaNow, Index& nPosNow, Index stepsSoFar) {
    if (P > 0) {
      dtNow = downhillDt(dtNow, nPosNow);
      if (++nPosNow > nDelay) alphaNow *= fAlpha;
      return false;
    }
    nPosNow = 0;
    if (!(initialDelay && stepsSoFar < nDelay)) {
      if (dtNow * fDec >= dtMin) dtNow *= fDec;
      alphaNow = alphaStart;
    }
    return true;
  };
  // Semi-implicit Euler, v += (dt/m) F, then the mixing v = (1 - alpha) v + alpha |v| F^
  // with the global norms (|v| that of the updated velocities, known from the sums), then the
  // drift, its step length capped at dmax D: the mixing factor, the bound on |v_i| after
  // mixing and the drift's time step.
  struct DriftPlan {
    Real mixF, vmax, hx;
  };
  auto planDrift = [&](const NodeSums& s, Real alphaNow, Real dtNow) {
    const Real Fn = std::sqrt(s.F2), vn = std::sqrt(s.W2);
    DriftPlan d{(Fn > 0) ? alphaNow * vn / Fn : 0, std::sqrt(s.maxW2) * (1 - alphaNow) + alphaNow * vn, dtNow};
    if (d.vmax * d.hx > stepCap) d.hx = stepCap / d.vmax;
    return d;
  };
  // A drift must be finite and not longer than D/2 (only reachable with dmax > 0.5). The
  // pass counts per block the components beyond 0.28 D (none with dmax < 0.28 unless
  // something is not finite); only such blocks are checked node by node.
  const Real safe = 0.28 * D, guard = D;

  // On several threads, runs of steps are taken inside one parallel region on a split of the
  // nodes with private position copies (ThreadDomains, as quenched Verlet: no position line
  // shared between cores), two barriers per step (after the drift, after the node sums) and
  // one more for a back-off or a list check. Every thread makes the same scalar decisions from
  // the same sums; thread 0 keeps the run's state. A stale list, an instability or a
  // non-finite force ends the split run; the loop below carries on from where it stopped.
  // Not with fixed nodes or external forces (applied by computeForces). Same bits.
  int numThreads = 1;
#ifdef _OPENMP
  numThreads = omp_get_max_threads();
#endif
  const Index granule = kBlock / kForceBlock;  // domains of whole node-sum blocks
  const bool split = splitSteps && numThreads > 1 && parallel && nBlocks >= numThreads &&
                     net.fixedNodes().empty() && net.externalForces().empty() &&
                     net.crossLinks.empty();  // cross-link: partners anywhere, the shared arrays only
  ThreadDomains domains;
  std::vector<FireSlot> slots(split ? numThreads : 0);
  // block sums of a back-off (its own array: the step's sums may still be read when the next
  // step backs off)
  std::vector<NodeSums> restBlocks(split ? nBlocks : 0);
  bool pendingForces = false;  // a split run stopped after a drift, before its force evaluation
  Index failBad = -1;          // and the node an instability named, with its drift
  Vec3 failDrift = Vec3::Zero();
  bool failForces = false;     // or a non-finite sum after a force evaluation
  // a split run that ended on a stale list rebuilds it for its pending force evaluation, whose
  // updateNeighbors that build was, and the next split run starts with that evaluation (no
  // evaluation on the shared arrays between split runs)
  bool rebuilt = false;
  // The hooks (RunPacer), between chunks of steps, at a completed step (forces evaluated, their
  // sums taken): not while a split run's force evaluation is pending. The state is then the
  // one a later run() starts from: stopping there keeps the minimisation's bits.
  RunPacer pacer(hooks);
  while (!res.converged && res.steps < maxSteps) {
    const bool resume = pendingForces && rebuilt;
    rebuilt = false;
    if (pendingForces && !(resume && split && net.listFreshWithin(net.checkedTop2(), net.movedSinceCheck()))) {
      pendingForces = false;
      net.computeForces();
      ++res.steps;
      ++state_.steps;
      afterForces(res.steps, h, downhillDt(h, nPos));
      continue;
    }
    if (!pendingForces && pacer.due(res.steps)) {
      const RunPacer::Verdict v = pacer.check(res.steps);
      if (v.stop || (v.progress && pacer.report(res.steps, res.residual))) {
        res.interrupted = true;
        break;
      }
    }
    if (split && net.listFreshWithin(net.checkedTop2(), net.movedSinceCheck())) {
      const Index chunkEnd = pacer.nextCheck();  // the split run ends at a completed step there
      if (!domains.matches(net, numThreads, granule)) domains.plan(net, numThreads, granule, 1, threadShares);
      if (vBack.empty()) vBack.resize(3 * n);
      const State s0 = state_;
      const NodeSums sums0 = sums;
      const Index steps0 = res.steps;
      const ThreadDomains::Bound bound0 = ThreadDomains::bound(net);
      bool started = false;
#pragma omp parallel num_threads(numThreads)
      {
        const auto [t, nt] = teamPlace();
        if (nt == numThreads) {
          if (t == 0) {
            started = true;
            pendingForces = false;  // (resume: this run evaluates them first)
          }
          domains.load(t, net);
          const Index lo = domains.firstNode(t), hi = domains.endNode(t);
          const Index b0 = lo / kBlock, b1 = (hi + kBlock - 1) / kBlock;  // its node-sum blocks
          const PositionView view = domains.view(t);
          Real* Xo = domains.ownPositions(t);  // node i at Xo[3 (i - lo)]
          auto blockLen = [&](Index b) { return 3 * (std::min(n, (b + 1) * kBlock) - b * kBlock); };
          Real hL = s0.dt, alphaL = s0.alpha, lastDrift = s0.lastDrift;
          Index nPosL = s0.nPos, stepsL = s0.steps, done = steps0;
          NodeSums sumsL = sums0;
          ThreadDomains::Bound bound = bound0;
          double seconds = 0;  // its part of the steps, barriers excluded (ThreadDomains::timed)
          using Clock = std::chrono::steady_clock;
          for (bool first = true;; first = false) {
            if (!(resume && first)) {  // (else the run starts at the pending force evaluation)
              const Index stepNow = done;
              const bool backedOff = decide(sumsL.P, hL, alphaL, nPosL, stepsL);
              const Real back = backedOff ? 0.5 * lastDrift : 0;
              if (backedOff) {
                for (Index b = b0; b < b1; ++b) {
                  backOffBlock(Xo + 3 * (b * kBlock - lo), V + 3 * b * kBlock, vBack.data() + 3 * b * kBlock,
                               blockLen(b), back);
                  restBlocks[b] = nodeSums(V, F, hL * invM, b * kBlock, std::min(n, (b + 1) * kBlock));
                }
                domains.barrier();
                NodeSums rest;
                for (const NodeSums& u : restBlocks) rest += u;
                sumsL.W2 = rest.W2;
                sumsL.maxW2 = rest.maxW2;
              }
              const auto driftStart = Clock::now();
              const DriftPlan dp = planDrift(sumsL, alphaL, hL);
              const Real hx = dp.hx, vmax = dp.vmax;
              lastDrift = hx;
              FireSlot& mine = slots[t];
              mine.bad = -1;
              for (Index b = b0; b < b1; ++b) {
                const Index i0 = b * kBlock, i1 = std::min(n, (b + 1) * kBlock);
                const Index beyond = kickMixDrift(Xo + 3 * (i0 - lo), V + 3 * i0, F + 3 * i0, 3 * (i1 - i0), hL * invM,
                                                  1 - alphaL, dp.mixF, hx, safe, guard);
                if (beyond > 0 && mine.bad < 0) mine.bad = firstBadDrift(V, i0, i1, hx, jump2);
              }
              if (mine.bad >= 0) mine.dBad = hx * net.vel[mine.bad];
              domains.publish(t, 0);
              seconds += std::chrono::duration<double>(Clock::now() - driftStart).count();
              domains.barrier();
              Index bad = -1;
              Vec3 dBad = Vec3::Zero();
              for (int u = 0; u < numThreads && bad < 0; ++u)
                if (slots[u].bad >= 0) {
                  bad = slots[u].bad;
                  dBad = slots[u].dBad;
                }
              if (t == 0) {  // the state after this step's decisions
                state_.dt = hL;
                state_.alpha = alphaL;
                state_.nPos = nPosL;
                state_.lastDrift = lastDrift;
                sums = sumsL;
              }
              if (bad >= 0) {
                for (Index b = b0; b < b1; ++b)
                  undoDrift(Xo + 3 * (b * kBlock - lo), V + 3 * b * kBlock,
                            backedOff ? vBack.data() + 3 * b * kBlock : nullptr, blockLen(b), hx, back, guard);
                if (t == 0) {
                  failBad = bad;
                  failDrift = dBad;
                  res.steps = stepNow;
                }
                break;
              }
              ThreadDomains::report(t, net, bound, backedOff ? std::numeric_limits<Real>::infinity() : hx * vmax);
              domains.refresh(t, 0);
              // the force evaluation's updateNeighbors; a stale list ends the split run before it
              // (the list is rebuilt after the run, and the next one evaluates the forces first)
              if (!domains.updateNeighbors(t, net, bound)) {
                if (t == 0) {
                  pendingForces = true;
                  res.steps = done;
                  state_.steps = stepsL;
                }
                break;
              }
            }
            const auto forceStart = Clock::now();
            computeForcesOnBlocks(net, domains.firstBlock(t), domains.endBlock(t), view);
            ++done;
            ++stepsL;
            const Real cNext = downhillDt(hL, nPosL) * invM;
            for (Index b = b0; b < b1; ++b) blocks[b] = nodeSums(V, F, cNext, b * kBlock, std::min(n, (b + 1) * kBlock));
            seconds += std::chrono::duration<double>(Clock::now() - forceStart).count();
            domains.barrier();
            sumsL = NodeSums();
            for (const NodeSums& u : blocks) sumsL += u;
            const bool finite = sumsL.F2 <= std::numeric_limits<Real>::max();
            const Real residual = residualOf(sumsL);
            if (t == 0) {
              res.steps = done;
              state_.steps = stepsL;
              sums = sumsL;
              res.residual = residual;
              res.converged = residual <= tolerance;
              failForces = !finite;
            }
            if (!finite || residual <= tolerance || done == maxSteps || done >= chunkEnd) break;
          }
          domains.store(t, net);
          domains.timed(t, seconds, done - steps0);
        }
      }
      if (started && pendingForces) {  // the list is rebuilt without restoring its entries first
        domains.rebuildList(net);
        rebuilt = true;
      }
      domains.release();  // the run ended on a stale list (or the call ends): the plan is spent
      if (started) {
        domains.rebalance(threadShares);
        if (failBad >= 0) reportBadDrift(res.steps, failBad, failDrift, h);
        if (failForces) {
          failForces = false;
          afterForces(res.steps, h, downhillDt(h, nPos));  // throws for a non-finite force
        }
        continue;
      }
      if (pendingForces) continue;  // (no team: the shared evaluation above takes them)
    }
    const Index step = res.steps;
    const bool backedOff = decide(sums.P, h, alpha, nPos, state_.steps);
    if (backedOff) {
      // step back half a step and stop: undo half of the last drift, which moved x by
      // lastDrift * v (lastDrift < h when the dmax cap was active: backing off by 0.5 h v
      // would then throw nodes far away)
      if (vBack.empty()) vBack.resize(3 * n);
      back = 0.5 * state_.lastDrift;
#pragma omp parallel for schedule(static) if (parallel)
      for (Index b = 0; b < nBlocks; ++b)
        backOffBlock(X + 3 * b * kBlock, V + 3 * b * kBlock, vBack.data() + 3 * b * kBlock,
                     3 * (std::min(n, (b + 1) * kBlock) - b * kBlock), back);
      // the velocity update now starts from rest, with this step's dt: its norms anew
      const NodeSums rest = sumNodes(h * invM);
      sums.W2 = rest.W2;
      sums.maxW2 = rest.maxW2;
    }
    // one pass over the nodes (kickMixDrift)
    const DriftPlan dp = planDrift(sums, alpha, h);
    const Real hx = dp.hx, vmax = dp.vmax;
    state_.lastDrift = hx;
#pragma omp parallel for schedule(static) if (parallel)
    for (Index b = 0; b < nBlocks; ++b)
      beyondSafe[b] = kickMixDrift(X + 3 * b * kBlock, V + 3 * b * kBlock, F + 3 * b * kBlock,
                                   3 * (std::min(n, (b + 1) * kBlock) - b * kBlock), h * invM, 1 - alpha, dp.mixF, hx,
                                   safe, guard);
    Index bad = -1;
    for (Index b = 0; b < nBlocks && bad < 0; ++b)
      if (beyondSafe[b] > 0) bad = firstBadDrift(V, b * kBlock, std::min(n, (b + 1) * kBlock), hx, jump2);
    if (bad >= 0) {
      // node `bad` (the first) must not move: undo the drifts as they were added, so that the
      // last good positions remain (to round-off)
      const Vec3 dBad = hx * net.vel[bad];
#pragma omp parallel for schedule(static) if (parallel)
      for (Index b = 0; b < nBlocks; ++b)
        undoDrift(X + 3 * b * kBlock, V + 3 * b * kBlock, backedOff ? vBack.data() + 3 * b * kBlock : nullptr,
                  3 * (std::min(n, (b + 1) * kBlock) - b * kBlock), hx, back, guard);
      reportBadDrift(step, bad, dBad, h);
    }
    net.addDisplacement(backedOff ? std::numeric_limits<Real>::infinity() : hx * vmax);
    net.computeForces();
    ++res.steps;
    ++state_.steps;
    afterForces(res.steps, h, downhillDt(h, nPos));
  }
  res.scratchBytes = (blocks.capacity() + restBlocks.capacity()) * sizeof(NodeSums) + vBack.capacity() * sizeof(Real) +
                     beyondSafe.capacity() * sizeof(Index) + slots.capacity() * sizeof(FireSlot) +
                     scratch.peakBytes(domains);
  res.wallTime = std::chrono::duration<Real>(std::chrono::steady_clock::now() - t0).count();
  return res;
}

}  // namespace yadefiber
