// yade-fiber: the energies and the virial, per fiber (the pass FiberNetwork::computeForces
// runs when they are asked for).
#pragma once

#include "core/FiberNetwork.hpp"

namespace yadefiber {

/// Energies by term and the configurational virial of each fiber f into acc[12 f .. 12 f + 11]
/// (stretch, bend, contact, W column-major; acc resized to 12 numFibers()), with the laws of
/// ForceLaws.hpp in their Vec3 forms; forces untouched. The neighbour list must be fresh.
void fiberEnergiesAndVirial(const FiberNetwork& net, std::vector<Real>& acc);

}  // namespace yadefiber
