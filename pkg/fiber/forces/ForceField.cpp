// yade-fiber: the force engine. Loops over the topology (bonds, triples) and the neighbour
// list and accumulates the force laws of ForceLaws.hpp.
//
// Forces (every step) are computed over fixed blocks of kBlock consecutive nodes, in
// structure-of-arrays passes the compiler vectorizes: bond vectors and stretch forces for
// all bonds touching the block, bending forces for all triples touching it, then a gather
// that sums for each node the contributions of its two bonds and three triples in a fixed
// order, then the Hertz pairs of the full neighbour list (node i adds only to its own force).
// A block writes only its own nodes and recomputes the few bonds and triples it shares with
// its neighbours, and the block boundaries do not depend on the thread count: the forces are
// bitwise identical for any thread count and schedule. A pass on one thread may take a half
// list instead (each pair once, its force given to both nodes in the full list's order; see
// hertzForces and HalfListSums): the same bits.
//
// Energies and the virial (asked for rarely: energy(), stress(), pressure()) are summed in a
// separate pass per fiber with the scalar laws, then over fibers in fiber order: also
// independent of the thread count.
//
// Virial W = sum_k x_k (x) F_k written in translation-invariant form:
//   bond (i, j=i+1), d = x_j - x_i:          d (x) F_j
//   triple (i-1, i, i+1), a, b from x_i:     a (x) F_{i-1} + b (x) F_{i+1}
//   pair (i, j), d = minImage(x_j - x_i):    d (x) F_j   (counted once, for i < j)
// so that P = tr(W)/(3V) = -dE/dV for an affine deformation of all nodes.
#include "core/FiberNetwork.hpp"
#include "forces/ForceLaws.hpp"
#include "forces/CrossLinkForces.hpp"  // (cross-link forces, energies, virial)

#include <algorithm>
#include <stdexcept>

#if defined(__AVX512F__) && defined(__AVX512VL__)
#include <immintrin.h>
// the Hertz pass's AVX-512 forms (without: portable loops, the same forces)
#define YADEFIBER_FF_AVX512 1
#endif

namespace yadefiber {

namespace {

/// Minimum image of a pair vector: inlined for an orthorhombic cell (the common case), the
/// cell's general form otherwise.
template <bool Ortho>
struct MinImage {
  const PeriodicCell& cell;
  Vec3 L, invL;
  explicit MinImage(const PeriodicCell& c) : cell(c), L(c.hSize().diagonal()), invL(L.cwiseInverse()) {}
  Vec3 operator()(const Vec3& d) const {
    if constexpr (Ortho) {
      return Vec3(d[0] - L[0] * std::nearbyint(d[0] * invL[0]), d[1] - L[1] * std::nearbyint(d[1] * invL[1]),
                  d[2] - L[2] * std::nearbyint(d[2] * invL[2]));
    } else {
      return cell.minImage(d);
    }
  }
};

/// Nodes per block of the force pass. The block's scratch (24 arrays of about kBlock doubles,
/// 25 KB) lives on the stack of the thread and stays in L1. The per-block costs (loop
/// prologues and epilogues, scheduling) are about 500 instructions: 64 nodes per block cost
/// 5 % more instructions per node, 256 save 2.5 % but no longer fit a 32 KB L1. On this
/// machine's 48 KB L1 (session 18; quenched Verlet, 2000 steps after FIRE's first 200,
/// alternated, the same checksums) 256 took from 1 % more to 4 % less time at one thread on
/// the benchmark networks (alpha = 50, rho_c 6.55, 6.63 / 6.58, 6.71 ns per node-step; 2 rho_c
/// 8.11, 8.27 / 7.94, 7.92), within the noise at two threads and at 1e6 nodes: kept at 128.
constexpr Index kBlock = kForceBlock;

/// Scratch of one block of nodes lo .. hi-1 (hi - lo <= kBlock), structure of arrays.
/// Bond slot k holds bond j = lo - 2 + k (nodes j, j+1), k = 0 .. kBlock + 2; triple slot k
/// holds the triple centred at c = lo - 1 + k, k = 0 .. kBlock + 1, whose bonds are the slots
/// k and k + 1. Node lo + k then sums bond slots k + 1, k + 2 and triple slots k .. k + 2.
struct BlockScratch {
  static constexpr Index kBonds = kBlock + 3, kTriples = kBlock + 2;
  // positions of the nodes lo - 2 .. hi + 1 (node slot k: node lo - 2 + k)
  // (padded by 16: the Hertz pass loads windows of 16 slots from an owner's)
  alignas(64) Real xs[kBonds + 17], ys[kBonds + 17], zs[kBonds + 17];
  // bond vector p = x_{j+1} - x_j, 1/|p|^2, the stretch force on node j+1 (-s on node j)
  alignas(64) Real px[kBonds], py[kBonds], pz[kBonds], ir2[kBonds];
  alignas(64) Real sx[kBonds], sy[kBonds], sz[kBonds];
  // 1 where the bond slot joins two nodes of one fiber (links bit 2 of node j: it has a
  // successor), else 0; triple slot k is bent where both its bonds k, k+1 are. 64-bit, not
  // the network's bytes: mixed with doubles, bytes make the vectorizer unpack 32 lanes at once.
  alignas(64) std::int64_t bonded[kBonds];
  // the forces of the triple on its first (fa) and last (fb) node (-(fa + fb) on the middle
  // one); 1 where the triple is beyond the series (computed again with atan2), else 0
  alignas(64) Real slow[kTriples];
  alignas(64) Real fax[kTriples], fay[kTriples], faz[kTriples], fbx[kTriples], fby[kTriples], fbz[kTriples];
  // bonded force on node lo + k; then, the Hertz forces subtracted, its force (and at
  // f[3 k ..] for a sink)
  alignas(64) Real gx[kBlock], gy[kBlock], gz[kBlock];
  alignas(64) Real f[3 * kBlock];
};

/// K_B phi / |p x q| of a triple beyond the atan series, from y2 = |p x q|^2 > 0 and x = p.q
/// (both bonded passes take this for such triples).
inline Real bendBeyondSeries(Real KB, Real y2, Real x) { return KB * std::atan2(std::sqrt(y2), x) / std::sqrt(y2); }

#if defined(YADEFIBER_FF_AVX512)
/// The bond pass, the triple pass and the gather of bondedForces in one pass over the block,
/// eight slots at a time, from the positions s.xs, s.ys, s.zs and the flags s.bonded of the
/// slots (m nodes; bond slots [kb, ke) and triple slots [tb, te) exist): the same
/// operations and roundings, the same bits (the unit test compares the two with every kind of
/// slot: fiber ends, coincident nodes, triples beyond the series). The loops stored seven
/// arrays per bond and six per triple and read them back shifted by one and two slots (the
/// gather alone took about a tenth of a force evaluation at alpha = 20, rho_c/2); here a slot's
/// neighbours come from the next vector of bonds or triples by shifts across two registers
/// (valignq), bonds two vectors ahead of the gather, triples one.
/// The roundings are written out as the compiler had contracted the loops' expressions:
/// a b + c d as fma(a, b, c d) (the first product fused), a b - c d as fma(a, b, -(c d)),
/// x y + y y + z z as fma(z, z, fma(x, x, y y)); the loops are the build without AVX-512.
void fusedBondedPass(BlockScratch& s, Index m, Index kb, Index ke, Index tb, Index te, Real D, Real kS, Real kS2,
                     Real KB) {
  using V8 = __m512d;
  const V8 zero = _mm512_setzero_pd(), one = _mm512_set1_pd(1);
  // (masked forms of valignq: GCC 12 warns of the plain one's undefined source)
  auto shift1 = [](V8 a, V8 next) {
    return _mm512_castsi512_pd(_mm512_maskz_alignr_epi64(0xFF, _mm512_castpd_si512(next), _mm512_castpd_si512(a), 1));
  };
  auto shift2 = [](V8 a, V8 next) {
    return _mm512_castsi512_pd(_mm512_maskz_alignr_epi64(0xFF, _mm512_castpd_si512(next), _mm512_castpd_si512(a), 2));
  };
  auto sum3 = [](V8 ax, V8 bx, V8 ay, V8 by, V8 az, V8 bz) {
    return _mm512_fmadd_pd(az, bz, _mm512_fmadd_pd(ax, bx, _mm512_mul_pd(ay, by)));
  };
  auto cross = [](V8 a, V8 b, V8 c, V8 d) { return _mm512_fmsub_pd(a, b, _mm512_mul_pd(c, d)); };  // a b - c d
  // the slots k0 .. k0+7 of [b, e), as a lane mask
  auto within = [](Index k0, Index b, Index e) -> __mmask8 {
    const Index lo8 = std::clamp<Index>(b - k0, 0, 8), hi8 = std::clamp<Index>(e - k0, 0, 8);
    return static_cast<__mmask8>(((1u << hi8) - 1) & ~((1u << lo8) - 1));
  };
  struct Bonds {
    V8 px, py, pz, ir2, sx, sy, sz;
    __mmask8 bonded;
  };
  const V8 vD = _mm512_set1_pd(D), vkS = _mm512_set1_pd(kS), vkS2 = _mm512_set1_pd(kS2);
  auto bonds = [&](Index k0) {  // bond slots k0 .. k0+7 (law::stretch, as the bond loop)
    Bonds b;
    const __mmask8 in = within(k0, kb, ke);
    const V8 px = _mm512_maskz_sub_pd(in, _mm512_maskz_loadu_pd(in, s.xs + k0 + 1), _mm512_maskz_loadu_pd(in, s.xs + k0));
    const V8 py = _mm512_maskz_sub_pd(in, _mm512_maskz_loadu_pd(in, s.ys + k0 + 1), _mm512_maskz_loadu_pd(in, s.ys + k0));
    const V8 pz = _mm512_maskz_sub_pd(in, _mm512_maskz_loadu_pd(in, s.zs + k0 + 1), _mm512_maskz_loadu_pd(in, s.zs + k0));
    const V8 r2 = sum3(px, px, py, py, pz, pz);
    const V8 r = _mm512_maskz_sqrt_pd(0xFF, r2), ir2 = _mm512_div_pd(one, r2);
    const V8 g = _mm512_mul_pd(_mm512_mul_pd(vkS2, _mm512_sub_pd(vD, r)), _mm512_mul_pd(r, ir2));
    const __m512i flags = _mm512_maskz_loadu_epi64(in, s.bonded + k0);
    b.bonded = _mm512_mask_test_epi64_mask(in, flags, flags);
    const __mmask8 along = _mm512_mask_cmp_pd_mask(b.bonded, r, zero, _CMP_GT_OQ);
    b.px = px;
    b.py = py;
    b.pz = pz;
    b.ir2 = _mm512_maskz_mov_pd(in, ir2);
    b.sx = _mm512_mask_mul_pd(_mm512_maskz_mov_pd(b.bonded, vkS), along, g, px);
    b.sy = _mm512_maskz_mul_pd(along, g, py);
    b.sz = _mm512_maskz_mul_pd(along, g, pz);
    return b;
  };
  struct Triples {
    V8 fax, fay, faz, fbx, fby, fbz;
  };
  const V8 vKB = _mm512_set1_pd(KB), limit = _mm512_set1_pd(law::kAtanSeriesMaxT * law::kAtanSeriesMaxT);
  // triple slots k0 .. k0+7 from the bonds of the slots k0 .. k0+7 (a) and those after (next)
  auto triples = [&](Index k0, const Bonds& a, const Bonds& next) {
    const V8 ax = a.px, ay = a.py, az = a.pz;
    const V8 bx = shift1(a.px, next.px), by = shift1(a.py, next.py), bz = shift1(a.pz, next.pz);
    const V8 ir2b = shift1(a.ir2, next.ir2);
    const __mmask8 bondedB = static_cast<__mmask8>((a.bonded >> 1) | (next.bonded << 7));
    const V8 mx = cross(ay, bz, az, by), my = cross(az, bx, ax, bz), mz = cross(ax, by, ay, bx);
    const V8 y2 = sum3(mx, mx, my, my, mz, mz);
    const V8 xd = sum3(ax, bx, ay, by, az, bz);
    const V8 ix = _mm512_div_pd(one, xd), t2 = _mm512_mul_pd(y2, _mm512_mul_pd(ix, ix));
    const __mmask8 in = within(k0, tb, te);
    const __mmask8 bent = in & a.bonded & bondedB;
    const __mmask8 straight = _mm512_cmp_pd_mask(xd, zero, _CMP_GT_OQ) & _mm512_cmp_pd_mask(t2, limit, _CMP_LE_OQ);
    // law::atanSeriesTail, its steps in lanes
    V8 tail = _mm512_set1_pd(law::kAtanTail[0]);
    for (int k = 1; k < 9; ++k) tail = _mm512_fmadd_pd(tail, t2, _mm512_set1_pd(law::kAtanTail[k]));
    V8 c = _mm512_mul_pd(_mm512_mul_pd(vKB, _mm512_fmadd_pd(t2, tail, one)), ix);
    const __mmask8 slow = bent & ~straight;
    if (__builtin_expect(slow != 0, 0)) {  // beyond the series: atan2, lane by lane
      alignas(64) Real cl[8], yl[8], xl[8];
      _mm512_store_pd(cl, c);
      _mm512_store_pd(yl, y2);
      _mm512_store_pd(xl, xd);
      for (int l = 0; l < 8; ++l)
        if ((slow >> l) & 1) cl[l] = bendBeyondSeries(KB, yl[l], xl[l]);
      c = _mm512_load_pd(cl);
    }
    const __mmask8 use = _mm512_mask_cmp_pd_mask(bent, y2, zero, _CMP_GT_OQ);
    const V8 ga = _mm512_maskz_mul_pd(use, c, a.ir2), gb = _mm512_maskz_mul_pd(use, c, ir2b);
    Triples t;
    t.fax = _mm512_maskz_mul_pd(in, ga, cross(ay, mz, az, my));
    t.fay = _mm512_maskz_mul_pd(in, ga, cross(az, mx, ax, mz));
    t.faz = _mm512_maskz_mul_pd(in, ga, cross(ax, my, ay, mx));
    t.fbx = _mm512_maskz_mul_pd(in, gb, cross(by, mz, bz, my));
    t.fby = _mm512_maskz_mul_pd(in, gb, cross(bz, mx, bx, mz));
    t.fbz = _mm512_maskz_mul_pd(in, gb, cross(bx, my, by, mx));
    return t;
  };
  // node slot k + 2 (node lo + k) gets +s of bond k+1, -s of bond k+2, fb of triple k,
  // -(fa + fb) of triple k+1 and fa of triple k+2, in this order (the gather loop's)
  auto gather = [&](V8 s0, V8 s1, V8 fa0, V8 fa1, V8 fb0, V8 fb1) {
    const V8 fa1s = shift1(fa0, fa1);
    return _mm512_add_pd(
        _mm512_sub_pd(_mm512_add_pd(_mm512_sub_pd(shift1(s0, s1), shift2(s0, s1)), fb0), _mm512_add_pd(fa1s, shift1(fb0, fb1))),
        shift2(fa0, fa1));
  };
  Bonds b0 = bonds(0), b1 = bonds(8);
  Triples t0 = triples(0, b0, b1);
  for (Index k0 = 0; k0 < m; k0 += 8) {
    const Bonds b2 = bonds(k0 + 16);
    const Triples t1 = triples(k0 + 8, b1, b2);
    _mm512_store_pd(s.gx + k0, gather(b0.sx, b1.sx, t0.fax, t1.fax, t0.fbx, t1.fbx));
    _mm512_store_pd(s.gy + k0, gather(b0.sy, b1.sy, t0.fay, t1.fay, t0.fby, t1.fby));
    _mm512_store_pd(s.gz + k0, gather(b0.sz, b1.sz, t0.faz, t1.faz, t0.fbz, t1.fbz));
    b0 = b1;
    b1 = b2;
    t0 = t1;
  }
}
#endif

/// Bonded (stretch and bending) forces on the nodes lo .. hi-1 into s.gx, s.gy, s.gz.
void bondedForces(const FiberNetwork& net, const PositionView& view, Index lo, Index hi, BlockScratch& s) {
  const FiberParams& p = net.params();
  const Index n = net.numNodes();
  const Real* X = view.X;  // x_j = X[3 (j - base) .. 3 (j - base) + 2]
  const Index base = view.base;
  const std::uint8_t* links = net.links().data();
  const Real D = p.D, kS = p.KS / D, kS2 = p.KS / (D * D), KB = p.KB;

  // Bond slots [kb, ke) exist (0 <= j <= n-2); the others get zero vectors and forces, so
  // that the gather needs no case for the ends of the node range.
  const Index kb = std::max<Index>(lo - 2, 0) - (lo - 2);
  const Index ke = std::min<Index>(hi, n - 2) + 1 - (lo - 2);
  auto clearBond = [&s](Index k) {
    s.px[k] = s.py[k] = s.pz[k] = s.ir2[k] = s.sx[k] = s.sy[k] = s.sz[k] = 0;
    s.bonded[k] = 0;
  };
  for (Index k = 0; k < kb; ++k) clearBond(k);
  for (Index k = ke; k < BlockScratch::kBonds; ++k) clearBond(k);
  for (Index k = kb; k < ke; ++k) s.bonded[k] = (links[lo - 2 + k] >> 1) & 1;

  // Stretch, E = K_S/2 (1 - r/D)^2: F_{j+1} = K_S/D^2 (D - r) p/r, in one pass per slot: the
  // bond vector, its length, the force, and the masks as selects: a bond between the last node
  // of a fiber and the first of the next gets zero, coincident nodes (r = 0) are pushed along
  // +x as law::stretch does. (Selects between values computed in every slot: GCC does not
  // vectorize a value computed only under a condition, it will not speculate floating-point
  // operations under the default -ftrapping-math.)
#pragma omp simd
  for (Index k = kb; k <= ke; ++k) {
    const Index j = lo - 2 + k - base;
    s.xs[k] = X[3 * j];
    s.ys[k] = X[3 * j + 1];
    s.zs[k] = X[3 * j + 2];
  }
  // Triple slots [tb, te) lie in the node range (0 <= c <= n-1); the others get zero forces.
  const Index tb = std::max<Index>(lo - 1, 0) - (lo - 1);
  const Index te = std::min<Index>(hi, n - 1) + 1 - (lo - 1);
#if defined(YADEFIBER_FF_AVX512)
  if (net.fusedBondedPass()) {
    fusedBondedPass(s, hi - lo, kb, ke, tb, te, D, kS, kS2, KB);
    return;
  }
#endif
#pragma omp simd
  for (Index k = kb; k < ke; ++k) {
    const Real px = s.xs[k + 1] - s.xs[k], py = s.ys[k + 1] - s.ys[k], pz = s.zs[k + 1] - s.zs[k];
    const Real r2 = px * px + py * py + pz * pz;
    const Real r = std::sqrt(r2), ir2 = 1 / r2;  // 1/r = r/r^2: one division, not two
    const Real g = kS2 * (D - r) * (r * ir2);
    s.px[k] = px;
    s.py[k] = py;
    s.pz[k] = pz;
    s.ir2[k] = ir2;
    const bool bonded = s.bonded[k] != 0, along = bonded & (r > 0);
    s.sx[k] = along ? g * px : (bonded ? kS : 0);
    s.sy[k] = along ? g * py : 0;
    s.sz[k] = along ? g * pz : 0;
  }

  auto clearTriple = [&s](Index k) { s.fax[k] = s.fay[k] = s.faz[k] = s.fbx[k] = s.fby[k] = s.fbz[k] = 0; };
  for (Index k = 0; k < tb; ++k) clearTriple(k);
  for (Index k = te; k < BlockScratch::kTriples; ++k) clearTriple(k);

  // Bending, E = K_B/2 phi^2 with phi = pi - theta = atan2(|p x q|, p.q) for the bonds
  // p = x_c - x_{c-1}, q = x_{c+1} - x_c (law::bend with a = -p, b = q). The force needs
  // phi/|p x q| only. For the nearly straight triples (0 <= y <= x/8 with y = |p x q|,
  // x = p.q: nearly all of them in a network near equilibrium) law::atanSeries gives
  // phi = t + t^3 P(t^2), t = y/x, hence phi/y = (1 + t^2 P(t^2))/x with t^2 = y^2/x^2: one
  // division, no square root. With m = p x q (= -(a x b)): fa = c/|p|^2 p x m on node c-1 and
  // fb = c/|q|^2 q x m on node c+1 (c = K_B phi/|m|), i.e. law::bend's -K_B phi/|a| (n x a^)
  // and -K_B phi/|b| (b^ x n); zero for triples that are not bent (fiber ends) and those with
  // m = 0 (exactly straight or folded), as the law has it (|m| > 0 implies p, q != 0).
  // One pass computes every triple so; the triples beyond the series are counted and, only
  // in blocks that have any, computed again with the scalar atan2 (two passes with c stored
  // between them were 1.5-3 % slower per force evaluation at alpha = 20, rho_c/2 and 2 rho_c,
  // one thread pinned: 7.22 / 7.04 and 15.65 / 15.44 ns, the same forces).
  auto bendAt = [&s, KB](Index k, bool slow) {
    const Real ax = s.px[k], ay = s.py[k], az = s.pz[k];
    const Real bx = s.px[k + 1], by = s.py[k + 1], bz = s.pz[k + 1];
    const Real mx = ay * bz - az * by, my = az * bx - ax * bz, mz = ax * by - ay * bx;
    const Real y2 = mx * mx + my * my + mz * mz;
    const Real xd = ax * bx + ay * by + az * bz;
    const Real ix = 1 / xd, t2 = y2 * (ix * ix);
    const bool bent = (s.bonded[k] & s.bonded[k + 1]) != 0;
    const bool straight = (xd > 0) & (t2 <= law::kAtanSeriesMaxT * law::kAtanSeriesMaxT);
    const Real c = slow ? bendBeyondSeries(KB, y2, xd)
                        : KB * (1 + t2 * law::atanSeriesTail(t2)) * ix;
    const bool use = bent & (y2 > 0);
    const Real ga = use ? c * s.ir2[k] : 0, gb = use ? c * s.ir2[k + 1] : 0;
    s.fax[k] = ga * (ay * mz - az * my);
    s.fay[k] = ga * (az * mx - ax * mz);
    s.faz[k] = ga * (ax * my - ay * mx);
    s.fbx[k] = gb * (by * mz - bz * my);
    s.fby[k] = gb * (bz * mx - bx * mz);
    s.fbz[k] = gb * (bx * my - by * mx);
    const bool beyond = bent & !straight;
    s.slow[k] = beyond ? 1 : 0;
    return beyond;
  };
  Index nSlow = 0;
#pragma omp simd reduction(+ : nSlow)
  for (Index k = tb; k < te; ++k) nSlow += bendAt(k, false);
  if (nSlow > 0)
    for (Index k = tb; k < te; ++k)
      if (s.slow[k] != 0) bendAt(k, true);

  // Gather: node i = lo + k gets +s of bond i-1, -s of bond i, fb of triple i-1,
  // -(fa + fb) of triple i and fa of triple i+1, always added in this order.
  const Index m = hi - lo;
#pragma omp simd
  for (Index k = 0; k < m; ++k) {
    s.gx[k] = (((s.sx[k + 1] - s.sx[k + 2]) + s.fbx[k]) - (s.fax[k + 1] + s.fbx[k + 1])) + s.fax[k + 2];
    s.gy[k] = (((s.sy[k + 1] - s.sy[k + 2]) + s.fby[k]) - (s.fay[k + 1] + s.fby[k + 1])) + s.fay[k + 2];
    s.gz[k] = (((s.sz[k + 1] - s.sz[k + 2]) + s.fbz[k]) - (s.faz[k + 1] + s.fbz[k + 1])) + s.faz[k + 2];
  }
}

/// List entries per chunk of the Hertz pass: the chunk's scratch (15 arrays, 27 KB) stays in
/// cache beside the block's.
constexpr Index kPairChunk = 256;

/// Scratch of one chunk of consecutive list entries, structure of arrays: the pair vector
/// d = minImage(x_j - x_i), r^2 and the owner i (its place in the block) of every entry; then
/// the touching entries (r < D), packed: their owners and partners' places, d (overwritten by
/// the force on j), r^2 and the direction (+1 or -1) in which a coincident pair pushes; sel:
/// places, for packing without AVX-512.
struct PairScratch {
  alignas(64) Real dx[kPairChunk], dy[kPairChunk], dz[kPairChunk], r2[kPairChunk];
  alignas(64) std::int32_t owner[kPairChunk], tOwner[kPairChunk], sel[kPairChunk];
  alignas(64) std::uint32_t tPartner[kPairChunk];
  alignas(64) Real fx[kPairChunk], fy[kPairChunk], fz[kPairChunk], tr2[kPairChunk], tSign[kPairChunk];
  alignas(64) Real ox[kPairChunk], oy[kPairChunk], oz[kPairChunk];  // the owner's position
  alignas(64) std::uint32_t ownerPlace[kPairChunk];  // (HalfListSums::Dense) the owner's place in X
  std::uint64_t prefetchedTo = 0;  // large networks: the entries whose partners were prefetched end here
  Index touching = 0;              // the touching entries of the chunks so far
};

/// The direction (+1 or -1) in which the law pushes the partner of a coincident pair (r = 0),
/// from the places of partner and owner (places are in node order): opposite for the pair's
/// two entries, or both nodes would get the same push.
inline Real coincidentPush(std::uint32_t partner, std::uint32_t owner) { return partner < owner ? -1 : 1; }

/// Pass (b) of the Hertz pass: the chunk's touching entries e < ne (r2 < D2), in list order,
/// with AVX-512 packed into c.tOwner, c.tPartner, c.fx, c.fy, c.fz (d), c.tr2 and c.tSign (-1 where the
/// partner's place cp[e] lies below the owner's, ownerBase + c.owner[e]; places are in node
/// order; coincidentPush); returns their number. The law's pass then reads consecutive values:
/// it had gathered six values per touching entry through its place (one thread, alpha = 20 at
/// 2 rho_c, 27.05 / 24.16 and 28.26 / 25.47 ns per node-evaluation, the same forces). Without
/// a branch: whether a listed pair touches is a coin toss near the transition. With AVX-512,
/// eight entries at a time by compresses under the comparison mask (the scalar loop, whose
/// write index advances by r2 < D2, had taken about a ninth of a force evaluation there);
/// without, only their places, in c.sel, through which the law's pass then reads (packing in
/// the scalar loop made an AVX2 build about 15 % slower at alpha = 20, 2 rho_c). The same
/// selection (a NaN r2 touches in neither).
template <bool Partners>
inline Index compactTouching(PairScratch& c, Index ne, Real D2, const std::uint32_t* cp, std::uint32_t ownerBase) {
  Index m = 0, e = 0;
#if defined(YADEFIBER_FF_AVX512)
  const __m512d d2 = _mm512_set1_pd(D2), plus = _mm512_set1_pd(1), minus = _mm512_set1_pd(-1);
  const __m256i base = _mm256_set1_epi32(ownerBase);
  // (8 values stored from m: m <= e, so within the chunk; registers compressed, then stored
  //  whole: the compressing store to memory is microcoded on AMD Zen 4)
  auto pack = [&m](Real* to, __mmask8 touch, __m512d v) { _mm512_storeu_pd(to + m, _mm512_maskz_compress_pd(touch, v)); };
  for (; e + 8 <= ne; e += 8) {
    const __m512d r2 = _mm512_load_pd(c.r2 + e);
    const __mmask8 touch = _mm512_cmp_pd_mask(r2, d2, _CMP_LT_OQ);
    const __m256i owner = _mm256_load_si256(reinterpret_cast<const __m256i*>(c.owner + e));
    const __m256i place = _mm256_add_epi32(base, owner);
    const __m256i partner = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(cp + e));
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(c.tOwner + m), _mm256_maskz_compress_epi32(touch, owner));
    if constexpr (Partners)
      _mm256_storeu_si256(reinterpret_cast<__m256i*>(c.tPartner + m), _mm256_maskz_compress_epi32(touch, partner));
    pack(c.fx, touch, _mm512_load_pd(c.dx + e));
    pack(c.fy, touch, _mm512_load_pd(c.dy + e));
    pack(c.fz, touch, _mm512_load_pd(c.dz + e));
    pack(c.tr2, touch, r2);
    pack(c.tSign, touch, _mm512_mask_blend_pd(_mm256_cmp_epu32_mask(place, partner, _MM_CMPINT_NLE), plus, minus));
    m += __builtin_popcount(touch);
  }
#endif
  // the rest (all entries without AVX-512): their places in c.sel; with AVX-512 then their
  // values packed as above (without, the law's pass reads them through c.sel: a separate
  // packing pass made an AVX2 build about 6 % slower at alpha = 20, 2 rho_c)
  const Index m0 = m;
  for (; e < ne; ++e) {
    c.sel[m] = static_cast<std::int32_t>(e);
    m += c.r2[e] < D2;
  }
#if defined(YADEFIBER_FF_AVX512)
#pragma omp simd
  for (Index q = m0; q < m; ++q) {
    const Index k = c.sel[q];
    c.tOwner[q] = c.owner[k];
    if constexpr (Partners) c.tPartner[q] = cp[k];
    c.fx[q] = c.dx[k];
    c.fy[q] = c.dy[k];
    c.fz[q] = c.dz[k];
    c.tr2[q] = c.r2[k];
    c.tSign[q] = coincidentPush(cp[k], ownerBase + static_cast<std::uint32_t>(c.owner[k]));
  }
#else
  (void)cp;
  (void)ownerBase;
  (void)m0;
#endif
  return m;
}

/// The owners' positions of the chunk's entries e < ne into c.ox, c.oy, c.oz, from the
/// block's (s.xs, ys, zs: the same values as the network's). With AVX-512, eight entries at a
/// time: their owners mostly lie within 16 consecutive nodes (entries come in owner order,
/// several per node in dense networks), whose positions are two loads per coordinate and
/// one permute; else a gather. One thread pinned, force evaluations on a fixed state,
/// gathers from the positions / this, ns per node-evaluation: alpha = 20 at 2 rho_c 23.33 /
/// 20.83 and 18.31 / 16.76, at rho_c 14.19 / 13.03 and 11.01 / 10.43, at rho_c/2 10.30 / 9.79
/// and 7.93 / 7.73.
inline void ownerPositions(const BlockScratch& s, PairScratch& c, Index ne) {
  Index e = 0;
#if defined(YADEFIBER_FF_AVX512)
  for (; e + 8 <= ne; e += 8) {
    // (the masked forms of the conversion and the gathers: GCC 12 warns of the others'
    //  undefined sources)
    const __m512i o = _mm512_maskz_cvtepi32_epi64(0xFF, _mm256_load_si256(reinterpret_cast<const __m256i*>(c.owner + e)));
    const std::int32_t o0 = c.owner[e];
    if (c.owner[e + 7] - o0 < 16) {  // (owners ascend)
      const __m512i lane = _mm512_sub_epi64(o, _mm512_set1_epi64(o0));
      const Index w = o0 + 2;  // node slot of owner o0 (lanes beyond the block's nodes are not picked)
      auto pick = [&](const Real* x) { return _mm512_permutex2var_pd(_mm512_loadu_pd(x + w), lane, _mm512_loadu_pd(x + w + 8)); };
      _mm512_store_pd(c.ox + e, pick(s.xs));
      _mm512_store_pd(c.oy + e, pick(s.ys));
      _mm512_store_pd(c.oz + e, pick(s.zs));
    } else {
      _mm512_store_pd(c.ox + e, _mm512_mask_i64gather_pd(_mm512_setzero_pd(), 0xFF, o, s.xs + 2, 8));
      _mm512_store_pd(c.oy + e, _mm512_mask_i64gather_pd(_mm512_setzero_pd(), 0xFF, o, s.ys + 2, 8));
      _mm512_store_pd(c.oz + e, _mm512_mask_i64gather_pd(_mm512_setzero_pd(), 0xFF, o, s.zs + 2, 8));
    }
  }
#endif
#pragma omp simd
  for (Index k = e; k < ne; ++k) {
    c.ox[k] = s.xs[c.owner[k] + 2];
    c.oy[k] = s.ys[c.owner[k] + 2];
    c.oz[k] = s.zs[c.owner[k] + 2];
  }
}

/// The positions of the nodes at places cp[e] (X[3 cp[e]] ..), e < ne, into x, y, z: the
/// partners' of a chunk's entries, and with HalfListSums::Dense the owners'. With AVX-512,
/// eight entries at a time: each node's x, y, z by one masked load of four lanes (the mask
/// keeps the load within the array), and a transpose in registers, where the compiler's
/// gather had made 24 loads and as many inserts. One thread pinned, force evaluations on a
/// fixed state, before / after, ns per node-evaluation: alpha = 20 at 2 rho_c 17.52 / 16.49
/// and 17.76 / 17.49, at rho_c 10.82 / 10.50 and 10.61 / 10.34, at rho_c/2 7.95 / 7.66 and
/// 7.91 / 7.71; alpha = 50 at 2 rho_c 10.07 / 9.65 and 10.05 / 9.37.
inline void positionsAt(const Real* X, const std::uint32_t* cp, Real* x, Real* y, Real* z, Index ne) {
  Index e = 0;
#if defined(YADEFIBER_FF_AVX512)
  const __m512i lo4 = _mm512_setr_epi64(0, 4, 8, 12, 1, 5, 9, 13), z4 = _mm512_setr_epi64(2, 6, 10, 14, 3, 7, 11, 15);
  const __m512i first = _mm512_setr_epi64(0, 1, 2, 3, 8, 9, 10, 11), second = _mm512_setr_epi64(4, 5, 6, 7, 12, 13, 14, 15);
  for (; e + 8 <= ne; e += 8) {
    auto row = [&](int k) { return _mm256_maskz_loadu_pd(0x7, X + 3 * static_cast<std::int64_t>(cp[e + k])); };
    // (the masked inserts: GCC 12 warns of the plain one's undefined source)
    auto two = [&](int k) {
      return _mm512_maskz_insertf64x4(0xFF, _mm512_maskz_insertf64x4(0xFF, _mm512_setzero_pd(), row(k), 0), row(k + 1), 1);
    };
    const __m512d r01 = two(0), r23 = two(2), r45 = two(4), r67 = two(6);
    // lanes x0-3 y0-3 and x4-7 y4-7, then z0-3 and z4-7
    const __m512d a = _mm512_permutex2var_pd(r01, lo4, r23), b = _mm512_permutex2var_pd(r45, lo4, r67);
    const __m512d za = _mm512_permutex2var_pd(r01, z4, r23), zb = _mm512_permutex2var_pd(r45, z4, r67);
    _mm512_store_pd(x + e, _mm512_permutex2var_pd(a, first, b));
    _mm512_store_pd(y + e, _mm512_permutex2var_pd(a, second, b));
    _mm512_store_pd(z + e, _mm512_permutex2var_pd(za, first, zb));
  }
#endif
  for (; e < ne; ++e) {
    const Real* p = X + 3 * static_cast<std::int64_t>(cp[e]);
    x[e] = p[0];
    y[e] = p[1];
    z[e] = p[2];
  }
}

/// The block's forces s.g (nodes lo .. lo + m - 1) to out[3 k ..], three per node.
inline void storeBlockForces(const BlockScratch& s, Index m, Real* out) {
  for (Index k = 0; k < m; ++k) {
    out[3 * k] = s.gx[k];
    out[3 * k + 1] = s.gy[k];
    out[3 * k + 2] = s.gz[k];
  }
}

/// Owe node j (of a later block) the force f (OwedForces), after those found before.
inline void owe(OwedForces& o, Index j, Real fx, Real fy, Real fz) {
  std::vector<OwedForces::Entry>& v = o.toBlock[j / kBlock];
  OwedForces::Entry& e = v.emplace_back();  // (fields stored one by one: an entry built aside
  e.node = static_cast<std::uint32_t>(j);   //  and copied whole is read back as one wide load
  e.f[0] = fx;                              //  that waits for its narrow stores)
  e.f[1] = fy;
  e.f[2] = fz;
}

/// The forces owed to the nodes of block b (lo ..) added to their bonded forces s.g, in the
/// order they were found; the block's list emptied (its storage kept).
inline void settleOwed(OwedForces& o, Index b, Index lo, BlockScratch& s) {
  std::vector<OwedForces::Entry>& v = o.toBlock[b];
  for (const OwedForces::Entry& x : v) {
    const Index k = static_cast<Index>(x.node) - lo;
    s.gx[k] += x.f[0];
    s.gy[k] += x.f[1];
    s.gz[k] += x.f[2];
  }
  v.clear();
}

/// Forces on the nodes lo .. hi-1: their bonded force s.g minus the Hertz forces of every
/// listed (non-consecutive) pair of the full list, in list order, into s.g. The full list
/// lets each node write only its own force.
///
/// The block's entries are taken in chunks of consecutive entries (the owner of each from
/// the list: no loop per node, whose few and varying trips would be mispredicted), in four
/// passes: (a) the pair vectors and r^2 of all entries, vectorized (with AVX-512 the owners'
/// positions taken from the block's, ownerPositions, and the partners' loaded by
/// positionsAt; else gathered); (b) the touching entries (r < D) compacted without a
/// branch (whether a listed pair touches is a coin toss near the transition: a branch on it
/// would be mispredicted often), with AVX-512 packed; (c) the law for them, vectorized; (d) each
/// node subtracts its pairs' forces, in list order (so the forces do not depend on the
/// chunking; they agree with law::hertz to the last bits). With a half list (one thread, the
/// blocks in order) each pair's force goes to both nodes: with owed not null
/// (HalfListSums::PerBlock), the partner's owed to its block when that comes later; with G
/// not null (HalfListSums::Dense) to both nodes' forces there (node i at G[3 i ..], which holds
/// every node's bonded force before the first block), s.g then unused.
template <bool Ortho>
void hertzForces(FiberNetwork& net, const MinImage<Ortho>& minImage, const PositionView& view, Index lo, Index hi,
                 BlockScratch& s, PairScratch& c, OwedForces* owed, Real* G) {
  const std::uint64_t* nbOff = net.neighbors().offsets().data();
  const std::uint8_t* own = net.neighbors().owners().data();  // owner i = lo + (own - lo) mod 256
  const Real D = net.params().D, D2 = D * D, invD = 1 / D, coef = 1.25 * net.params().KI / D;
  const Real* X = view.X;  // node j at X[3 (j - base)], the partner of entry k at X[3 partners[k - firstEntry]]
  const Index base = view.base;
  const std::uint8_t lo8 = static_cast<std::uint8_t>(lo);
  static_assert(kBlock <= 256, "owners are found from their low 8 bits");
  // Networks of at least kLargeNetworkNodes prefetch the Hertz partners' positions. In smaller
  // ones the positions stay in cache and the prefetches only cost issue slots: one thread
  // pinned to one core, prefetching on / off, ns per node-step: 1e4 nodes 9.6 / 8.8-9.2,
  // alpha = 20 at 2 rho_c (8000 nodes) 34.8-35.5 / 32.0-33.2, 1e5 nodes 10.7-11.1 / 9.9-13.4,
  // 3e5 nodes 16.8-17.7 / 18.2-18.7 (and 1e6 nodes about 22 / 26-27).
  const bool prefetch = net.numNodes() >= kLargeNetworkNodes;
  const Real L0 = minImage.L[0], L1 = minImage.L[1], L2 = minImage.L[2];
  const Real iL0 = minImage.invL[0], iL1 = minImage.invL[1], iL2 = minImage.invL[2];
  for (std::uint64_t k0 = nbOff[lo], kEnd = nbOff[hi]; k0 < kEnd; k0 += kPairChunk) {
    const std::uint8_t* const co = own + k0;
    const std::uint32_t* const cp = view.partners + (k0 - view.firstEntry);  // partner's place in X
    const Index ne = static_cast<Index>(std::min<std::uint64_t>(kPairChunk, kEnd - k0));
    // partners are scattered over the node array (in large networks their loads set the
    // cost): those of the next chunk's entries (maybe the next blocks') are prefetched while
    // this one is computed, each entry's once (a block has fewer entries than a chunk: the
    // windows of consecutive blocks overlapped, and the partners of a block's entries were
    // prefetched about twice; 1e6 nodes in an increment, alternated, ns per node-step, one
    // thread 13.23 / 12.15, 13.14 / 11.40, 12.56 / 12.45, 13.31 / 11.99; two threads
    // 9.05 / 8.38, 8.97 / 7.95, 8.60 / 7.66, 8.15 / 7.11; 3e5 nodes 16.15 / 14.91, 16.63 / 15.78)
    if (prefetch) {
      const std::uint64_t n1 = std::min<std::uint64_t>(view.endEntry, k0 + 2 * kPairChunk);
      for (std::uint64_t k = std::max(c.prefetchedTo, k0 + kPairChunk); k < n1; ++k)
        __builtin_prefetch(X + 3 * static_cast<std::int64_t>(view.partners[k - view.firstEntry]));
      c.prefetchedTo = std::max(c.prefetchedTo, n1);
    }
    // (a)
#pragma omp simd
    for (Index e = 0; e < ne; ++e) c.owner[e] = static_cast<std::uint8_t>(co[e] - lo8);
    if constexpr (Ortho) {
      // the minimum image of x_j - x_i and its r^2 into entry e
      auto pairVector = [&c, L0, L1, L2, iL0, iL1, iL2](Index e, Real dx, Real dy, Real dz) {
        dx -= L0 * std::nearbyint(dx * iL0);
        dy -= L1 * std::nearbyint(dy * iL1);
        dz -= L2 * std::nearbyint(dz * iL2);
        c.dx[e] = dx;
        c.dy[e] = dy;
        c.dz[e] = dz;
        c.r2[e] = dx * dx + dy * dy + dz * dz;
      };
#if defined(YADEFIBER_FF_AVX512)
      if (G) {  // (no block positions: gathered from X, like the partners')
#pragma omp simd
        for (Index e = 0; e < ne; ++e) c.ownerPlace[e] = static_cast<std::uint32_t>(lo - base + c.owner[e]);
        positionsAt(X, c.ownerPlace, c.ox, c.oy, c.oz, ne);
      } else {
        ownerPositions(s, c, ne);
      }
      positionsAt(X, cp, c.dx, c.dy, c.dz, ne);
#pragma omp simd
      for (Index e = 0; e < ne; ++e) pairVector(e, c.dx[e] - c.ox[e], c.dy[e] - c.oy[e], c.dz[e] - c.oz[e]);
#else
      // (without AVX-512 the compiler's gathers, straight from the positions: the two passes
      //  above made an AVX2 build 11 % slower at alpha = 20, 2 rho_c)
#pragma omp simd
      for (Index e = 0; e < ne; ++e) {
        const std::int64_t i = lo - base + c.owner[e], j = cp[e];
        pairVector(e, X[3 * j] - X[3 * i], X[3 * j + 1] - X[3 * i + 1], X[3 * j + 2] - X[3 * i + 2]);
      }
#endif
    } else {
      for (Index e = 0; e < ne; ++e) {
        const Real* xi = X + 3 * (lo - base + c.owner[e]);
        const Real* xj = X + 3 * static_cast<std::int64_t>(cp[e]);
        const Vec3 d = minImage(Vec3(xj[0] - xi[0], xj[1] - xi[1], xj[2] - xi[2]));
        c.dx[e] = d[0];
        c.dy[e] = d[1];
        c.dz[e] = d[2];
        c.r2[e] = d.squaredNorm();
      }
    }
    // (b)
    const Index m = owed || G ? compactTouching<true>(c, ne, D2, cp, static_cast<std::uint32_t>(lo - base))
                              : compactTouching<false>(c, ne, D2, cp, static_cast<std::uint32_t>(lo - base));
    c.touching += m;
    // (c) F_j = (5/4) K_I/D (1 - r/D)^(3/2) d/r (law::hertz); coincident nodes (r = 0) are
    //     pushed along +x or -x (coincidentPush)
    auto law = [&c, invD, coef](Index q, Real r2, Real dx, Real dy, Real dz, Real sign) {
      const Real r = std::sqrt(r2), delta = 1 - r * invD;  // delta >= 0: r <= D
      const Real g = coef * delta * std::sqrt(delta);
      const bool apart = r > 0;
      const Real ir = apart ? 1 / r : 0;
      c.fx[q] = apart ? g * (dx * ir) : g * sign;
      c.fy[q] = g * (dy * ir);
      c.fz[q] = g * (dz * ir);
    };
#if defined(YADEFIBER_FF_AVX512)
#pragma omp simd
    for (Index q = 0; q < m; ++q) law(q, c.tr2[q], c.fx[q], c.fy[q], c.fz[q], c.tSign[q]);
    auto ownerOf = [&c](Index q) { return c.tOwner[q]; };  // of touching entry q
    auto partnerOf = [&c](Index q) { return c.tPartner[q]; };
#else
#pragma omp simd
    for (Index q = 0; q < m; ++q) {
      const Index e = c.sel[q];
      law(q, c.r2[e], c.dx[e], c.dy[e], c.dz[e], coincidentPush(cp[e], static_cast<std::uint32_t>(lo - base + c.owner[e])));
    }
    auto ownerOf = [&c](Index q) { return c.owner[c.sel[q]]; };
    auto partnerOf = [&c, cp](Index q) { return cp[c.sel[q]]; };
#endif
    // (d) in list order. With a half list the pair's force also goes to the partner j > i
    // (g_j - (-f) = g_j + f exactly: the full list's entry of j gives -f bitwise, since d and
    // the law are odd in d), at once when j is in the block, else owed to j's block. Every
    // node thus gets its pairs in the full list's order: the lower partners ascending (owed
    // ones from earlier blocks first), then its own entries.
    if (G) {  // (the full list's order as below; the partner j > i in any block, G[3 j] += f)
      for (Index q = 0; q < m; ++q) {
        Real* const gi = G + 3 * (lo + ownerOf(q));
        Real* const gj = G + 3 * (static_cast<Index>(partnerOf(q)) + base);
        gi[0] -= c.fx[q];
        gi[1] -= c.fy[q];
        gi[2] -= c.fz[q];
        gj[0] += c.fx[q];
        gj[1] += c.fy[q];
        gj[2] += c.fz[q];
      }
      continue;
    }
    for (Index q = 0; q < m; ++q) {
      const Index a = ownerOf(q);
      s.gx[a] -= c.fx[q];
      s.gy[a] -= c.fy[q];
      s.gz[a] -= c.fz[q];
      if (!owed) continue;
      const Index j = static_cast<Index>(partnerOf(q)) + base;
      if (j < hi) {
        s.gx[j - lo] += c.fx[q];
        s.gy[j - lo] += c.fy[q];
        s.gz[j - lo] += c.fz[q];
      } else {
        owe(*owed, j, c.fx[q], c.fy[q], c.fz[q]);
      }
    }
  }
}

/// Forces on the nodes of blocks b0 .. b1-1 (the calling thread's share), to the sink.
template <bool Ortho>
void forcesOnBlocks(FiberNetwork& net, Index b0, Index b1, const PositionView& view, const BlockSink& sink) {
  const MinImage<Ortho> minImage(net.cell());
  const Index n = net.numNodes();
  BlockScratch s;
  PairScratch c;
  // In networks of at least kLargeNetworkNodes the next block's positions and list entries
  // (partners, owner bytes) are prefetched before this block is computed. The hardware
  // prefetcher sees each array read in bursts of one block, a microsecond apart, and runs too
  // little ahead: one thread pinned, 1e6 nodes in a compression increment (alpha = 20,
  // rho_c/2), with / without, ns per node-step 12.85 / 15.09 (together with the velocity
  // prefetch of quenched Verlet's update, 12.32); at 1.4e5 and 3e5 nodes 10-14 % less. At 1e4
  // nodes (in L2) it cost 6 %.
  const bool large = n >= kLargeNetworkNodes;
  const std::uint64_t* nbOff = net.neighbors().offsets().data();
  const std::uint8_t* own = net.neighbors().owners().data();
  const bool crossLinked = !net.crossLinks.empty();  // cross-link: their forces after the Hertz pairs'
  // a half list: one pass over all blocks in order (a thread's share of a full list else)
  OwedForces* owed = nullptr;
  if (net.neighbors().half()) {
    const Index nBlocks = (n + kBlock - 1) / kBlock;
    if (b0 != 0 || b1 != nBlocks || view.base != 0)
      throw std::logic_error("force pass over a half neighbour list: not one pass over all blocks");
    OwedForces& o = net.owedForces();
    const HalfListSums how = net.halfListSums();
    const bool dense = how == HalfListSums::Dense ||
                       (how == HalfListSums::Auto &&
                        (o.touching < 0 ||
                         static_cast<Real>(o.touching) >= FiberNetwork::kDenseTouching * static_cast<Real>(n)));
    o.touching = -1;  // (unknown after a pass that threw)
    if (dense) {
      // the bonded forces of all nodes, then the blocks' Hertz forces added to them
      // (hertzForces), the block handed on as soon as its own pairs are in: every later pair
      // gives only to nodes beyond the block
      Real* const G = net.force.data()->data();
      for (Index b = b0; b < b1; ++b) {
        const Index lo = b * kBlock, hi = std::min(n, lo + kBlock);
        bondedForces(net, view, lo, hi, s);
        storeBlockForces(s, hi - lo, G + 3 * lo);
      }
      for (Index b = b0; b < b1; ++b) {
        const Index lo = b * kBlock, hi = std::min(n, lo + kBlock);
        hertzForces(net, minImage, view, lo, hi, s, c, nullptr, G);
        if (crossLinked) addCrossLinkForces(net, view, lo, hi, G + 3 * lo, G + 3 * lo + 1, G + 3 * lo + 2, 3);  // cross-link
        if (sink.fn) sink.fn(sink.ctx, lo, hi, G + 3 * lo);
      }
      o.touching = c.touching;
      return;
    }
    owed = &o;
    owed->toBlock.resize(nBlocks);
    for (auto& v : owed->toBlock) v.clear();  // (empty but after a pass that threw)
  }
  for (Index b = b0; b < b1; ++b) {
    const Index lo = b * kBlock, hi = std::min(n, lo + kBlock);
    if (large && b + 1 < b1) {
      const Index nhi = std::min(n, hi + kBlock);
      const Real* Xb = view.X + 3 * (hi - view.base);
      for (Index k = 0; k < 3 * (nhi - hi); k += 8) __builtin_prefetch(Xb + k);
      const std::uint64_t e0 = nbOff[hi], e1 = nbOff[nhi];
      for (std::uint64_t k = e0; k < e1; k += 16) __builtin_prefetch(view.partners + (k - view.firstEntry));
      for (std::uint64_t k = e0; k < e1; k += 64) __builtin_prefetch(own + k);
    }
    bondedForces(net, view, lo, hi, s);
    if (owed) settleOwed(*owed, b, lo, s);
    hertzForces(net, minImage, view, lo, hi, s, c, owed, nullptr);
    if (crossLinked) addCrossLinkForces(net, view, lo, hi, s.gx, s.gy, s.gz, 1);  // cross-link
    storeBlockForces(s, hi - lo, sink.fn ? s.f : net.force.data()->data() + 3 * lo);
    if (sink.fn) sink.fn(sink.ctx, lo, hi, s.f);
  }
  if (owed) owed->touching = c.touching;
}

/// Forces on all nodes, parallel over blocks: each thread takes a contiguous range of blocks,
/// the same at every step and the same as the integrators' static passes over the nodes, so
/// the positions it reads for the bonded terms and the forces it writes stay in its core's
/// cache (with a dynamic schedule half of them crossed over); with the fibers in spatial
/// order (FiberNetwork::sortFibers) about 78 % of the Hertz partners are its own too
/// (alpha = 20, two threads).
template <bool Ortho>
void evaluateForces(FiberNetwork& net) {
  const Index n = net.numNodes(), nBlocks = (n + kBlock - 1) / kBlock;
  const PositionView view{net.pos.data()->data(), 0, net.neighbors().neighbors().data(), 0,
                          net.neighbors().neighbors().size()};
#pragma omp parallel if (n >= kParallelMinNodes && !net.neighbors().half())
  {
    const auto [t, nt] = teamPlace();
    forcesOnBlocks<Ortho>(net, nBlocks * t / nt, nBlocks * (t + 1) / nt, view, BlockSink());
  }
}

/// Energies by term and the virial of each fiber f into acc[12 f .. 12 f + 11] (stretch,
/// bend, contact, W column-major), with the scalar laws of ForceLaws.hpp; forces untouched.
template <bool Ortho>
void evaluateEnergiesAndVirial(FiberNetwork& net, std::vector<Real>& acc) {
  const FiberParams& p = net.params();
  const MinImage<Ortho> minImage(net.cell());
  const std::vector<Index>& off = net.fiberOffsets();
  const auto& nbOff = net.neighbors().offsets();
  const auto& nb = net.neighbors().neighbors();
  const Vec3* x = net.pos.data();
  const Index nf = net.numFibers();
  const Real D = p.D, D2 = D * D, KS = p.KS, KB = p.KB, KI = p.KI;

#pragma omp parallel for schedule(dynamic, 4) if (net.numNodes() >= kParallelMinNodes)
  for (Index f = 0; f < nf; ++f) {
    const Index a = off[f], b = off[f + 1];
    Real eS = 0, eB = 0, eC = 0;
    Mat3 W = Mat3::Zero();
    // stretch: consecutive pairs
    for (Index i = a; i + 1 < b; ++i) {
      const Vec3 d = x[i + 1] - x[i];
      Vec3 fj;
      eS += law::stretch(d, D, KS, fj);
      W.noalias() += d * fj.transpose();
    }
    // bending: consecutive triples, angle at the middle node
    for (Index i = a + 1; i + 1 < b; ++i) {
      const Vec3 u = x[i - 1] - x[i], v = x[i + 1] - x[i];
      Vec3 fu, fv;
      eB += law::bend(u, v, KB, fu, fv);
      W.noalias() += u * fu.transpose() + v * fv.transpose();
    }
    // Hertz: every listed pair once (i < j)
    for (Index i = a; i < b; ++i) {
      for (std::uint64_t k = nbOff[i]; k < nbOff[i + 1]; ++k) {
        const Index j = nb[k];
        if (j < i) continue;
        const Vec3 d = minImage(x[j] - x[i]);
        const Real r2 = d.squaredNorm();
        if (r2 >= D2) continue;
        Vec3 fj;
        eC += law::hertz(d, r2, D, KI, fj);
        W.noalias() += d * fj.transpose();
      }
    }
    Real* s = &acc[12 * f];
    s[0] = eS;
    s[1] = eB;
    s[2] = eC;
    for (int k = 0; k < 9; ++k) s[3 + k] = W.data()[k];
  }
}

}  // namespace

void computeForcesOnBlocks(FiberNetwork& net, Index b0, Index b1, const PositionView& view, const BlockSink& sink) {
  if (net.cell().isOrthorhombic()) forcesOnBlocks<true>(net, b0, b1, view, sink);
  else forcesOnBlocks<false>(net, b0, b1, view, sink);
}

void FiberNetwork::computeForces(Energies* energies, Mat3* virial, std::vector<Energies>* perFiber) {
  updateNeighbors();
  const bool acc = energies || virial || perFiber;
  const bool ortho = cell_.isOrthorhombic();
  if (ortho) evaluateForces<true>(*this);
  else evaluateForces<false>(*this);
  applyConstraints();
  if (!acc) return;
  const Index nf = numFibers();
  scratch_.resize(12 * nf);
  if (ortho) evaluateEnergiesAndVirial<true>(*this, scratch_);
  else evaluateEnergiesAndVirial<false>(*this, scratch_);
  Energies e;
  Mat3 W = Mat3::Zero();
  if (perFiber) perFiber->resize(nf);
  for (Index f = 0; f < nf; ++f) {
    const Real* s = &scratch_[12 * f];
    e.stretch += s[0];
    e.bend += s[1];
    e.contact += s[2];
    for (int k = 0; k < 9; ++k) W.data()[k] += s[3 + k];
    if (perFiber) (*perFiber)[f] = Energies{s[0], s[1], s[2]};
  }
  if (!crossLinks.empty()) addCrossLinkEnergyAndVirial(*this, e.crosslink, W, perFiber);  // cross-link
  if (energies) *energies = e;
  if (virial) *virial = W;
}

}  // namespace yadefiber
