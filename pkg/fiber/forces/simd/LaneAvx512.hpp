// yade-fiber: simd::D8, eight doubles in one AVX-512 register, the lane type with which the laws
// of ForceLaws.hpp run eight terms at once (forces/simd/BondedAvx512.hpp), and simd::M8, its
// mask of eight bits.
//
// It provides what the laws use (ForceLaws.hpp lists it) and nothing more. Every operation is
// the scalar one lane by lane, rounded as IEEE rounds it: + - * / and sqrt (vaddpd, vsubpd,
// vmulpd, vdivpd, vsqrtpd), the comparisons ordered (false where a lane is NaN, as for Real),
// fmadd, fmsub and fnmadd fused (as law's are on every AVX-512 target: it defines
// FP_FAST_FMA). A law thus gives in each lane the bits it gives for Real on that lane's
// geometry. A Real mixed with a lane is broadcast.
#pragma once

#include "forces/simd/Avx512.hpp"

#if defined(YADEFIBER_FF_AVX512)

#include "core/Types.hpp"

#include <cmath>
#include <immintrin.h>

#if !(defined(__FMA__) || defined(FP_FAST_FMA))
#error "law::fmadd is not fused on this target, simd::fmadd would round differently"
#endif

// (always inlined: a lane operation out of line would pass its register through memory)
#define YADEFIBER_LANE inline __attribute__((always_inline))

namespace yadefiber {
namespace simd {

/// A mask of eight lanes: bit l for lane l.
struct M8 {
  __mmask8 bits;
};
YADEFIBER_LANE M8 operator&(M8 a, M8 b) { return {static_cast<__mmask8>(a.bits & b.bits)}; }
YADEFIBER_LANE M8 operator!(M8 a) { return {static_cast<__mmask8>(~a.bits)}; }

/// Eight doubles, lane l of v for slot l.
struct D8 {
  __m512d v;
  D8() = default;
  YADEFIBER_LANE explicit D8(__m512d x) : v(x) {}
  YADEFIBER_LANE explicit D8(Real x) : v(_mm512_set1_pd(x)) {}  ///< x in every lane
};

YADEFIBER_LANE D8 operator+(D8 a, D8 b) { return D8(_mm512_add_pd(a.v, b.v)); }
YADEFIBER_LANE D8 operator-(D8 a, D8 b) { return D8(_mm512_sub_pd(a.v, b.v)); }
YADEFIBER_LANE D8 operator*(D8 a, D8 b) { return D8(_mm512_mul_pd(a.v, b.v)); }
YADEFIBER_LANE D8 operator/(D8 a, D8 b) { return D8(_mm512_div_pd(a.v, b.v)); }
YADEFIBER_LANE D8 operator+(Real a, D8 b) { return D8(a) + b; }
YADEFIBER_LANE D8 operator-(Real a, D8 b) { return D8(a) - b; }
YADEFIBER_LANE D8 operator*(Real a, D8 b) { return D8(a) * b; }
YADEFIBER_LANE D8 operator/(Real a, D8 b) { return D8(a) / b; }
YADEFIBER_LANE D8 operator+(D8 a, Real b) { return a + D8(b); }
YADEFIBER_LANE D8 operator-(D8 a, Real b) { return a - D8(b); }
YADEFIBER_LANE D8 operator*(D8 a, Real b) { return a * D8(b); }
YADEFIBER_LANE D8 operator/(D8 a, Real b) { return a / D8(b); }
/// -a: the sign bit flipped, as for Real (GCC's negation of a vector, which it folds into
/// the fused operations).
YADEFIBER_LANE D8 operator-(D8 a) { return D8(-a.v); }

YADEFIBER_LANE M8 operator<(D8 a, D8 b) { return {_mm512_cmp_pd_mask(a.v, b.v, _CMP_LT_OQ)}; }
YADEFIBER_LANE M8 operator<=(D8 a, D8 b) { return {_mm512_cmp_pd_mask(a.v, b.v, _CMP_LE_OQ)}; }
YADEFIBER_LANE M8 operator>(D8 a, D8 b) { return {_mm512_cmp_pd_mask(a.v, b.v, _CMP_GT_OQ)}; }
YADEFIBER_LANE M8 operator>=(D8 a, D8 b) { return {_mm512_cmp_pd_mask(a.v, b.v, _CMP_GE_OQ)}; }
YADEFIBER_LANE M8 operator<(D8 a, Real b) { return a < D8(b); }
YADEFIBER_LANE M8 operator<=(D8 a, Real b) { return a <= D8(b); }
YADEFIBER_LANE M8 operator>(D8 a, Real b) { return a > D8(b); }
YADEFIBER_LANE M8 operator>=(D8 a, Real b) { return a >= D8(b); }

/// The lane functions of the laws (found by argument-dependent lookup), as law's for Real.
/// (fmsub and fnmadd: law's fmadd(a, b, -c) and fmadd(-a, b, c), a negation being exact)
YADEFIBER_LANE D8 fmadd(D8 a, D8 b, D8 c) { return D8(_mm512_fmadd_pd(a.v, b.v, c.v)); }
YADEFIBER_LANE D8 fmsub(D8 a, D8 b, D8 c) { return D8(_mm512_fmsub_pd(a.v, b.v, c.v)); }
YADEFIBER_LANE D8 fnmadd(D8 a, D8 b, D8 c) { return D8(_mm512_fnmadd_pd(a.v, b.v, c.v)); }
/// a in the lanes of m, b in the others.
YADEFIBER_LANE D8 select(M8 m, D8 a, D8 b) { return D8(_mm512_mask_blend_pd(m.bits, b.v, a.v)); }
/// (the masked form: GCC 12 warns of the plain one's undefined source)
YADEFIBER_LANE D8 sqrt(D8 a) { return D8(_mm512_maskz_sqrt_pd(0xFF, a.v)); }
/// std::atan2 lane by lane (libm has no vector form: a caller that needs speed takes the lanes
/// that need atan2 apart, as law::Bend's beyondSeries does).
inline D8 atan2(D8 y, D8 x) {
  alignas(64) Real a[8], b[8];
  _mm512_store_pd(a, y.v);
  _mm512_store_pd(b, x.v);
  for (int l = 0; l < 8; ++l) a[l] = std::atan2(a[l], b[l]);
  return D8(_mm512_load_pd(a));
}

/// The lanes of m from p[0 .. 7], +0 in the others (which are not read: p may end before).
YADEFIBER_LANE D8 loadIn(M8 m, const Real* p) { return D8(_mm512_maskz_loadu_pd(m.bits, p)); }
/// a to p[0 .. 7], p aligned to 64 bytes.
YADEFIBER_LANE void store(Real* p, D8 a) { _mm512_store_pd(p, a.v); }

}  // namespace simd
}  // namespace yadefiber

#endif
