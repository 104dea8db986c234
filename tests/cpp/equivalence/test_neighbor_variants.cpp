// Equivalence tests of the neighbour list's candidate scan: the AVX2 and AVX-512 forms
// (neighbors/simd/) against the portable reference (neighbors/CandidateScan.hpp), on random
// bins and partner lists of every length up to past the sorting networks' 32. Tier:
// equivalence (< 1 s).
#include "neighbors/CandidateScan.hpp"

#include <gtest/gtest.h>

#include <random>
#include <vector>

using namespace yadefiber;

namespace {

/// Random bin arrays of n candidates, padded as a build pads them.
struct Bins {
  std::vector<Real> x, y, z;
  std::vector<std::uint32_t> node;
  Bins(std::size_t n, std::mt19937_64& rng) {
    std::uniform_real_distribution<Real> u(-2, 2);
    for (std::size_t k = 0; k < n + scan::kBinPad; ++k) {
      x.push_back(u(rng));
      y.push_back(u(rng));
      z.push_back(u(rng));
      node.push_back(static_cast<std::uint32_t>(rng() % 5000));
    }
  }
  scan::BinArrays arrays() const { return {x.data(), y.data(), z.data(), node.data()}; }
};

template <class Scan>
std::vector<std::uint32_t> scanned(const Bins& b, std::uint32_t begin, std::uint32_t end, const Vec3& shift) {
  Scan s(1.3 * 1.3);
  s.setShift(shift);
  std::vector<std::uint32_t> out(end - begin + 16);
  const std::uint32_t* last = s.scan(b.arrays(), begin, end, out.data());
  out.resize(static_cast<std::size_t>(last - out.data()));
  return out;
}

template <class Finish>
std::vector<std::uint32_t> finished(std::vector<std::uint32_t> a, const scan::Excluded& ex, Finish finish) {
  const std::size_t k = a.size();
  a.resize(k + 16, 0xDEADBEEF);  // the slack the vector forms may read and write
  a.resize(finish(a.data(), k, ex));
  return a;
}

}  // namespace

TEST(CandidateScanVariants, EveryFormListsTheReferencesCandidatesInItsOrder) {
  std::mt19937_64 rng(7);
  const Bins b(400, rng);
  std::uniform_real_distribution<Real> u(-1, 1);
  Index compared = 0;
  for (int trial = 0; trial < 300; ++trial) {
    const std::uint32_t begin = static_cast<std::uint32_t>(rng() % 300), end = begin + static_cast<std::uint32_t>(rng() % 60);
    const Vec3 shift(u(rng), u(rng), u(rng));
    const auto ref = scanned<scan::portable::CandidateScan>(b, begin, end, shift);
#if defined(YADEFIBER_NL_AVX2)
    EXPECT_EQ(scanned<scan::avx2::CandidateScan>(b, begin, end, shift), ref) << begin << " " << end;
    ++compared;
#endif
#if defined(YADEFIBER_NL_AVX512)
    EXPECT_EQ(scanned<scan::avx512::CandidateScan>(b, begin, end, shift), ref) << begin << " " << end;
    ++compared;
#endif
  }
  if (compared == 0) GTEST_SKIP() << "built without AVX2 and AVX-512: the portable form only";
}

TEST(CandidateScanVariants, EveryFormDropsTheExcludedAndSortsAsTheReference) {
  std::mt19937_64 rng(11);
  Index compared = 0;
  for (std::size_t k = 0; k <= 40; ++k) {
    for (int trial = 0; trial < 40; ++trial) {
      std::vector<std::uint32_t> a(k);
      for (auto& j : a) j = static_cast<std::uint32_t>(rng() % 64);
      const std::uint32_t lo = static_cast<std::uint32_t>(rng() % 64), span = static_cast<std::uint32_t>(rng() % 3);
      const scan::Excluded ex{lo, span};
      const auto ref = finished(a, ex, scan::portable::finishPartners);
      ASSERT_TRUE(std::is_sorted(ref.begin(), ref.end()));
#if defined(YADEFIBER_NL_AVX2)
      EXPECT_EQ(finished(a, ex, scan::avx2::finishPartners), ref) << "k = " << k;
      ++compared;
#endif
#if defined(YADEFIBER_NL_AVX512)
      EXPECT_EQ(finished(a, ex, scan::avx512::finishPartners), ref) << "k = " << k;
      ++compared;
#endif
    }
  }
  if (compared == 0) GTEST_SKIP() << "built without AVX2 and AVX-512: the portable form only";
}
