// Unit tests of randomNetwork (NetworkGenerator.hpp): density formula, isotropy of the
// directions, uniform centres, straight fibers spaced D, reproducibility. Tier: unit.
#include "core/NetworkGenerator.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>

using namespace yadefiber;

struct DensityRow {
  const char* name;
  Index nF, alpha;
  Real rho, D;
};

TEST(RandomNetwork, DensityFormulaHoldsExactly) {
  const DensityRow rows[] = {{"alpha 10, rho 0.1", 50, 10, 0.1, 1.0}, {"alpha 2, rho 0.3", 80, 2, 0.3, 1.0},
                             {"alpha 50, rho 0.02, D = 0.7", 7, 50, 0.02, 0.7},
                             {"alpha 25, rho 0.4, D = 2", 40, 25, 0.4, 2.0}};
  for (const auto& row : rows) {
    SCOPED_TRACE(row.name);
    FiberParams p;
    p.D = row.D;
    auto net = randomNetwork(row.nF, row.alpha, row.rho, 3, p);
    // rho = pi D^3 (3 alpha - 1)/12 * N_F / V  =>  V = pi D^3 (3 alpha - 1) N_F / (12 rho)
    const Real V = M_PI * std::pow(row.D, 3) * (3 * row.alpha - 1) * row.nF / (12 * row.rho);
    EXPECT_NEAR(net->cell().volume(), V, 1e-12 * V);
    EXPECT_TRUE(net->cell().isOrthorhombic());
    const Vec3 size = net->cell().size();
    EXPECT_NEAR(size[0], std::cbrt(V), 1e-12 * size[0]);
    EXPECT_DOUBLE_EQ(size[0], size[1]);
    EXPECT_DOUBLE_EQ(size[0], size[2]);
    EXPECT_NEAR(net->density(), row.rho, 1e-12 * row.rho);
    EXPECT_EQ(net->numFibers(), row.nF);
    EXPECT_EQ(net->numNodes(), row.nF * row.alpha);
  }
}

TEST(RandomNetwork, FibersAreStraightWithSpacingD) {
  FiberParams p;
  p.D = 1.3;
  auto net = randomNetwork(60, 12, 0.1, 9, p);
  for (Index f = 0; f < net->numFibers(); ++f) {
    const Index a = net->fiberOffsets()[f];
    ASSERT_EQ(net->fiberSize(f), 12);
    const Vec3 u = (net->pos[a + 1] - net->pos[a]).normalized();
    for (Index i = a; i + 1 < a + 12; ++i) {
      const Vec3 d = net->pos[i + 1] - net->pos[i];
      EXPECT_NEAR(d.norm(), p.D, 1e-12);
      EXPECT_LT((d / d.norm() - u).norm(), 1e-12) << "fiber " << f << " not straight at node " << i;
    }
  }
  Energies e;
  net->computeForces(&e);
  EXPECT_LT(e.stretch, 1e-24);
  EXPECT_LT(e.bend, 1e-24);
}

// Directions: for u uniform on the sphere each component has <u_k^2> = 1/3 and
// Var(u_k^2) = <u_k^4> - 1/9 = 1/5 - 1/9 = 4/45, so the mean over N fibers has standard
// error sqrt(4/45/N). Centres: fractional coordinates uniform in [0, 1) have mean 1/2 (s.e.
// sqrt(1/12/N)) and variance 1/12 (s.e. of the sample variance sqrt(1/180/N), since
// Var((s - 1/2)^2) = 1/80 - 1/144 = 1/180). Each is checked within 4 standard errors
// (a false alarm has probability ~6e-5 per check; the seeds are fixed anyway).
TEST(RandomNetwork, DirectionsIsotropicAndCentresUniform) {
  const Index N = 20000;
  FiberParams p;
  auto net = randomNetwork(N, 3, 0.01, 12345, p);
  const Real edge = net->cell().size()[0];
  Vec3 cos2 = Vec3::Zero(), mean = Vec3::Zero(), sq = Vec3::Zero(), positive = Vec3::Zero();
  for (Index f = 0; f < N; ++f) {
    const Index a = net->fiberOffsets()[f];
    const Vec3 u = (net->pos[a + 2] - net->pos[a]).normalized();
    cos2 += u.cwiseProduct(u);
    for (int k = 0; k < 3; ++k) positive[k] += u[k] > 0;
    const Vec3 c = net->fiberCentre(f);
    for (int k = 0; k < 3; ++k) {
      EXPECT_GE(c[k], 0);
      EXPECT_LT(c[k], edge);
    }
    const Vec3 s = c / edge;
    mean += s;
    sq += (s.array() - 0.5).square().matrix();
  }
  cos2 /= N;
  mean /= N;
  sq /= N;
  positive /= N;
  const Real seCos2 = std::sqrt(4.0 / 45.0 / N), seMean = std::sqrt(1.0 / 12.0 / N), seVar = std::sqrt(1.0 / 180.0 / N);
  for (int k = 0; k < 3; ++k) {
    SCOPED_TRACE("axis " + std::to_string(k));
    EXPECT_NEAR(cos2[k], 1.0 / 3.0, 4 * seCos2);
    EXPECT_NEAR(mean[k], 0.5, 4 * seMean);
    EXPECT_NEAR(sq[k], 1.0 / 12.0, 4 * seVar);
    // no hemisphere preferred: P(u_k > 0) = 1/2, s.e. sqrt(1/4/N)
    EXPECT_NEAR(positive[k], 0.5, 4 * std::sqrt(0.25 / N));
  }
}

TEST(RandomNetwork, SameSeedSameNetworkOtherSeedOtherNetwork) {
  FiberParams p;
  auto a = randomNetwork(30, 10, 0.1, 77, p);
  auto b = randomNetwork(30, 10, 0.1, 77, p);
  auto c = randomNetwork(30, 10, 0.1, 78, p);
  ASSERT_EQ(a->numNodes(), b->numNodes());
  ASSERT_EQ(a->numNodes(), c->numNodes());
  Real diffAB = 0, diffAC = 0;
  for (Index i = 0; i < a->numNodes(); ++i) {
    diffAB = std::max(diffAB, (a->pos[i] - b->pos[i]).cwiseAbs().maxCoeff());
    diffAC = std::max(diffAC, (a->pos[i] - c->pos[i]).cwiseAbs().maxCoeff());
  }
  EXPECT_EQ(diffAB, 0.0);
  EXPECT_GT(diffAC, 0.1);
  // a different seed changes every fiber's centre, not just a few
  Index same = 0;
  for (Index f = 0; f < a->numFibers(); ++f) same += (a->fiberCentre(f) - c->fiberCentre(f)).norm() < 1e-9;
  EXPECT_EQ(same, 0);
}

TEST(RandomNetwork, RejectsBadParameters) {
  FiberParams p;
  EXPECT_THROW(randomNetwork(0, 10, 0.1, 1, p), std::invalid_argument);
  EXPECT_THROW(randomNetwork(10, 1, 0.1, 1, p), std::invalid_argument);
  EXPECT_THROW(randomNetwork(10, 10, 0.0, 1, p), std::invalid_argument);
  EXPECT_THROW(randomNetwork(10, 10, 1.5, 1, p), std::invalid_argument);
  EXPECT_THROW(randomNetwork(1, 2, 0.9, 1, p), std::invalid_argument);  // cell narrower than 2 D
}

// sortFibers renumbers fibers along the Morton curve of their wrapped centres: checked
// against an independent key (bits interleaved one at a time), with the physics unchanged
// (the forces and energies are those of the same fibers, permuted) and the per-node data
// (velocities, fixed nodes, external forces) following their nodes.
TEST(SortFibers, MortonOrderOfCentresWithTheNodesAndTheirDataFollowing) {
  // fibers of unequal length at random places, in placement (not spatial) order
  std::mt19937_64 rng(21);
  std::uniform_real_distribution<Real> u(0, 1);
  const Real L = 14;
  std::vector<Vec3> pos;
  std::vector<Index> off(1, 0);
  for (int f = 0; f < 30; ++f) {
    const Index len = 3 + f % 5;
    const Vec3 c(L * u(rng), L * u(rng), L * u(rng) - L);  // some centres outside the cell
    const Vec3 d = Vec3(u(rng) - 0.5, u(rng) - 0.5, u(rng) - 0.5).normalized();
    for (Index k = 0; k < len; ++k) pos.push_back(c + (static_cast<Real>(k) - 0.5 * static_cast<Real>(len - 1)) * d);
    off.push_back(off.back() + len);
  }
  FiberNetwork net(PeriodicCell(L * Mat3::Identity()), pos, off, FiberParams());
  for (Index i = 0; i < net.numNodes(); ++i) net.vel[i] = Vec3(static_cast<Real>(i), 0, 0);
  net.setFixedNodes({4, 17});
  net.setExternalForces({{9, Vec3(0, 0, 1.5)}});
  Energies e0;
  net.computeForces(&e0);
  const std::vector<Vec3> force0 = net.force;
  const FiberNetwork before = net;

  const std::vector<Index> order = net.sortFibers();
  ASSERT_EQ(static_cast<Index>(order.size()), net.numFibers());
  auto key = [&](const Vec3& centre) {
    Vec3 s = centre / L;
    std::uint64_t b[3], k = 0;
    for (int a = 0; a < 3; ++a) b[a] = static_cast<std::uint64_t>((s[a] - std::floor(s[a])) * (1 << 21));
    for (int bit = 20; bit >= 0; --bit)
      for (int a = 0; a < 3; ++a) k = k << 1 | ((b[a] >> bit) & 1);
    return k;
  };
  std::vector<bool> seen(order.size(), false);
  for (Index f = 0; f < net.numFibers(); ++f) {
    const Index g = order[f];
    ASSERT_FALSE(seen[g]) << "fiber " << g << " twice";
    seen[g] = true;
    ASSERT_EQ(net.fiberSize(f), before.fiberSize(g));
    for (Index k = 0; k < net.fiberSize(f); ++k) {
      const Index i = net.fiberOffsets()[f] + k, j = before.fiberOffsets()[g] + k;
      EXPECT_EQ(net.pos[i], before.pos[j]);
      EXPECT_EQ(net.vel[i], before.vel[j]);
    }
    if (f > 0) {
      EXPECT_LE(key(net.fiberCentre(f - 1)), key(net.fiberCentre(f))) << "fiber " << f;
    }
  }
  // the data of old nodes 4, 17 and 9 moved with them
  auto newIndex = [&](Index j) {
    const Index g = before.fiberOf(j);
    const Index f = std::find(order.begin(), order.end(), g) - order.begin();
    return net.fiberOffsets()[f] + (j - before.fiberOffsets()[g]);
  };
  EXPECT_EQ(net.fixedNodes(), (std::vector<Index>{newIndex(4), newIndex(17)}));
  ASSERT_EQ(net.externalForces().size(), 1u);
  EXPECT_EQ(net.externalForces()[0].first, newIndex(9));
  // the same physics: energies and the forces of every node
  Energies e1;
  net.computeForces(&e1);
  ASSERT_GT(e0.contact, 0) << "the test network has no contact";
  EXPECT_NEAR(e1.stretch, e0.stretch, 1e-12 * (1 + e0.stretch));
  EXPECT_NEAR(e1.bend, e0.bend, 1e-12 * (1 + e0.bend));
  EXPECT_NEAR(e1.contact, e0.contact, 1e-12 * e0.contact);
  for (Index j = 0; j < before.numNodes(); ++j)
    EXPECT_LT((net.force[newIndex(j)] - force0[j]).norm(), 1e-12) << "old node " << j;
  // and the generator's networks come sorted: sorting again changes nothing
  auto gen = randomNetwork(50, 6, 0.1, 8, FiberParams());
  const std::vector<Index> again = gen->sortFibers();
  for (Index f = 0; f < gen->numFibers(); ++f) EXPECT_EQ(again[f], f);
}
