// Unit tests of the core's bounds (issue 28) and run hooks (issue 29): the cell list's bins
// are capped by the node count whatever the cell, with the pairs of brute force; states beyond
// the bound are refused; a run stopped by its hooks ends at a completed step from which another
// run continues bit for bit, and hooks change no bit of a trajectory. Tier: unit (< 1 s each).
#include "relax/FireIntegrator.hpp"
#include "core/NetworkGenerator.hpp"
#include "relax/QuenchedVerletIntegrator.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <set>

using namespace yadefiber;

namespace {

std::set<std::pair<Index, Index>> listed(const FiberNetwork& net) {
  std::set<std::pair<Index, Index>> s;
  const auto& off = net.neighbors().offsets();
  const auto& nb = net.neighbors().neighbors();
  for (Index i = 0; i < net.numNodes(); ++i)
    for (std::uint64_t k = off[i]; k < off[i + 1]; ++k) s.emplace(std::min<Index>(i, nb[k]), std::max<Index>(i, nb[k]));
  return s;
}

std::set<std::pair<Index, Index>> brute(const FiberNetwork& net, Real rc) {
  std::set<std::pair<Index, Index>> s;
  for (Index i = 0; i < net.numNodes(); ++i)
    for (Index j = i + 1; j < net.numNodes(); ++j) {
      if (j == i + 1 && net.fiberOf(i) == net.fiberOf(j)) continue;
      if (net.cell().minImage(net.pos[j] - net.pos[i]).norm() < rc) s.emplace(i, j);
    }
  return s;
}

bool samePositions(const FiberNetwork& a, const FiberNetwork& b) {
  return std::memcmp(a.pos.data(), b.pos.data(), a.pos.size() * sizeof(Vec3)) == 0 &&
         std::memcmp(a.vel.data(), b.vel.data(), a.vel.size() * sizeof(Vec3)) == 0;
}

}  // namespace

TEST(CellListBound, BinsAreCappedByTheNodesWhateverTheCell) {
  for (const Real w : {10.0, 1e3, 1e6, 1e30}) {
    for (const Index n : {Index(3), Index(1000), Index(100000)}) {
      const Eigen::Vector3i nb = NeighborList::binCounts(Vec3(w, w, 2 * w), 1.3, n);
      const std::uint64_t padded = std::uint64_t(nb[0] + 2) * (nb[1] + 2) * (nb[2] + 2);
      if (nb.minCoeff() >= 3) {
        EXPECT_LE(padded, NeighborList::maxPaddedBins(n)) << w << " " << n;
      }
      for (int k = 0; k < 3; ++k) EXPECT_LE(nb[k], 1024);
    }
  }
  // a cell of fewer bins than the cap keeps them all (bins of width >= rl, as before)
  EXPECT_EQ(NeighborList::binCounts(Vec3(13, 13, 13), 1.3, 1000), Eigen::Vector3i(10, 10, 10));
  // the cap never takes an axis below 3 bins
  EXPECT_GE(NeighborList::binCounts(Vec3(1e9, 4, 4), 1.3, 3).minCoeff(), 3);
}

TEST(CellListBound, AWideCellListsThePairsOfBruteForce) {
  auto base = randomNetwork(40, 6, 0.3, 3, FiberParams());
  for (const Real scale : {1.0, 40.0, 1e5}) {
    FiberNetwork net(PeriodicCell(scale * base->cell().hSize()), base->pos, base->fiberOffsets(), FiberParams());
    net.updateNeighbors(true);
    EXPECT_TRUE(net.neighbors().usedCellList()) << scale;
    EXPECT_EQ(listed(net), brute(net, net.neighbors().listCutoff())) << scale;
  }
}

TEST(StateBound, NodesBeyondTwoToTheTwentyCellImagesAreRefused) {
  auto net = randomNetwork(4, 5, 0.1, 1, FiberParams());
  const Real L = net->cell().hSize()(0, 0);
  net->pos[3][0] = 0.999 * FiberNetwork::kMaxCellImages * L;
  EXPECT_NO_THROW(net->requireValidState());
  net->pos[3][0] = 1.001 * FiberNetwork::kMaxCellImages * L;
  EXPECT_THROW(net->requireValidState(), std::invalid_argument);
  EXPECT_NO_THROW(net->requireValidState(0, 3));  // (a range without node 3)
  QuenchedVerletIntegrator qv;
  EXPECT_THROW(qv.run(*net, 1), std::invalid_argument);
  net->pos[3][0] = 1e155;
  EXPECT_THROW(FiberNetwork(net->cell(), net->pos, net->fiberOffsets(), FiberParams()), std::invalid_argument);
}

TEST(RunHooks, HooksChangeNoBitAndAStopContinuesBitForBit) {
  for (const bool fire : {false, true}) {
    auto a = randomNetwork(30, 20, 0.3, 7, FiberParams());
    auto b = randomNetwork(30, 20, 0.3, 7, FiberParams());
    QuenchedVerletIntegrator qa, qb;
    FireIntegrator fa, fb;
    fa.tolerance = fb.tolerance = 1e-14;
    auto run = [&](FiberNetwork& net, bool first, Index steps, const RunHooks* h) {
      return fire ? (first ? fa : fb).run(net, steps, h) : (first ? qa : qb).run(net, steps, h);
    };
    // a stop at the 5th check (checks every few steps: pollSeconds 0), progress at every check
    RunHooks hooks;
    int checks = 0, reports = 0;
    Index lastReport = -1;
    hooks.pollSeconds = 0;
    hooks.stop = [&checks]() { return ++checks == 5; };
    hooks.progressSeconds = 0;
    hooks.progress = [&](Index s, Real r) {
      EXPECT_TRUE(std::isfinite(r));
      lastReport = s;
      ++reports;
      return false;
    };
    const RelaxResult ra = run(*a, true, 100000, &hooks);
    EXPECT_TRUE(ra.interrupted) << fire;
    EXPECT_GT(ra.steps, 0);
    EXPECT_LT(ra.steps, 100000);
    EXPECT_GT(reports, 0);
    EXPECT_LE(lastReport, ra.steps);
    // the same number of steps in one run without hooks: the same bits
    const RelaxResult rb = run(*b, false, ra.steps, nullptr);
    EXPECT_TRUE(samePositions(*a, *b)) << fire;
    EXPECT_FALSE(rb.interrupted);
    // and both continue alike
    run(*a, true, 300, nullptr);
    run(*b, false, 300, nullptr);
    EXPECT_TRUE(samePositions(*a, *b)) << fire;
  }
}
