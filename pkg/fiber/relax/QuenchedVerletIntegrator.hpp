// yade-fiber: the reference relaxation, velocity Verlet with per-node quenching.
#pragma once

#include "relax/Relaxation.hpp"

namespace yadefiber {

/// Velocity Verlet in which each node's velocity is set to zero whenever F_i . v_i < 0
/// (Rodney et al. 2005: "the nodal inertial term set to zero whenever the product of the
/// force on a node times its velocity is negative"). With quench = false it is plain
/// velocity Verlet (energy-conserving dynamics).
///
/// One step:  v += dt/(2m) F;  x += dt v;  F = F(x);  v += dt/(2m) F;  v_i = 0 if F_i.v_i < 0.
class QuenchedVerletIntegrator {
 public:
  Real dtFactor = 0.16;  ///< c in dt = sqrt(c m D^2 / K_eff) (see defaultTimeStep)
  Real dt = 0;           ///< explicit time step; 0 = from dtFactor
  bool quench = true;
  Real tolerance = 0;    ///< stop when the residual <= tolerance; 0 = run the whole budget
  ResidualNorm residualNorm = ResidualNorm::Max;
  /// With a fixed budget on several threads, take the steps between neighbour-list checks in
  /// one parallel region on a split of the nodes (ThreadDomains); false: the shared arrays.
  /// The trajectory is the same bits either way.
  bool splitSteps = true;
  /// Split runs: each thread's share of the estimated work, from the measured speeds of the
  /// threads (ThreadDomains::rebalance); empty = equal shares. Kept from one run() to the next.
  /// Which thread takes which nodes does not change the trajectory.
  mutable std::vector<double> threadShares;

  void validate() const;
  Real timeStep(const FiberNetwork& net) const;
  /// Advance at most maxSteps steps; throws InstabilityError (state kept at the last good
  /// step) on non-finite forces or a node that would move more than D/2 in one step. hooks
  /// (optional): stop and progress between chunks of steps (RunHooks; the same trajectory).
  RelaxResult run(FiberNetwork& net, Index maxSteps, const RunHooks* hooks = nullptr) const;
};

}  // namespace yadefiber
