// yade-fiber: the bonded forces of one block of the force pass (stretch and bending), in
// structure-of-arrays loops the compiler vectorizes: the bond vectors and stretch forces of
// all bonds touching the block, the bending forces of all triples touching it, then a gather
// that sums for each node the contributions of its two bonds and three triples in a fixed
// order. The block recomputes the few bonds and triples it shares with its neighbours, so
// that it writes only its own nodes.
//
// These loops are the reference. With AVX-512 the three run as one pass in registers
// (forces/simd/BondedAvx512.hpp) that calls the same laws with a lane type and gives the
// same bits.
#include "forces/BlockPasses.hpp"
#include "forces/ForceLaws.hpp"
#include "forces/simd/Avx512.hpp"

#include <algorithm>

#if defined(YADEFIBER_FF_AVX512)
#include "forces/simd/BondedAvx512.hpp"
#endif

namespace yadefiber {

void bondedForces(const FiberNetwork& net, const PositionView& view, Index lo, Index hi, BlockScratch& s) {
  const FiberParams& p = net.params();
  const Index n = net.numNodes();
  const Real* X = view.X;  // x_j = X[3 (j - base) .. 3 (j - base) + 2]
  const Index base = view.base;
  const std::uint8_t* links = net.links().data();
  const law::Stretch stretch(p.D, p.KS);
  const law::Bend bend(p.KB);

  // Bond slots [kb, ke) exist (0 <= j <= n-2); the others get zero vectors and forces, so
  // that the gather needs no case for the ends of the node range. Triple slots [tb, te) lie
  // in the node range (0 <= c <= n-1); the others get zero forces.
  const Index kb = std::max<Index>(lo - 2, 0) - (lo - 2);
  const Index ke = std::min<Index>(hi, n - 2) + 1 - (lo - 2);
  const Index tb = std::max<Index>(lo - 1, 0) - (lo - 1);
  const Index te = std::min<Index>(hi, n - 1) + 1 - (lo - 1);
  for (Index k = kb; k < ke; ++k) s.bonded[k] = (links[lo - 2 + k] >> 1) & 1;
#pragma omp simd
  for (Index k = kb; k <= ke; ++k) {
    const Index j = lo - 2 + k - base;
    s.xs[k] = X[3 * j];
    s.ys[k] = X[3 * j + 1];
    s.zs[k] = X[3 * j + 2];
  }
#if defined(YADEFIBER_FF_AVX512)
  if (net.forcePassState().bondedPass == BondedPass::Auto) {
    simd::bondedForces(s, hi - lo, kb, ke, tb, te, stretch, bend);
    return;
  }
#endif
  auto clearBond = [&s](Index k) {
    s.px[k] = s.py[k] = s.pz[k] = s.ir2[k] = s.sx[k] = s.sy[k] = s.sz[k] = 0;
    s.bonded[k] = 0;
  };
  for (Index k = 0; k < kb; ++k) clearBond(k);
  for (Index k = ke; k < BlockScratch::kBonds; ++k) clearBond(k);

  // Stretch (law::Stretch), one pass per slot: the bond vector, the force, and the bond's
  // existence as a select (a bond between the last node of a fiber and the first of the next
  // gets zero). (Selects between values computed in every slot: GCC does not vectorize a
  // value computed only under a condition, it will not speculate floating-point operations
  // under the default -ftrapping-math.)
#pragma omp simd
  for (Index k = kb; k < ke; ++k) {
    const law::V3<Real> b{s.xs[k + 1] - s.xs[k], s.ys[k + 1] - s.ys[k], s.zs[k + 1] - s.zs[k]};
    const law::Stretch::Term<Real> t = stretch(b, law::dot(b, b), s.bonded[k] != 0);
    s.px[k] = b.x;
    s.py[k] = b.y;
    s.pz[k] = b.z;
    s.ir2[k] = t.ir2;
    s.sx[k] = t.fj.x;
    s.sy[k] = t.fj.y;
    s.sz[k] = t.fj.z;
  }

  auto clearTriple = [&s](Index k) { s.fax[k] = s.fay[k] = s.faz[k] = s.fbx[k] = s.fby[k] = s.fbz[k] = 0; };
  for (Index k = 0; k < tb; ++k) clearTriple(k);
  for (Index k = te; k < BlockScratch::kTriples; ++k) clearTriple(k);

  // Bending (law::Bend) of the triple of bond slots k, k+1, where both bonds exist. One pass
  // computes every triple with the atan series; the triples beyond it (rare near
  // equilibrium) are counted and, only in blocks that have any, computed again with atan2
  // (keeping the first pass free of a branch and of stored intermediates).
  // (always inlined: the first loop then vectorizes with beyondSeries false folded away)
  auto bendAt = [&s, &bend](Index k, bool beyondSeries) __attribute__((always_inline)) {
    const law::V3<Real> a{s.px[k], s.py[k], s.pz[k]}, b{s.px[k + 1], s.py[k + 1], s.pz[k + 1]};
    const law::Bend::Term<Real, bool> t =
        bend(a, b, law::Bend::geometry(a, b), s.ir2[k], s.ir2[k + 1], (s.bonded[k] & s.bonded[k + 1]) != 0, beyondSeries);
    s.fax[k] = t.fa.x;
    s.fay[k] = t.fa.y;
    s.faz[k] = t.fa.z;
    s.fbx[k] = t.fb.x;
    s.fby[k] = t.fb.y;
    s.fbz[k] = t.fb.z;
    s.slow[k] = t.beyond ? 1 : 0;
    return t.beyond;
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

}  // namespace yadefiber
