// yade-fiber: random networks of straight fibers (the reference's initial state).
#pragma once

#include "core/FiberNetwork.hpp"

#include <memory>

namespace yadefiber {

/// Cube edge for nFibers fibers of alpha nodes at relative density rho:
/// V = pi D^3 (3 alpha - 1)/12 * N_F / rho.
Real cubeEdgeForDensity(Index nFibers, Index alpha, Real density, Real D);

/// N_F straight fibers of alpha nodes spaced D, centres uniform in a cubic periodic cell
/// sized for the relative density, directions uniform on the unit sphere. Reproducible: the
/// same seed gives the same network on every machine (64-bit Mersenne twister, doubles from
/// its top 53 bits). The fibers are numbered in spatial order (FiberNetwork::sortFibers).
///
/// overlap = true: fibers are placed independently (they may interpenetrate; the first
/// relaxation pushes them apart). overlap = false: random sequential addition, a trial fiber
/// is redrawn while any of its nodes is closer than D to a node of an already placed fiber
/// (minimum image), so the network starts in the free-fiber state (no contact, E = 0); at
/// most maxAttempts draws per fiber, then std::invalid_argument (density too high).
std::shared_ptr<FiberNetwork> randomNetwork(Index nFibers, Index alpha, Real density,
                                            std::uint64_t seed, const FiberParams& params,
                                            bool overlap = true, Index maxAttempts = 100000);

}  // namespace yadefiber
