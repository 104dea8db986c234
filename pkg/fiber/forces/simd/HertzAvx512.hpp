// yade-fiber: the AVX-512 forms of the Hertz pass's data movement (HertzForces.hpp), eight list
// entries at a time. Each does the whole groups of eight of a chunk's entries and returns where
// it stopped; the portable loop of HertzForces.hpp, which states what the function computes,
// does the rest (all entries without AVX-512). The same values either way.
#pragma once

#include "forces/BlockPasses.hpp"

#include <immintrin.h>

namespace yadefiber {
namespace simd {

/// compactTouching's groups of eight: the touching entries packed by compresses under the
/// comparison mask, from m on (m advanced); returns the first entry not done.
template <bool Partners>
inline Index packTouching(PairScratch& c, Index ne, Real D2, const std::uint32_t* cp, std::uint32_t ownerBase, Index& m) {
  Index e = 0;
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
  return e;
}

/// ownerPositions's groups of eight: their owners mostly lie within 16 consecutive nodes
/// (entries come in owner order, several per node in dense networks), whose positions are two
/// loads per coordinate and one permute; else a gather. Returns the first entry not done.
inline Index ownerPositions(const BlockScratch& s, PairScratch& c, Index ne) {
  Index e = 0;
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
  return e;
}

/// positionsAt's groups of eight: each node's x, y, z by one masked load of four lanes (the
/// mask keeps the load within the array), and a transpose in registers. Returns the first
/// entry not done.
inline Index positionsAt(const Real* X, const std::uint32_t* cp, Real* x, Real* y, Real* z, Index ne) {
  Index e = 0;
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
  return e;
}

}  // namespace simd
}  // namespace yadefiber
