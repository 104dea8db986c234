// yade-fiber: the AVX2 form of the neighbour list's candidate scan (neighbors/CandidateScan.hpp
// holds the portable reference and what the forms share; the same pairs in the same order).
#pragma once

#include "neighbors/CandidateScan.hpp"

#if defined(__AVX2__) && defined(__BMI2__) && defined(__POPCNT__)
#define YADEFIBER_NL_AVX2 1
#include <immintrin.h>

namespace yadefiber {
namespace scan {
namespace avx2 {

constexpr std::size_t kSlack = 8;

/// kCompress4.shuffle[m]: the byte shuffle moving the 32-bit lanes set in the 4-bit mask m
/// to the front, in order.
struct Compress4 {
  alignas(16) std::uint8_t shuffle[16][16];
};
constexpr Compress4 compress4() {
  Compress4 c{};
  for (int m = 0; m < 16; ++m) {
    int out = 0;
    for (int l = 0; l < 4; ++l)
      if (m & (1 << l)) {
        for (int b = 0; b < 4; ++b) c.shuffle[m][4 * out + b] = static_cast<std::uint8_t>(4 * l + b);
        ++out;
      }
    for (int b = 4 * out; b < 16; ++b) c.shuffle[m][b] = 0x80;
  }
  return c;
}
constexpr Compress4 kCompress4 = compress4();

/// Four candidates per step; the accepted indices are moved to the front by one byte shuffle
/// from a table.
class CandidateScan {
 public:
  explicit CandidateScan(Real rl2) : rl2_(_mm256_set1_pd(rl2)) {}
  void setShift(const Vec3& s) {
    tx_ = _mm256_set1_pd(s[0]);
    ty_ = _mm256_set1_pd(s[1]);
    tz_ = _mm256_set1_pd(s[2]);
  }
  std::uint32_t* scan(BinArrays a, std::uint32_t begin, std::uint32_t end, std::uint32_t* out) const {
    const Real *x = a.x, *y = a.y, *z = a.z;  // local copies: the stores through out may alias a
    const std::uint32_t* node = a.node;
    const __m256i last = _mm256_set1_epi64x(end);
    __m256i lane = _mm256_add_epi64(_mm256_set1_epi64x(begin), _mm256_setr_epi64x(0, 1, 2, 3));
    for (std::uint32_t k = begin; k < end; k += 4) {
      const __m256d dx = _mm256_add_pd(_mm256_loadu_pd(x + k), tx_);
      const __m256d dy = _mm256_add_pd(_mm256_loadu_pd(y + k), ty_);
      const __m256d dz = _mm256_add_pd(_mm256_loadu_pd(z + k), tz_);
      const __m256d d2 =
          _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dy, dy)), _mm256_mul_pd(dz, dz));
      const __m256d live = _mm256_castsi256_pd(_mm256_cmpgt_epi64(last, lane));
      const unsigned accept =
          static_cast<unsigned>(_mm256_movemask_pd(_mm256_and_pd(_mm256_cmp_pd(d2, rl2_, _CMP_LT_OQ), live)));
      const __m128i j = _mm_loadu_si128(reinterpret_cast<const __m128i*>(node + k));
      const __m128i pick = _mm_load_si128(reinterpret_cast<const __m128i*>(kCompress4.shuffle[accept]));
      _mm_storeu_si128(reinterpret_cast<__m128i*>(out), _mm_shuffle_epi8(j, pick));
      out += _mm_popcnt_u32(accept);
      lane = _mm256_add_epi64(lane, _mm256_set1_epi64x(4));
    }
    return out;
  }

 private:
  __m256d rl2_, tx_ = _mm256_setzero_pd(), ty_ = _mm256_setzero_pd(), tz_ = _mm256_setzero_pd();
};

/// Bitonic sort of up to four registers of eight lanes, in the form where every block is
/// sorted ascending: merging two sorted blocks of k/2 lanes into k first compares each lane
/// of the lower block with its mirror image in the upper one, then halves the distance
/// (k/4, ..., 1); in every compare-exchange the lower lane keeps the minimum. A register
/// past the last one in use would hold 2^32 - 1 only and would never change, so it is left
/// out: three registers cost three quarters of four. Stage (k, j) compares lanes j apart
/// (j = k/2: mirrored), within each register for j < 8 (lane l with l ^ x; blend immediate:
/// the lanes keeping the maximum), across registers r and r ^ across otherwise. The stages
/// are unrolled at compile time, so that the registers stay in registers.
struct SortStage8 {
  int across, x, keepMax;
  bool flip;
};
constexpr SortStage8 sortStage8(int k, int j) {
  const bool flip = j == k / 2;
  return {j >= 8 ? (flip ? k / 8 - 1 : j / 8) : 0, flip ? (k - 1) & 7 : j & 7,
          (j & 1 ? 0xAA : 0) | (j & 2 ? 0xCC : 0) | (j & 4 ? 0xF0 : 0), flip};
}
// sorting 8, 16 or 32 lanes takes the first 6, 10 or 15 stages
constexpr SortStage8 kSort32[15] = {sortStage8(2, 1),  sortStage8(4, 2),  sortStage8(4, 1),   sortStage8(8, 4),
                                    sortStage8(8, 2),  sortStage8(8, 1),  sortStage8(16, 8),  sortStage8(16, 4),
                                    sortStage8(16, 2), sortStage8(16, 1), sortStage8(32, 16), sortStage8(32, 8),
                                    sortStage8(32, 4), sortStage8(32, 2), sortStage8(32, 1)};

/// Lane l of the result is lane l ^ X of v.
template <int X>
inline __m256i lanesXor(__m256i v) {
  if constexpr (X == 1) return _mm256_shuffle_epi32(v, 0xB1);
  if constexpr (X == 2) return _mm256_shuffle_epi32(v, 0x4E);
  if constexpr (X == 3) return _mm256_shuffle_epi32(v, 0x1B);
  if constexpr (X == 4) return _mm256_permute2x128_si256(v, v, 1);
  if constexpr (X == 7)
    return _mm256_permute2x128_si256(_mm256_shuffle_epi32(v, 0x1B), _mm256_shuffle_epi32(v, 0x1B), 1);
}

template <int R, int St, int r>
inline void sortStep(__m256i (&v)[R]) {
  constexpr SortStage8 s = kSort32[St];
  if constexpr (s.across == 0) {
    const __m256i w = lanesXor<s.x>(v[r]);
    v[r] = _mm256_blend_epi32(_mm256_min_epu32(v[r], w), _mm256_max_epu32(v[r], w), s.keepMax);
  } else {
    constexpr int p = r ^ s.across;
    if constexpr (p > r && p < R) {
      const __m256i w = s.flip ? lanesXor<7>(v[p]) : v[p];
      const __m256i mx = _mm256_max_epu32(v[r], w);
      v[r] = _mm256_min_epu32(v[r], w);
      v[p] = s.flip ? lanesXor<7>(mx) : mx;
    }
  }
}
template <int R, int St, int... Rs>
inline void sortStage(__m256i (&v)[R], std::integer_sequence<int, Rs...>) {
  (sortStep<R, St, Rs>(v), ...);
}
template <int R, int... St>
inline void bitonicSort(__m256i (&v)[R], std::integer_sequence<int, St...>) {
  (sortStage<R, St>(v, std::make_integer_sequence<int, R>{}), ...);
}

/// R registers of eight: the whole registers are loaded and stored back (the lanes past k
/// read and write the slack).
template <int R>
inline std::size_t finishPartnersIn(std::uint32_t* a, std::size_t k, const Excluded& ex) {
  const __m256i lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7), lo = _mm256_set1_epi32(static_cast<int>(ex.lo)),
                span = _mm256_set1_epi32(static_cast<int>(ex.span)),
                lastLane = _mm256_set1_epi32(static_cast<int>(k) - 1);
  __m256i v[R];
  unsigned dropped = 0;
  for (int r = 0; r < R; ++r) {
    const __m256i x = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(a + 8 * r));
    const __m256i past = _mm256_cmpgt_epi32(_mm256_add_epi32(lane, _mm256_set1_epi32(8 * r)), lastLane);
    const __m256i rel = _mm256_sub_epi32(x, lo);
    const __m256i out = _mm256_andnot_si256(past, _mm256_cmpeq_epi32(_mm256_min_epu32(rel, span), rel));
    dropped += _mm_popcnt_u32(static_cast<unsigned>(_mm256_movemask_ps(_mm256_castsi256_ps(out))));
    v[r] = _mm256_or_si256(x, _mm256_or_si256(past, out));
  }
  constexpr int nStages = R == 1 ? 6 : (R == 2 ? 10 : 15);
  bitonicSort<R>(v, std::make_integer_sequence<int, nStages>{});
  for (int r = 0; r < R; ++r) _mm256_storeu_si256(reinterpret_cast<__m256i*>(a + 8 * r), v[r]);
  return k - dropped;
}
inline std::size_t finishPartners(std::uint32_t* a, std::size_t k, const Excluded& ex) {
  if (k <= 8) return finishPartnersIn<1>(a, k, ex);
  if (k <= 16) return finishPartnersIn<2>(a, k, ex);
  if (k <= 24) return finishPartnersIn<3>(a, k, ex);
  if (k <= 32) return finishPartnersIn<4>(a, k, ex);
  return finishLongPartners(a, k, ex);
}

}  // namespace avx2
}  // namespace scan
}  // namespace yadefiber
#endif
