#include "relax/QuenchedVerletIntegrator.hpp"

#include "parallel/ThreadDomains.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <type_traits>

#ifdef _OPENMP
#include <omp.h>
#endif
#if defined(__AVX512F__) && defined(__AVX512DQ__)
// the one-pass update (kickQuenchDrift); without: the two passes, the same bits
#define YADEFIBER_QV_AVX512 1
#include <immintrin.h>
#elif defined(__SSE2__)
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
/// both give the same bits. The update passes write every rounding as std::fma: the compiler
/// had fused a + b c where the product had one use and not where it had two (the scalar ends
/// of its vector loops), so the same node could take other bits in another pass.
inline void kickDrift(Real* Xn, const Real* Xc, Real* V, const Real* F, Index b, Index e, Real half, Real h) {
#pragma omp simd
  for (Index k = b; k < e; ++k) {
    V[k] = std::fma(half, F[k], V[k]);
    Xn[k] = std::fma(h, V[k], Xc[k]);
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

/// What the update pass of a block found: nodes whose coming drift is not ok, max |F|^2, and a
/// bound on the squared drifts of the coming step, driftBound2 of the largest component of any
/// drift (below). Combined by max and integer sums: in any order, the same result.
struct UpdateStats {
  Index bad = 0;
  Real maxF2 = 0, maxD2 = 0;
  void add(const UpdateStats& o) {
    bad += o.bad;
    maxF2 = std::max(maxF2, o.maxF2);
    maxD2 = std::max(maxD2, o.maxD2);
  }
};

/// The bound on |d|^2 of the drifts d whose largest component |d_c| is c: 3 c^2, with room for
/// the rounding of |d|^2 and of the bound. It takes one max per component where the exact
/// largest |d|^2 took the three terms of every node brought into one lane (kickQuenchDrift),
/// and it is at most 3x that: it only bounds the drifts for the neighbour list, whose staleness
/// passes decide the rebuilds (the bound only lets passes be skipped), so it moves no rebuild.
/// Every update pass reports this bound, so that every path makes the same passes.
constexpr Real kDriftBoundSlack = 1 + 1e-14;
inline Real driftBound2(Real c) { return 3 * kDriftBoundSlack * c * c; }

/// a_x b_x + a_y b_y + a_z b_z as the update passes round it: (a_y b_y) first, then the x and z
/// terms fused (what GCC had made of the plain sum in the vector loops)
inline Real sum3(Real ax, Real bx, Real ay, Real by, Real az, Real bz) { return std::fma(az, bz, std::fma(ax, bx, ay * by)); }

/// |h (v + half F)|^2, the squared drift a node with velocity v (after its second half kick)
/// and force F takes in the coming step (half = h/(2 mass)). One expression for the update
/// passes and the search of the offending node, so that all decide alike.
inline Real comingDrift2(Real vx, Real vy, Real vz, Real fx, Real fy, Real fz, Real half, Real h) {
  const Real dx = h * std::fma(half, fx, vx), dy = h * std::fma(half, fy, vy), dz = h * std::fma(half, fz, vz);
  return sum3(dx, dx, dy, dy, dz, dz);
}

/// Second half kick + quench of the m nodes of a block (V, F at its first node's), with its
/// stats; h the time step, half = h/(2 mass), jump2 the largest squared drift allowed; the
/// drift bound (maxD2) only when `next` (a drift of the coming step follows), else 0.
/// Branch-free, so that it vectorizes and no unpredictable quench branch stalls it.
UpdateStats kickQuench(Real* __restrict V, const Real* __restrict F, Index m, Real half, Real h, Real jump2,
                       bool quench, bool next) {
  Index bad = 0;
  Real m2 = 0;
#pragma omp simd reduction(+ : bad) reduction(max : m2)
  for (Index i = 0; i < m; ++i) {
    const Real fx = F[3 * i], fy = F[3 * i + 1], fz = F[3 * i + 2];
    const Real vx = std::fma(half, fx, V[3 * i]), vy = std::fma(half, fy, V[3 * i + 1]), vz = std::fma(half, fz, V[3 * i + 2]);
    const bool stop = quench & (sum3(fx, vx, fy, vy, fz, vz) < 0);
    const Real qx = stop ? 0 : vx, qy = stop ? 0 : vy, qz = stop ? 0 : vz;
    V[3 * i] = qx;
    V[3 * i + 1] = qy;
    V[3 * i + 2] = qz;
    bad += comingDrift2(qx, qy, qz, fx, fy, fz, half, h) <= jump2 ? 0 : 1;
    m2 = std::max(m2, sum3(fx, fx, fy, fy, fz, fz));
  }
  // the largest component of the drifts, over the flat arrays (in the loop above, GCC made
  // hardware gathers of the node's components for it: 2.8x the time of the pass)
  Real cmax = 0;
  if (next) {
#pragma omp simd reduction(max : cmax)
    for (Index k = 0; k < 3 * m; ++k) cmax = std::max(cmax, std::abs(h * std::fma(half, F[k], V[k])));
  }
  UpdateStats st;
  st.bad = bad;
  st.maxF2 = m2;
  st.maxD2 = driftBound2(cmax);
  return st;
}

/// The next half kick and drift of the nodes [b, e) of a block (V, F, Xc, Xn at its first
/// node), node by node, after kickQuench found some of them bad: a node whose coming drift is
/// allowed takes kickDrift from Xc into Xn; the others keep their quenched velocities and are
/// handed to stuck(k), k within the block (their Xn is not written: a step with a stuck node
/// keeps the positions it started from, and every caller then discards Xn). Returns their
/// number.
template <class Stuck>
Index driftNodes(Real* Xn, const Real* Xc, Real* V, const Real* F, Index b, Index e, Real half, Real h, Real jump2,
                 Stuck&& stuck) {
  Index bad = 0;
  for (Index k = b; k < e; ++k) {
    const Index c = 3 * k;
    if (comingDrift2(V[c], V[c + 1], V[c + 2], F[c], F[c + 1], F[c + 2], half, h) <= jump2) {
      kickDrift(Xn, Xc, V, F, c, c + 3, half, h);
    } else {
      stuck(k);
      ++bad;
    }
  }
  return bad;
}

#if defined(YADEFIBER_QV_AVX512)
/// kickQuench and then, for the nodes that may drift, kickDrift from Xc into Xn (another
/// array), in one pass over a block of m nodes, eight nodes (three vectors of the flat arrays)
/// at a time: the same bits as the two passes (the tests compare them), where those made
/// twice the loads and stores and regrouped every node's x, y, z into lanes and back (18
/// permutes per eight nodes), about a third of a step at low density. Here the three terms
/// of a node's sums are brought to its x lane by shifts across the vectors (valignq), and the
/// quench mask of its x lane is spread to its y and z lanes as bits.
///
/// Differences from the two passes, neither of which changes a trajectory:
/// - maxF2 is not computed (0): only the last step of a run, which takes kickQuench, needs it;
/// - maxD2 is a bound, 3 (1 + 1e-14) max_c d_c^2 over the components d_c of every drift, up to
///   3x the largest squared drift: it only bounds the drift for the neighbour list, whose
///   rebuilds stay where they were (a staleness pass decides them, the bound only lets passes
///   be skipped).
/// Eight nodes one of whose drift components comes within sqrt(3) of the limit sqrt(jump2)
/// (a component^2 beyond jump2 / 3) take driftNodes, as a block with bad nodes does after
/// kickQuench: the nodes beyond the limit are handed to stuck(k).
/// Stream: the drifts go out with streaming stores (Xn 16-byte aligned), as kickDriftStreamed.
template <bool Stream, class Stuck>
UpdateStats kickQuenchDrift(Real* __restrict V, const Real* __restrict F, const Real* __restrict Xc, Real* __restrict Xn,
                            Index m, Real half, Real h, Real jump2, bool quench, Stuck&& stuck) {
  const __m512d vhalf = _mm512_set1_pd(half), vh = _mm512_set1_pd(h), zero = _mm512_setzero_pd();
  const __m512d absMask = _mm512_castsi512_pd(_mm512_set1_epi64(0x7FFFFFFFFFFFFFFFLL));
  // no component beyond sqrt(jump2 / (3 slack)): no drift beyond sqrt(jump2)
  const __m512d componentLimit = _mm512_set1_pd(jump2 / (3 * kDriftBoundSlack));
  // lanes k and k + s of a flat vector and the one after it, at lane k (s = 1, 2)
  auto shifted = [](__m512d next, __m512d a, auto s) {
    // (the masked forms of valignq and vmaxpd: GCC 12 warns of the others' undefined sources)
    return _mm512_castsi512_pd(_mm512_maskz_alignr_epi64(0xFF, _mm512_castpd_si512(next), _mm512_castpd_si512(a), decltype(s)::value));
  };
  using One = std::integral_constant<int, 1>;
  using Two = std::integral_constant<int, 2>;
  // sum3 of every node of the eight, at its x lane (3i of the 24)
  auto sums = [&](const __m512d* a, const __m512d* b, __m512d* out) {
    for (int j = 0; j < 3; ++j) {
      const __m512d an = j < 2 ? a[j + 1] : zero, bn = j < 2 ? b[j + 1] : zero;
      out[j] = _mm512_fmadd_pd(shifted(an, a[j], Two()), shifted(bn, b[j], Two()),
                               _mm512_fmadd_pd(a[j], b[j], _mm512_mul_pd(shifted(an, a[j], One()), shifted(bn, b[j], One()))));
    }
  };
  constexpr __mmask8 xLanes[3] = {0x49, 0x92, 0x24};  // lanes 0, 3, .., 21 of the 24
  const std::uint32_t quenchBits = quench ? 0xFFFFFFu : 0u;
  auto storeDrift = [](Real* x, __m512d d) {
    if constexpr (Stream) {
      _mm_stream_pd(x, _mm512_maskz_extractf64x2_pd(0x3, d, 0));
      _mm_stream_pd(x + 2, _mm512_maskz_extractf64x2_pd(0x3, d, 1));
      _mm_stream_pd(x + 4, _mm512_maskz_extractf64x2_pd(0x3, d, 2));
      _mm_stream_pd(x + 6, _mm512_maskz_extractf64x2_pd(0x3, d, 3));
    } else {
      _mm512_storeu_pd(x, d);
    }
  };
  Index bad = 0, i = 0;
  __m512d largest = zero;  // of the components' |drift|
  for (; i + 8 <= m; i += 8) {
    Real* v = V + 3 * i;
    const Real* f = F + 3 * i;
    __m512d fv[3], w[3], dot[3];
    for (int j = 0; j < 3; ++j) {
      fv[j] = _mm512_loadu_pd(f + 8 * j);
      w[j] = _mm512_fmadd_pd(vhalf, fv[j], _mm512_loadu_pd(v + 8 * j));  // the second half kick
    }
    sums(fv, w, dot);
    std::uint32_t stop = 0;  // F.v < 0, at x lanes, as 24 bits
    for (int j = 0; j < 3; ++j)
      stop |= static_cast<std::uint32_t>(_mm512_mask_cmp_pd_mask(xLanes[j], dot[j], zero, _CMP_LT_OQ)) << (8 * j);
    stop &= quenchBits;
    const std::uint32_t keep = ~(stop | stop << 1 | stop << 2);
    __m512d u[3], d[3], big = zero;
    for (int j = 0; j < 3; ++j) {
      w[j] = _mm512_maskz_mov_pd(static_cast<__mmask8>(keep >> (8 * j)), w[j]);  // quenched
      u[j] = _mm512_fmadd_pd(vhalf, fv[j], w[j]);                                // the next first half kick
      d[j] = _mm512_mul_pd(vh, u[j]);                                             // the coming drift
      big = _mm512_maskz_max_pd(0xFF, big, _mm512_and_pd(d[j], absMask));
    }
    largest = _mm512_maskz_max_pd(0xFF, largest, big);
    // a component that may come within sqrt(3) of the limit (or NaN, which fails the
    // comparison): these eight node by node, with their quenched velocities
    if (__builtin_expect(_mm512_cmp_pd_mask(_mm512_mul_pd(big, big), componentLimit, _CMP_LE_OQ) != 0xFF, 0)) {
      for (int j = 0; j < 3; ++j) _mm512_storeu_pd(v + 8 * j, w[j]);
      bad += driftNodes(Xn, Xc, V, F, i, i + 8, half, h, jump2, stuck);
      continue;
    }
    for (int j = 0; j < 3; ++j) {
      _mm512_storeu_pd(v + 8 * j, u[j]);
      storeDrift(Xn + 3 * i + 8 * j, _mm512_fmadd_pd(vh, u[j], _mm512_loadu_pd(Xc + 3 * i + 8 * j)));
    }
  }
  alignas(64) Real lanes[8];
  _mm512_store_pd(lanes, largest);
  const Real c = *std::max_element(lanes, lanes + 8);
  UpdateStats st;
  st.maxD2 = driftBound2(c);
  st.bad = bad;
  if (i < m) {  // the last nodes (fewer than eight): the two passes
    const UpdateStats rest = kickQuench(V + 3 * i, F + 3 * i, m - i, half, h, jump2, quench, true);
    st.maxD2 = std::max(st.maxD2, rest.maxD2);
    st.bad += driftNodes(Xn, Xc, V, F, i, m, half, h, jump2, stuck);
  }
  return st;
}
#endif

/// Per thread of a split run, the stats of its nodes, on a cache line of its own.
struct alignas(64) StatsSlot {
  UpdateStats s;
};

}  // namespace

RelaxResult QuenchedVerletIntegrator::run(FiberNetwork& net, Index maxSteps, const RunHooks* hooks) const {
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

  net.requireValidState();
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
                     (n + kForceBlock - 1) / kForceBlock >= numThreads &&
                     net.crossLinks.empty();  // cross-link: partners anywhere, the shared arrays only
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
  // in a block that has nodes that may not drift (listed in stuck; the step then keeps its
  // positions).
  // (driftBlock: the second part, for a block whose first part found `bad` nodes.)
  // a block's nodes that did not drift (k within the block from lo), in `stuck`
  auto stuckNode = [&stuck](Index lo) {
    return [&stuck, lo](Index k) {
#pragma omp critical(qvStuck)
      stuck.push_back(lo + k);
    };
  };
  auto driftBlock = [&](Index lo, Index hi, const Real* Fb, const Real* Xc, Real* Xn, Index bad) {
    Real* Vb = V + 3 * lo;
    if (bad == 0) {
      if (streamDrifts && Xn != Xc && reinterpret_cast<std::uintptr_t>(Xn) % 16 == 0)
        kickDriftStreamed(Xn, Xc, Vb, Fb, 0, 3 * (hi - lo), half, h);
      else
        kickDrift(Xn, Xc, Vb, Fb, 0, 3 * (hi - lo), half, h);
      return;
    }
    driftNodes(Xn, Xc, Vb, Fb, 0, hi - lo, half, h, jump2, stuckNode(lo));
  };
  auto updateBlock = [&](Index lo, Index hi, const Real* Fb, const Real* Xc, Real* Xn, bool next) {
    // (beyond the caches the next block's velocities are prefetched for writing, like the
    //  force pass's positions: 1e6 nodes, one thread, 12.85 -> 12.32 ns per node-step)
    if (streamDrifts) {
      const Index pe = 3 * std::min(n, hi + (hi - lo));
      for (Index k = 3 * hi; k < pe; k += 8) __builtin_prefetch(V + k, 1);
    }
#if defined(YADEFIBER_QV_AVX512)
    // both halves in one pass, into the other buffer
    if (next && Xn != Xc) {
      if (!streamDrifts) return kickQuenchDrift<false>(V + 3 * lo, Fb, Xc, Xn, hi - lo, half, h, jump2, quenchOn, stuckNode(lo));
      if (reinterpret_cast<std::uintptr_t>(Xn) % 16 == 0)
        return kickQuenchDrift<true>(V + 3 * lo, Fb, Xc, Xn, hi - lo, half, h, jump2, quenchOn, stuckNode(lo));
    }
#endif
    const UpdateStats st = kickQuench(V + 3 * lo, Fb, hi - lo, half, h, jump2, quenchOn, next);
    if (next) driftBlock(lo, hi, Fb, Xc, Xn, st.bad);
    return st;
  };
  // The update of a block whose forces Fb the force pass hands over (BlockSink) instead of
  // storing them: they are stored only at the last step of the run (`next` false), where the
  // network must be left with its forces.
  auto updateHandedBlock = [&](Index lo, Index hi, const Real* Fb, const Real* Xc, Real* Xn, bool next) {
    const UpdateStats st = updateBlock(lo, hi, Fb, Xc, Xn, next);
    Real* const stored = net.force.data()->data() + 3 * lo;
    if (!next && Fb != stored) std::copy(Fb, Fb + 3 * (hi - lo), stored);  // (HalfListSums::Dense: there)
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
  // The hooks (RunPacer), between chunks of steps: a stop or a progress report wants a
  // completed step, which a fused step is not (x and v already took the next step's half kick
  // and drift), so the step before it is made the last of its chunk, as the last step of a
  // run is (`next` false: its update ends with the quench, the forces stored). The separate
  // passes of the step after it are the same arithmetic: the trajectory keeps its bits.
  RunPacer pacer(hooks);
  Index limit = maxSteps;                                     // lowered by a stop
  Index completeAt = std::numeric_limits<Index>::max();       // a step that must end completed
  bool reportDue = false;
  auto residualNow = [&]() { return tolerance > 0 || res.steps == 0 ? res.residual : residualAfter(lastMaxF2); };
  while (!res.converged && res.steps < limit) {
    if (pacer.due(res.steps)) {
      const RunPacer::Verdict v = pacer.check(res.steps);
      if (v.stop) {
        res.interrupted = true;
        limit = res.steps + (drifted ? 1 : 0);
        if (!drifted) break;
      } else if (v.progress) {
        reportDue = true;
      }
    }
    if (reportDue && !drifted) {
      reportDue = false;
      completeAt = std::numeric_limits<Index>::max();
      if (pacer.report(res.steps, residualNow())) {
        res.interrupted = true;
        break;
      }
    }
    if (reportDue && drifted) completeAt = res.steps + 1;
    const Index stepEnd = std::min(limit, completeAt);  // the steps after which x, v must be completed
    const bool checked = rebuilt;  // this step's updateNeighbors was that rebuild
    rebuilt = false;
    if (split && drifted && net.listFreshWithin(net.checkedTop2(), net.movedSinceCheck())) {
      const Index chunkEnd = pacer.nextCheck();  // (> res.steps: the split run ends there)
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
            if (steps >= chunkEnd) break;  // (the same answer in every thread; never at the first)
            // this step's updateNeighbors; a stale list ends the split run before the step
            // (it is rebuilt below)
            if (check && !domains.updateNeighbors(t, net, bound)) {
              if (t == 0) endedStale = true;
              break;
            }
            const auto start = std::chrono::steady_clock::now();
            const bool next = steps + 1 < stepEnd;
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
    const bool next = fused && res.steps + 1 < stepEnd;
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
      Real maxF2 = 0, maxD2 = 0;  // max |F|^2; the bound on the squared drifts of the coming step
      Real* Xa = X();
      if (blockBad.empty() && next) blockBad.resize(nBlocks);
#pragma omp parallel for schedule(static) reduction(+ : nBad) reduction(max : maxF2, maxD2) if (n >= kParallelMinNodes)
      for (Index b = 0; b < nBlocks; ++b) {
        const Index lo = b * kUpdateBlock, hi = std::min(n, lo + kUpdateBlock);
        const UpdateStats st = kickQuench(V + 3 * lo, F + 3 * lo, hi - lo, half, h, jump2, quenchOn, next);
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
