#include "Types.hpp"

#include <cmath>
#include <sstream>

namespace yadefiber {

std::string formatReal(Real v) {
  std::ostringstream o;
  o.precision(17);
  o << v;
  return o.str();
}

void throwBadParameter(const std::string& name, const std::string& value,
                       const std::string& allowed) {
  throw std::invalid_argument("invalid " + name + " = " + value + ": " + allowed);
}

void requirePositive(const std::string& name, Real v) {
  if (!(std::isfinite(v) && v > 0)) throwBadParameter(name, formatReal(v), "must be finite and > 0");
}

void requireNonNegative(const std::string& name, Real v) {
  if (!(std::isfinite(v) && v >= 0)) throwBadParameter(name, formatReal(v), "must be finite and >= 0");
}

void requireFinite(const std::string& name, const Vec3& v) {
  if (!v.allFinite()) {
    std::ostringstream o;
    o << "(" << v.transpose() << ")";
    throwBadParameter(name, o.str(), "all components must be finite");
  }
}

void requireFinite(const std::string& name, const Mat3& m) {
  if (!m.allFinite()) {
    std::ostringstream o;
    o << m;
    throwBadParameter(name, o.str(), "all components must be finite");
  }
}

}  // namespace yadefiber
