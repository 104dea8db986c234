#include "core/PeriodicCell.hpp"

#include <sstream>

namespace yadefiber {

PeriodicCell::PeriodicCell() { setHSize(Mat3::Identity()); }

PeriodicCell::PeriodicCell(const Mat3& hSize) { setHSize(hSize); }

void PeriodicCell::setHSize(const Mat3& h) {
  requireFinite("hSize", h);
  const Real det = h.determinant();
  const Mat3 inv = h.inverse();
  if (!(det > 0 && std::isfinite(det) && inv.allFinite())) {
    std::ostringstream o;
    o << "[" << h.row(0) << "; " << h.row(1) << "; " << h.row(2) << "]";
    throwBadParameter("hSize", o.str(),
                      "the cell matrix must have a positive determinant (right-handed, "
                      "non-degenerate cell vectors as columns), a finite volume and a finite inverse");
  }
  h_ = h;
  hInv_ = inv;
  volume_ = det;
  ortho_ = (h(0, 1) == 0 && h(0, 2) == 0 && h(1, 0) == 0 && h(1, 2) == 0 && h(2, 0) == 0 &&
            h(2, 1) == 0);
  diag_ = h.diagonal();
  invDiag_ = diag_.cwiseInverse();
  for (int k = 0; k < 3; ++k) {
    const Vec3 a = h.col((k + 1) % 3), b = h.col((k + 2) % 3);
    widths_[k] = volume_ / a.cross(b).stableNorm();  // (stable: no overflow of the squares)
  }
}

Vec3 PeriodicCell::wrap(const Vec3& x) const {
  Vec3 s = hInv_ * x;
  for (int k = 0; k < 3; ++k) {
    s[k] -= std::floor(s[k]);
    if (s[k] >= 1) s[k] = 0;  // guard the rounding of -tiny - floor(-tiny) == 1
  }
  return h_ * s;
}

void PeriodicCell::requireCutoff(Real rc, const std::string& what) const {
  if (!(rc < 0.5 * minWidth())) {
    throwBadParameter("cell", "minimum perpendicular width " + formatReal(minWidth()),
                      "the cell is too small for the minimum-image convention: its width must "
                      "exceed twice the " + what + " (" + formatReal(rc) + ")");
  }
}

}  // namespace yadefiber
