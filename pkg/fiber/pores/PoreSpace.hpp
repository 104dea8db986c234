// The pore space of a bead network in a cubic periodic cell, from CGAL's periodic 3D Delaunay
// triangulation of the bead centres.
#pragma once

#include <array>
#include <cstdint>
#include <vector>

namespace yadefiber {
namespace pores {

/// One tetrahedron of the periodic Delaunay triangulation of the bead centres: the sphere through
/// its four vertices holds no centre (the empty-sphere property), so the largest sphere about its
/// centre that misses every bead of diameter D has radius circumradius - D/2.
struct Tetrahedron {
  std::array<double, 3> circumcentre;  ///< wrapped into [0, L)^3
  double circumradius;
  double volume;
};

/// The triangulation of points (wrapped into the cube [0, L)^3 first) and queries on it.
class PoreSpace {
 public:
  /// points: bead centres (any coordinates; wrapped); edge: the cube's edge L (> 0).
  /// Throws std::invalid_argument for fewer than 1 point, a non-finite coordinate or edge <= 0.
  PoreSpace(const std::vector<std::array<double, 3>>& points, double edge);
  ~PoreSpace();
  PoreSpace(const PoreSpace&) = delete;
  PoreSpace& operator=(const PoreSpace&) = delete;

  /// Every tetrahedron of the periodic triangulation, each once.
  std::vector<Tetrahedron> tetrahedra() const;
  /// Distance from each query point to the nearest bead centre (minimum image).
  std::vector<double> nearestCentreDistance(const std::vector<std::array<double, 3>>& queries) const;
  /// Number of distinct centres in the triangulation (coincident points count once).
  std::int64_t numVertices() const;
  double edge() const { return edge_; }

 private:
  struct Impl;
  Impl* impl_;
  double edge_;
};

}  // namespace pores
}  // namespace yadefiber
