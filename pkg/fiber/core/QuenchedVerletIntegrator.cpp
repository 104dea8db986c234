#include "QuenchedVerletIntegrator.hpp"

#include "ThreadDomains.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>

#ifdef _OPENMP
#include <omp.h>
#endif
#if defined(__SSE2__)
#include <emmintrin.h>
#endif

namespace yadefiber {

void QuenchedVerletIntegrator::validate() const {
  requirePositive("dtFactor", dtFactor);
  requireNonNegative("dt", dt);
  requireNonNegative("tolerance", tolerance);
}

Real QuenchedVerletIntegrator::timeStep(const FiberNetwork& net) const {
  return dt > 0 ? dt : defaultTimeStep(net.params(), dtFactor);
}

namespace {

/// Nodes per block of the update passes: a block's positions, velocities and forces (18 KB)
/// stay in L1 between its second half kick and the next step's first half kick and drift.
constexpr Index kUpdateBlock = 256;

/// Half kick and drift of the doubles [b, e) of the flat arrays (3 per node): v += half F,
/// x' = x + h v, from the positions Xc into Xn (the same array, or the other buffer of a
/// double-buffered run). Written once, for the fused and the separate passes alike, so that
/// both give the same bits.
inline void kickDrift(Real* Xn, const Real* Xc, Real* V, const Real* F, Index b, Index e, Real half, Real h) {
#pragma omp simd
  for (Index k = b; k < e; ++k) {
    V[k] += half * F[k];
    Xn[k] = Xc[k] + h * V[k];
  }
}

/// kickDrift into the other buffer of a large network with streaming stores: that buffer is
/// written whole every step and read only at the next one, by when it has left the caches
/// anyway; a plain store first reads every line it writes (24 of the ~150 bytes per node-step
/// that pass between memory and core). Through an L1 chunk with the same kickDrift, so the
/// same bits. Xn must be 16-byte aligned at b (even b: Vec3 arrays are). The caller fences
/// (_mm_sfence) before another thread reads Xn.
inline void kickDriftStreamed(Real* Xn, const Real* Xc, Real* V, const Real* F, Index b, Index e, Real half, Real h) {
#if defined(__SSE2__)
  constexpr Index kChunk = 96;
  alignas(64) Real chunk[kChunk];
  for (Index c = b; c < e; c += kChunk) {
    const Index m = std::min(kChunk, e - c);
    kickDrift(chunk, Xc + c, V + c, F + c, 0, m, half, h);
    Index k = 0;
    for (; k + 2 <= m; k += 2) _mm_stream_pd(Xn + c + k, _mm_load_pd(chunk + k));
    if (k < m) Xn[c + k] = chunk[k];
  }
#else
  kickDrift(Xn, Xc, V, F, b, e, half, h);
#endif
}

/// What the update pass of a block found: nodes whose coming drift is not ok, max |F|^2, the
/// max squared drift of the coming step. Combined by max and integer sums: in any order, the
/// same result.
struct UpdateStats {
  Index bad = 0;
  Real maxF2 = 0, maxD2 = 0;
  void add(const UpdateStats& o) {
    bad += o.bad;
    maxF2 = std::max(maxF2, o.maxF2);
    maxD2 = std::max(maxD2, o.maxD2);
  }
};

/// |h (v + half F)|^2, the squared drift a node with velocity v (after its second half kick)
/// and force F takes in the coming step (half = h/(2 mass)). One expression for the update
/// pass and the search of the offending node, so that both decide alike.
inline Real comingDrift2(Real vx, Real vy, Real vz, Real fx, Real fy, Real fz, Real half, Real h) {
  const Real dx = h * (vx + half * fx), dy = h * (vy + half * fy), dz = h * (vz + half * fz);
  return dx * dx + dy * dy + dz * dz;
}

/// Second half kick + quench of the m nodes of a block (V, F at its first node's), with its
/// stats; h the time step, half = h/(2 mass), jump2 the largest squared drift allowed.
/// Branch-free, so that it vectorizes and no unpredictable quench branch stalls it.
UpdateStats kickQuench(Real* __restrict V, const Real* __restrict F, Index m, Real half, Real h, Real jump2,
                       bool quench) {
  Index bad = 0;
  Real m2 = 0, d2max = 0;
#pragma omp simd reduction(+ : bad) reduction(max : m2, d2max)
  for (Index i = 0; i < m; ++i) {
    const Real fx = F[3 * i], fy = F[3 * i + 1], fz = F[3 * i + 2];
    const Real vx = V[3 * i] + half * fx, vy = V[3 * i + 1] + half * fy, vz = V[3 * i + 2] + half * fz;
    const bool stop = quench & (fx * vx + fy * vy + fz * vz < 0);
    const Real qx = stop ? 0 : vx, qy = stop ? 0 : vy, qz = stop ? 0 : vz;
    V[3 * i] = qx;
    V[3 * i + 1] = qy;
    V[3 * i + 2] = qz;
    const Real d2 = comingDrift2(qx, qy, qz, fx, fy, fz, half, h);
    bad += d2 <= jump2 ? 0 : 1;
    d2max = std::max(d2max, d2);
    m2 = std::max(m2, fx * fx + fy * fy + fz * fz);
  }
  UpdateStats st;
  st.bad = bad;
  st.maxF2 = m2;
  st.maxD2 = d2max;
  return st;
}

/// Per thread of a split run, the stats of its nodes, on a cache line of its own.
struct alignas(64) StatsSlot {
  UpdateStats s;
};

}  // namespace

RelaxResult QuenchedVerletIntegrator::run(FiberNetwork& net, Index maxSteps) const {
  validate();
  if (maxSteps < 0) throwBadParameter("maxSteps", std::to_string(maxSteps), "must be >= 0");
  const auto t0 = std::chrono::steady_clock::now();
  const Real h = timeStep(net);
  const Real half = 0.5 * h / net.params().mass;
  const Real jump2 = 0.25 * net.params().D * net.params().D;  // (D/2)^2
  const Index n = net.numNodes(), nBlocks = (n + kUpdateBlock - 1) / kUpdateBlock;
  // flat views: node i's v, F are V[3i .. 3i+2], F[3i .. 3i+2]; its x is at X() (the array
  // moves in a double-buffered run, below)
  Real* V = net.vel.data()->data();
  const Real* F = net.force.data()->data();
  auto X = [&net]() { return net.pos.data()->data(); };
  const bool quenchOn = quench;
  RelaxResult res;

  net.requireFiniteState();
  // only this run moves the nodes: the fused pass reports its largest drift, so that the
  // neighbour list's staleness pass is skipped while the drifts provably left it fresh
  DisplacementTracking tracking(net);
  // the list builds and the split runs borrow one block of scratch in turn, kept for the run
  RunScratch scratch(net);
  net.computeForces();
  // Whether a node with velocity v and force f (3 doubles each) may take the coming drift
  // h (v + h/(2m) f): its length is at most D/2 (false for a non-finite force or velocity:
  // NaN and infinity fail the comparison).
  auto driftOk = [=](const Real* v, const Real* f) {
    return comingDrift2(v[0], v[1], v[2], f[0], f[1], f[2], half, h) <= jump2;
  };
  // The first node that may not (the offending node), or -1.
  auto check = [&]() -> Index {
    Index bad = std::numeric_limits<Index>::max();
#pragma omp parallel for schedule(static) reduction(min : bad) if (n >= kParallelMinNodes)
    for (Index i = 0; i < n; ++i)
      if (!driftOk(V + 3 * i, F + 3 * i)) bad = std::min(bad, i);
    return bad == std::numeric_limits<Index>::max() ? -1 : bad;
  };
  auto failIfBad = [&](Index step) {
    const Index bad = check();
    if (bad < 0) return;
    if (!net.force[bad].allFinite()) throwInstability(net, step, bad, "has a non-finite force", h);
    const Real jump = (h * (net.vel[bad] + half * net.force[bad])).norm() / net.params().D;
    throwInstability(net, step, bad, "would move " + formatReal(jump) + " D in one time step (limit 0.5 D)", h);
  };
  failIfBad(0);
  res.residual = forceResidual(net, residualNorm);
  if (tolerance > 0 && res.residual <= tolerance) res.converged = true;

  const Real scale = net.params().D / net.params().forceScaleK();
  // the residual after a step whose pass found max |F|^2 = maxF2 (the max norm needs no pass)
  auto residualAfter = [&](Real maxF2) {
    return residualNorm == ResidualNorm::Max ? std::sqrt(maxF2) * scale : forceResidual(net, residualNorm);
  };
  // With a fixed budget (tolerance 0) nothing but an instability stops the loop early, so the
  // second half kick of a step and the first half kick and drift of the next one are fused,
  // block by block, while the block is in L1 (the arithmetic, hence every bit of the
  // trajectory, is that of the separate passes). An instability found in the fused pass
  // keeps the positions of the step exactly and undoes the kicks (to round-off) before it is
  // reported.
  const bool fused = tolerance <= 0;
  // Fused, without fixed nodes or external forces (applied by computeForces after the force
  // pass), the update of a block is made by the force pass itself, on the block's forces as
  // it leaves them in L1: one pass over the node arrays per step instead of two, and the
  // forces are not stored (but at the last step of the run, and before an instability is
  // reported). The force pass still reads the positions of the step from every block, so the
  // drifted positions go to a second position buffer, swapped with the network's after the
  // step; the run ends with the positions in the network's own array.
  const bool direct = fused && net.fixedNodes().empty() && net.externalForces().empty();
  // With a fixed budget on several threads, runs of steps during which the neighbour list
  // provably stays fresh are taken inside one parallel region, each thread on its own nodes
  // with private position copies (ThreadDomains: no position line shared between cores), one
  // barrier per step. Not with fixed nodes or external forces (they are applied per step by
  // computeForces). Same arithmetic, same bits.
  int numThreads = 1;
#ifdef _OPENMP
  numThreads = omp_get_max_threads();
#endif
  const bool split = direct && numThreads > 1 && n >= kParallelMinNodes && splitSteps &&
                     (n + kForceBlock - 1) / kForceBlock >= numThreads;
  // (the split runs double-buffer their private copies; the steps outside them, the first one
  // and those a team smaller than asked for takes, use the separate passes in place and need
  // no second network-sized buffer)
  const bool sinkShared = direct && !split;
  std::vector<Vec3> spare(sinkShared ? n : 0);
  const Vec3* const ownPos = net.pos.data();
  struct OwnArray {  // at the end of the run (also when it throws): the network's own array
    FiberNetwork& net;
    std::vector<Vec3>& spare;
    const Vec3* own;
    ~OwnArray() {
      if (net.pos.data() == own) return;
      std::swap(net.pos, spare);
      std::copy(spare.begin(), spare.end(), net.pos.begin());
    }
  } ownArray{net, spare, ownPos};
  // drifts into the other buffer with streaming stores in networks beyond the caches
  const bool streamDrifts = n >= kLargeNetworkNodes;
  bool drifted = false;  // fused: x and v already advanced by the next step's kick and drift
  std::vector<Index> stuck;  // fused: the nodes that did not drift (instability only)
  Real lastMaxF2 = 0;        // max |F|^2 after the last step

  // The update of the nodes lo .. hi-1 (a block), their forces at Fb (node lo's first), their
  // positions at Xc (node lo's first): half kick + quench, and the stats; then, when `next`,
  // the next step's half kick + drift into Xn (Xc itself, or the other buffer), node by node
  // in a block that has nodes that may not drift (they keep their positions).
  // (driftBlock: the second part, for a block whose first part found `bad` nodes.)
  auto driftBlock = [&](Index lo, Index hi, const Real* Fb, const Real* Xc, Real* Xn, Index bad) {
    Real* Vb = V + 3 * lo;
    if (bad == 0) {
      if (streamDrifts && Xn != Xc && reinterpret_cast<std::uintptr_t>(Xn) % 16 == 0)
        kickDriftStreamed(Xn, Xc, Vb, Fb, 0, 3 * (hi - lo), half, h);
      else
        kickDrift(Xn, Xc, Vb, Fb, 0, 3 * (hi - lo), half, h);
      return;
    }
    for (Index i = lo; i < hi; ++i) {
      const Index k = 3 * (i - lo);
      if (driftOk(Vb + k, Fb + k)) {
        kickDrift(Xn, Xc, Vb, Fb, k, k + 3, half, h);
      } else {
        std::copy(Xc + k, Xc + k + 3, Xn + k);
#pragma omp critical(qvStuck)
        stuck.push_back(i);
      }
    }
  };
  auto updateBlock = [&](Index lo, Index hi, const Real* Fb, const Real* Xc, Real* Xn, bool next) {
    // (beyond the caches the next block's velocities are prefetched for writing, like the
    //  force pass's positions: 1e6 nodes, one thread, 12.85 -> 12.32 ns per node-step)
    if (streamDrifts) {
      const Index pe = 3 * std::min(n, hi + (hi - lo));
      for (Index k = 3 * hi; k < pe; k += 8) __builtin_prefetch(V + k, 1);
    }
    const UpdateStats st = kickQuench(V + 3 * lo, Fb, hi - lo, half, h, jump2, quenchOn);
    if (next) driftBlock(lo, hi, Fb, Xc, Xn, st.bad);
    return st;
  };
  // The update of a block whose forces Fb the force pass hands over (BlockSink) instead of
  // storing them: they are stored only at the last step of the run (`next` false), where the
  // network must be left with its forces.
  auto updateHandedBlock = [&](Index lo, Index hi, const Real* Fb, const Real* Xc, Real* Xn, bool next) {
    const UpdateStats st = updateBlock(lo, hi, Fb, Xc, Xn, next);
    if (!next) std::copy(Fb, Fb + 3 * (hi - lo), net.force.data()->data() + 3 * lo);
    return st;
  };
  // After a step whose update found nBad > 0: the kicks of the next step are undone (to
  // round-off), then the instability is reported. The positions of the step were kept (the
  // drifts went to the other buffer, or were not made); a direct step did not store its forces:
  // they are computed again (the same bits) to undo the kicks.
  auto undoAndFail = [&](bool next) {
    if (next) {
      net.computeForces();
      std::sort(stuck.begin(), stuck.end());
#pragma omp parallel for schedule(static) if (n >= kParallelMinNodes)
      for (Index i = 0; i < n; ++i) {
        if (std::binary_search(stuck.begin(), stuck.end(), i)) continue;
        for (int c = 0; c < 3; ++c) V[3 * i + c] -= half * F[3 * i + c];
      }
    }
    failIfBad(res.steps);
  };

  ThreadDomains domains;
  std::vector<Index> blockBad;  // the in-place steps' bad nodes per update block
  std::vector<StatsSlot> slots(split ? 2 * numThreads : 0);
  // a split run that ended on a stale list rebuilds it for the coming step, whose
  // updateNeighbors that build was, and the next split run takes that step (no step on the
  // shared arrays between split runs)
  bool rebuilt = false;
  while (!res.converged && res.steps < maxSteps) {
    const bool checked = rebuilt;  // this step's updateNeighbors was that rebuild
    rebuilt = false;
    if (split && drifted && net.listFreshWithin(net.checkedTop2(), net.movedSinceCheck())) {
      if (!domains.matches(net, numThreads, 1, 2)) domains.plan(net, numThreads, 1, 2, threadShares);
      const ThreadDomains::Bound bound0 = ThreadDomains::bound(net);
      const Index steps0 = res.steps;
      Index stepsDone = steps0;
      bool lastNext = true, started = false, endedStale = false;
      UpdateStats last;
#pragma omp parallel num_threads(numThreads)
      {
        const auto [t, nt] = teamPlace();
        if (nt == numThreads) {  // (else nobody steps: the loop below goes on without the split)
          if (t == 0) started = true;
          domains.load(t, net);
          const Index lo = domains.firstNode(t);
          ThreadDomains::Bound bound = bound0;
          Index steps = steps0;
          int parity = 0;
          double seconds = 0;  // its part of the steps (ThreadDomains::timed)
          for (bool check = !checked;; check = true) {
            // this step's updateNeighbors; a stale list ends the split run before the step
            // (it is rebuilt below)
            if (check && !domains.updateNeighbors(t, net, bound)) {
              if (t == 0) endedStale = true;
              break;
            }
            const auto start = std::chrono::steady_clock::now();
            const bool next = steps + 1 < maxSteps;
            // forces and update as in the shared step below, on the thread's copies: node i
            // at Xc[3 (i - lo)] in the current one, Xn in the other
            const Real* Xc = domains.ownPositions(t);
            Real* Xn = domains.otherOwnPositions(t);
            UpdateStats mine;
            auto finish = [&](Index b, Index e, const Real* Fb) {
              mine.add(updateHandedBlock(b, e, Fb, Xc + 3 * (b - lo), Xn + 3 * (b - lo), next));
            };
            computeForcesOnBlocks(net, domains.firstBlock(t), domains.endBlock(t), domains.view(t),
                                  BlockSink::to(finish));
            if (next) {
              domains.flip(t);
              domains.publish(t, parity);
            }
            slots[parity * numThreads + t].s = mine;
            seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
            domains.barrier();
            UpdateStats all;
            for (int u = 0; u < numThreads; ++u) all.add(slots[parity * numThreads + u].s);
            ++steps;
            if (next) ThreadDomains::report(t, net, bound, std::sqrt(all.maxD2));
            if (t == 0) {
              stepsDone = steps;
              lastNext = next;
              last = all;
            }
            if (all.bad > 0 && next) domains.flip(t);  // the positions of the step are kept
            if (all.bad > 0 || !next) break;
            domains.refresh(t, parity);
            parity ^= 1;
          }
          domains.store(t, net);
          domains.timed(t, seconds, steps - steps0);
        }
      }
      if (endedStale) {  // the list is rebuilt without restoring its entries first
        domains.rebuildList(net);
        rebuilt = true;
      }
      domains.release();  // the run ended on a stale list (or the call ends): the plan is spent
      if (started && stepsDone > steps0) {
        domains.rebalance(threadShares);
        res.steps = stepsDone;
        drifted = lastNext;
        lastMaxF2 = last.maxF2;
        if (last.bad > 0) undoAndFail(lastNext);
        continue;
      }
      if (rebuilt) continue;  // (the list went stale before the first step)
    }
    if (!drifted) {
      Real* Xa = X();
#pragma omp parallel for schedule(static) if (n >= kParallelMinNodes)
      for (Index b = 0; b < nBlocks; ++b)
        kickDrift(Xa, Xa, V, F, 3 * b * kUpdateBlock, 3 * std::min(n, (b + 1) * kUpdateBlock), half, h);
      net.addDisplacement(std::numeric_limits<Real>::infinity());  // not measured: check
    }
    const bool next = fused && res.steps + 1 < maxSteps;
    // per block: half kick + quench with the stats (the max-norm residual: max is exact in
    // any order, deterministic), and with a fixed budget the next step's kick and drift
    UpdateStats all;
    if (sinkShared) {
      net.updateNeighbors();
      const Real* Xc = X();
      Real* Xn = spare.data()->data();
      const auto& nb = net.neighbors().neighbors();
      const PositionView view{Xc, 0, nb.data(), 0, nb.size()};
      const Index nForceBlocks = (n + kForceBlock - 1) / kForceBlock;
#pragma omp parallel if (n >= kParallelMinNodes && !net.neighbors().half())
      {
        const auto [t, nt] = teamPlace();
        UpdateStats mine;
        auto finish = [&](Index lo, Index hi, const Real* Fb) {
          mine.add(updateHandedBlock(lo, hi, Fb, Xc + 3 * lo, Xn + 3 * lo, next));
        };
        computeForcesOnBlocks(net, nForceBlocks * t / nt, nForceBlocks * (t + 1) / nt, view, BlockSink::to(finish));
#if defined(__SSE2__)
        if (streamDrifts) _mm_sfence();  // (the streamed drifts, before other threads read them)
#endif
#pragma omp critical(qvStats)
        all.add(mine);
      }
      if (next && all.bad == 0) std::swap(net.pos, spare);
    } else {
      // in place, in two passes: the first half of every block's update, then, with the
      // stats of all, its second half (the kick and drift of the next step), the drifts into
      // the positions when no node is bad, else into a scratch block, so that an instability
      // leaves the positions of the step exactly, as the direct steps do (same kicks)
      net.computeForces();
      Index nBad = 0;
      Real maxF2 = 0, maxD2 = 0;  // max |F|^2; max squared drift of the coming step
      Real* Xa = X();
      if (blockBad.empty() && next) blockBad.resize(nBlocks);
#pragma omp parallel for schedule(static) reduction(+ : nBad) reduction(max : maxF2, maxD2) if (n >= kParallelMinNodes)
      for (Index b = 0; b < nBlocks; ++b) {
        const Index lo = b * kUpdateBlock, hi = std::min(n, lo + kUpdateBlock);
        const UpdateStats st = kickQuench(V + 3 * lo, F + 3 * lo, hi - lo, half, h, jump2, quenchOn);
        if (next) blockBad[b] = st.bad;
        nBad += st.bad;
        maxF2 = std::max(maxF2, st.maxF2);
        maxD2 = std::max(maxD2, st.maxD2);
      }
      if (next) {
#pragma omp parallel for schedule(static) if (n >= kParallelMinNodes)
        for (Index b = 0; b < nBlocks; ++b) {
          const Index lo = b * kUpdateBlock, hi = std::min(n, lo + kUpdateBlock);
          Real scratch[3 * kUpdateBlock];
          driftBlock(lo, hi, F + 3 * lo, Xa + 3 * lo, nBad == 0 ? Xa + 3 * lo : scratch, blockBad[b]);
        }
      }
      all.bad = nBad;
      all.maxF2 = maxF2;
      all.maxD2 = maxD2;
    }
    drifted = next;
    if (next) net.addDisplacement(std::sqrt(all.maxD2));
    lastMaxF2 = all.maxF2;
    ++res.steps;
    if (all.bad > 0) undoAndFail(next);
    if (tolerance > 0) {
      res.residual = residualAfter(all.maxF2);
      res.converged = res.residual <= tolerance;
    }
  }
  if (tolerance <= 0 && res.steps > 0) res.residual = residualAfter(lastMaxF2);
  // the most held at once: the second buffer, and what the list builds and the split runs held
  res.scratchBytes = spare.capacity() * sizeof(Vec3) + scratch.peakBytes(domains);
  res.wallTime = std::chrono::duration<Real>(std::chrono::steady_clock::now() - t0).count();
  return res;
}

}  // namespace yadefiber
