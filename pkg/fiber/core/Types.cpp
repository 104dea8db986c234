#include "core/Types.hpp"

#include <cmath>
#include <sstream>

#ifdef _OPENMP
#include <omp.h>
#endif

namespace yadefiber {

TeamPlace teamPlace() {
#ifdef _OPENMP
  return TeamPlace{omp_get_thread_num(), omp_get_num_threads()};
#else
  return TeamPlace{0, 1};
#endif
}

bool passOnOneThread(Index n) {
  if (n < kParallelMinNodes) return true;
#ifdef _OPENMP
  return !omp_in_parallel() && omp_get_max_threads() == 1;
#else
  return true;
#endif
}

std::string formatReal(Real v) {
  // shortest of 15 or 17 significant digits that reads back as v (1.9, not 1.8999999999999999)
  for (int digits : {15, 17}) {
    std::ostringstream o;
    o.precision(digits);
    o << v;
    if (digits == 17 || std::stod(o.str()) == v || !std::isfinite(v)) return o.str();
  }
  return {};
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
