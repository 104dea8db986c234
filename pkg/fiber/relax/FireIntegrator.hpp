// yade-fiber: FIRE minimiser (Bitzek et al., PRL 97, 170201, 2006) with the FIRE 2.0
// refinements of Guenole et al., Comput. Mater. Sci. 175, 109584 (2020): semi-implicit
// Euler, velocity mixing after the velocity update, half-step back-off on P <= 0, an
// initial delay before the time step may shrink, and a cap on the step length (dmax).
#pragma once

#include "relax/Integrator.hpp"

namespace yadefiber {

class FireIntegrator : public Integrator {
 public:
  FireIntegrator() : Integrator(1e-4) {}
  // dtFactor: the initial dt0 = defaultTimeStep(params, dtFactor) unless dt > 0 (Integrator)
  // Defaults tuned on compressed alpha = 20 networks: alphaStart 0.1, nDelay 5 and dtMaxRatio
  // 1.0 converge where the FIRE 2.0 paper's 0.25, 20 and 1.1 did not, and a larger dtMaxRatio
  // does not either (dt0 is already 80 % of the Verlet limit of the bending stencil, less for
  // compressed bonds).
  Real dtMaxRatio = 1.0;  ///< dt_max = dtMaxRatio dt0
  Real dtMinRatio = 0.02; ///< dt_min = dtMinRatio dt0
  Index nDelay = 5;      ///< steps with P > 0 before dt may grow (N_delay)
  Real fInc = 1.1, fDec = 0.5, alphaStart = 0.1, fAlpha = 0.99;
  bool initialDelay = true;  ///< no dt reduction during the first nDelay steps
  Real dmax = 0.1;       ///< largest displacement of a node in one step, in units of D
  // tolerance (Integrator): default 1e-4, must be > 0

  /// Throws (naming the parameter, the value and what is allowed) unless the real parameter
  /// `name` allows v: the table in FireIntegrator.cpp, which validate() checks too.
  static void checkParameter(const std::string& name, Real v);
  void validate() const;
  Real initialTimeStep(const FiberNetwork& net) const { return timeStep(net); }
  /// Minimise for at most maxSteps steps, starting from the network's velocities. The FIRE
  /// state (dt, alpha, the P > 0 counter, steps since the start) carries over from the
  /// previous call when it was on the same network, so repeated short calls continue one
  /// minimisation; restart() (or another network) starts afresh.
  /// hooks (optional): stop and progress between chunks of steps (RunHooks; the same
  /// minimisation).
  RelaxResult run(FiberNetwork& net, Index maxSteps, const RunHooks* hooks = nullptr);
  /// Forget the FIRE state: the next run() starts with dt0, alphaStart and the initial delay.
  void restart();

  /// What run() carries from one call to the next besides the network's positions and
  /// velocities: with them, all that a continued minimisation depends on.
  struct RunState {
    Index numNodes = 0;  ///< of the network it belongs to
    Real dt = 0;         ///< the current time step
    Real alpha = 0;      ///< the current mixing factor
    Index nPos = 0;      ///< steps with P > 0 in a row
    Index steps = 0;     ///< steps since the start (the initial delay counts them)
    Real lastDrift = 0;  ///< time step of the last drift x += lastDrift v (capped by dmax)
  };
  /// The running state, or false when there is none (fresh: restart() or never run).
  bool runState(RunState& out) const;
  /// Adopt a saved state (validated): the next run() continues it on whichever network it is
  /// given, which must have s.numNodes nodes (a copy or a restored save of the one it was
  /// taken from); bit for bit the run the saving integrator would have made.
  void setRunState(const RunState& s);

 private:
  struct State : RunState {
    const FiberNetwork* net = nullptr;
    bool adopted = false;  ///< set by setRunState: belongs to the next network run() is given
  };
  State state_;
};

}  // namespace yadefiber
