// yade-fiber: the reference relaxation, velocity Verlet with per-node quenching.
#pragma once

#include "relax/Integrator.hpp"

namespace yadefiber {

/// Velocity Verlet in which each node's velocity is set to zero whenever F_i . v_i < 0
/// (Rodney et al. 2005: "the nodal inertial term set to zero whenever the product of the
/// force on a node times its velocity is negative"). With quench = false it is plain
/// velocity Verlet (energy-conserving dynamics). quenchRule Component zeroes each Cartesian
/// component of v_i on its own where F_ic v_ic < 0 (a variant the reference's wording leaves
/// open; Node is the reference's rule).
///
/// One step:  v += dt/(2m) F;  x += dt v;  F = F(x);  v += dt/(2m) F;  v_i = 0 if F_i.v_i < 0.
class QuenchedVerletIntegrator : public Integrator {
 public:
  /// Which velocities the quench zeroes.
  enum class QuenchRule {
    Node,       ///< v_i = 0 where F_i . v_i < 0 (the reference's rule)
    Component,  ///< v_ic = 0 where F_ic v_ic < 0, for each component c = x, y, z on its own
  };
  /// tolerance (Integrator): 0 = run the whole budget (the reference's fixed step count)
  QuenchedVerletIntegrator() : Integrator(0) {}
  bool quench = true;  ///< zero v_i whenever F_i . v_i < 0; false: plain velocity Verlet
  QuenchRule quenchRule = QuenchRule::Node;  ///< (quench) per node or per component

  /// Throws (naming the parameter, the value and what is allowed) unless the real parameter
  /// `name` allows v: the table in QuenchedVerletIntegrator.cpp, which validate() checks too.
  static void checkParameter(const std::string& name, Real v);
  void validate() const;
  /// Advance at most maxSteps steps; throws InstabilityError (state kept at the last good
  /// step) on non-finite forces or a node that would move more than D/2 in one step. hooks
  /// (optional): stop and progress between chunks of steps (RunHooks; the same trajectory).
  RelaxResult run(FiberNetwork& net, Index maxSteps, const RunHooks* hooks = nullptr) const;
};

}  // namespace yadefiber
