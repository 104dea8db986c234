// Unit tests of the virial: pressure() = -dE/dV and stress() = dE/d(strain) / V by
// Richardson-extrapolated central differences of affine cell deformations
// (deformCell(..., AffineMode::Nodes)). Tier: unit (< 1 s each).
#include "core/FiberNetwork.hpp"
#include "core/NetworkGenerator.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <random>

using namespace yadefiber;

namespace {

Real richardson(const std::function<Real(Real)>& f, Real h) {
  auto g = [&](Real s) { return (f(s) - f(-s)) / (2 * s); };
  return (4 * g(0.5 * h) - g(h)) / 3;
}

/// Energy after mapping the cell and every node by x -> F x (a copy; net is untouched).
Real energyAfter(const FiberNetwork& net, const Mat3& F) {
  FiberNetwork c = net;
  c.deformCell(F * net.cell().hSize(), AffineMode::Nodes);
  Energies e;
  c.computeForces(&e);
  return e.total();
}

/// A compressed random network with contacts, bonds and bends all strained.
std::shared_ptr<FiberNetwork> strainedNetwork(std::uint64_t seed, Real shear) {
  FiberParams p;
  p.KS = 3;
  p.KB = 1;
  p.KI = 2;
  auto net = randomNetwork(15, 8, 0.3, seed, p);
  std::mt19937_64 rng(seed * 7 + 1);
  std::uniform_real_distribution<Real> u(-0.12, 0.12);
  for (auto& x : net->pos) x += Vec3(u(rng), u(rng), u(rng));
  if (shear != 0) {
    Mat3 h = net->cell().hSize();
    h(1, 2) += shear * h(2, 2);
    net->deformCell(h, AffineMode::FiberCentres);
  }
  return net;
}

}  // namespace

struct VirialRow {
  const char* name;
  std::uint64_t seed;
  Real shear;  // initial shear of the cell (non-orthorhombic path)
};

const VirialRow kVirialRows[] = {{"cubic cell", 1, 0.0}, {"cubic cell, other seed", 2, 0.0},
                                 {"sheared cell", 3, 0.25}};

TEST(Virial, PressureEqualsMinusDEnergyDVolume) {
  for (const auto& row : kVirialRows) {
    SCOPED_TRACE(row.name);
    auto net = strainedNetwork(row.seed, row.shear);
    Energies e;
    net->computeForces(&e);
    ASSERT_GT(e.contact, 0);
    ASSERT_GT(e.bend, 0);
    ASSERT_GT(e.stretch, 0);
    const Real P = net->pressure();
    // V(s) = s^3 V0 under x -> s x, so dE/dV at s = 1 is E'(1) / (3 V0)
    const Real dEds = richardson([&](Real t) { return energyAfter(*net, (1 + t) * Mat3::Identity()); }, 1e-4);
    const Real fdP = -dEds / (3 * net->cell().volume());
    EXPECT_NE(P, 0.0);
    EXPECT_NEAR(P, fdP, 1e-6 * std::abs(fdP)) << "P " << P << " -dE/dV " << fdP;
  }
}

TEST(Virial, StressTensorEqualsDEnergyDStrain) {
  // Under x -> (I + eps e_a e_b^T) x the energy changes by dE/deps = -sum_k F_k,a x_k,b
  // = -W(b, a) with W = sum r (x) F, and stress() = -W / V, so dE/deps = V stress(b, a).
  for (const auto& row : kVirialRows) {
    SCOPED_TRACE(row.name);
    auto net = strainedNetwork(row.seed, row.shear);
    const Mat3 sigma = net->stress();
    const Real V = net->cell().volume();
    const Real scale = sigma.cwiseAbs().maxCoeff();
    ASSERT_GT(scale, 0);
    EXPECT_NEAR(net->pressure(), -sigma.trace() / 3, 1e-12 * scale);
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b) {
        auto E = [&](Real t) {
          Mat3 F = Mat3::Identity();
          F(a, b) += t;
          return energyAfter(*net, F);
        };
        const Real fd = richardson(E, 1e-4) / V;
        EXPECT_NEAR(sigma(b, a), fd, 1e-6 * scale) << "component (" << b << ", " << a << ")";
      }
    // internal forces are torque-free: the virial is symmetric
    EXPECT_LT((sigma - sigma.transpose()).cwiseAbs().maxCoeff(), 1e-12 * scale);
  }
}
