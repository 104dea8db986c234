// Unit tests of the three force laws (ForceLaws.hpp) and of the force engine
// (FiberNetwork::computeForces): force = minus the gradient of the energy by Richardson-
// extrapolated central differences, energies against values written out from Eq. 1, and
// momentum conservation. Tier: unit (< 1 s each).
#include "core/FiberNetwork.hpp"
#include "forces/ForceLaws.hpp"
#include "core/NetworkGenerator.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <random>

using namespace yadefiber;

namespace {

/// d/dx f at x by central differences, Richardson-extrapolated from steps h and h/2:
/// (4 g(h/2) - g(h)) / 3 has error O(h^4).
Real richardson(const std::function<Real(Real)>& f, Real h) {
  auto g = [&](Real s) { return (f(s) - f(-s)) / (2 * s); };
  return (4 * g(0.5 * h) - g(h)) / 3;
}

/// Gradient of E(v) with respect to the 3 components of v, by richardson().
Vec3 gradient(const std::function<Real(const Vec3&)>& E, const Vec3& v, Real h) {
  Vec3 g;
  for (int k = 0; k < 3; ++k)
    g[k] = richardson([&](Real s) { Vec3 w = v; w[k] += s; return E(w); }, h);
  return g;
}

/// Network from explicit fibers in a cubic cell of edge L.
FiberNetwork makeNetwork(Real L, const std::vector<std::vector<Vec3>>& fibers, const FiberParams& p) {
  std::vector<Vec3> pos;
  std::vector<Index> off{0};
  for (const auto& f : fibers) {
    pos.insert(pos.end(), f.begin(), f.end());
    off.push_back(static_cast<Index>(pos.size()));
  }
  return FiberNetwork(PeriodicCell(L * Mat3::Identity()), pos, off, p);
}

/// Unit vector of a fixed, "generic" direction (no special alignment with the axes).
Vec3 genericDir() { return Vec3(0.3, -0.7, 0.55).normalized(); }

}  // namespace

// ---------------------------------------------------------------------------------------
// Stretch law: E = K_S/2 (1 - r/D)^2, force on j = -dE/dd.
struct StretchRow {
  const char* name;
  Real r;  // in units of D
};

TEST(ForceLaws, StretchForceIsMinusGradient) {
  const Real D = 1.3, KS = 2.5;
  const StretchRow rows[] = {{"compressed 0.5", 0.5}, {"compressed 0.9", 0.9}, {"rest 1.0", 1.0},
                             {"stretched 1.3", 1.3}, {"deep 0.3", 0.3}};
  for (const auto& row : rows) {
    SCOPED_TRACE(row.name);
    const Vec3 d = row.r * D * genericDir();
    Vec3 f;
    const Real e = law::stretch(d, D, KS, f);
    EXPECT_NEAR(e, 0.5 * KS * (1 - row.r) * (1 - row.r), 1e-14);
    auto E = [&](const Vec3& v) { Vec3 tmp; return law::stretch(v, D, KS, tmp); };
    const Vec3 fd = -gradient(E, d, 1e-3 * D);
    const Real scale = KS / D * std::abs(1 - row.r);
    if (scale == 0) {
      EXPECT_LT(f.norm(), 1e-14);
      EXPECT_LT(fd.norm(), 1e-9);
    } else {
      EXPECT_LT((f - fd).norm(), 1e-6 * f.norm()) << "f " << f.transpose() << " fd " << fd.transpose();
      EXPECT_NEAR(f.norm(), scale, 1e-12 * scale);
    }
  }
}

// ---------------------------------------------------------------------------------------
// Bending law: E = K_B/2 (theta - pi)^2 at the middle node, theta = angle(a, b).
struct BendRow {
  const char* name;
  Real theta;   // rad
  Real la, lb;  // |a|, |b| in units of D
};

TEST(ForceLaws, BendForceIsMinusGradient) {
  const Real D = 1.0, KB = 1.7;
  const BendRow rows[] = {
      {"straight (theta = pi exactly)", M_PI, 1.0, 1.0},
      {"nearly straight pi - 1e-6", M_PI - 1e-6, 1.0, 1.0},
      {"pi - 1e-3, unequal arms", M_PI - 1e-3, 0.9, 1.2},
      {"right angle", 0.5 * M_PI, 1.0, 1.0},
      {"theta = 0.5", 0.5, 1.1, 0.8},
      {"nearly folded 1e-3", 1e-3, 1.0, 1.0},
      {"theta = 2.0, stretched arms", 2.0, 1.3, 1.05},
  };
  // an orthonormal frame in generic orientation: a along e1, b in the (e1, e2) plane
  const Vec3 e1 = genericDir();
  const Vec3 e2 = e1.cross(Vec3(0.1, 0.2, 0.9)).normalized();
  for (const auto& row : rows) {
    SCOPED_TRACE(row.name);
    const Vec3 a = row.la * D * e1;
    // theta = pi built exactly antiparallel (sin(M_PI) is 1.2e-16, not 0)
    const Vec3 b = row.theta == M_PI ? Vec3(-row.lb * D * e1)
                                     : Vec3(row.lb * D * (std::cos(row.theta) * e1 + std::sin(row.theta) * e2));
    Vec3 fa, fb;
    const Real e = law::bend(a, b, KB, fa, fb);
    const Real phi = M_PI - row.theta;
    EXPECT_NEAR(e, 0.5 * KB * phi * phi, 1e-12 * (1 + e));
    // the step must be small against the angular scale theta |a| where E has its cusp (fold)
    const Real h = std::min<Real>(1e-3, 1e-2 * row.theta) * D;
    auto Ea = [&](const Vec3& v) { Vec3 x, y; return law::bend(v, b, KB, x, y); };
    auto Eb = [&](const Vec3& v) { Vec3 x, y; return law::bend(a, v, KB, x, y); };
    const Vec3 fdA = -gradient(Ea, a, h), fdB = -gradient(Eb, b, h);
    if (row.theta == M_PI) {
      // straight: zero force (to round-off: with FMA contraction a x (-a) is ~1e-17, not 0),
      // and the symmetric difference is zero as well
      EXPECT_LT(fa.norm(), 1e-14 * KB / D);
      EXPECT_LT(fb.norm(), 1e-14 * KB / D);
      EXPECT_LT(fdA.norm(), 1e-9);
      EXPECT_LT(fdB.norm(), 1e-9);
      continue;
    }
    // |fa| = K_B phi / |a| analytically
    EXPECT_NEAR(fa.norm(), KB * phi / (row.la * D), 1e-9 * KB * phi / (row.la * D));
    EXPECT_LT((fa - fdA).norm(), 1e-6 * fa.norm()) << "fa " << fa.transpose() << " fd " << fdA.transpose();
    EXPECT_LT((fb - fdB).norm(), 1e-6 * fb.norm()) << "fb " << fb.transpose() << " fd " << fdB.transpose();
  }
}

// ---------------------------------------------------------------------------------------
// Hertz law: E = K_I/2 H(D - r) (1 - r/D)^(5/2).
struct HertzRow {
  const char* name;
  Real r;  // units of D
};

TEST(ForceLaws, HertzForceIsMinusGradient) {
  const Real D = 0.8, KI = 3.0;
  const HertzRow rows[] = {{"deep overlap 0.3", 0.3}, {"0.5", 0.5}, {"0.9", 0.9},
                           {"shallow 0.999", 0.999}, {"outside 1.1", 1.1}, {"outside 1.0", 1.0}};
  for (const auto& row : rows) {
    SCOPED_TRACE(row.name);
    // r = D exactly needs an axis direction (r * D * genericDir() has round-off)
    const Vec3 d = row.r == 1.0 ? Vec3(D * Vec3::UnitY()) : Vec3(row.r * D * genericDir());
    Vec3 f;
    const Real e = law::hertz(d, d.squaredNorm(), D, KI, f);
    const Real delta = std::max<Real>(0, 1 - row.r);
    EXPECT_NEAR(e, 0.5 * KI * std::pow(delta, 2.5), 1e-14);
    if (delta == 0) {
      EXPECT_EQ(f.norm(), 0.0);
      continue;
    }
    // E is C^2 at r = D only, so the step must be small against the overlap D - r
    const Real h = std::min<Real>(1e-3, 1e-2 * delta) * D;
    auto E = [&](const Vec3& v) { Vec3 tmp; return law::hertz(v, v.squaredNorm(), D, KI, tmp); };
    const Vec3 fd = -gradient(E, d, h);
    EXPECT_NEAR(f.norm(), 1.25 * KI / D * std::pow(delta, 1.5), 1e-12 * f.norm());
    EXPECT_LT((f - fd).norm(), 1e-6 * f.norm()) << "f " << f.transpose() << " fd " << fd.transpose();
  }
}

TEST(ForceLaws, CoincidentNodesGetFiniteRepulsionAlongX) {
  Vec3 f;
  const Real e = law::hertz(Vec3::Zero(), 0, 1.0, 2.0, f);
  EXPECT_DOUBLE_EQ(e, 1.0);  // K_I/2 * 1^(5/2)
  EXPECT_TRUE(f.allFinite());
  EXPECT_DOUBLE_EQ(f.x(), 1.25 * 2.0);
  EXPECT_EQ(f.y(), 0.0);
  EXPECT_EQ(f.z(), 0.0);
}

// ---------------------------------------------------------------------------------------
// Energies of 2- and 3-node configurations, written out from Eq. 1 by hand.
struct EnergyRow {
  const char* name;
  std::vector<std::vector<Vec3>> fibers;  // units of D = 1
  Real stretch, bend, contact;
};

TEST(FiberNetworkEnergies, HandComputedSmallConfigurations) {
  FiberParams p;
  p.D = 1;
  p.KS = 2;
  p.KB = 3;
  p.KI = 5;
  const Real s45 = 2 * std::sin(M_PI / 8);  // |x0 - x2| for a 45 degree triple with arms D
  const EnergyRow rows[] = {
      // two nodes of one fiber at 0.9 D: stretch KS/2 (0.1)^2
      {"bond r = 0.9", {{Vec3(0, 0, 0), Vec3(0.9, 0, 0)}}, 0.5 * 2 * 0.01, 0, 0},
      {"bond r = 1.2", {{Vec3(0, 0, 0), Vec3(0, 1.2, 0)}}, 0.5 * 2 * 0.04, 0, 0},
      // two single-node fibers at 0.9 D: Hertz KI/2 (0.1)^(5/2)
      {"pair r = 0.9", {{Vec3(0, 0, 0)}, {Vec3(0, 0, 0.9)}}, 0, 0, 0.5 * 5 * std::pow(0.1, 2.5)},
      {"pair r = 1.05 (no contact)", {{Vec3(0, 0, 0)}, {Vec3(1.05, 0, 0)}}, 0, 0, 0},
      // right angle, arms D: bend KB/2 (pi/2)^2, |x0 - x2| = sqrt(2) D > D
      {"right angle", {{Vec3(1, 0, 0), Vec3(0, 0, 0), Vec3(0, 1, 0)}}, 0, 0.5 * 3 * (M_PI / 2) * (M_PI / 2), 0},
      // 45 degrees: bend KB/2 (3 pi/4)^2 and Hertz between the ends at 2 sin(pi/8) D
      {"45 degrees", {{Vec3(1, 0, 0), Vec3(0, 0, 0), Vec3(std::cos(M_PI / 4), std::sin(M_PI / 4), 0)}},
       0, 0.5 * 3 * (0.75 * M_PI) * (0.75 * M_PI), 0.5 * 5 * std::pow(1 - s45, 2.5)},
      // straight, spacing 1.1: two bonds KS/2 (0.1)^2 each
      {"straight 1.1", {{Vec3(0, 0, 0), Vec3(1.1, 0, 0), Vec3(2.2, 0, 0)}}, 2 * 0.5 * 2 * 0.01, 0, 0},
      // straight, spacing 0.4: two bonds KS/2 (0.6)^2, ends at 0.8 D: KI/2 (0.2)^(5/2)
      {"straight 0.4", {{Vec3(0, 0, 0), Vec3(0.4, 0, 0), Vec3(0.8, 0, 0)}}, 2 * 0.5 * 2 * 0.36, 0,
       0.5 * 5 * std::pow(0.2, 2.5)},
      // across the periodic boundary (L = 5): nodes at x = 0.2 and 4.7 are 0.5 apart
      {"pair across the boundary", {{Vec3(0.2, 1, 1)}, {Vec3(4.7, 1, 1)}}, 0, 0, 0.5 * 5 * std::pow(0.5, 2.5)},
  };
  for (const auto& row : rows) {
    SCOPED_TRACE(row.name);
    FiberNetwork net = makeNetwork(5.0, row.fibers, p);
    Energies e;
    net.computeForces(&e);
    EXPECT_NEAR(e.stretch, row.stretch, 1e-13);
    EXPECT_NEAR(e.bend, row.bend, 1e-13);
    EXPECT_NEAR(e.contact, row.contact, 1e-13);
    EXPECT_NEAR(e.total(), row.stretch + row.bend + row.contact, 1e-13);
  }
}

// ---------------------------------------------------------------------------------------
// Whole network: computeForces against -grad of Energies::total by finite differences.
namespace {

/// Max over nodes of |F_i - F_FD,i| / max_j |F_j|, and checks the energy is C^1 there.
Real networkForceError(FiberNetwork& net, Real h) {
  net.computeForces();
  const std::vector<Vec3> F = net.force;
  Real fmax = 0;
  for (const auto& f : F) fmax = std::max(fmax, f.norm());
  Real err = 0;
  for (Index i = 0; i < net.numNodes(); ++i) {
    const Vec3 x0 = net.pos[i];
    auto E = [&](const Vec3& x) {
      net.pos[i] = x;
      Energies e;
      net.computeForces(&e);
      return e.total();
    };
    const Vec3 fd = -gradient(E, x0, h);
    net.pos[i] = x0;
    err = std::max(err, (F[i] - fd).norm() / fmax);
  }
  net.computeForces();
  return err;
}

/// A random network compressed enough for many contacts, with every node displaced
/// randomly so that bonds and bends are all strained.
std::shared_ptr<FiberNetwork> strainedRandomNetwork(std::uint64_t seed, Index nF, Index alpha, Real rho,
                                                    Real jitter) {
  FiberParams p;
  p.KS = 4;
  p.KB = 1;
  p.KI = 2;
  auto net = randomNetwork(nF, alpha, rho, seed, p);
  std::mt19937_64 rng(seed + 17);
  std::uniform_real_distribution<Real> u(-jitter, jitter);
  for (auto& x : net->pos) x += Vec3(u(rng), u(rng), u(rng));
  return net;
}

}  // namespace

struct NetworkFdRow {
  const char* name;
  std::uint64_t seed;
  Index nF, alpha;
  Real rho, jitter;
};

TEST(ForceEngine, ForcesAreMinusGradientOfTotalEnergyOnRandomNetworks) {
  const NetworkFdRow rows[] = {
      {"sparse, short fibers", 1, 12, 5, 0.05, 0.15},
      {"dense, alpha 8", 2, 10, 8, 0.25, 0.1},
      {"dense, strongly jittered", 3, 8, 6, 0.3, 0.3},
  };
  for (const auto& row : rows) {
    SCOPED_TRACE(row.name);
    auto net = strainedRandomNetwork(row.seed, row.nF, row.alpha, row.rho, row.jitter);
    Energies e;
    net->computeForces(&e);
    ASSERT_GT(e.contact, 0) << "the configuration should have overlaps";
    ASSERT_GT(e.bend, 0);
    ASSERT_GT(e.stretch, 0);
    EXPECT_LT(networkForceError(*net, 1e-4), 1e-6);
  }
}

TEST(ForceEngine, ForcesAreMinusGradientAcrossThePeriodicBoundaryAndDeepOverlaps) {
  FiberParams p;
  p.KS = 3;
  p.KB = 2;
  p.KI = 5;
  const Real L = 6;
  // fiber A crosses the face x = L (unwrapped, continues beyond it), bent at its middle node;
  // fiber B sits near x = 0 and touches the image of A; fiber C overlaps B deeply (r = 0.3)
  std::vector<std::vector<Vec3>> fibers = {
      {Vec3(4.5, 2, 2), Vec3(5.5, 2.1, 2), Vec3(6.5, 2, 2.2), Vec3(7.4, 2.3, 2.1)},
      {Vec3(0.2, 1.5, 2.6), Vec3(0.3, 2.4, 2.7), Vec3(0.25, 3.35, 2.9)},
      {Vec3(0.3 + 0.3 * 0.6, 2.4 + 0.3 * 0.8, 2.7), Vec3(1.2, 3.0, 3.4)},
  };
  FiberNetwork net = makeNetwork(L, fibers, p);
  Energies e;
  net.computeForces(&e);
  ASSERT_GT(e.contact, 0.5 * p.KI * std::pow(0.7, 2.5));  // at least the deep pair
  EXPECT_LT(networkForceError(net, 1e-4), 1e-6);
}

// ---------------------------------------------------------------------------------------
// Momentum conservation: internal forces sum to zero.
TEST(ForceEngine, SumOfForcesIsZero) {
  const NetworkFdRow rows[] = {
      {"sparse", 11, 40, 10, 0.05, 0.1},
      {"dense", 12, 30, 10, 0.3, 0.2},
      {"long fibers in a small cell", 13, 6, 30, 0.2, 0.1},
  };
  for (const auto& row : rows) {
    SCOPED_TRACE(row.name);
    auto net = strainedRandomNetwork(row.seed, row.nF, row.alpha, row.rho, row.jitter);
    net->computeForces();
    Vec3 sum = Vec3::Zero();
    Real sumAbs = 0;
    for (const auto& f : net->force) {
      sum += f;
      sumAbs += f.norm();
    }
    ASSERT_GT(sumAbs, 0);
    EXPECT_LT(sum.norm(), 1e-13 * sumAbs) << "sum " << sum.transpose();
  }
}

// The bending cases of the law test, evaluated through the force engine (3-node fibers).
struct TripleRow {
  const char* name;
  Real theta;
  Real KI;  // 0 where the end nodes nearly coincide (the Hertz term has a cusp at r = 0)
};

TEST(ForceEngine, TripleForcesAreMinusGradientAtHardAngles) {
  const TripleRow rows[] = {{"theta = pi exactly", M_PI, 1.0},
                            {"theta = pi - 1e-6", M_PI - 1e-6, 1.0},
                            {"theta = 0.5 (ends overlap)", 0.5, 1.0},
                            {"theta = 1e-3 (folded)", 1e-3, 0.0}};
  for (const auto& row : rows) {
    SCOPED_TRACE(row.name);
    FiberParams p;
    p.KS = 2;
    p.KB = 1.5;
    p.KI = row.KI;
    // straight row along x so that it is exactly straight; the others in generic orientation
    const bool exact = row.theta == M_PI;
    const Vec3 e1 = exact ? Vec3(Vec3::UnitX()) : genericDir();
    const Vec3 e2 = e1.cross(Vec3(0.1, 0.2, 0.9)).normalized();
    const Vec3 c(2, 3, 4);
    const Vec3 x2 = exact ? Vec3(c - e1) : Vec3(c + 1.05 * (std::cos(row.theta) * e1 + std::sin(row.theta) * e2));
    FiberNetwork net = makeNetwork(6.0, {{c + 0.95 * e1, c, x2}}, p);
    if (exact) {
      net.pos[0] = c + e1;
      net.pos[2] = c - e1;
      net.computeForces();
      for (const auto& f : net.force) EXPECT_LT(f.norm(), 1e-14);
      // FD of the total energy is ~0 too
      for (Index i = 0; i < 3; ++i) {
        const Vec3 x0 = net.pos[i];
        auto E = [&](const Vec3& x) { net.pos[i] = x; Energies e; net.computeForces(&e); return e.total(); };
        EXPECT_LT(gradient(E, x0, 1e-3).norm(), 1e-9);
        net.pos[i] = x0;
      }
      continue;
    }
    const Real h = std::min<Real>(1e-4, 1e-2 * row.theta);
    EXPECT_LT(networkForceError(net, h), 1e-6);
  }
}
