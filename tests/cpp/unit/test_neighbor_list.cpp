// Unit tests of the Verlet list (NeighborList via FiberNetwork::neighbors()) against a
// brute-force O(N^2) search whose minimum image is found independently (explicit search
// over the 64 nearest periodic images, not PeriodicCell::minImage), and of the Hertz forces
// computed through the list against the same brute force. Tier: unit (< 1 s each).
// Every listed node's partners must also be in ascending index order (the force sum depends
// on it), and the list must not depend on the number of threads.
#include "core/FiberNetwork.hpp"
#include "core/NetworkGenerator.hpp"

#include <gtest/gtest.h>
#ifdef _OPENMP
#include <omp.h>
#endif

#include <algorithm>
#include <cmath>
#include <random>
#include <set>

using namespace yadefiber;

namespace {

/// Shortest periodic image of d: d is first brought near the cell (unwrapped fibers can be
/// several cells long), then every shift h m with m in {-2..1}^3 is tried (fractional part in [0, 1)).
Vec3 bruteMinImage(const Mat3& h, const Vec3& d0) {
  Vec3 s = h.inverse() * d0;
  for (int k = 0; k < 3; ++k) s[k] = std::floor(s[k]);
  const Vec3 d = d0 - h * s;
  Vec3 best = d;
  for (int a = -2; a <= 1; ++a)
    for (int b = -2; b <= 1; ++b)
      for (int c = -2; c <= 1; ++c) {
        const Vec3 t = d + h * Vec3(a, b, c);
        if (t.squaredNorm() < best.squaredNorm()) best = t;
      }
  return best;
}

/// Consecutive on one fiber, from the fiber offsets (independent of FiberNetwork::links()).
bool bonded(const FiberNetwork& net, Index i, Index j) {
  return std::abs(i - j) == 1 && net.fiberOf(i) == net.fiberOf(j);
}

/// All ordered non-consecutive pairs (i, j), i != j, closer than rc.
std::set<std::pair<Index, Index>> brutePairs(const FiberNetwork& net, Real rc) {
  std::set<std::pair<Index, Index>> s;
  const Mat3& h = net.cell().hSize();
  for (Index i = 0; i < net.numNodes(); ++i)
    for (Index j = 0; j < net.numNodes(); ++j) {
      if (i == j || bonded(net, i, j)) continue;
      if (bruteMinImage(h, net.pos[j] - net.pos[i]).norm() < rc) s.emplace(i, j);
    }
  return s;
}

/// True when every node's partners are in strictly ascending order.
bool ascending(const NeighborList& nl) {
  for (std::size_t i = 0; i + 1 < nl.offsets().size(); ++i)
    for (std::uint64_t k = nl.offsets()[i] + 1; k < nl.offsets()[i + 1]; ++k)
      if (!(nl.neighbors()[k - 1] < nl.neighbors()[k])) return false;
  return true;
}

/// The most partners of any node.
std::uint64_t mostPartners(const NeighborList& nl) {
  std::uint64_t m = 0;
  for (std::size_t i = 0; i + 1 < nl.offsets().size(); ++i) m = std::max(m, nl.offsets()[i + 1] - nl.offsets()[i]);
  return m;
}

/// The ordered pairs (i, j) of a list: its entries, and for a half list their mirror images
/// too. An entry j <= i of a half list is given as (-1, -1), which no brute-force set holds.
std::set<std::pair<Index, Index>> listedPairs(const NeighborList& nl) {
  std::set<std::pair<Index, Index>> s;
  const auto& off = nl.offsets();
  const auto& nb = nl.neighbors();
  for (Index i = 0; i + 1 < static_cast<Index>(off.size()); ++i)
    for (std::uint64_t k = off[i]; k < off[i + 1]; ++k) {
      const Index j = nb[k];
      if (!nl.half()) {
        s.emplace(i, j);
      } else if (j > i) {
        s.emplace(i, j);
        s.emplace(j, i);
      } else {
        s.emplace(-1, -1);
      }
    }
  return s;
}
std::set<std::pair<Index, Index>> listedPairs(const FiberNetwork& net) { return listedPairs(net.neighbors()); }

/// Ordered pairs a list without duplicates gives: its entries, twice for a half list.
std::size_t distinctPairs(const NeighborList& nl) { return (nl.half() ? 2 : 1) * nl.neighbors().size(); }

/// Both kinds of list (half and full) built afresh on the network's state, with the skin in use,
/// against the brute-force pairs.
void expectBothKindsEqual(const FiberNetwork& net, const std::set<std::pair<Index, Index>>& expected) {
  for (bool half : {false, true}) {
    SCOPED_TRACE(half ? "half list" : "full list");
    NeighborList nl;
    nl.build(net.pos, net.cell(), net.links(), net.params().D, net.neighbors().skin(), nullptr, half);
    ASSERT_EQ(nl.half(), half);
    ASSERT_EQ(nl.listCutoff(), net.neighbors().listCutoff());
    const auto listed = listedPairs(nl);
    EXPECT_EQ(listed.size(), distinctPairs(nl)) << "duplicate entries";
    EXPECT_TRUE(listed == expected) << "listed " << listed.size() << " pairs, brute force " << expected.size();
    EXPECT_TRUE(ascending(nl));
  }
}

}  // namespace

struct ListRow {
  const char* name;
  std::uint64_t seed;
  Index nF, alpha;
  Real rho;
  Real shrink;    // cell matrix multiplied by this factor (deformCell, fiber centres follow)
  Real shear;     // then h(0, 1) += shear * h(1, 1) (sheared, non-orthorhombic cell)
  bool cellList;  // expected algorithm: cell list (true) or brute-force fallback (false)
};

TEST(NeighborList, EqualsBruteForceOnRandomPeriodicConfigurations) {
  const ListRow rows[] = {
      {"dilute", 1, 30, 10, 0.02, 1.0, 0.0, true},
      {"moderate", 2, 40, 8, 0.1, 1.0, 0.0, true},
      {"dense", 3, 40, 6, 0.4, 1.0, 0.0, true},
      {"long fibers", 4, 8, 40, 0.15, 1.0, 0.0, true},
      {"two-node fibers", 5, 150, 2, 0.1, 1.0, 0.0, true},
      {"after shrink to 0.8", 6, 40, 8, 0.1, 0.8, 0.0, true},
      {"after shrink to 0.6", 7, 40, 8, 0.05, 0.6, 0.0, true},
      {"sheared 0.3", 8, 40, 8, 0.1, 1.0, 0.3, true},
      {"shrunk and sheared -0.45", 9, 40, 8, 0.08, 0.85, -0.45, true},
      {"small cell, brute-force fallback", 10, 2, 5, 0.2, 1.0, 0.0, false},
      {"small sheared cell, fallback", 11, 3, 4, 0.2, 1.0, 0.2, false},
      {"dense two-node fibers", 12, 300, 2, 0.3, 1.0, 0.0, true},
  };
  for (const auto& row : rows) {
    SCOPED_TRACE(row.name);
    FiberParams p;
    auto net = randomNetwork(row.nF, row.alpha, row.rho, row.seed, p);
    net->updateNeighbors(true);  // a list for the original cell, to be invalidated below
    Mat3 h = row.shrink * net->cell().hSize();
    h(0, 1) += row.shear * h(1, 1);
    if (row.shrink != 1.0 || row.shear != 0.0) net->deformCell(h, AffineMode::FiberCentres);
    net->updateNeighbors();  // must notice the changed cell
    EXPECT_EQ(net->neighbors().usedCellList(), row.cellList);
    const Real rl = net->neighbors().listCutoff();
    EXPECT_GE(rl, p.D);
    const auto expected = brutePairs(*net, rl);
    const auto listed = listedPairs(*net);
    EXPECT_FALSE(expected.empty());
    EXPECT_EQ(listed.size(), distinctPairs(net->neighbors())) << "duplicate entries";
    EXPECT_TRUE(listed == expected) << "listed " << listed.size() << " pairs, brute force " << expected.size();
    EXPECT_TRUE(ascending(net->neighbors()));
    expectBothKindsEqual(*net, expected);
  }
}

// Cells with all six off-diagonal terms and clumps of nodes far denser than any relaxed
// network: up to ~80 partners per node (the sorts for 2-16, 17-32 and more partners), clumps
// placed at a corner of the cell so that their partners are found through the ghost bins of
// all three directions at once, and the smallest cells that still use the cell list.
struct ClumpRow {
  const char* name;
  std::uint64_t seed;
  Mat3 h;                     // cell matrix (columns: cell vectors)
  std::vector<Index> clumps;  // clumps of two-node fibers, nodes in a ball of radius 0.9 D
  Index freeFibers;           // random straight 6-node fibers anywhere
};

TEST(NeighborList, EqualsBruteForceInTriclinicCellsWithDenseClumps) {
  Mat3 tri;
  tri << 9.0, 2.1, -1.7,
         -1.2, 8.5, 2.4,
         1.5, -2.2, 9.5;
  Mat3 small;  // three bins of width >= rl along each vector
  small << 4.4, 0.6, 0.0,
           0.0, 4.3, -0.5,
           0.4, 0.0, 4.5;
  const ClumpRow rows[] = {
      {"cubic, one clump of 40", 41, Mat3::Identity() * 10.0, {40}, 20},
      {"triclinic, clumps of 24 and 80", 42, tri, {24, 80}, 30},
      {"triclinic, four clumps of 20 to 50", 43, tri, {50, 20, 30, 40}, 10},
      {"three bins per vector", 44, small, {30}, 8},
  };
  for (const auto& row : rows) {
    SCOPED_TRACE(row.name);
    std::mt19937_64 rng(row.seed);
    std::uniform_real_distribution<Real> u(-1, 1);
    std::vector<Vec3> pos;
    std::vector<Index> offsets{0};
    const PeriodicCell cell(row.h);
    for (std::size_t c = 0; c < row.clumps.size(); ++c) {
      // the first clump sits at the corner (fractional (0, 0, 0)), the others anywhere
      const Vec3 centre = c == 0 ? Vec3::Zero() : Vec3(row.h * Vec3(u(rng) + 1, u(rng) + 1, u(rng) + 1) / 2);
      const Index size = row.clumps[c];
      for (Index k = 0; k < size; ++k) {
        Vec3 d;
        do d = Vec3(u(rng), u(rng), u(rng));
        while (d.norm() > 1);
        pos.push_back(centre + 0.9 * d);
        if (k % 2 == 1 || k + 1 == size) offsets.push_back(static_cast<Index>(pos.size()));
      }
    }
    for (Index f = 0; f < row.freeFibers; ++f) {
      Vec3 x = row.h * Vec3(u(rng) + 1, u(rng) + 1, u(rng) + 1) / 2;
      const Vec3 dir = Vec3(u(rng), u(rng), u(rng)).normalized();
      for (int k = 0; k < 6; ++k, x += dir) pos.push_back(x);
      offsets.push_back(static_cast<Index>(pos.size()));
    }
    FiberNetwork net(cell, pos, offsets, FiberParams());
    net.setAdaptiveSkin(false);
    net.updateNeighbors(true);
    ASSERT_TRUE(net.neighbors().usedCellList());
    const auto expected = brutePairs(net, net.neighbors().listCutoff());
    const auto listed = listedPairs(net);
    EXPECT_EQ(listed.size(), distinctPairs(net.neighbors())) << "duplicate entries";
    EXPECT_TRUE(listed == expected) << "listed " << listed.size() << " pairs, brute force " << expected.size();
    EXPECT_TRUE(ascending(net.neighbors()));
    expectBothKindsEqual(net, expected);
    NeighborList full;
    full.build(net.pos, net.cell(), net.links(), net.params().D, net.neighbors().skin());
    EXPECT_GT(mostPartners(full), 32u) << "the test missed the long lists";
  }
}

TEST(NeighborList, SameListForAnyNumberOfThreads) {
  // large enough to be listed in parallel (kParallelMinNodes), built twice per thread count
  // (the second build reuses the storage of the first), both kinds
  auto net = randomNetwork(300, 12, 0.2, 51, FiberParams());
  ASSERT_GE(net->numNodes(), kParallelMinNodes);
  for (bool half : {false, true}) {
    SCOPED_TRACE(half ? "half list" : "full list");
    NeighborList nl;
    auto list = [&](int threads) {
#ifdef _OPENMP
      const int before = omp_get_max_threads();
      omp_set_num_threads(threads);
#endif
      for (int k = 0; k < 2; ++k) nl.build(net->pos, net->cell(), net->links(), 1.0, 0.3, nullptr, half);
#ifdef _OPENMP
      omp_set_num_threads(before);
#endif
      return std::make_pair(nl.offsets(), nl.neighbors());
    };
    const auto one = list(1);
    EXPECT_TRUE(ascending(nl));
    EXPECT_GT(one.second.size(), 0u);
    for (int t : {2, 3}) EXPECT_TRUE(list(t) == one) << t << " threads";
  }
}

// The list kind follows the thread count of the force pass (FiberNetwork::halfListWanted):
// a half list when it runs on one thread (one OpenMP thread, or a network below
// kParallelMinNodes) over fewer than kLargeNetworkNodes, else the full list; a list of the
// other kind is rebuilt.
TEST(NeighborList, HalfListForOneThreadFullListForSeveral) {
#ifdef _OPENMP
  const int before = omp_get_max_threads();
  auto net = randomNetwork(300, 12, 0.2, 52, FiberParams());
  auto small = randomNetwork(40, 12, 0.2, 53, FiberParams());
  ASSERT_GE(net->numNodes(), kParallelMinNodes);
  ASSERT_LT(small->numNodes(), kParallelMinNodes);
  omp_set_num_threads(1);
  net->trackDisplacements(true);  // (the drift bound of an integrator's run: no node moves)
  net->updateNeighbors();
  EXPECT_TRUE(net->neighbors().half());
  const Index builds = net->neighbors().numBuilds();
  net->updateNeighbors();
  EXPECT_EQ(net->neighbors().numBuilds(), builds) << "a fresh list of the right kind was rebuilt";
  EXPECT_TRUE(net->listFreshWithin(0, 0));
  omp_set_num_threads(2);
  EXPECT_FALSE(net->listFreshWithin(0, 0)) << "a list of the other kind counted as fresh";
  net->updateNeighbors();
  EXPECT_FALSE(net->neighbors().half());
  EXPECT_EQ(net->neighbors().numBuilds(), builds + 1);
  net->trackDisplacements(false);
  small->updateNeighbors();
  EXPECT_TRUE(small->neighbors().half()) << "a small network's pass runs on one thread";
  omp_set_num_threads(1);
  net->updateNeighbors();
  EXPECT_TRUE(net->neighbors().half());
  EXPECT_EQ(net->neighbors().numBuilds(), builds + 2);
  auto large = randomNetwork(kLargeNetworkNodes / 20 + 1, 20, 0.1, 54, FiberParams());
  ASSERT_GE(large->numNodes(), kLargeNetworkNodes);
  large->updateNeighbors();
  EXPECT_FALSE(large->neighbors().half()) << "a large network at one thread";
  omp_set_num_threads(before);
#else
  GTEST_SKIP() << "without OpenMP every list is a half list";
#endif
}

TEST(NeighborList, StaysFreshWhileTheTwoLargestDisplacementsAddUpToLessThanTheSkin) {
  FiberParams p;
  auto net = randomNetwork(40, 8, 0.2, 21, p);
  net->updateNeighbors(true);
  const Index builds = net->neighbors().numBuilds();
  const Real skin = net->neighbors().skin();
  ASSERT_GT(skin, 0);
  const std::vector<Vec3> x0 = net->pos;
  std::mt19937_64 rng(5);
  std::normal_distribution<Real> g(0, 1);
  for (auto& x : net->pos) {
    const Vec3 dir = Vec3(g(rng), g(rng), g(rng)).normalized();
    x += 0.49 * skin * dir;  // everybody moves almost skin/2, in random directions
  }
  net->updateNeighbors();
  EXPECT_EQ(net->neighbors().numBuilds(), builds) << "no rebuild is needed yet";
  const auto within = brutePairs(*net, p.D);
  const auto listed = listedPairs(*net);
  for (const auto& pr : within) EXPECT_TRUE(listed.count(pr)) << "missing pair " << pr.first << ", " << pr.second;
  // one fast node alone may move almost a whole skin
  net->pos = x0;
  net->pos[3] = x0[3] + 0.95 * skin * Vec3::UnitX();
  net->updateNeighbors();
  EXPECT_EQ(net->neighbors().numBuilds(), builds);
  // a second one moving 0.1 skin makes the pair sum exceed the skin
  net->pos[7] = x0[7] + 0.1 * skin * Vec3::UnitY();
  net->updateNeighbors();
  EXPECT_EQ(net->neighbors().numBuilds(), builds + 1);
}

TEST(NeighborList, RebuildsBeforeAnUnlistedPairComesWithinTheCutoff) {
  // two single-node fibers just outside D + skin, moving towards each other by 0.51 skin each:
  // neither moved a whole skin, both together did, and the pair must then be listed
  FiberParams p;
  auto two = [&](Real gap) {
    return std::make_shared<FiberNetwork>(PeriodicCell(Mat3::Identity() * 20.0),
                                          std::vector<Vec3>{Vec3(5, 5, 5), Vec3(5 + gap, 5, 5)},
                                          std::vector<Index>{0, 1, 2}, p);
  };
  auto probe = two(1.0);
  probe->setAdaptiveSkin(false);
  probe->updateNeighbors(true);
  const Real skin = probe->neighbors().skin();
  auto net = two(p.D + 1.001 * skin);
  net->setAdaptiveSkin(false);
  net->updateNeighbors(true);
  EXPECT_TRUE(net->neighbors().neighbors().empty());
  net->pos[0].x() += 0.51 * skin;
  net->pos[1].x() -= 0.51 * skin;
  ASSERT_LT((net->pos[1] - net->pos[0]).norm(), p.D);
  net->updateNeighbors();
  ASSERT_EQ(distinctPairs(net->neighbors()), 2u) << "the approaching pair was not listed";
  net->computeForces();
  EXPECT_LT(net->force[0].x(), 0) << "no Hertz repulsion: the pair was missed";
}

TEST(NeighborList, AdaptiveSkinWidensForFastNodesAndLeavesTrajectoriesUnchanged) {
  FiberParams p;
  auto net = randomNetwork(60, 10, 0.15, 4, p);
  ASSERT_TRUE(net->adaptiveSkin());
  net->updateNeighbors(true);
  const Real skin0 = net->neighbors().skin();
  std::mt19937_64 rng(9);
  std::normal_distribution<Real> g(0, 1);
  // every evaluation moves every node by 0.6 of the current skin: stale at every check
  for (int k = 0; k < 12; ++k) {
    const Real s = net->neighbors().skin();
    for (auto& x : net->pos) x += 0.6 * s * Vec3(g(rng), g(rng), g(rng)).normalized();
    net->updateNeighbors();
    const auto within = brutePairs(*net, p.D);
    const auto listed = listedPairs(*net);
    for (const auto& pr : within) ASSERT_TRUE(listed.count(pr)) << "missing pair after " << k << " moves";
  }
  const Real wide = net->neighbors().skin();
  EXPECT_GT(wide, 1.9 * skin0);  // (grown to the cap, 2x the default skin)
  EXPECT_LE(wide, FiberNetwork::kMaxAdaptiveSkin * p.D + 1e-12);
  // a list that lasted longer than kSlowRebuild checks narrows the skin again
  for (Index k = 0; k <= FiberNetwork::kSlowRebuild; ++k) net->updateNeighbors();
  for (auto& x : net->pos) x += 0.6 * wide * Vec3(g(rng), g(rng), g(rng)).normalized();
  net->updateNeighbors();
  EXPECT_LT(net->neighbors().skin(), wide);

  // the same network driven by its forces plus the same random kicks (fast enough to make
  // lists stale within a few steps), with and without the adaptive skin: identical bits
  auto a = randomNetwork(60, 10, 0.3, 5, p), b = randomNetwork(60, 10, 0.3, 5, p);
  b->setAdaptiveSkin(false);
  for (int step = 0; step < 200; ++step) {
    std::vector<Vec3> kick(a->numNodes());
    for (auto& v : kick) v = 0.08 * Vec3(g(rng), g(rng), g(rng));
    for (auto* n : {a.get(), b.get()}) {
      n->computeForces();
      for (Index i = 0; i < n->numNodes(); ++i) n->pos[i] += 0.05 * n->force[i] + kick[i];
    }
  }
  EXPECT_GT(a->neighbors().skin(), b->neighbors().skin()) << "the test did not exercise the adaptive skin";
  for (Index i = 0; i < a->numNodes(); ++i) ASSERT_EQ(a->pos[i], b->pos[i]) << "node " << i;
}

// Hertz forces and energy through the list equal a brute-force O(N^2) evaluation of
// F_j = (5/4) K_I / D (1 - r/D)^(3/2) d^ over all non-consecutive minimum-image pairs.
struct HertzRow {
  const char* name;
  std::uint64_t seed;
  Index nF, alpha;
  Real rho, shear;
};

TEST(NeighborList, HertzForcesThroughTheListEqualBruteForce) {
  const HertzRow rows[] = {
      {"dense cubic", 31, 40, 6, 0.35, 0.0},
      {"dense sheared", 32, 40, 6, 0.3, 0.4},
      {"small cell fallback", 33, 3, 5, 0.3, 0.0},
  };
  for (const auto& row : rows) {
    SCOPED_TRACE(row.name);
    FiberParams p;
    p.D = 1.1;
    p.KS = 0;
    p.KB = 0;
    p.KI = 2.5;
    auto net = randomNetwork(row.nF, row.alpha, row.rho, row.seed, p);
    if (row.shear != 0) {
      Mat3 h = net->cell().hSize();
      h(0, 2) += row.shear * h(2, 2);
      net->deformCell(h, AffineMode::FiberCentres);
    }
    Energies e;
    net->computeForces(&e);
    std::vector<Vec3> F(net->numNodes(), Vec3::Zero());
    Real E = 0;
    const Real D = p.D;
    for (Index i = 0; i < net->numNodes(); ++i)
      for (Index j = i + 1; j < net->numNodes(); ++j) {
        if (bonded(*net, i, j)) continue;
        const Vec3 d = bruteMinImage(net->cell().hSize(), net->pos[j] - net->pos[i]);
        const Real r = d.norm();
        if (r >= D) continue;
        const Vec3 fj = 1.25 * p.KI / D * std::pow(1 - r / D, 1.5) * d / r;
        F[j] += fj;
        F[i] -= fj;
        E += 0.5 * p.KI * std::pow(1 - r / D, 2.5);
      }
    ASSERT_GT(E, 0);
    EXPECT_NEAR(e.contact, E, 1e-12 * E);
    EXPECT_EQ(e.stretch, 0.0);
    EXPECT_EQ(e.bend, 0.0);
    Real fmax = 0;
    for (const auto& f : F) fmax = std::max(fmax, f.norm());
    for (Index i = 0; i < net->numNodes(); ++i)
      EXPECT_LT((net->force[i] - F[i]).norm(), 1e-12 * fmax) << "node " << i;
  }
}
