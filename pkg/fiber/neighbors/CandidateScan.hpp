// yade-fiber: the candidate scan of a cell-list build of the neighbour list (NeighborList.cpp):
// the portable reference, and the types and helpers its SIMD forms share.
#pragma once

#include "core/Types.hpp"

#include <algorithm>
#include <cstddef>
#include <cstdint>

namespace yadefiber {
namespace scan {

/// Wrapped node positions in bin order as three arrays, and the node indices. The arrays are
/// padded with kBinPad entries, so that a vector load may run past the last range.
struct BinArrays {
  const Real *x, *y, *z;
  const std::uint32_t* node;
};
constexpr std::size_t kBinPad = 7;

/// The nodes never listed as partners of node i: i itself and its neighbours on its fiber,
/// the interval [lo, lo + span] (from i - 1 or i to i + 1 or i; in a half list from 0),
/// tested as one unsigned comparison j - lo <= span.
struct Excluded {
  std::uint32_t lo, span;
};

/// Drops the excluded nodes of a[0 .. k), keeping the order of the others; returns how many.
inline std::size_t dropExcluded(std::uint32_t* a, std::size_t k, const Excluded& ex) {
  return static_cast<std::size_t>(std::remove_if(a, a + k, [&](std::uint32_t j) { return j - ex.lo <= ex.span; }) - a);
}

/// finishPartners (below) of a list too long for the sorting networks: drop, then std::sort.
inline std::size_t finishLongPartners(std::uint32_t* a, std::size_t k, const Excluded& ex) {
  const std::size_t kept = dropExcluded(a, k, ex);
  std::sort(a, a + kept);
  return kept;
}

// A node's partners are listed in two steps, in one of three forms that list the same pairs:
// the portable reference below, and the AVX-512 and AVX2 forms of neighbors/simd/ (the build
// takes the widest its target has, scan::best):
//  - CandidateScan: setShift() gives the vector added to the candidates' positions (minus
//    the node's own); scan() appends the candidates of the range [begin, end) of the bin
//    arrays closer than rl, in the range's order, and returns the new end. The vector forms
//    test a register of candidates without a branch (the accept branch of the scalar loop
//    depends on the data and mispredicts often): one lane mask from d^2 < rl^2 and the range
//    end, the accepted indices moved to the front of a register and stored whole.
//  - finishPartners() drops the excluded nodes (the node itself is always among the scanned
//    ones) and sorts the rest in ascending order, so that the force sum does not depend on
//    the bin layout; it returns the number kept. The vector forms replace the excluded
//    entries by 2^32 - 1, which sorts last, and sort registers of 16 (AVX-512) or 8 (AVX2)
//    lanes by a bitonic network, up to 32 entries (std::sort beyond, rare): no branch per
//    entry, where an insertion sort mispredicts about once per entry.
// kSlack: entries past a node's candidates that the two steps may read and write.

/// The portable reference: one candidate at a time.
namespace portable {

constexpr std::size_t kSlack = 0;

class CandidateScan {
 public:
  explicit CandidateScan(Real rl2) : rl2_(rl2) {}
  void setShift(const Vec3& s) { t_ = s; }
  std::uint32_t* scan(BinArrays a, std::uint32_t begin, std::uint32_t end, std::uint32_t* out) const {
    for (std::uint32_t k = begin; k < end; ++k) {
      const Real dx = a.x[k] + t_[0], dy = a.y[k] + t_[1], dz = a.z[k] + t_[2];
      if (dx * dx + dy * dy + dz * dz < rl2_) *out++ = a.node[k];
    }
    return out;
  }

 private:
  Real rl2_;
  Vec3 t_ = Vec3::Zero();
};

/// Insertion sort for the usual handful, std::sort beyond.
inline std::size_t finishPartners(std::uint32_t* a, std::size_t k, const Excluded& ex) {
  if (k > 24) return finishLongPartners(a, k, ex);
  k = dropExcluded(a, k, ex);
  for (std::size_t p = 1; p < k; ++p) {
    const std::uint32_t v = a[p];
    std::size_t q = p;
    for (; q > 0 && a[q - 1] > v; --q) a[q] = a[q - 1];
    a[q] = v;
  }
  return k;
}

}  // namespace portable
}  // namespace scan
}  // namespace yadefiber

#include "neighbors/simd/CandidateScanAvx2.hpp"
#include "neighbors/simd/CandidateScanAvx512.hpp"

namespace yadefiber {
namespace scan {
// the widest form the build's target has
#if defined(YADEFIBER_NL_AVX512)
namespace best = avx512;
#elif defined(YADEFIBER_NL_AVX2)
namespace best = avx2;
#else
namespace best = portable;
#endif
}  // namespace scan
}  // namespace yadefiber
