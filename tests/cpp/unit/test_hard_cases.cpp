// Hard numerical cases of the force engine: straight and folded triples, coincident nodes,
// extreme stiffness ratios, fibers longer than the cell, two-node fibers, a single fiber and
// a sheared cell. Forces are checked against central finite differences of the energy, and
// energies against analytic values or an independent brute-force sum over periodic images.
#include "core/FiberNetwork.hpp"
#include "forces/ForceLaws.hpp"
#include "core/NetworkGenerator.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <random>

using namespace yadefiber;

namespace {

Energies energyOf(FiberNetwork& net) {
  Energies e;
  net.computeForces(&e);
  return e;
}

/// max_i |F_i - (-dE/dx_i)_FD| / max_i |F_i|, central differences with step h (length).
Real fdRelativeError(FiberNetwork& net, Real h) {
  net.computeForces();
  const std::vector<Vec3> F = net.force;
  Real fmax = 0, err = 0;
  for (const Vec3& f : F) fmax = std::max(fmax, f.norm());
  for (Index i = 0; i < net.numNodes(); ++i) {
    Vec3 g;
    for (int k = 0; k < 3; ++k) {
      const Real x0 = net.pos[i][k];
      net.pos[i][k] = x0 + h;
      const Real ep = energyOf(net).total();
      net.pos[i][k] = x0 - h;
      const Real em = energyOf(net).total();
      net.pos[i][k] = x0;
      g[k] = -(ep - em) / (2 * h);
    }
    err = std::max(err, (g - F[i]).norm());
  }
  net.computeForces();
  return fmax > 0 ? err / fmax : err;
}

bool allFinite(const std::vector<Vec3>& v) {
  for (const Vec3& x : v)
    if (!x.allFinite()) return false;
  return true;
}

Vec3 totalForce(const FiberNetwork& net) {
  Vec3 s = Vec3::Zero();
  for (const Vec3& f : net.force) s += f;
  return s;
}

FiberParams params(Real KS = 1, Real KB = 1, Real KI = 1, Real D = 1) {
  FiberParams p;
  p.D = D;
  p.KS = KS;
  p.KB = KB;
  p.KI = KI;
  return p;
}

/// One fiber from a list of nodes in a large cubic cell (edge L).
FiberNetwork oneFiber(const std::vector<Vec3>& x, const FiberParams& p, Real L = 40) {
  return FiberNetwork(PeriodicCell(L * Mat3::Identity()), x, {0, static_cast<Index>(x.size())}, p);
}

/// A triple with the angle theta at the middle node, arms of length D. The middle node sits
/// at the origin so that coordinates keep full precision for theta near pi.
std::vector<Vec3> triple(Real theta, Real D = 1) {
  return {Vec3(D, 0, 0), Vec3(0, 0, 0), Vec3(D * std::cos(theta), D * std::sin(theta), 0)};
}

/// Random perturbation of every node by up to amp in each component.
void jiggle(FiberNetwork& net, Real amp, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<Real> u(-amp, amp);
  for (Vec3& x : net.pos) x += Vec3(u(rng), u(rng), u(rng));
}

/// Independent reference energy: stretch and bend from their definitions (acos), Hertz over
/// all non-consecutive pairs and the periodic images n + {-2..2}^3 around the nearest
/// lattice translation n (no minimum image; unwrapped positions may be many cells apart).
Energies bruteEnergy(const FiberNetwork& net) {
  const FiberParams& p = net.params();
  const Mat3& h = net.cell().hSize();
  Energies e;
  const auto& off = net.fiberOffsets();
  for (Index f = 0; f < net.numFibers(); ++f) {
    for (Index i = off[f]; i + 1 < off[f + 1]; ++i) {
      const Real r = (net.pos[i + 1] - net.pos[i]).norm();
      e.stretch += 0.5 * p.KS * (1 - r / p.D) * (1 - r / p.D);
    }
    for (Index i = off[f] + 1; i + 1 < off[f + 1]; ++i) {
      const Vec3 a = net.pos[i - 1] - net.pos[i], b = net.pos[i + 1] - net.pos[i];
      const Real c = std::max<Real>(-1, std::min<Real>(1, a.dot(b) / (a.norm() * b.norm())));
      const Real t = std::acos(c);
      e.bend += 0.5 * p.KB * (t - M_PI) * (t - M_PI);
    }
  }
  const Index n = net.numNodes();
  for (Index i = 0; i < n; ++i)
    for (Index j = i + 1; j < n; ++j) {
      if (j == i + 1 && net.fiberOf(i) == net.fiberOf(j)) continue;
      const Vec3 d0 = net.pos[j] - net.pos[i];
      const Vec3 s0 = (net.cell().invHSize() * d0).array().round().matrix();
      for (int a = -2; a <= 2; ++a)
        for (int b = -2; b <= 2; ++b)
          for (int c = -2; c <= 2; ++c) {
            const Vec3 d = d0 - h * (s0 + Vec3(a, b, c));
            const Real r = d.norm();
            if (r < p.D) e.contact += 0.5 * p.KI * std::pow(1 - r / p.D, 2.5);
          }
    }
  return e;
}

}  // namespace

// ---- bending: straight, almost straight, folded ------------------------------------------

TEST(HardCases, StraightTripleExactlyPiHasZeroEnergyAndForce) {
  FiberNetwork net = oneFiber({Vec3(4, 5, 5), Vec3(5, 5, 5), Vec3(6, 5, 5)}, params());
  const Energies e = energyOf(net);
  EXPECT_EQ(e.bend, 0.0);
  EXPECT_EQ(e.stretch, 0.0);
  for (const Vec3& f : net.force) EXPECT_EQ(f.norm(), 0.0);
  // E ~ phi^2 is smooth through straight: finite differences agree (gradient 0)
  for (const Vec3& f : net.force) EXPECT_TRUE(f.allFinite());
  net.computeForces();
  Real err = 0;
  const Real hstep = 1e-5;
  for (Index i = 0; i < 3; ++i)
    for (int k = 0; k < 3; ++k) {
      const Real x0 = net.pos[i][k];
      net.pos[i][k] = x0 + hstep;
      const Real ep = energyOf(net).total();
      net.pos[i][k] = x0 - hstep;
      const Real em = energyOf(net).total();
      net.pos[i][k] = x0;
      err = std::max(err, std::abs(ep - em) / (2 * hstep));
    }
  EXPECT_LT(err, 1e-9);
}

TEST(HardCases, TripleOneEMinus12FromStraight) {
  const Real eps = 1e-12;
  // theta = pi - eps built from eps itself (M_PI - eps would round eps by ~4e-4)
  FiberNetwork net = oneFiber({Vec3(1, 0, 0), Vec3(0, 0, 0), Vec3(-std::cos(eps), std::sin(eps), 0)}, params(1, 2, 1));
  const Energies e = energyOf(net);
  // phi = eps: E = KB/2 eps^2, |F_end| = KB eps / D, perpendicular to its arm
  EXPECT_NEAR(e.bend / (0.5 * 2 * eps * eps), 1.0, 1e-6);
  EXPECT_NEAR(net.force[0].norm() / (2 * eps), 1.0, 1e-6);
  EXPECT_NEAR(net.force[2].norm() / (2 * eps), 1.0, 1e-6);
  EXPECT_LT(std::abs(net.force[0].x()), 1e-20);  // perpendicular to a = +x
  EXPECT_LT(totalForce(net).norm(), 1e-24);
  // a power-of-two step keeps x +- h exact, so rounding of the coordinates (~1e-16 absolute,
  // large against forces of 1e-12) does not enter the difference quotient
  EXPECT_LT(fdRelativeError(net, std::ldexp(1.0, -20)), 1e-6);
}

TEST(HardCases, FoldedTriples) {
  for (Real theta : {1e-3, 1e-8}) {
    SCOPED_TRACE(theta);
    FiberNetwork net = oneFiber(triple(theta), params());
    const Energies e = energyOf(net);
    ASSERT_TRUE(allFinite(net.force));
    const Real r02 = 2 * std::sin(0.5 * theta);  // distance of the end nodes (|i-j| = 2: Hertz)
    EXPECT_NEAR(e.bend, 0.5 * (M_PI - theta) * (M_PI - theta), 1e-12);
    EXPECT_NEAR(e.contact, 0.5 * std::pow(1 - r02, 2.5), 1e-12);
    EXPECT_LT(e.stretch, 1e-28);
    EXPECT_LT(totalForce(net).norm(), 1e-12);
    // |F_end| <= bend K_B pi / D + Hertz 1.25 K_I / D
    for (const Vec3& f : net.force) EXPECT_LT(f.norm(), 2 * (M_PI + 1.25));
    // finite differences with a step well below the fold's length scale (D theta)
    EXPECT_LT(fdRelativeError(net, theta * 1e-3), theta > 1e-6 ? 1e-6 : 1e-3);
  }
}

TEST(HardCases, ExactlyFoldedTripleIsFinite) {
  FiberNetwork net = oneFiber(triple(0.0), params());
  const Energies e = energyOf(net);
  ASSERT_TRUE(allFinite(net.force));
  EXPECT_NEAR(e.bend, 0.5 * M_PI * M_PI, 1e-14);
  EXPECT_NEAR(e.contact, 0.5, 1e-14);  // end nodes coincide: r = 0
  EXPECT_LT(totalForce(net).norm(), 1e-14);
  // bend cusp gets zero force; the coincident ends push apart along +-x, 1.25 K_I / D
  EXPECT_NEAR((net.force[2] - net.force[0]).norm(), 2 * 1.25, 1e-12);
}

// ---- coincident nodes -------------------------------------------------------------------

TEST(HardCases, CoincidentConsecutiveNodes) {
  FiberNetwork net = oneFiber({Vec3(5, 5, 5), Vec3(5, 5, 5)}, params(3, 1, 1));
  const Energies e = energyOf(net);
  ASSERT_TRUE(allFinite(net.force));
  EXPECT_DOUBLE_EQ(e.stretch, 1.5);  // KS/2
  EXPECT_EQ(e.contact, 0.0);         // consecutive: no Hertz
  EXPECT_DOUBLE_EQ(net.force[1].norm(), 3.0);  // KS / D
  EXPECT_EQ((net.force[0] + net.force[1]).norm(), 0.0);
  // three coincident nodes: bend (phi = atan2(0, -0) = pi) finite, Hertz between 0 and 2
  FiberNetwork net3 = oneFiber({Vec3(5, 5, 5), Vec3(5, 5, 5), Vec3(5, 5, 5)}, params());
  const Energies e3 = energyOf(net3);
  EXPECT_TRUE(allFinite(net3.force));
  EXPECT_TRUE(std::isfinite(e3.total()));
  EXPECT_LT(totalForce(net3).norm(), 1e-14);
}

TEST(HardCases, CoincidentNonConsecutiveNodes) {
  // two single-node fibers on top of each other, and across the periodic boundary
  for (const Vec3& shift : {Vec3(0, 0, 0), Vec3(10, 0, -10)}) {
    FiberNetwork net(PeriodicCell(10 * Mat3::Identity()), {Vec3(1, 2, 3), Vec3(1, 2, 3) + shift}, {0, 1, 2}, params(1, 1, 2));
    const Energies e = energyOf(net);
    ASSERT_TRUE(allFinite(net.force));
    EXPECT_NEAR(e.contact, 1.0, 1e-14);  // KI/2 at r = 0
    EXPECT_NEAR(net.force[1].norm(), 1.25 * 2, 1e-12);
    EXPECT_LT((net.force[0] + net.force[1]).norm(), 1e-12);
  }
}

TEST(HardCases, CoincidentPairsPushTheLaterNodeAlongPlusX) {
  // six pairs of coincident single-node fibers, apart from each other: more entries than
  // one vector step of the Hertz pass packs; the node of the higher index gets the force the
  // law gives its j (+x), the other its opposite, exactly
  std::vector<Vec3> x;
  std::vector<Index> off{0};
  for (int k = 0; k < 6; ++k)
    for (int twice = 0; twice < 2; ++twice) {
      x.push_back(Vec3(1 + 3 * k, 2 + (k % 3), 3 + 2 * (k % 2)));
      off.push_back(static_cast<Index>(x.size()));
    }
  FiberNetwork net(PeriodicCell(20 * Mat3::Identity()), x, off, params(1, 1, 2));
  energyOf(net);
  Vec3 fj;
  law::hertz(Vec3::Zero(), 0, 1.0, 2.0, fj);
  for (Index k = 0; k < 6; ++k) {
    SCOPED_TRACE(k);
    EXPECT_EQ(net.force[2 * k + 1], fj);
    EXPECT_EQ(net.force[2 * k], -fj);
  }
}

// ---- stiffness extremes -----------------------------------------------------------------

TEST(HardCases, VeryStiffAndVeryFlexibleFibers) {
  struct Row {
    Real KS, KB, KI;
  };
  for (const Row& r : {Row{100, 1, 100}, Row{1, 1e-4, 1}, Row{1, 0, 1}, Row{1e4, 1, 1e4}}) {
    SCOPED_TRACE(r.KB);
    auto net = randomNetwork(12, 8, 0.3, 7, params(r.KS, r.KB, r.KI));
    jiggle(*net, 0.05, 3);
    const Energies e = energyOf(*net);
    ASSERT_TRUE(std::isfinite(e.total()));
    ASSERT_GT(e.contact, 0.0);  // contacts present
    const Energies ref = bruteEnergy(*net);
    EXPECT_NEAR(e.stretch, ref.stretch, 1e-12 * (1 + ref.stretch));
    EXPECT_NEAR(e.bend, ref.bend, 1e-9 * (1 + ref.bend));
    EXPECT_NEAR(e.contact, ref.contact, 1e-12 * (1 + ref.contact));
    EXPECT_LT(fdRelativeError(*net, 1e-6), 1e-6);
  }
}

// ---- periodicity --------------------------------------------------------------------------

TEST(HardCases, StraightFiberLongerThanCellHasNoBondedEnergy) {
  // 25 nodes (24 D long) along an irrational direction in a 6 D cube: wraps ~4 times
  const Vec3 u = Vec3(1, 0.37, 0.21).normalized();
  std::vector<Vec3> x;
  for (int k = 0; k < 25; ++k) x.push_back(Vec3(0.3, 0.2, 0.1) + k * u);
  FiberNetwork net = oneFiber(x, params(), 6.0);
  const Energies e = energyOf(net);
  EXPECT_LT(e.stretch, 1e-28);
  EXPECT_LT(e.bend, 1e-24);
  const Energies ref = bruteEnergy(net);
  EXPECT_NEAR(e.contact, ref.contact, 1e-12);
  // bonded forces vanish; only its own periodic images can push it
  if (ref.contact == 0) {
    for (const Vec3& f : net.force) EXPECT_LT(f.norm(), 1e-12);
  }
}

TEST(HardCases, WrappingFibersMatchFiniteDifferencesAndImageSum) {
  // bent, jiggled fibers of 20 nodes in a 5 D cube: each crosses the cell several times
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<Real> u(-1, 1);
  std::vector<Vec3> x;
  std::vector<Index> off{0};
  for (int f = 0; f < 3; ++f) {
    Vec3 p(2.5 + u(rng), 2.5 + u(rng), 2.5 + u(rng)), dir = Vec3(u(rng), u(rng), u(rng)).normalized();
    for (int k = 0; k < 20; ++k) {
      x.push_back(p);
      dir = (dir + 0.3 * Vec3(u(rng), u(rng), u(rng))).normalized();
      p += (1 + 0.05 * u(rng)) * dir;
    }
    off.push_back(off.back() + 20);
  }
  FiberNetwork net(PeriodicCell(5 * Mat3::Identity()), x, off, params());
  const Energies e = energyOf(net);
  const Energies ref = bruteEnergy(net);
  ASSERT_GT(ref.contact, 0.0);
  EXPECT_NEAR(e.stretch, ref.stretch, 1e-12);
  EXPECT_NEAR(e.bend, ref.bend, 1e-9);
  EXPECT_NEAR(e.contact, ref.contact, 1e-12 * (1 + ref.contact));
  EXPECT_LT(fdRelativeError(net, 1e-6), 1e-6);
}

TEST(HardCases, SheardCellMatchesFiniteDifferencesAndImageSum) {
  Mat3 h;
  h << 7, 2.5, -1.0,  //
      0, 6.5, 1.5,    //
      0.5, 0, 7.2;
  auto gen = randomNetwork(10, 6, 0.25, 5, params());
  // map the cube's fractional coordinates into the sheared cell
  const Mat3 F = h * gen->cell().invHSize();
  std::vector<Vec3> x;
  for (const Vec3& p : gen->pos) x.push_back(F * p);
  // restore unit bond lengths along each fiber (keep the first node, the mapped directions)
  for (Index f = 0; f < gen->numFibers(); ++f)
    for (Index i = gen->fiberOffsets()[f] + 1; i < gen->fiberOffsets()[f + 1]; ++i)
      x[i] = x[i - 1] + (F * (gen->pos[i] - gen->pos[i - 1])).normalized();
  FiberNetwork net(PeriodicCell(h), x, gen->fiberOffsets(), params(2, 1, 3));
  ASSERT_FALSE(net.cell().isOrthorhombic());
  jiggle(net, 0.05, 9);
  const Energies e = energyOf(net);
  const Energies ref = bruteEnergy(net);
  ASSERT_GT(ref.contact, 0.0);
  EXPECT_NEAR(e.contact, ref.contact, 1e-12 * (1 + ref.contact));
  EXPECT_NEAR(e.stretch, ref.stretch, 1e-12);
  EXPECT_LT(fdRelativeError(net, 1e-6), 1e-6);
  EXPECT_LT(totalForce(net).norm(), 1e-10);
}

// ---- degenerate topologies ------------------------------------------------------------------

TEST(HardCases, TwoNodeFibersHaveNoBending) {
  auto net = randomNetwork(30, 2, 0.3, 2, params());
  jiggle(*net, 0.1, 4);
  const Energies e = energyOf(*net);
  EXPECT_EQ(e.bend, 0.0);
  EXPECT_GT(e.stretch, 0.0);
  const Energies ref = bruteEnergy(*net);
  EXPECT_NEAR(e.contact, ref.contact, 1e-12 * (1 + ref.contact));
  EXPECT_LT(fdRelativeError(*net, 1e-6), 1e-6);
}

TEST(HardCases, SingleFiberSelfContact) {
  // a helix-like coil folding back on itself: |i - j| >= 2 pairs of one fiber interact
  std::vector<Vec3> x;
  for (int k = 0; k < 16; ++k) {
    const Real t = 0.9 * k;
    x.push_back(Vec3(10 + 0.8 * std::cos(t), 10 + 0.8 * std::sin(t), 10 + 0.12 * k));
  }
  FiberNetwork net = oneFiber(x, params(), 20);
  EXPECT_EQ(net.numFibers(), 1);
  const Energies e = energyOf(net);
  const Energies ref = bruteEnergy(net);
  ASSERT_GT(ref.contact, 0.0);
  EXPECT_NEAR(e.contact, ref.contact, 1e-12 * (1 + ref.contact));
  EXPECT_NEAR(e.bend, ref.bend, 1e-9);
  EXPECT_LT(fdRelativeError(net, 1e-6), 1e-6);
  EXPECT_LT(totalForce(net).norm(), 1e-12);
}

TEST(HardCases, SingleNodeFiberAlone) {
  FiberNetwork net = oneFiber({Vec3(1, 1, 1)}, params(), 3);
  const Energies e = energyOf(net);
  EXPECT_EQ(e.total(), 0.0);
  EXPECT_EQ(net.force[0].norm(), 0.0);
}
