// yade-fiber: what the relaxation engines share: the base of FireIntegrator and
// QuenchedVerletIntegrator (time step, stopping residual, split runs, the table of their
// parameters' ranges), the result record, the hooks of a long run, the residual, the time
// step rule and the instability report.
#pragma once

#include "core/FiberNetwork.hpp"

#include <chrono>
#include <cmath>
#include <functional>
#include <limits>
#include <string>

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

/// The values a real parameter allows, and the message that says so.
struct Range {
  bool (*allows)(Real);
  const char* allowed;
};
inline constexpr Range kPositive{[](Real v) { return std::isfinite(v) && v > 0; }, "must be finite and > 0"};
inline constexpr Range kNonNegative{[](Real v) { return std::isfinite(v) && v >= 0; }, "must be finite and >= 0"};
inline constexpr Range kAtLeastOne{[](Real v) { return std::isfinite(v) && v >= 1; }, "must be finite and >= 1"};
inline constexpr Range kOpenUnit{[](Real v) { return v > 0 && v < 1; }, "must be in (0, 1)"};
inline constexpr Range kUnit{[](Real v) { return v >= 0 && v <= 1; }, "must be in [0, 1]"};
inline constexpr Range kHalfOpenUnit{[](Real v) { return v > 0 && v <= 1; }, "must be in (0, 1]"};

/// One row of an integrator's parameter table: the name (as in Python), the member, its range.
/// The table is the one place a range is written: validate() checks every row, the Python
/// setters check the value they are given (checkParameter), and scripts/compress.py passes its
/// options through them.
template <class T>
struct RealParameter {
  const char* name;
  Real T::*member;
  Range range;
};

/// Throws (throwBadParameter: the name, the value, what is allowed) unless the row `name` of
/// the table allows v.
template <class T, std::size_t N>
void checkParameter(const RealParameter<T> (&table)[N], const std::string& name, Real v) {
  for (const RealParameter<T>& p : table)
    if (name == p.name) {
      if (!p.range.allows(v)) throwBadParameter(name, formatReal(v), p.range.allowed);
      return;
    }
  throw std::logic_error("checkParameter: no parameter '" + name + "' in the table");
}
/// Every row of the table, on the values of o.
template <class T, std::size_t N>
void checkParameters(const T& o, const RealParameter<T> (&table)[N]) {
  for (const RealParameter<T>& p : table) checkParameter(table, p.name, o.*p.member);
}

/// What FireIntegrator and QuenchedVerletIntegrator share: the time step, the residual that
/// stops a run, and how a run's steps use several threads.
class Integrator {
 public:
  Real dtFactor = 0.16;  ///< c in dt = sqrt(c m D^2 / K_eff) (defaultTimeStep); FIRE: its initial dt0
  Real dt = 0;           ///< explicit time step (FIRE: the initial one); 0 = from dtFactor
  Real tolerance;        ///< stop when the residual <= tolerance (defaults: the integrators')
  ResidualNorm residualNorm = ResidualNorm::Max;
  /// On several threads, take runs of steps in one parallel region on a split of the nodes with
  /// private position copies (SplitRuns); false: the shared arrays. The same bits either way.
  bool splitSteps = true;
  /// Split runs: each thread's share of the estimated work, from the measured speeds of the
  /// threads (ThreadDomains::rebalance); empty = equal shares. Kept from one run() to the next
  /// (a cache of the machine's speeds, hence mutable). Which thread takes which nodes does not
  /// change the results.
  mutable std::vector<double> threadShares;

  /// The time step for this network: dt if > 0, else defaultTimeStep(net.params(), dtFactor).
  Real timeStep(const FiberNetwork& net) const { return dt > 0 ? dt : defaultTimeStep(net.params(), dtFactor); }

 protected:
  explicit Integrator(Real defaultTolerance) : tolerance(defaultTolerance) {}
};

}  // namespace yadefiber
