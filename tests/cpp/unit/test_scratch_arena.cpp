// The scratch block that list builds and split runs borrow in turn (ScratchArena), and the
// split runs' rebuild without restoring the list first (ThreadDomains::rebuildList).
#include "relax/FireIntegrator.hpp"
#include "core/NetworkGenerator.hpp"
#include "relax/QuenchedVerletIntegrator.hpp"
#include "parallel/ScratchArena.hpp"
#include "parallel/ThreadDomains.hpp"
#include <gtest/gtest.h>
#include <cstdint>
#include <omp.h>

using namespace yadefiber;

namespace {
bool aligned64(const Real* p) { return reinterpret_cast<std::uintptr_t>(p) % 64 == 0; }
}  // namespace

// One borrower at a time; a block given back is freed unless the arena is held, and then the
// next borrower gets the same block (no fresh pages) unless it needs more; a lease falls back
// to memory of its own while the block is lent; a copy starts empty; a hold that ends while the
// block is lent does not free it.
TEST(ScratchArena, LendsOneBlockInTurnAndKeepsItOnlyWhileHeld) {
  ScratchArena a;
  Real* p = a.take(1000);
  ASSERT_NE(p, nullptr);
  EXPECT_TRUE(aligned64(p));
  EXPECT_GE(a.bytes(), 1000 * sizeof(Real));
  for (int k = 0; k < 1000; ++k) p[k] = k;  // (the whole block is usable)
  EXPECT_EQ(a.take(10), nullptr) << "lent twice";
  {
    ScratchArena::Lease own;
    Real* q = own.take(&a, 100);
    ASSERT_NE(q, nullptr);
    EXPECT_TRUE(aligned64(q));
    EXPECT_GE(own.ownBytes(), 100 * sizeof(Real)) << "the fallback is not its own memory";
  }
  a.giveBack();
  EXPECT_EQ(a.bytes(), 0u) << "kept without a hold";
  EXPECT_GE(a.takePeak(), 1000 * sizeof(Real));
  EXPECT_EQ(a.takePeak(), 0u);
  {
    ScratchArena::Hold hold(a);
    ScratchArena::Lease first;
    Real* p1 = first.take(&a, 1000);
    EXPECT_EQ(first.ownBytes(), 0u) << "not borrowed from the arena";
    first.reset();
    EXPECT_GE(a.bytes(), 1000 * sizeof(Real)) << "freed while held";
    const std::size_t kept = a.bytes();
    ScratchArena::Lease second;
    EXPECT_EQ(second.take(&a, 600), p1) << "a smaller borrower got another block";
    EXPECT_EQ(a.bytes(), kept);
    Real* p3 = second.take(&a, 5000);  // (gives back the 600 first)
    EXPECT_TRUE(aligned64(p3));
    EXPECT_GE(a.bytes(), 5000 * sizeof(Real));
    const ScratchArena copy(a);
    EXPECT_EQ(copy.bytes(), 0u) << "a copy took the block";
    second.reset();
    EXPECT_GE(a.bytes(), 5000 * sizeof(Real));
  }
  EXPECT_EQ(a.bytes(), 0u) << "the last hold did not free the block";
  EXPECT_GE(a.takePeak(), 5000 * sizeof(Real));
  {  // a hold that ends while the block is lent leaves it to its borrower, who frees it
    ScratchArena::Lease late;
    Real* q = nullptr;
    {
      ScratchArena::Hold hold(a);
      q = late.take(&a, 300);
    }
    ASSERT_GE(a.bytes(), 300 * sizeof(Real)) << "the hold freed a lent block";
    for (int k = 0; k < 300; ++k) q[k] = k;  // (still usable)
    late.reset();
    EXPECT_EQ(a.bytes(), 0u) << "the borrower's return did not free an unheld block";
  }
}

// A split plan borrows the network's block for its copies and counts only memory of its own; a
// list build while the copies are lent builds in memory of its own (the copies keep their
// values), and release() after that build leaves the new list alone. Held, the block survives
// the release and the next build borrows it: its own scratch then holds no positions.
TEST(ScratchArena, SplitPlansAndListBuildsBorrowTheNetworksBlockInTurn) {
  const int before = omp_get_max_threads();
  omp_set_num_threads(2);  // (a split plans on the full list of several threads)
  auto net = randomNetwork(160, 20, 0.3, 5, FiberParams());
  FireIntegrator().run(*net, 50);
  const Index n = net->numNodes();
  ScratchArena& arena = net->scratchArena();
  ScratchArena::Hold hold(arena);
  net->updateNeighbors(true);
  net->takeListScratchPeak();
  ThreadDomains domains;
  domains.plan(*net, 2, 1, 2);
  const std::size_t block = arena.bytes();
  EXPECT_GE(block, 2 * 3 * n * sizeof(Real)) << "the two copies are not in the block";
  EXPECT_LT(domains.bytes(), block / 2) << "the plan counts the borrowed block as its own";
  for (int t = 0; t < 2; ++t) domains.load(t, *net);
  const std::vector<Real> copy0(domains.ownPositions(0), domains.ownPositions(0) + 30);
  const Index builds = net->neighbors().numBuilds();
  net->updateNeighbors(true);  // (the block is lent: the build uses memory of its own)
  const std::vector<std::uint32_t> list = net->neighbors().neighbors();
  const std::size_t ownPositions = net->takeListScratchPeak();
  EXPECT_EQ(std::vector<Real>(domains.ownPositions(0), domains.ownPositions(0) + 30), copy0)
      << "the build wrote into the lent copies";
  domains.release();
  EXPECT_EQ(net->neighbors().numBuilds(), builds + 1);
  EXPECT_TRUE(net->neighbors().neighbors() == list) << "release() restored a list built since the plan";
  EXPECT_EQ(arena.bytes(), block) << "the held block was freed at the release";
  net->updateNeighbors(true);
  // (the build's other scratch, bins and a thread's part of the list, is its own either way)
  EXPECT_GE(ownPositions, net->takeListScratchPeak() + 24 * static_cast<std::size_t>(n))
      << "the binned positions of the build while the block was lent were not its own, or those of the next "
         "build were";
  EXPECT_EQ(arena.bytes(), block) << "the build took a new block";
  omp_set_num_threads(before);
}

// The integrators hold the arena for their run only: during a run on two threads (split runs,
// list builds in between) the block is kept between its borrowers, so that it is allocated
// again only when one needs more, not at every build and plan; after the run the network holds
// no scratch, and the run's scratch figure counts the block.
TEST(ScratchArena, IntegratorRunsFreeTheBlockAtTheEnd) {
  const int before = omp_get_max_threads();
  omp_set_num_threads(2);
  auto net = randomNetwork(160, 20, 0.3, 5, FiberParams());
  const Index builds = net->neighbors().numBuilds();
  const std::size_t allocated = net->scratchArena().allocations();
  const RelaxResult fire = FireIntegrator().run(*net, 300);
  const Index fireBuilds = net->neighbors().numBuilds() - builds;
  EXPECT_GT(fireBuilds, 3) << "few builds: the lending is not tested";
  EXPECT_LE(net->scratchArena().allocations() - allocated, static_cast<std::size_t>(fireBuilds) / 2)
      << "the block was not kept between its borrowers during the run";
  EXPECT_EQ(net->scratchArena().bytes(), 0u);
  const Index n = net->numNodes();
  EXPECT_GE(fire.scratchBytes, 24 * static_cast<std::size_t>(n)) << "the copies are not counted";
  const RelaxResult qv = QuenchedVerletIntegrator().run(*net, 300);
  EXPECT_EQ(net->scratchArena().bytes(), 0u);
  EXPECT_GE(qv.scratchBytes, 48 * static_cast<std::size_t>(n)) << "the two copies are not counted";
  omp_set_num_threads(before);
}
