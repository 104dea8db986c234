// yade-fiber Python bindings: the pore space (module yadefiber._pores, used by yadefiber.pores).
#include "pores/PoreSpace.hpp"

#include <boost/python.hpp>
#include <boost/python/numpy.hpp>

#include <stdexcept>
#include <string>

namespace bp = boost::python;
namespace np = boost::python::numpy;
using yadefiber::pores::PoreSpace;

namespace {

/// An (N, 3) float64 array from any array-like, else ValueError naming the argument.
std::vector<std::array<double, 3>> pointsFrom(const char* name, bp::object o) {
  np::ndarray a = np::from_object(o, np::dtype::get_builtin<double>(), 2, 2, np::ndarray::C_CONTIGUOUS);
  if (a.shape(1) != 3) {
    PyErr_SetString(PyExc_ValueError, (std::string("invalid ") + name + ": must be an (N, 3) array").c_str());
    bp::throw_error_already_set();
  }
  const Py_intptr_t n = a.shape(0);
  const double* d = reinterpret_cast<const double*>(a.get_data());
  std::vector<std::array<double, 3>> out(static_cast<std::size_t>(n));
  for (Py_intptr_t i = 0; i < n; ++i) out[i] = {d[3 * i], d[3 * i + 1], d[3 * i + 2]};
  return out;
}

std::shared_ptr<PoreSpace> make(bp::object points, double edge) {
  try {
    return std::make_shared<PoreSpace>(pointsFrom("points", points), edge);
  } catch (const std::invalid_argument& e) {
    PyErr_SetString(PyExc_ValueError, e.what());
    bp::throw_error_already_set();
  }
  return nullptr;
}

/// (circumcentres (M, 3), circumradii (M,), volumes (M,)) of the tetrahedra.
bp::tuple tetrahedra(const PoreSpace& s) {
  const auto t = s.tetrahedra();
  const Py_intptr_t m = static_cast<Py_intptr_t>(t.size());
  np::ndarray c = np::empty(bp::make_tuple(m, 3), np::dtype::get_builtin<double>());
  np::ndarray r = np::empty(bp::make_tuple(m), np::dtype::get_builtin<double>());
  np::ndarray v = np::empty(bp::make_tuple(m), np::dtype::get_builtin<double>());
  double* cd = reinterpret_cast<double*>(c.get_data());
  double* rd = reinterpret_cast<double*>(r.get_data());
  double* vd = reinterpret_cast<double*>(v.get_data());
  for (Py_intptr_t k = 0; k < m; ++k) {
    for (int a = 0; a < 3; ++a) cd[3 * k + a] = t[k].circumcentre[a];
    rd[k] = t[k].circumradius;
    vd[k] = t[k].volume;
  }
  return bp::make_tuple(c, r, v);
}

np::ndarray nearest(const PoreSpace& s, bp::object queries) {
  const auto d = s.nearestCentreDistance(pointsFrom("queries", queries));
  np::ndarray out = np::empty(bp::make_tuple(static_cast<Py_intptr_t>(d.size())), np::dtype::get_builtin<double>());
  std::copy(d.begin(), d.end(), reinterpret_cast<double*>(out.get_data()));
  return out;
}

}  // namespace

BOOST_PYTHON_MODULE(_pores) {
  np::initialize();
  bp::class_<PoreSpace, std::shared_ptr<PoreSpace>, boost::noncopyable>(
      "PoreSpace",
      "CGAL's periodic 3D Delaunay triangulation of bead centres in the cube [0, edge)^3\n"
      "(points are wrapped into it). See yadefiber.pores for the pore-space measures.",
      bp::no_init)
      .def("__init__", bp::make_constructor(&make, bp::default_call_policies(), (bp::arg("points"), bp::arg("edge"))),
           "PoreSpace(points, edge): points an (N, 3) array, edge the cube's edge (> 0).")
      .def("tetrahedra", &tetrahedra,
           "tetrahedra() -> (circumcentres (M, 3), circumradii (M,), volumes (M,)), each periodic\n"
           "tetrahedron once; circumcentres wrapped into the cube.")
      .def("nearestCentreDistance", &nearest, (bp::arg("queries")),
           "nearestCentreDistance(queries) -> (Q,) distances from each query point to the nearest\n"
           "centre (minimum image).")
      .add_property("numVertices", &PoreSpace::numVertices, "Distinct centres in the triangulation.")
      .add_property("edge", &PoreSpace::edge, "The cube's edge.");
}
