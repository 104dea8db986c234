// yade-fiber Python bindings: conversions between Python and Eigen / numpy.
//
// Inside a yade session YADE's minieigen module has registered Vector3/Matrix3 (Eigen
// double types) in the shared Boost.Python registry: we then take and return YADE's own
// Vector3/Matrix3. In a plain python3 without yade, sequences and numpy arrays are accepted
// and numpy arrays returned. Nothing is registered for to-Python, so importing yade after
// yadefiber never conflicts.
#pragma once

#include "../../core/Types.hpp"

#include <boost/python.hpp>
#include <boost/python/numpy.hpp>

namespace yadefiber {
namespace py {

namespace bp = boost::python;
namespace np = boost::python::numpy;

/// Register from-Python converters for Vec3 and Mat3 (any sequence of 3 / 3x3 numbers).
void registerConverters();

bp::object toPython(const Vec3& v);
bp::object toPython(const Mat3& m);

/// (n, 3) float64 numpy array viewing `data` (no copy), kept alive by `owner`.
np::ndarray viewN3(Vec3* data, Index n, bp::object owner);
/// (n, 3) float64 numpy copy.
np::ndarray copyN3(const std::vector<Vec3>& data);
/// Copy an (n, 3) array-like of finite numbers into dst (size n), else ValueError naming `name`.
void assignN3(const std::string& name, bp::object src, std::vector<Vec3>& dst);
/// Convert an array-like of shape (n, 3) to a vector of Vec3 (any n), validated finite.
std::vector<Vec3> toVec3List(const std::string& name, bp::object src);

}  // namespace py
}  // namespace yadefiber
