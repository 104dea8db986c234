// yade-fiber: random networks of straight fibers (the reference's initial state).
#pragma once

#include "FiberNetwork.hpp"

#include <memory>

namespace yadefiber {

/// Cube edge for nFibers fibers of alpha nodes at relative density rho:
/// V = pi D^3 (3 alpha - 1)/12 * N_F / rho.
Real cubeEdgeForDensity(Index nFibers, Index alpha, Real density, Real D);

/// N_F straight fibers of alpha nodes spaced D, centres uniform in a cubic periodic cell
/// sized for the relative density, directions uniform on the unit sphere. Overlaps are
/// allowed (the first relaxation removes them). Reproducible: the same seed gives the same
/// network on every machine (64-bit Mersenne twister, doubles from its top 53 bits).
std::shared_ptr<FiberNetwork> randomNetwork(Index nFibers, Index alpha, Real density,
                                            std::uint64_t seed, const FiberParams& params);

}  // namespace yadefiber
