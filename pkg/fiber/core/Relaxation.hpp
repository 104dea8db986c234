// yade-fiber: what the relaxation engines share: result record, residual, time step rule,
// instability checks.
#pragma once

#include "FiberNetwork.hpp"

namespace yadefiber {

/// Outcome of one call to an integrator's run().
struct RelaxResult {
  Index steps = 0;         ///< time steps taken in this call
  Real residual = 0;       ///< force residual at the end (see residualNorm)
  bool converged = false;  ///< residual <= tolerance reached
  Real wallTime = 0;       ///< seconds
  /// The most bytes of scratch the call held at once, on top of the network's: a second
  /// position buffer, block sums, and the larger of the split runs' private copies and of a
  /// list build's bins (never held together).
  std::size_t scratchBytes = 0;
};

enum class ResidualNorm { Max, Rms };

/// Residual of the current forces: max_i |F_i| or sqrt(mean_i |F_i|^2), times D / K with
/// K = FiberParams::forceScaleK() (K_B unless it is 0). Deterministic for any thread count.
Real forceResidual(FiberNetwork& net, ResidualNorm norm);

/// Default time step: dt = sqrt(c m D^2 / K_eff), K_eff = max(K_B, K_S/4, K_I/4).
/// For K_S = K_B = K_I this is the reference's K_B dt^2/(m D^2) = c (c = 0.16); the factors
/// 1/4 keep the same stability margin for the stretch and contact springs, whose Verlet
/// limit is K dt^2/(m D^2) < 1 against 1/4 for the three-node bending stencil.
Real defaultTimeStep(const FiberParams& p, Real dtFactor);

/// Throw InstabilityError naming the step, node, fiber and likely cause.
[[noreturn]] void throwInstability(const FiberNetwork& net, Index step, Index node, const std::string& what,
                                   Real dt);

}  // namespace yadefiber
