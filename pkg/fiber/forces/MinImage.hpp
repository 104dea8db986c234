// yade-fiber: the minimum image of a pair vector, as the force passes take it.
#pragma once

#include "core/PeriodicCell.hpp"

#include <cmath>

namespace yadefiber {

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

}  // namespace yadefiber
