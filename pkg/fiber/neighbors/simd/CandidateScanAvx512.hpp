// yade-fiber: the AVX-512 form of the neighbour list's candidate scan (neighbors/CandidateScan.hpp
// holds the portable reference and what the forms share; the same pairs in the same order).
#pragma once

#include "neighbors/CandidateScan.hpp"

#if defined(__AVX512F__) && defined(__AVX512VL__) && defined(__BMI2__)
#define YADEFIBER_NL_AVX512 1
#include <immintrin.h>

namespace yadefiber {
namespace scan {
namespace avx512 {

constexpr std::size_t kSlack = 8;

/// Eight candidates per step; the accepted indices are compressed in a register and stored
/// whole (the compressing store to memory is microcoded on AMD Zen 4).
class CandidateScan {
 public:
  explicit CandidateScan(Real rl2) : rl2_(_mm512_set1_pd(rl2)) {}
  void setShift(const Vec3& s) {
    tx_ = _mm512_set1_pd(s[0]);
    ty_ = _mm512_set1_pd(s[1]);
    tz_ = _mm512_set1_pd(s[2]);
  }
  std::uint32_t* scan(BinArrays a, std::uint32_t begin, std::uint32_t end, std::uint32_t* out) const {
    const Real *x = a.x, *y = a.y, *z = a.z;  // local copies: the stores through out may alias a
    const std::uint32_t* node = a.node;
    const __m512i last = _mm512_set1_epi64(end);
    __m512i lane = _mm512_add_epi64(_mm512_set1_epi64(begin), _mm512_setr_epi64(0, 1, 2, 3, 4, 5, 6, 7));
    for (std::uint32_t k = begin; k < end; k += 8) {
      const __m512d dx = _mm512_add_pd(_mm512_loadu_pd(x + k), tx_);
      const __m512d dy = _mm512_add_pd(_mm512_loadu_pd(y + k), ty_);
      const __m512d dz = _mm512_add_pd(_mm512_loadu_pd(z + k), tz_);
      const __m512d d2 =
          _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(dx, dx), _mm512_mul_pd(dy, dy)), _mm512_mul_pd(dz, dz));
      const __mmask8 accept = _mm512_mask_cmp_pd_mask(_mm512_cmplt_epu64_mask(lane, last), d2, rl2_, _CMP_LT_OQ);
      const __m256i j = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(node + k));
      _mm256_storeu_si256(reinterpret_cast<__m256i*>(out), _mm256_maskz_compress_epi32(accept, j));
      out += _mm_popcnt_u32(accept);
      lane = _mm512_add_epi64(lane, _mm512_set1_epi64(8));
    }
    return out;
  }

 private:
  __m512d rl2_, tx_ = _mm512_setzero_pd(), ty_ = _mm512_setzero_pd(), tz_ = _mm512_setzero_pd();
};

/// One compare-exchange stage (k, j) of the ascending bitonic sort of 16 lanes: lane l meets
/// lane l ^ j and keeps the larger value (bit l of keepMax) when it is the upper of its pair
/// in an ascending block of k lanes or the lower one in a descending block.
struct BitonicStage {
  alignas(64) std::uint32_t partner[16];
  std::uint16_t keepMax;
};
constexpr BitonicStage bitonicStage(int k, int j) {
  BitonicStage s{};
  for (int l = 0; l < 16; ++l) {
    s.partner[l] = static_cast<std::uint32_t>(l ^ j);
    if (((l & j) != 0) != ((l & k) != 0)) s.keepMax = static_cast<std::uint16_t>(s.keepMax | (1u << l));
  }
  return s;
}
// the last four stages alone merge a bitonic sequence of 16 into ascending order
constexpr BitonicStage kSort16[10] = {bitonicStage(2, 1),  bitonicStage(4, 2),  bitonicStage(4, 1),
                                      bitonicStage(8, 4),  bitonicStage(8, 2),  bitonicStage(8, 1),
                                      bitonicStage(16, 8), bitonicStage(16, 4), bitonicStage(16, 2),
                                      bitonicStage(16, 1)};

/// The stages that sort k <= 16 entries: 0, 1 (k = 2), 3 (up to 4), 6 (up to 8), 10.
constexpr int kStagesFor[17] = {0, 0, 1, 3, 3, 6, 6, 6, 6, 10, 10, 10, 10, 10, 10, 10, 10};

/// All 16 lanes: the masked forms of the intrinsics are used because GCC 12 warns about the
/// undefined source register of the unmasked ones.
constexpr __mmask16 kAll16 = 0xFFFF;

inline __m512i bitonic(__m512i v, const BitonicStage* first, const BitonicStage* last) {
  for (const BitonicStage* s = first; s != last; ++s) {
    const __m512i w = _mm512_maskz_permutexvar_epi32(kAll16, _mm512_load_si512(s->partner), v);
    v = _mm512_mask_max_epu32(_mm512_maskz_min_epu32(kAll16, v, w), s->keepMax, v, w);
  }
  return v;
}

/// Up to 16 entries in one register; up to 32 as two sorted halves, merged by a min/max
/// against the reversed upper half and a bitonic merge of each result.
inline std::size_t finishPartners(std::uint32_t* a, std::size_t k, const Excluded& ex) {
  const __m512i pad = _mm512_set1_epi32(-1), lo = _mm512_set1_epi32(static_cast<int>(ex.lo)),
                span = _mm512_set1_epi32(static_cast<int>(ex.span));
  // the first min(k, 16) entries from a + 16 h, the excluded ones and the rest replaced by pad
  auto load = [&](int h, unsigned& dropped) {
    const std::size_t r = k - std::min<std::size_t>(k, 16 * h);
    const __mmask16 m = static_cast<__mmask16>(_bzhi_u32(0xFFFF, static_cast<unsigned>(std::min<std::size_t>(r, 16))));
    const __m512i v = _mm512_mask_loadu_epi32(pad, m, a + 16 * h);
    const __mmask16 out = _mm512_mask_cmple_epu32_mask(m, _mm512_sub_epi32(v, lo), span);
    dropped += _mm_popcnt_u32(out);
    return _mm512_mask_mov_epi32(v, out, pad);
  };
  auto store = [&](int h, std::size_t kept, __m512i v) {
    const std::size_t r = kept - std::min<std::size_t>(kept, 16 * h);
    _mm512_mask_storeu_epi32(
        a + 16 * h, static_cast<__mmask16>(_bzhi_u32(0xFFFF, static_cast<unsigned>(std::min<std::size_t>(r, 16)))), v);
  };
  unsigned dropped = 0;
  if (k <= 16) {
    // entries in lanes 0 .. k-1, pads (the largest value) above: the stages of blocks up to
    // 2^m >= k lanes alone leave lanes 0 .. 2^m - 1 ascending (the blocks above hold only pads)
    const __m512i v = bitonic(load(0, dropped), kSort16, kSort16 + kStagesFor[k]);
    store(0, k - dropped, v);
  } else if (k <= 32) {
    const __m512i lower = bitonic(load(0, dropped), kSort16, kSort16 + 10);
    const __m512i upper = bitonic(load(1, dropped), kSort16, kSort16 + 10);
    const __m512i rev = _mm512_maskz_permutexvar_epi32(
        kAll16, _mm512_set_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15), upper);
    store(0, k - dropped, bitonic(_mm512_maskz_min_epu32(kAll16, lower, rev), kSort16 + 6, kSort16 + 10));
    store(1, k - dropped, bitonic(_mm512_maskz_max_epu32(kAll16, lower, rev), kSort16 + 6, kSort16 + 10));
  } else {
    return finishLongPartners(a, k, ex);
  }
  return k - dropped;
}

}  // namespace avx512
}  // namespace scan
}  // namespace yadefiber
#endif
