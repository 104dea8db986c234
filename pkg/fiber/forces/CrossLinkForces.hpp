// yade-fiber: forces, energies and virial of the cross-links (core/CrossLinks.hpp).
//
// A cross-link between nodes i < j is a linear spring with rest length r0 (law::crossLink,
// forces/ForceLaws.hpp):
//   E = K_X/2 ((r - r0)/D)^2,   r = |d|,  d = minImage(x_j - x_i),
// the stretch law's form K_S/2 (1 - r/D)^2 (lengths in D, energies in units of K_X). The
// force on j is F_j = -dE/dr d^ = -K_X (r - r0)/D^2 d^ (pulling the nodes together when
// stretched), and F_i = -F_j. Bonds use the minimum image: their length must stay below half
// the cell's smallest width (it starts below D, which the cell exceeds twice over).
//
// The force pass (addCrossLinkForces) runs per block of nodes, after the block's bonded and
// Hertz forces: each node adds its own bonds' forces, in the order of its row of
// CrossLinks (ascending other node). Both nodes of a bond compute d = minImage(x_j - x_i) with
// the same operands and take +F_j or -F_j, so the two forces are exact negatives, and a node's
// force has the same bits for any thread count, block order and neighbour-list kind.
// Energies and the virial (addCrossLinkEnergyAndVirial) are summed over the bonds in their
// order, on one thread: W += d (x) F_j once per bond (translation-invariant form, as the
// pairs of forces/Observables.cpp), so that P = tr(W)/(3V) = -dE/dV holds with bonds.
#pragma once

#include "core/FiberNetwork.hpp"
#include "forces/ForceLaws.hpp"
#include "forces/ForcePass.hpp"

#include <cmath>

namespace yadefiber {

/// Add the cross-link forces of the nodes lo .. hi-1 to their forces: node lo + k's at
/// gx[k s], gy[k s], gz[k s] (s = stride). Positions are read through view, which must show
/// every node (view.base = 0: the network's arrays or a full copy; not a thread's private
/// copy of a split run, std::logic_error). Nothing to do when the network has no cross-link.
void addCrossLinkForces(const FiberNetwork& net, const PositionView& view, Index lo, Index hi, Real* gx, Real* gy,
                        Real* gz, Index stride);

/// The cross-links' energy added to energy and their virial to W; with perFiber, half of each
/// bond's energy added to the crosslink energy of each of its two fibers' entries.
void addCrossLinkEnergyAndVirial(const FiberNetwork& net, Real& energy, Mat3& W, std::vector<Energies>* perFiber);

}  // namespace yadefiber
