// yade-fiber: basic numeric types shared by the whole core.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

namespace yadefiber {

using Real = double;
using Vec3 = Eigen::Vector3d;
using Mat3 = Eigen::Matrix3d;
using Index = std::int64_t;

/// Loops over fewer nodes than this run on one thread: below it the fork/join of a parallel
/// region costs more than it saves (and oversubscribed machines suffer most). Results do not
/// depend on it (see forces/ForcePass.cpp).
constexpr Index kParallelMinNodes = 2048;

/// From this many nodes on, the node arrays (72 B per node) are beyond a core's caches (1 MB of
/// L2 here): the force pass prefetches the Hertz partners, a list build fills its bins in
/// parallel, and quenched Verlet streams its drifts to the other position buffer. Below, each
/// costs more than it saves (forces/ForcePass.cpp, forces/HertzForces.hpp, NeighborList.cpp,
/// QuenchedVerletIntegrator.cpp).
constexpr Index kLargeNetworkNodes = Index(1) << 17;

/// The calling thread's number in its OpenMP team and the team's size (0 and 1 outside a
/// parallel region or without OpenMP).
struct TeamPlace {
  int thread, size;
};
TeamPlace teamPlace();

/// Whether a pass over n nodes started here runs on one thread: n below kParallelMinNodes,
/// or outside a parallel region with one OpenMP thread (inside one, no).
bool passOnOneThread(Index n);

/// Thrown when a relaxation or dynamics run becomes numerically unstable
/// (non-finite force or position, or a node jumping more than D/2 in one step).
/// Translated to yadefiber.InstabilityError in Python.
class InstabilityError : public std::runtime_error {
 public:
  InstabilityError(const std::string& what, Index step, Index node)
      : std::runtime_error(what), step_(step), node_(node) {}
  Index step() const { return step_; }
  Index node() const { return node_; }

 private:
  Index step_;
  Index node_;
};

/// Throw std::invalid_argument (Python ValueError) naming the parameter, its value and
/// what is allowed.
[[noreturn]] void throwBadParameter(const std::string& name, const std::string& value,
                                    const std::string& allowed);
std::string formatReal(Real v);

/// Validation helpers: each throws through throwBadParameter with a clear message.
void requirePositive(const std::string& name, Real v);        // finite and > 0
void requireNonNegative(const std::string& name, Real v);     // finite and >= 0
void requireFinite(const std::string& name, const Vec3& v);
void requireFinite(const std::string& name, const Mat3& m);

}  // namespace yadefiber
