// Unit tests of the cross-links (core/CrossLinks.hpp, forces/CrossLinkForces.hpp): the law
// against finite differences, the network's forces = -dE/dx with bonds (across the periodic
// boundary too), the virial = -dE/dV, the same force bits at one and two threads and for every
// way of summing a half list, the choice of contacts, and a two-fiber cross-link under tension
// against the spring's analytic extension. Tier: unit (< 1 s each).
#include "core/Contacts.hpp"
#include "core/CrossLinks.hpp"
#include "core/NetworkGenerator.hpp"
#include "forces/CrossLinkForces.hpp"
#include "forces/ForcePassVariants.hpp"
#include "relax/FireIntegrator.hpp"
#include "relax/QuenchedVerletIntegrator.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <functional>
#include <omp.h>
#include <random>

using namespace yadefiber;

namespace {

Real richardson(const std::function<Real(Real)>& f, Real h) {
  auto g = [&](Real s) { return (f(s) - f(-s)) / (2 * s); };
  return (4 * g(0.5 * h) - g(h)) / 3;
}

Real totalEnergy(FiberNetwork& net) {
  Energies e;
  net.computeForces(&e);
  return e.total();
}

/// A compressed random network with all its contacts cross-linked (K_X = kx), then shaken so
/// that the bonds are stretched and compressed.
std::shared_ptr<FiberNetwork> crossLinkedNetwork(Index nFibers, Index alpha, Real density, std::uint64_t seed,
                                                 Real kx, Real shake, Real D = 1) {
  FiberParams p;
  p.D = D;
  p.KS = 3;
  p.KB = 1;
  p.KI = 2;
  auto net = randomNetwork(nFibers, alpha, density, seed, p);
  net->crossLinks.setKX(kx);
  crossLinkContacts(*net, 1.0, 0, 0.996 * D);
  std::mt19937_64 rng(seed * 7 + 1);
  std::uniform_real_distribution<Real> u(-shake * D, shake * D);
  for (auto& x : net->pos) x += Vec3(u(rng), u(rng), u(rng));
  return net;
}

/// Bonds whose unwrapped node separation is not its minimum image (they cross the boundary).
Index bondsAcrossBoundary(const FiberNetwork& net) {
  Index k = 0;
  for (const CrossLink& b : net.crossLinks.bonds()) {
    const Vec3 d = net.pos[b.j] - net.pos[b.i];
    if ((net.cell().minImage(d) - d).norm() > 1e-9) ++k;
  }
  return k;
}

}  // namespace

struct LawRow {
  const char* name;
  Vec3 d;
  Real r0, D, KX, energy;  // expected E = K_X/2 ((r - r0)/D)^2
};

TEST(CrossLinkLaw, EnergyAndForceAgainstFormulaAndFiniteDifferences) {
  const LawRow rows[] = {
      {"stretched", Vec3(0.6, 0.8, 0), 0.9, 1, 2, 0.5 * 2 * 0.01},
      {"compressed", Vec3(0, 0, 0.7), 0.9, 1, 1, 0.5 * 0.04},
      {"at rest", Vec3(0.3, 0.4, 0), 0.5, 1, 5, 0},
      {"D = 2", Vec3(1.2, 1.6, 0), 1.5, 2, 3, 0.5 * 3 * 0.0625},
      {"oblique", Vec3(0.3, -0.5, 0.7), 0.7, 1.3, 0.7, 0.5 * 0.7 * std::pow((std::sqrt(0.83) - 0.7) / 1.3, 2)},
  };
  for (const auto& row : rows) {
    SCOPED_TRACE(row.name);
    Vec3 f;
    EXPECT_NEAR(law::crossLink(row.d, row.r0, row.D, row.KX, f), row.energy, 1e-14);
    for (int k = 0; k < 3; ++k) {
      auto E = [&](Real t) {
        Vec3 d = row.d, g;
        d[k] += t;
        return law::crossLink(d, row.r0, row.D, row.KX, g);
      };
      EXPECT_NEAR(f[k], -richardson(E, 1e-4), 1e-9) << "component " << k;
    }
    // |F| = K_X |r - r0| / D^2
    EXPECT_NEAR(f.norm(), row.KX * std::abs(row.d.norm() - row.r0) / (row.D * row.D), 1e-14);
  }
  Vec3 f;  // coincident nodes: a finite push along +x
  law::crossLink(Vec3::Zero(), 0.5, 1, 1, f);
  EXPECT_EQ(f, Vec3(0.5, 0, 0));
}

TEST(CrossLinks, StoreValidatesAndKeepsRowsSorted) {
  CrossLinks x;
  EXPECT_TRUE(x.empty());
  EXPECT_TRUE(x.nodeBegin().empty());
  x.assign({{3, 5, 0.9}, {0, 5, 0.8}, {1, 3, 0.7}}, 6);
  ASSERT_EQ(x.size(), 3);
  // node 5's row: partners 0 then 3; node 3's: 1 then 5
  const auto& b = x.nodeBegin();
  ASSERT_EQ(b[6] - b[5], 2u);
  EXPECT_EQ(x.partners()[b[5]], 0);
  EXPECT_EQ(x.restLengths()[b[5]], 0.8);
  EXPECT_EQ(x.partners()[b[5] + 1], 3);
  EXPECT_EQ(x.partners()[b[3]], 1);
  EXPECT_EQ(x.partners()[b[3] + 1], 5);
  EXPECT_THROW(x.assign({{2, 2, 0.9}}, 6), std::invalid_argument);      // i < j
  EXPECT_THROW(x.assign({{2, 6, 0.9}}, 6), std::invalid_argument);      // beyond the nodes
  EXPECT_THROW(x.assign({{1, 2, -0.1}}, 6), std::invalid_argument);     // r0 < 0
  EXPECT_THROW(x.assign({{1, 2, NAN}}, 6), std::invalid_argument);      // r0 not finite
  EXPECT_THROW(x.assign({{1, 2, 1}, {1, 2, 1}}, 6), std::invalid_argument);  // twice
  EXPECT_EQ(x.size(), 3);  // (unchanged by the refused ones)
  EXPECT_EQ(x.add({{0, 5, 1.0}, {2, 4, 1.0}}, 6), 1);  // (0, 5) is bonded already
  EXPECT_EQ(x.size(), 4);
  EXPECT_THROW(x.setKX(-1), std::invalid_argument);
  EXPECT_THROW(x.setKX(INFINITY), std::invalid_argument);
  x.clear();
  EXPECT_TRUE(x.empty());
}

TEST(CrossLinks, ContactsChosenAtRandomOrAll) {
  auto net = randomNetwork(60, 10, 0.35, 4, FiberParams());
  const ContactStats stats = countContacts(*net, 0.996);
  const Index C = stats.numContacts;
  ASSERT_GT(C, 20);
  // all: one bond per contact, at its closest pair, rest length = its distance now
  FiberNetwork all = *net;
  EXPECT_EQ(crossLinkContacts(all, 1.0, 0, 0.996), C);
  for (std::size_t k = 0; k < stats.contacts.size(); ++k) {
    const Contact& c = stats.contacts[k];
    const CrossLink& b = all.crossLinks.bonds()[k];
    EXPECT_EQ(b.i, c.closestI);
    EXPECT_EQ(b.j, c.closestJ);
    EXPECT_EQ(b.r0, all.cell().minImage(all.pos[b.j] - all.pos[b.i]).norm());
    EXPECT_LT(b.r0, 0.996);
  }
  EXPECT_EQ(crossLinkContacts(all, 1.0, 0, 0.996), 0);  // every contact is bonded already
  // a fraction: round(f C) distinct contacts, the same for the same seed, others for another
  auto chosen = [&](Real f, std::uint64_t seed) {
    FiberNetwork c = *net;
    EXPECT_EQ(crossLinkContacts(c, f, seed, 0.996), std::llround(f * C));
    return c.crossLinks.bonds();
  };
  const auto a = chosen(0.4, 7), b = chosen(0.4, 7), o = chosen(0.4, 8);
  ASSERT_EQ(a.size(), b.size());
  bool same = true, differs = false;
  for (std::size_t k = 0; k < a.size(); ++k) {
    same = same && a[k].i == b[k].i && a[k].j == b[k].j;
    differs = differs || a[k].i != o[k].i || a[k].j != o[k].j;
  }
  EXPECT_TRUE(same);
  EXPECT_TRUE(differs);
  EXPECT_TRUE(chosen(0.0, 1).empty());
  // no self-contacts when asked
  FiberNetwork noSelf = *net;
  const Index self = std::count_if(stats.contacts.begin(), stats.contacts.end(),
                                   [](const Contact& c) { return c.fiberI == c.fiberJ; });
  EXPECT_EQ(crossLinkContacts(noSelf, 1.0, 0, 0.996, false), C - self);
  for (const CrossLink& x : noSelf.crossLinks.bonds()) EXPECT_NE(noSelf.fiberOf(x.i), noSelf.fiberOf(x.j));
  // bad input
  FiberNetwork bad = *net;
  EXPECT_THROW(crossLinkContacts(bad, -0.1, 0, 0.996), std::invalid_argument);
  EXPECT_THROW(crossLinkContacts(bad, 1.5, 0, 0.996), std::invalid_argument);
  EXPECT_THROW(crossLinkContacts(bad, NAN, 0, 0.996), std::invalid_argument);
  EXPECT_THROW(crossLinkContacts(bad, 0.5, 0, 1.2), std::invalid_argument);
  EXPECT_TRUE(bad.crossLinks.empty());
}

TEST(CrossLinks, ClosestPairOfEachContact) {
  // two fibers crossing at a shallow angle: a contact of several close pairs, bonded at the
  // pair closest now (not the lowest-index one)
  const Index n = 12;
  std::vector<Vec3> pos;
  for (Index k = 0; k < n; ++k) pos.emplace_back(10 + k, 10, 10);
  for (Index k = 0; k < n; ++k) pos.emplace_back(10 + k, 10 + 0.1 * (k - 7.3), 10.3);
  FiberNetwork net(PeriodicCell(30 * Mat3::Identity()), pos, {0, n, 2 * n}, FiberParams());
  const ContactStats s = countContacts(net, 0.996);
  ASSERT_EQ(s.numContacts, 1);
  ASSERT_GT(s.contacts[0].numPairs, 3);
  EXPECT_EQ(s.contacts[0].closestI, 7);
  EXPECT_EQ(s.contacts[0].closestJ, n + 7);
  EXPECT_NE(s.contacts[0].i, 7);
}

TEST(CrossLinks, ForcesAreMinusTheEnergyGradient) {
  // the cell is small enough for bonds across the boundary; orthorhombic and sheared
  for (const Real shear : {0.0, 0.2}) {
    SCOPED_TRACE(shear);
    auto net = crossLinkedNetwork(20, 8, 0.35, 3, 1.7, 0.08, 1.3);
    if (shear != 0) {
      Mat3 h = net->cell().hSize();
      h(0, 2) += shear * h(2, 2);
      net->deformCell(h, AffineMode::FiberCentres);
    }
    ASSERT_GT(net->crossLinks.size(), 10);
    ASSERT_GT(bondsAcrossBoundary(*net), 0);
    Energies e;
    net->computeForces(&e);
    ASSERT_GT(e.crosslink, 0);
    const std::vector<Vec3> F = net->force;
    Real scale = 0;
    for (const Vec3& f : F) scale = std::max(scale, f.cwiseAbs().maxCoeff());
    // every node of every fourth bond, and its fiber neighbours
    for (std::size_t k = 0; k < net->crossLinks.bonds().size(); k += 4)
      for (Index i : {net->crossLinks.bonds()[k].i, net->crossLinks.bonds()[k].j})
        for (int c = 0; c < 3; ++c) {
          FiberNetwork probe = *net;
          auto E = [&](Real t) {
            probe.pos[i][c] = net->pos[i][c] + t;
            return totalEnergy(probe);
          };
          EXPECT_NEAR(F[i][c], -richardson(E, 1e-5), 1e-7 * scale) << "node " << i << " component " << c;
        }
    // momentum: internal forces sum to zero
    Vec3 sum = Vec3::Zero();
    for (const Vec3& f : F) sum += f;
    EXPECT_LT(sum.cwiseAbs().maxCoeff(), 1e-10 * scale * std::sqrt(static_cast<Real>(F.size())));
  }
}

TEST(CrossLinks, EnergyTermAndPerFiberShares) {
  auto net = crossLinkedNetwork(20, 8, 0.35, 5, 2.0, 0.05);
  Energies e;
  std::vector<Energies> per;
  net->computeForces(&e, nullptr, &per);
  Real direct = 0, fromFibers = 0;
  for (const CrossLink& b : net->crossLinks.bonds()) {
    const Real r = net->cell().minImage(net->pos[b.j] - net->pos[b.i]).norm();
    direct += 0.5 * 2.0 * (r - b.r0) * (r - b.r0);
  }
  for (const Energies& p : per) fromFibers += p.crosslink;
  EXPECT_NEAR(e.crosslink, direct, 1e-12 * direct);
  EXPECT_NEAR(fromFibers, direct, 1e-12 * direct);
  EXPECT_EQ(e.total(), e.stretch + e.bend + e.contact + e.crosslink);
  // removing them removes the term and its forces
  net->crossLinks.clear();
  net->computeForces(&e);
  EXPECT_EQ(e.crosslink, 0);
}

TEST(CrossLinks, PressureAndStressAreEnergyDerivatives) {
  for (const Real shear : {0.0, 0.25}) {
    SCOPED_TRACE(shear);
    auto net = crossLinkedNetwork(20, 8, 0.35, 6, 1.5, 0.08);
    if (shear != 0) {
      Mat3 h = net->cell().hSize();
      h(1, 2) += shear * h(2, 2);
      net->deformCell(h, AffineMode::FiberCentres);
    }
    ASSERT_GT(bondsAcrossBoundary(*net), 0);
    // the bonds' share of the virial alone: W with bonds minus W without
    FiberNetwork bare = *net;
    bare.crossLinks.clear();
    Mat3 w, w0;
    net->computeForces(nullptr, &w);
    bare.computeForces(nullptr, &w0);
    ASSERT_GT((w - w0).cwiseAbs().maxCoeff(), 1e-3 * w.cwiseAbs().maxCoeff());
    auto energyAfter = [&](const Mat3& F) {
      FiberNetwork c = *net;
      c.deformCell(F * net->cell().hSize(), AffineMode::Nodes);
      return totalEnergy(c);
    };
    const Real V = net->cell().volume();
    const Real P = net->pressure();
    const Real fdP = -richardson([&](Real t) { return energyAfter((1 + t) * Mat3::Identity()); }, 1e-4) / (3 * V);
    EXPECT_NEAR(P, fdP, 1e-6 * std::abs(fdP));
    const Mat3 sigma = net->stress();
    const Real scale = sigma.cwiseAbs().maxCoeff();
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b) {
        const Real fd = richardson(
                            [&](Real t) {
                              Mat3 F = Mat3::Identity();
                              F(a, b) += t;
                              return energyAfter(F);
                            },
                            1e-4) /
                        V;
        EXPECT_NEAR(sigma(b, a), fd, 1e-6 * scale) << "component (" << b << ", " << a << ")";
      }
  }
}

TEST(CrossLinks, ForcesKeepTheirBitsAtOneAndTwoThreadsAndEverySum) {
  auto net = crossLinkedNetwork(150, 20, 0.3, 8, 1.0, 0.05);
  ASSERT_GE(net->numNodes(), kParallelMinNodes);
  ASSERT_GT(net->crossLinks.size(), 100);
  const int saved = omp_get_max_threads();
  auto forcesWith = [&](int threads, HalfListSums how) {
    omp_set_num_threads(threads);
    FiberNetwork c = *net;
    variants::setHalfListSums(c, how);
    c.computeForces();
    c.computeForces();  // (Auto: the second pass chooses by the first's count)
    return c.force;
  };
  const std::vector<Vec3> one = forcesWith(1, HalfListSums::Auto);  // a half list
  const std::vector<Vec3> two = forcesWith(2, HalfListSums::Auto);  // the full list, two threads
  const std::vector<Vec3> dense = forcesWith(1, HalfListSums::Dense);
  const std::vector<Vec3> perBlock = forcesWith(1, HalfListSums::PerBlock);
  omp_set_num_threads(saved);
  auto same = [](const std::vector<Vec3>& a, const std::vector<Vec3>& b) {
    return std::memcmp(a.data(), b.data(), a.size() * sizeof(Vec3)) == 0;
  };
  EXPECT_TRUE(same(one, two));
  EXPECT_TRUE(same(one, dense));
  EXPECT_TRUE(same(one, perBlock));
  // and the bonds are in them
  FiberNetwork bare = *net;
  bare.crossLinks.clear();
  bare.computeForces();
  EXPECT_FALSE(same(one, bare.force));
}

TEST(CrossLinks, IntegratorsRunTheSameBitsAtOneAndTwoThreads) {
  // a cross-linked network runs on the shared arrays (no split run, whose private copies hold
  // only a thread's nodes and their list partners): the same minimisation at any thread count
  auto net = crossLinkedNetwork(150, 20, 0.3, 9, 1.0, 0.02);
  const int saved = omp_get_max_threads();
  auto run = [&](int threads, bool fire) {
    omp_set_num_threads(threads);
    FiberNetwork c = *net;
    if (fire) {
      FireIntegrator f;
      f.run(c, 60);
    } else {
      QuenchedVerletIntegrator q;
      q.run(c, 60);
    }
    return c.pos;
  };
  for (const bool fire : {true, false}) {
    SCOPED_TRACE(fire ? "FIRE" : "quenched Verlet");
    const auto a = run(1, fire), b = run(2, fire);
    EXPECT_EQ(std::memcmp(a.data(), b.data(), a.size() * sizeof(Vec3)), 0);
    EXPECT_NE(std::memcmp(a.data(), net->pos.data(), a.size() * sizeof(Vec3)), 0);  // (it moved)
  }
  omp_set_num_threads(saved);
}

TEST(CrossLinks, TwoFibersHeldTogetherUnderTension) {
  // Two straight fibers crossing at right angles, 0.9 D apart at their middle nodes, bonded
  // there; every node of one pulled by +F/n along z, every node of the other by -F/n. At
  // equilibrium the bond carries F, so its length is r0 + F D^2 / K_X (beyond D: no Hertz
  // force left), whatever the fibers' bending.
  const Real D = 1.5, KX = 2, r0 = 0.9 * D;
  const Real F = 0.5 * KX / D;  // extension F D^2 / K_X = 0.5 D
  const Index n = 9, mid = 4;
  std::vector<Vec3> pos;
  for (Index k = 0; k < n; ++k) pos.emplace_back(20 + D * (k - mid), 20, 20);
  for (Index k = 0; k < n; ++k) pos.emplace_back(20, 20 + D * (k - mid), 20 + r0);
  FiberParams p;
  p.D = D;
  FiberNetwork net(PeriodicCell(40 * Mat3::Identity()), pos, {0, n, 2 * n}, p);
  net.crossLinks.setKX(KX);
  ASSERT_EQ(crossLinkContacts(net, 1.0, 0, 0.996 * D), 1);
  ASSERT_EQ(net.crossLinks.bonds()[0].i, mid);
  ASSERT_EQ(net.crossLinks.bonds()[0].j, n + mid);
  std::vector<std::pair<Index, Vec3>> pull;
  for (Index k = 0; k < n; ++k) {
    pull.emplace_back(k, Vec3(0, 0, -F / n));
    pull.emplace_back(n + k, Vec3(0, 0, F / n));
  }
  net.setExternalForces(pull);
  FireIntegrator fire;
  fire.tolerance = 1e-10;
  const RelaxResult r = fire.run(net, 200000);
  ASSERT_TRUE(r.converged) << r.residual;
  const Real length = (net.pos[n + mid] - net.pos[mid]).norm();
  EXPECT_NEAR(length, r0 + F * D * D / KX, 1e-7 * D);
  EXPECT_GT(length, D);
}
