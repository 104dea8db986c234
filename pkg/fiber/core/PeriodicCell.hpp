// yade-fiber: the periodic cell (YADE's Cell.hSize convention: columns are the cell vectors).
#pragma once

#include "core/Types.hpp"

#include <cmath>

namespace yadefiber {

/// A periodic parallelepiped spanned by the columns of hSize, with its origin at 0.
/// Orthorhombic cells (diagonal hSize) take a fast path in minImage().
class PeriodicCell {
 public:
  PeriodicCell();
  explicit PeriodicCell(const Mat3& hSize);

  /// Replace the cell matrix (validated: finite, positive and finite determinant, finite inverse).
  void setHSize(const Mat3& hSize);
  const Mat3& hSize() const { return h_; }
  const Mat3& invHSize() const { return hInv_; }
  bool isOrthorhombic() const { return ortho_; }
  Real volume() const { return volume_; }
  /// Lengths of the three cell vectors (the edge lengths for an orthorhombic cell).
  Vec3 size() const { return h_.colwise().stableNorm().transpose(); }
  /// Distances between opposite faces: V / |a_j x a_k|.
  const Vec3& perpendicularWidths() const { return widths_; }
  Real minWidth() const { return widths_.minCoeff(); }

  /// Fractional coordinates s = hSize^-1 x.
  Vec3 fractional(const Vec3& x) const { return hInv_ * x; }
  /// The periodic image of x inside the cell (fractional coordinates in [0, 1)).
  Vec3 wrap(const Vec3& x) const;

  /// Minimum image of a separation vector. Exact whenever the true minimum image is shorter
  /// than minWidth()/2, which requireCutoff() guarantees for all interacting pairs.
  Vec3 minImage(const Vec3& d) const {
    if (ortho_) {
      return Vec3(d[0] - diag_[0] * std::nearbyint(d[0] * invDiag_[0]),
                  d[1] - diag_[1] * std::nearbyint(d[1] * invDiag_[1]),
                  d[2] - diag_[2] * std::nearbyint(d[2] * invDiag_[2]));
    }
    Vec3 s = hInv_ * d;
    for (int k = 0; k < 3; ++k) s[k] -= std::nearbyint(s[k]);
    return h_ * s;
  }

  /// Throw std::invalid_argument unless the minimum-image convention holds for the
  /// cutoff rc, i.e. rc < minWidth()/2.
  void requireCutoff(Real rc, const std::string& what) const;

 private:
  Mat3 h_, hInv_;
  Vec3 diag_, invDiag_, widths_;
  Real volume_ = 0;
  bool ortho_ = true;
};

}  // namespace yadefiber
