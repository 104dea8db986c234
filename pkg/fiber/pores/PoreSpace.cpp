#include "pores/PoreSpace.hpp"

#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/Periodic_3_Delaunay_triangulation_3.h>
#include <CGAL/Periodic_3_Delaunay_triangulation_traits_3.h>

#include <cmath>
#include <iterator>
#include <stdexcept>
#include <string>

namespace yadefiber {
namespace pores {

namespace {
using K = CGAL::Exact_predicates_inexact_constructions_kernel;
using Gt = CGAL::Periodic_3_Delaunay_triangulation_traits_3<K>;
using P3DT3 = CGAL::Periodic_3_Delaunay_triangulation_3<Gt>;
using Point = P3DT3::Point;

/// x wrapped into [0, L): floor-based, then guarded against x - L floor(x/L) rounding up to L.
double wrap(double x, double L) {
  double w = x - L * std::floor(x / L);
  if (w >= L) w -= L;
  if (w < 0) w = 0;
  return w;
}
}  // namespace

struct PoreSpace::Impl {
  explicit Impl(double L) : t(P3DT3::Iso_cuboid(0, 0, 0, L, L, L)) {}
  P3DT3 t;
};

PoreSpace::PoreSpace(const std::vector<std::array<double, 3>>& points, double edge) : impl_(nullptr), edge_(edge) {
  if (!(std::isfinite(edge) && edge > 0)) throw std::invalid_argument("cell edge must be finite and > 0");
  if (points.empty()) throw std::invalid_argument("the network has no node");
  std::vector<Point> wrapped;
  wrapped.reserve(points.size());
  for (std::size_t k = 0; k < points.size(); ++k) {
    const auto& p = points[k];
    if (!(std::isfinite(p[0]) && std::isfinite(p[1]) && std::isfinite(p[2])))
      throw std::invalid_argument("node " + std::to_string(k) + " has a non-finite position");
    wrapped.emplace_back(wrap(p[0], edge), wrap(p[1], edge), wrap(p[2], edge));
  }
  impl_ = new Impl(edge);
  // spatial sorting inside insert(range) makes the construction O(N log N) expected
  impl_->t.insert(wrapped.begin(), wrapped.end(), true);
}

PoreSpace::~PoreSpace() { delete impl_; }

std::int64_t PoreSpace::numVertices() const { return static_cast<std::int64_t>(impl_->t.number_of_vertices()); }

std::vector<Tetrahedron> PoreSpace::tetrahedra() const {
  const P3DT3& t = impl_->t;
  std::vector<Tetrahedron> out;
  for (auto it = t.periodic_tetrahedra_begin(P3DT3::UNIQUE); it != t.periodic_tetrahedra_end(P3DT3::UNIQUE); ++it) {
    const K::Tetrahedron_3 tet = t.construct_tetrahedron(*it);
    const K::Point_3 c = CGAL::circumcenter(tet[0], tet[1], tet[2], tet[3]);
    Tetrahedron r;
    r.circumcentre = {wrap(c.x(), edge_), wrap(c.y(), edge_), wrap(c.z(), edge_)};
    r.circumradius = std::sqrt(CGAL::squared_distance(c, tet[0]));
    r.volume = std::abs(tet.volume());
    out.push_back(r);
  }
  return out;
}

std::vector<double> PoreSpace::nearestCentreDistance(const std::vector<std::array<double, 3>>& queries) const {
  const P3DT3& t = impl_->t;
  const double L = edge_;
  std::vector<double> out;
  out.reserve(queries.size());
  // squared minimum-image distance in the cube
  auto dist2 = [L](const Point& p, const Point& c) {
    double d2 = 0;
    for (int a = 0; a < 3; ++a) {
      double d = std::abs(p[a] - c[a]);
      d = std::min(d, L - d);
      d2 += d * d;
    }
    return d2;
  };
  P3DT3::Cell_handle hint;
  std::vector<P3DT3::Vertex_handle> adjacent;
  for (const auto& q : queries) {
    const Point p(wrap(q[0], L), wrap(q[1], L), wrap(q[2], L));
    P3DT3::Vertex_handle v = t.nearest_vertex(p, hint);
    // CGAL's answer, then a greedy walk over Delaunay neighbours by the minimum-image distance:
    // a centre nearer to p than all its Delaunay neighbours is the nearest centre (the
    // Delaunay graph contains the nearest-neighbour graph), whatever covering the periodic
    // triangulation uses
    double best = dist2(p, v->point());
    for (bool moved = true; moved;) {
      moved = false;
      adjacent.clear();
      t.adjacent_vertices(v, std::back_inserter(adjacent));
      for (const auto& w : adjacent) {
        const double d = dist2(p, w->point());
        if (d < best) {
          best = d;
          v = w;
          moved = true;
        }
      }
    }
    hint = v->cell();  // nearby queries start from here
    out.push_back(std::sqrt(best));
  }
  return out;
}

}  // namespace pores
}  // namespace yadefiber
