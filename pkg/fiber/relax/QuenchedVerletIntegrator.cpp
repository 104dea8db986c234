#include "relax/QuenchedVerletIntegrator.hpp"

#include "parallel/SplitRun.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <type_traits>

#if defined(__AVX512F__) && defined(__AVX512DQ__)
// the one-pass update (kickQuenchDrift); without: the two passes, the same bits
#define YADEFIBER_QV_AVX512 1
#include <immintrin.h>
#elif defined(__SSE2__)
#include <emmintrin.h>
#endif

namespace yadefiber {

namespace {
/// The real parameters' allowed values (Integrator.hpp: RealParameter).
const RealParameter<QuenchedVerletIntegrator> kParameters[] = {
    {"dtFactor", &QuenchedVerletIntegrator::dtFactor, kPositive},
    {"dt", &QuenchedVerletIntegrator::dt, kNonNegative},
    {"tolerance", &QuenchedVerletIntegrator::tolerance, kNonNegative},
};
}  // namespace

void QuenchedVerletIntegrator::checkParameter(const std::string& name, Real v) {
  yadefiber::checkParameter(kParameters, name, v);
}

void QuenchedVerletIntegrator::validate() const { checkParameters(*this, kParameters); }

namespace {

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

using QuenchRule = QuenchedVerletIntegrator::QuenchRule;

/// Second half kick + quench (by Rule, where quench) of the m nodes of a block (V, F at its
/// first node's), with its stats; h the time step, half = h/(2 mass), jump2 the largest squared
/// drift allowed; the drift bound (maxD2) only when `next` (a drift of the coming step
/// follows), else 0. Branch-free, so that it vectorizes and no unpredictable quench branch
/// stalls it.
template <QuenchRule Rule>
UpdateStats kickQuench(Real* __restrict V, const Real* __restrict F, Index m, Real half, Real h, Real jump2,
                       bool quench, bool next) {
  Index bad = 0;
  Real m2 = 0;
#pragma omp simd reduction(+ : bad) reduction(max : m2)
  for (Index i = 0; i < m; ++i) {
    const Real fx = F[3 * i], fy = F[3 * i + 1], fz = F[3 * i + 2];
    const Real vx = std::fma(half, fx, V[3 * i]), vy = std::fma(half, fy, V[3 * i + 1]), vz = std::fma(half, fz, V[3 * i + 2]);
    Real qx, qy, qz;
    if constexpr (Rule == QuenchRule::Node) {  // the node's F . v
      const bool stop = quench & (sum3(fx, vx, fy, vy, fz, vz) < 0);
      qx = stop ? 0 : vx;
      qy = stop ? 0 : vy;
      qz = stop ? 0 : vz;
    } else {  // each component's F_c v_c
      qx = (quench & (fx * vx < 0)) ? 0 : vx;
      qy = (quench & (fy * vy < 0)) ? 0 : vy;
      qz = (quench & (fz * vz < 0)) ? 0 : vz;
    }
    V[3 * i] = qx;
    V[3 * i + 1] = qy;
    V[3 * i + 2] = qz;
    bad += comingDrift2(qx, qy, qz, fx, fy, fz, half, h) <= jump2 ? 0 : 1;
    m2 = std::max(m2, sum3(fx, fx, fy, fy, fz, fz));
  }
  // the largest component of the drifts, over the flat arrays (in the loop above, GCC makes
  // hardware gathers of the node's components for it, slower than a second pass)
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

/// kickQuench by the integrator's rule.
inline UpdateStats kickQuench(Real* V, const Real* F, Index m, Real half, Real h, Real jump2, bool quench,
                              QuenchRule rule, bool next) {
  return rule == QuenchRule::Node ? kickQuench<QuenchRule::Node>(V, F, m, half, h, jump2, quench, next)
                                  : kickQuench<QuenchRule::Component>(V, F, m, half, h, jump2, quench, next);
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
/// permutes per eight nodes). Here the three terms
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
    const UpdateStats rest = kickQuench<QuenchRule::Node>(V + 3 * i, F + 3 * i, m - i, half, h, jump2, quench, true);
    st.maxD2 = std::max(st.maxD2, rest.maxD2);
    st.bad += driftNodes(Xn, Xc, V, F, i, m, half, h, jump2, stuck);
  }
  return st;
}
#endif

/// What a quenched Verlet step reads and changes besides the node arrays. Every thread of a
/// split run keeps a copy.
struct QvWalk {
  Index steps = 0;       // steps taken in this call
  bool drifted = false;  // x and v already took the next step's first half kick and drift
  UpdateStats last;      // what the last step's update found
};

/// How a step ended: done; before its force evaluation on a stale list (a split run ends
/// there); with nodes whose coming drift is refused.
enum class QvEnd { Done, StaleList, Bad };

/// Where the update lists a block's nodes that did not drift (k within the block from lo).
struct StuckNodes {
  std::vector<Index>* list;
  Index lo;
  void operator()(Index k) const {
#pragma omp critical(qvStuck)
    list->push_back(lo + k);
  }
};

/// One step of velocity Verlet with quenching (per node or per component), written once for the nodes it is given:
/// the shared arrays (SharedNodes) or one thread's part of a split run (SplitPart), which keep
/// the same bits. Fused (`next`), the second half kick of a step and the first half kick and
/// drift of the next one are made block by block while the block is in L1, on the forces the
/// force pass hands over or on the stored ones; the arithmetic, hence every bit of the
/// trajectory, is that of the separate passes.
class QuenchedVerletStep {
 public:
  QuenchedVerletStep(FiberNetwork& net, Real h, bool quench, QuenchRule rule, std::vector<Index>& stuck)
      : net_(net),
        n_(net.numNodes()),
        h_(h),
        half_(0.5 * h / net.params().mass),
        jump2_(0.25 * net.params().D * net.params().D),
        quench_(quench),
        rule_(rule),
        streamDrifts_(n_ >= kLargeNetworkNodes),
        V_(net.vel.data()->data()),
        F_(net.force.data()->data()),
        stuck_(stuck) {}

  /// next: the update also takes the next step's first half kick and drift; checkList: the
  /// step makes its updateNeighbors (false: a list build just made it).
  template <class Nodes>
  QvEnd operator()(Nodes& nodes, QvWalk& w, bool next, bool checkList) {
    // v += h/(2m) F; x += h v: the first half of the step, unless the last step's update made it
    // (its drift not measured: the list is checked)
    if (!w.drifted) {
      nodes.forBlocks(SharedNodes::kUpdateBlock, [&](Index, Index lo, Index hi, Real* X) {
        kickDrift(X, X, V_ + 3 * lo, F_ + 3 * lo, 0, 3 * (hi - lo), half_, h_);
      });
      nodes.reportMove(std::numeric_limits<Real>::infinity());
    }
    if (checkList && !nodes.checkNeighbors()) return QvEnd::StaleList;
    // F = F(x); v += h/(2m) F; v_i = 0 where F_i . v_i < 0; when next: v += h/(2m) F and the
    // drift x' = x + h v (into the other buffer where the forces are handed over). Per block,
    // its stats: refused drifts, max |F|^2 (the max-norm residual), the drift bound.
    next_ = next;
    const UpdateStats mine = nodes.template forcesThen<UpdateStats>(*this, next);
    if (next) nodes.flip();
    const UpdateStats all = next ? nodes.share(mine) : nodes.join(mine);
    ++w.steps;
    w.drifted = next;
    w.last = all;
    if (next) nodes.reportMove(std::sqrt(all.maxD2));
    if (all.bad > 0) {
      if (next) nodes.flip();  // the positions of the step are kept
      return QvEnd::Bad;
    }
    if (next) nodes.refresh();
    return QvEnd::Done;
  }

  // The update of the nodes lo .. hi-1 (a block), their forces at F (node lo's first), their
  // positions at Xc (node lo's first): half kick + quench, and the stats; then, when `next`,
  // the next step's half kick + drift into Xn (Xc itself, or the other buffer), node by node
  // in a block that has nodes that may not drift (listed in stuck; the step then keeps its
  // positions). whole: all of it, on forces handed over by the force pass (stored only at the
  // last step of the run, `next` false, where the network must be left with its forces);
  // first and second: the two halves, for the in-place passes.
  UpdateStats whole(Index lo, Index hi, const Real* F, const Real* Xc, Real* Xn) {
    // (beyond the caches the next block's velocities are prefetched for writing, like the
    //  force pass's positions)
    if (streamDrifts_) {
      const Index pe = 3 * std::min(n_, hi + (hi - lo));
      for (Index k = 3 * hi; k < pe; k += 8) __builtin_prefetch(V_ + k, 1);
    }
    UpdateStats st;
#if defined(YADEFIBER_QV_AVX512)
    // both halves in one pass, into the other buffer (the per-node rule)
    if (next_ && Xn != Xc && rule_ == QuenchRule::Node && (!streamDrifts_ || reinterpret_cast<std::uintptr_t>(Xn) % 16 == 0)) {
      st = streamDrifts_ ? kickQuenchDrift<true>(V_ + 3 * lo, F, Xc, Xn, hi - lo, half_, h_, jump2_, quench_, stuckNode(lo))
                         : kickQuenchDrift<false>(V_ + 3 * lo, F, Xc, Xn, hi - lo, half_, h_, jump2_, quench_, stuckNode(lo));
    } else
#endif
    {
      st = first(lo, hi, F);
      if (next_) second(lo, hi, F, Xc, Xn, st.bad);
    }
    Real* const stored = net_.force.data()->data() + 3 * lo;
    if (!next_ && F != stored) std::copy(F, F + 3 * (hi - lo), stored);  // (HalfListSums::Dense: there)
    return st;
  }
  UpdateStats first(Index lo, Index hi, const Real* F) {
    return kickQuench(V_ + 3 * lo, F, hi - lo, half_, h_, jump2_, quench_, rule_, next_);
  }
  void second(Index lo, Index hi, const Real* F, const Real* Xc, Real* Xn, Index bad) {
    Real* V = V_ + 3 * lo;
    if (bad == 0) {
      if (streamDrifts_ && Xn != Xc && reinterpret_cast<std::uintptr_t>(Xn) % 16 == 0)
        kickDriftStreamed(Xn, Xc, V, F, 0, 3 * (hi - lo), half_, h_);
      else
        kickDrift(Xn, Xc, V, F, 0, 3 * (hi - lo), half_, h_);
      return;
    }
    driftNodes(Xn, Xc, V, F, 0, hi - lo, half_, h_, jump2_, stuckNode(lo));
  }

 private:
  StuckNodes stuckNode(Index lo) { return StuckNodes{&stuck_, lo}; }
  FiberNetwork& net_;
  const Index n_;
  const Real h_, half_, jump2_;
  const bool quench_;
  const QuenchRule rule_;
  const bool streamDrifts_;  // drifts into the other buffer with streaming stores beyond the caches
  Real* const V_;
  const Real* const F_;
  std::vector<Index>& stuck_;  // fused: the nodes that did not drift (instability only)
  bool next_ = false;
};

}  // namespace

RelaxResult QuenchedVerletIntegrator::run(FiberNetwork& net, Index maxSteps, const RunHooks* hooks) const {
  validate();
  if (maxSteps < 0) throwBadParameter("maxSteps", std::to_string(maxSteps), "must be >= 0");
  const auto t0 = std::chrono::steady_clock::now();
  const Real h = timeStep(net);
  const Real half = 0.5 * h / net.params().mass;
  const Real jump2 = 0.25 * net.params().D * net.params().D;  // (D/2)^2
  const Index n = net.numNodes();
  // flat views: node i's v, F are V[3i .. 3i+2], F[3i .. 3i+2]
  Real* V = net.vel.data()->data();
  const Real* F = net.force.data()->data();
  RelaxResult res;

  net.requireValidState();
  // only this run moves the nodes: the fused pass reports its largest drift, so that the
  // neighbour list's staleness pass is skipped while the drifts provably left it fresh
  DisplacementTracking tracking(net);
  // With a fixed budget (tolerance 0) nothing but an instability stops the loop early, so the
  // second half kick of a step and the first half kick and drift of the next one are fused
  // (QuenchedVerletStep). An instability found in the fused pass keeps the positions of the
  // step exactly and undoes the kicks (to round-off) before it is reported.
  const bool fused = tolerance <= 0;
  // Fused on several threads: runs of steps during which the neighbour list provably stays
  // fresh are taken inside one parallel region, each thread on its own nodes with two private
  // position copies (one read by the force pass, the other written by the drifts), one barrier
  // per step.
  SplitRuns splitRuns(net, splitSteps && fused, 1, 2, threadShares);
  // Fused, without fixed nodes or external forces (applied by computeForces after the force
  // pass), on the shared arrays the update of a block is made by the force pass itself, on the
  // block's forces as it leaves them in L1: one pass over the node arrays per step instead of
  // two, the drifted positions into a second buffer (the force pass still reads the positions
  // of the step). With split runs the steps outside them (the first one, those a smaller team
  // takes) use the passes in place and need no second network-sized buffer.
  SharedNodes shared(net, fused && net.fixedNodes().empty() && net.externalForces().empty() && !splitRuns.on());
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
  std::vector<Index> stuck;
  QuenchedVerletStep step(net, h, quench, quenchRule, stuck);
  QvWalk walk;
  // After a step whose update found bad nodes: the kicks of the next step are undone (to
  // round-off), then the instability is reported. The positions of the step were kept (the
  // drifts went to the other buffer, or were not made); a handed-over step did not store its
  // forces: they are computed again (the same bits) to undo the kicks.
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
    failIfBad(walk.steps);
  };

  // a split run that ended on a stale list rebuilt it for the coming step, whose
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
  auto residualNow = [&]() { return tolerance > 0 || walk.steps == 0 ? res.residual : residualAfter(walk.last.maxF2); };
  while (!res.converged && walk.steps < limit) {
    if (pacer.due(walk.steps)) {
      const RunPacer::Verdict v = pacer.check(walk.steps);
      if (v.stop) {
        res.interrupted = true;
        limit = walk.steps + (walk.drifted ? 1 : 0);
        if (!walk.drifted) break;
      } else if (v.progress) {
        reportDue = true;
      }
    }
    if (reportDue && !walk.drifted) {
      reportDue = false;
      completeAt = std::numeric_limits<Index>::max();
      if (pacer.report(walk.steps, residualNow())) {
        res.interrupted = true;
        break;
      }
    }
    if (reportDue && walk.drifted) completeAt = walk.steps + 1;
    const Index stepEnd = std::min(limit, completeAt);  // the steps after which x, v must be completed
    const bool checked = rebuilt;  // this step's updateNeighbors was that rebuild
    rebuilt = false;
    if (walk.drifted && splitRuns.ready()) {
      const Index chunkEnd = pacer.nextCheck();  // (> walk.steps: the split run ends there)
      const QvWalk from = walk;
      const bool ran = splitRuns.run([&](SplitPart& part) {
        QvWalk w = from;
        for (bool check = !checked; w.steps < chunkEnd; check = true)
          if (step(part, w, w.steps + 1 < stepEnd, check) != QvEnd::Done || !w.drifted) break;
        if (part.leader()) walk = w;
      });
      rebuilt = splitRuns.endedStale();
      if (ran && walk.steps > from.steps) {
        if (walk.last.bad > 0) undoAndFail(walk.drifted);
        continue;
      }
      if (rebuilt) continue;  // (the list went stale before the first step)
    }
    const bool next = fused && walk.steps + 1 < stepEnd;
    if (step(shared, walk, next, true) == QvEnd::Bad) undoAndFail(next);
    if (tolerance > 0) {
      res.residual = residualAfter(walk.last.maxF2);
      res.converged = res.residual <= tolerance;
    }
  }
  res.steps = walk.steps;
  if (tolerance <= 0 && res.steps > 0) res.residual = residualAfter(walk.last.maxF2);
  // the most held at once: the second buffer, and what the list builds and the split runs held
  res.scratchBytes = shared.bytes() + splitRuns.peakBytes();
  res.wallTime = std::chrono::duration<Real>(std::chrono::steady_clock::now() - t0).count();
  return res;
}

}  // namespace yadefiber
