// yade-fiber: the bonded forces of a block with AVX-512: the bond loop, the triple loop and the
// gather of BondedForces.cpp in one pass over the block, eight slots at a time in registers.
// The laws are law::Stretch and law::Bend called with the lane type simd::D8; what is written
// here is data movement only: loads under the masks of the slot ranges, the neighbouring slots
// by shifts across two registers, the triples beyond the atan series by the scalar law, and
// the gather's sums in the loop's order. Each lane gets the operands the loops give that slot,
// hence the loops' bits (tests/cpp/equivalence/test_force_variants.cpp compares the two). The
// loops store seven arrays per bond and six per triple and read them back shifted by one and
// two slots; here a slot's neighbours come from the next vector of bonds (two vectors ahead of
// the gather) or triples (one ahead).
#pragma once

#include "forces/BlockPasses.hpp"
#include "forces/ForceLaws.hpp"
#include "forces/simd/LaneAvx512.hpp"

#include <algorithm>

namespace yadefiber {
namespace simd {

/// The slots k0 .. k0+7 that lie in [b, e).
YADEFIBER_LANE M8 slotsIn(Index k0, Index b, Index e) {
  const Index lo8 = std::clamp<Index>(b - k0, 0, 8), hi8 = std::clamp<Index>(e - k0, 0, 8);
  return {static_cast<__mmask8>(((1u << hi8) - 1) & ~((1u << lo8) - 1))};
}
/// The slots k0+1 .. k0+8 from a (k0 ..) and next (k0+8 ..): valignq.
/// (masked forms: GCC 12 warns of the plain one's undefined source)
YADEFIBER_LANE D8 shift1(D8 a, D8 next) {
  return D8(_mm512_castsi512_pd(_mm512_maskz_alignr_epi64(0xFF, _mm512_castpd_si512(next.v), _mm512_castpd_si512(a.v), 1)));
}
/// The slots k0+2 .. k0+9.
YADEFIBER_LANE D8 shift2(D8 a, D8 next) {
  return D8(_mm512_castsi512_pd(_mm512_maskz_alignr_epi64(0xFF, _mm512_castpd_si512(next.v), _mm512_castpd_si512(a.v), 2)));
}
YADEFIBER_LANE law::V3<D8> shift1(const law::V3<D8>& a, const law::V3<D8>& next) {
  return {shift1(a.x, next.x), shift1(a.y, next.y), shift1(a.z, next.z)};
}
/// a in the lanes of m, +0 in the others.
YADEFIBER_LANE law::V3<D8> zeroOutside(M8 m, const law::V3<D8>& a) {
  const D8 zero(0.0);
  return {select(m, a.x, zero), select(m, a.y, zero), select(m, a.z, zero)};
}

/// The bonded forces of the block's m nodes into s.gx, s.gy, s.gz, as bondedForces's loops
/// compute them, from the positions s.xs, s.ys, s.zs of the node slots and the flags s.bonded
/// of the bond slots [kb, ke) (those outside are not read); the triple slots are [tb, te).
/// The bond slots outside [kb, ke) and triple slots outside [tb, te) are +0 in every value, as
/// the loops clear them. (The laws by value: the stores to s could alias a law's parameters
/// through a reference, which would then be loaded again at every step.)
inline void bondedForces(BlockScratch& s, Index m, Index kb, Index ke, Index tb, Index te, const law::Stretch stretch,
                         const law::Bend bend) {
  static_assert(kBlock % 8 == 0, "the gather stores eight nodes at a time");
  using V = law::V3<D8>;
  struct Bonds {  // bond slots k0 .. k0+7: vector p, 1/|p|^2, stretch force s on the second node
    V p;
    D8 ir2;
    V s;
    M8 bonded;
  };
  auto bonds = [&](Index k0) __attribute__((always_inline)) {  // (law::Stretch as the bond loop)
    const M8 in = slotsIn(k0, kb, ke);
    const V p{loadIn(in, s.xs + k0 + 1) - loadIn(in, s.xs + k0), loadIn(in, s.ys + k0 + 1) - loadIn(in, s.ys + k0),
              loadIn(in, s.zs + k0 + 1) - loadIn(in, s.zs + k0)};
    const __m512i flags = _mm512_maskz_loadu_epi64(in.bits, s.bonded + k0);
    const M8 bonded{_mm512_mask_test_epi64_mask(in.bits, flags, flags)};
    const law::Stretch::Term<D8> t = stretch(p, law::dot(p, p), bonded);
    return Bonds{p, select(in, t.ir2, D8(0.0)), t.fj, bonded};
  };
  struct Triples {  // triple slots k0 .. k0+7: the forces on the first and last node
    V fa, fb;
  };
  // triple slots k0 .. k0+7 from the bond slots k0 .. k0+7 (a) and those after (next), as the
  // triple loop: law::Bend with the series in every lane, then the lanes beyond it again with
  // the scalar law and atan2 (rare near equilibrium)
  auto triples = [&](Index k0, const Bonds& a, const Bonds& next) __attribute__((always_inline)) {
    const V& p = a.p;
    const V q = shift1(a.p, next.p);
    const D8 ir2q = shift1(a.ir2, next.ir2);
    const M8 in = slotsIn(k0, tb, te);
    const M8 exists = in & a.bonded & M8{static_cast<__mmask8>((a.bonded.bits >> 1) | (next.bonded.bits << 7))};
    law::Bend::Term<D8, M8> t = bend(p, q, law::Bend::geometry(p, q), a.ir2, ir2q, exists, false);
    if (__builtin_expect(t.beyond.bits != 0, 0)) {
      alignas(64) Real pl[3][8], ql[3][8], ir2pl[8], ir2ql[8];
      store(pl[0], p.x);
      store(pl[1], p.y);
      store(pl[2], p.z);
      store(ql[0], q.x);
      store(ql[1], q.y);
      store(ql[2], q.z);
      store(ir2pl, a.ir2);
      store(ir2ql, ir2q);
      for (int l = 0; l < 8; ++l) {
        if (!((t.beyond.bits >> l) & 1)) continue;
        const law::V3<Real> p1{pl[0][l], pl[1][l], pl[2][l]}, q1{ql[0][l], ql[1][l], ql[2][l]};
        const law::Bend::Term<Real, bool> u = bend(p1, q1, law::Bend::geometry(p1, q1), ir2pl[l], ir2ql[l], true, true);
        const M8 at{static_cast<__mmask8>(1u << l)};
        t.fa = {select(at, D8(u.fa.x), t.fa.x), select(at, D8(u.fa.y), t.fa.y), select(at, D8(u.fa.z), t.fa.z)};
        t.fb = {select(at, D8(u.fb.x), t.fb.x), select(at, D8(u.fb.y), t.fb.y), select(at, D8(u.fb.z), t.fb.z)};
      }
    }
    return Triples{zeroOutside(in, t.fa), zeroOutside(in, t.fb)};
  };
  // node slot k + 2 (node lo + k) gets +s of bond k+1, -s of bond k+2, fb of triple k,
  // -(fa + fb) of triple k+1 and fa of triple k+2, in this order (the gather loop's)
  auto gather = [](D8 s0, D8 s1, D8 fa0, D8 fa1, D8 fb0, D8 fb1) __attribute__((always_inline)) {
    return (((shift1(s0, s1) - shift2(s0, s1)) + fb0) - (shift1(fa0, fa1) + shift1(fb0, fb1))) + shift2(fa0, fa1);
  };
  Bonds b0 = bonds(0), b1 = bonds(8);
  Triples t0 = triples(0, b0, b1);
  for (Index k0 = 0; k0 < m; k0 += 8) {
    const Bonds b2 = bonds(k0 + 16);
    const Triples t1 = triples(k0 + 8, b1, b2);
    // (eight nodes stored: the lanes beyond the block's m nodes fall within s.gx's kBlock,
    //  and nothing reads them)
    store(s.gx + k0, gather(b0.s.x, b1.s.x, t0.fa.x, t1.fa.x, t0.fb.x, t1.fb.x));
    store(s.gy + k0, gather(b0.s.y, b1.s.y, t0.fa.y, t1.fa.y, t0.fb.y, t1.fb.y));
    store(s.gz + k0, gather(b0.s.z, b1.s.z, t0.fa.z, t1.fa.z, t0.fb.z, t1.fb.z));
    b0 = b1;
    b1 = b2;
    t0 = t1;
  }
}

}  // namespace simd
}  // namespace yadefiber
