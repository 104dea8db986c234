// yade-fiber: what the relaxation engines share: result record, residual, time step rule,
// instability checks.
#pragma once

#include "core/FiberNetwork.hpp"

#include <chrono>
#include <functional>
#include <limits>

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
  /// The run was stopped before its end by RunHooks (stop, or progress asking to stop), at a
  /// completed step: a later run() continues it as if it had not stopped.
  bool interrupted = false;
};

/// Hooks of a long run: called between chunks of steps, on the thread that called run() and
/// outside any parallel region (a split run of steps ends at a chunk boundary first), never
/// per step. Chunks are sized from the measured step rate to take about pollSeconds. Where
/// they end does not change the trajectory (the same bits as a run without hooks).
struct RunHooks {
  /// Asked at every chunk boundary, about every pollSeconds of wall time: true stops the run
  /// at a completed step (RelaxResult::interrupted), e.g. on a pending Ctrl-C.
  std::function<bool()> stop;
  double pollSeconds = 0.1;
  /// Called with (steps taken in this call, residual after them) at a completed step, at most
  /// about every progressSeconds (and at most once per chunk); true stops the run as stop.
  std::function<bool(Index, Real)> progress;
  double progressSeconds = 1;
};

/// Where a run's loop meets its RunHooks: due() is one integer comparison per iteration of the
/// loop; at a due step check() reads the clock, asks stop and says whether progress is due,
/// and schedules the next due step from the measured rate (the stride at most doubles from
/// one chunk to the next). Without hooks nothing is ever due.
class RunPacer {
 public:
  explicit RunPacer(const RunHooks* hooks);
  bool due(Index steps) const { return steps >= next_; }
  /// The step count at which the next check falls due (a split run ends there).
  Index nextCheck() const { return next_; }
  struct Verdict {
    bool stop = false, progress = false;
  };
  Verdict check(Index steps);
  /// Calls the progress hook; true: stop.
  bool report(Index steps, Real residual);

 private:
  using Clock = std::chrono::steady_clock;
  const RunHooks* hooks_;
  Index next_, stride_ = 1, lastSteps_ = 0;
  Clock::time_point lastCheck_, lastProgress_;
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
