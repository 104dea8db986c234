// yade-fiber Python bindings: conversions between Python and Eigen / numpy.
//
// Inside a yade session YADE's minieigen module has registered Vector3/Matrix3 (Eigen
// double types) in the shared Boost.Python registry: we then take and return YADE's own
// Vector3/Matrix3. In a plain python3 without yade, sequences and numpy arrays are accepted
// and numpy arrays returned. Nothing is registered for to-Python, so importing yade after
// yadefiber never conflicts.
#pragma once

#include "core/Types.hpp"

#include <boost/python.hpp>
#include <boost/python/numpy.hpp>
#include <boost/python/raw_function.hpp>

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

/// The Python type name of o (e.g. 'str', 'numpy.float64').
std::string pyTypeName(bp::object o);
/// Raise TypeError naming the parameter, the type received and what is allowed.
[[noreturn]] void throwBadType(const std::string& name, bp::object o, const std::string& allowed);
/// A real number from Python (int, float, numpy scalar; not str or bool), else TypeError
/// naming the parameter.
double realFrom(const std::string& name, bp::object o);
/// An integer from Python (int or numpy integer, through operator.index; not bool or float),
/// else ValueError naming the parameter, its value and `allowed`.
Index indexFrom(const std::string& name, bp::object o, const std::string& allowed);
/// True or False (Python or numpy bool), else TypeError naming the parameter.
bool boolFrom(const std::string& name, bp::object o);
/// A str, else TypeError naming the parameter.
std::string strFrom(const std::string& name, bp::object o, const std::string& allowed);

/// The arguments of a call bound with boost::python::raw_function, (args, kwargs), taken by the
/// names and defaults of a signature, so that an unknown keyword, a missing argument or too
/// many of them raise a TypeError naming it and the signature (where Boost.Python's own
/// overload resolution says only that the "Python argument types did not match"). The values
/// are then converted by the helpers above, which name the parameter.
class CallArgs {
 public:
  struct Param {
    Param(const char* n) : name(n), required(true) {}  // NOLINT: a required parameter by its name
    Param(const char* n, bp::object d) : name(n), deflt(d), required(false) {}
    const char* name;
    bp::object deflt;
    bool required;
  };
  /// func: the name in messages; args: positional arguments, of which the first `skip` (self) are not the signature's.
  CallArgs(const std::string& func, std::vector<Param> sig, bp::tuple args, bp::dict kw, int skip = 0);
  /// The value of parameter `name` (given or default).
  bp::object operator[](const char* name) const;
  /// "func(a, b, c=1, ...)".
  std::string signature() const;

 private:
  std::string func_;
  std::vector<Param> sig_;
  std::vector<bp::object> values_;
};

}  // namespace py
}  // namespace yadefiber
