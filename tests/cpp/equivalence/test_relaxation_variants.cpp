// Equivalence tests of the relaxation engines: their fused and split passes against the plain
// ones, bit for bit (FIRE step by step, its undo of a refused drift, split thread runs against
// the shared arrays, the half list's two ways of summing). Tier: equivalence (< 1 s each).
#include "relax/FireIntegrator.hpp"
#include "core/NetworkGenerator.hpp"
#include "relax/QuenchedVerletIntegrator.hpp"
#include "parallel/ThreadDomains.hpp"
#include "forces/ForcePassVariants.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <omp.h>
#include <string>

using namespace yadefiber;
namespace {

enum class Engine { Fire, QuenchedVerlet };
const char* engineName(Engine e) { return e == Engine::Fire ? "FIRE" : "QuenchedVerlet"; }

}  // namespace


// The fixed-budget quenched Verlet fuses the second half kick of a step with the next step's
// half kick and drift, and updates each block in the force pass (drifts into a second position
// buffer, forces stored at the last step only); a tolerance that is never reached takes the
// separate passes. Both must give the same trajectory bit for bit, and the same stored forces,
// with the positions back in the network's own array after an even and an odd number of
// buffer swaps (large enough to run threaded; one thread, and two in split runs; quenching
// and not).
// From kLargeNetworkNodes on, the fused steps stream their drifts to the other position buffer
// (and the force pass prefetches the Hertz partners and the next block's positions and list
// entries, the update the next block's velocities, a list build bins in parallel): the same
// bits as the separate passes, at one thread and in split runs at two.
TEST(Relaxation, FusedStepsOfALargeNetworkEqualSeparatePasses) {
  const int before = omp_get_max_threads();
  const Index fibers = kLargeNetworkNodes / 20 + 1;
  for (int threads : {1, 2}) {
    omp_set_num_threads(threads);
    SCOPED_TRACE(std::to_string(threads) + " threads");
    auto a = randomNetwork(fibers, 20, 0.12, 3, FiberParams());
    auto b = randomNetwork(fibers, 20, 0.12, 3, FiberParams());
    ASSERT_GE(a->numNodes(), kLargeNetworkNodes);
    QuenchedVerletIntegrator fused, separate;
    separate.tolerance = 1e-300;  // never reached: the unfused loop
    for (Index steps : {6, 7}) {  // (two calls: the second starts from a drifted network)
      fused.run(*a, steps);
      separate.run(*b, steps);
    }
    for (Index i = 0; i < a->numNodes(); ++i) {
      ASSERT_EQ(a->pos[i], b->pos[i]) << "node " << i;
      ASSERT_EQ(a->vel[i], b->vel[i]) << "node " << i;
    }
  }
  omp_set_num_threads(before);
}

// (alpha = 21: 3150 nodes, a last block of 78, whose last six nodes the one-pass update of
// eight nodes at a time leaves to the two passes)
TEST(Relaxation, FusedFixedBudgetQuenchedVerletEqualsSeparatePasses) {
  const int before = omp_get_max_threads();
  for (int threads : {1, 2}) {
    for (Index alpha : {20, 21})
    for (bool quench : {true, false})
      for (Index steps : {400, 401}) {
        omp_set_num_threads(threads);
        SCOPED_TRACE(std::to_string(threads) + " threads, alpha " + std::to_string(alpha) + ", " +
                     (quench ? "quenched, " : "plain Verlet, ") + std::to_string(steps) + " steps");
        auto a = randomNetwork(150, alpha, 0.3, 12, FiberParams());
        auto b = randomNetwork(150, alpha, 0.3, 12, FiberParams());
        ASSERT_GE(a->numNodes(), kParallelMinNodes);
        const Vec3* own = a->pos.data();
        QuenchedVerletIntegrator fused, separate;
        fused.quench = separate.quench = quench;
        separate.tolerance = 1e-300;  // never reached: the unfused loop
        const RelaxResult ra = fused.run(*a, steps);
        const RelaxResult rb = separate.run(*b, steps);
        EXPECT_EQ(ra.steps, steps);
        EXPECT_EQ(rb.steps, steps);
        EXPECT_FALSE(rb.converged);
        EXPECT_EQ(ra.residual, rb.residual);
        EXPECT_EQ(a->pos.data(), own) << "the positions left the network's array (numpy views would be stale)";
        for (Index i = 0; i < a->numNodes(); ++i) {
          ASSERT_EQ(a->pos[i], b->pos[i]) << "node " << i;
          ASSERT_EQ(a->vel[i], b->vel[i]) << "node " << i;
          ASSERT_EQ(a->force[i], b->force[i]) << "node " << i;
        }
      }
  }
  omp_set_num_threads(before);
}

// ---------------------------------------------------------------------------------------
// FIRE step by step. FireIntegrator fuses its node passes (the norms of the coming velocity
// update are taken right after the force evaluation; velocity update, mixing and drift are
// one pass; sums run in fixed lanes), so it is compared here with the FIRE 2.0 steps written
// out plainly, node by node, on overlapping networks whose relaxation takes uphill back-offs
// and dmax-capped steps. The sums are added in another order, so the two agree to round-off,
// not bitwise.
namespace {

struct FireTrace {
  Index backOffs = 0, capped = 0;
};

FireTrace referenceFire(FiberNetwork& net, const FireIntegrator& p, Index steps) {
  const Real dt0 = p.initialTimeStep(net), dtMax = p.dtMaxRatio * dt0, dtMin = p.dtMinRatio * dt0;
  const Real m = net.params().mass, stepCap = p.dmax * net.params().D;
  const Index n = net.numNodes();
  Real dt = dt0, alpha = p.alphaStart, lastDrift = 0;
  Index nPos = 0;
  FireTrace trace;
  net.computeForces();
  for (Index step = 0; step < steps; ++step) {
    std::vector<Vec3>& x = net.pos;
    std::vector<Vec3>& v = net.vel;
    const std::vector<Vec3>& F = net.force;
    Real P = 0;
    for (Index i = 0; i < n; ++i) P += F[i].dot(v[i]);
    if (P > 0) {
      if (++nPos > p.nDelay) {
        dt = std::min(dt * p.fInc, dtMax);
        alpha *= p.fAlpha;
      }
    } else {
      // uphill: shrink dt and restart mixing (not during the initial delay), back off half
      // of the last drift and stop
      nPos = 0;
      if (!(p.initialDelay && step < p.nDelay)) {
        if (dt * p.fDec >= dtMin) dt *= p.fDec;
        alpha = p.alphaStart;
      }
      for (Index i = 0; i < n; ++i) {
        x[i] -= 0.5 * lastDrift * v[i];
        v[i].setZero();
      }
      ++trace.backOffs;
    }
    Real v2 = 0, F2 = 0, vmax2 = 0;
    for (Index i = 0; i < n; ++i) {
      v[i] += dt / m * F[i];  // semi-implicit Euler: velocity first
      v2 += v[i].squaredNorm();
      F2 += F[i].squaredNorm();
      vmax2 = std::max(vmax2, v[i].squaredNorm());
    }
    const Real vn = std::sqrt(v2), Fn = std::sqrt(F2);
    const Real mix = Fn > 0 ? alpha * vn / Fn : 0;
    const Real vmax = std::sqrt(vmax2) * (1 - alpha) + alpha * vn;  // bound on |v_i| after mixing
    Real hx = dt;
    if (vmax * hx > stepCap) {
      hx = stepCap / vmax;
      ++trace.capped;
    }
    lastDrift = hx;
    for (Index i = 0; i < n; ++i) {
      v[i] = (1 - alpha) * v[i] + mix * F[i];
      x[i] += hx * v[i];
    }
    net.computeForces();
  }
  return trace;
}

Real maxAbs(const std::vector<Vec3>& a) {
  Real m = 0;
  for (const Vec3& x : a) m = std::max(m, x.lpNorm<Eigen::Infinity>());
  return m;
}

}  // namespace

TEST(Relaxation, FireFollowsThePlainFireStepsBackOffsAndCapIncluded) {
  struct Row {
    Index fibers, alpha, steps;
  };
  // 210 nodes (serial) and 3020 nodes (parallel blocks when threads are available); neither
  // a multiple of 8, so that the lane sums have a tail
  const Row rows[] = {{21, 10, 1}, {21, 10, 8}, {21, 10, 60}, {21, 10, 200}, {151, 20, 30}};
  for (const Row& row : rows) {
    SCOPED_TRACE(std::to_string(row.fibers) + " fibers, " + std::to_string(row.steps) + " steps");
    auto a = randomNetwork(row.fibers, row.alpha, 0.3, 3, FiberParams());
    auto b = randomNetwork(row.fibers, row.alpha, 0.3, 3, FiberParams());
    FireIntegrator fire;
    fire.tolerance = 1e-300;  // never reached: every step is taken
    const RelaxResult r = fire.run(*a, row.steps);
    const FireTrace trace = referenceFire(*b, fire, row.steps);
    ASSERT_EQ(r.steps, row.steps);
    if (row.steps >= 60) {
      EXPECT_GT(trace.backOffs, 0);  // the comparison covers the back-off ...
      EXPECT_GT(trace.capped, 0);    // ... and the dmax cap
    }
    const Real xScale = 1 + maxAbs(b->pos), vScale = maxAbs(b->vel);
    for (Index i = 0; i < a->numNodes(); ++i) {
      ASSERT_LT((a->pos[i] - b->pos[i]).lpNorm<Eigen::Infinity>(), 1e-11 * xScale) << "node " << i;
      ASSERT_LT((a->vel[i] - b->vel[i]).lpNorm<Eigen::Infinity>(), 1e-9 * vScale) << "node " << i;
    }
  }
}

// A drift longer than D/2 is refused and reported; the network keeps the positions of the
// last good step. The pull on the fastest node goes roughly along its velocity (P > 0: the
// drifts of the step are undone) or against it (P < 0: the back-off is undone as well), on a
// small (serial) and a large (parallel) network; with dmax = 0.6 the refused drift is just
// beyond the limit (0.6 D), with dmax = 10 far beyond.
TEST(Relaxation, FireRefusedDriftRestoresTheLastGoodPositions) {
  struct Row {
    Index fibers, alpha;
    bool uphill;
    Real dmax;
  };
  const Row rows[] = {{20, 10, false, 10}, {20, 10, true, 10}, {20, 10, false, 0.6}, {20, 10, true, 0.6},
                      {150, 20, false, 10}, {150, 20, true, 0.6}};
  for (const Row& row : rows) {
    SCOPED_TRACE(std::to_string(row.fibers) + " fibers, " + (row.uphill ? "uphill" : "downhill") +
                 ", dmax = " + std::to_string(row.dmax));
    auto net = randomNetwork(row.fibers, row.alpha, 0.3, 5, FiberParams());
    FireIntegrator fire;
    fire.tolerance = 1e-300;
    fire.run(*net, 20);  // moving now, and the FIRE state carries over to the next call
    Index k = 0;
    for (Index i = 0; i < net->numNodes(); ++i)
      if (net->vel[i].squaredNorm() > net->vel[k].squaredNorm()) k = i;
    ASSERT_GT(net->vel[k].norm(), 1e-6);
    const std::vector<Vec3> good = net->pos;
    // along the diagonal nearest to v_k, so that each component of a 0.6 D drift is 0.35 D
    const Vec3& vk = net->vel[k];
    const Vec3 diagonal = Vec3(vk.x() < 0 ? -1 : 1, vk.y() < 0 ? -1 : 1, vk.z() < 0 ? -1 : 1).normalized();
    const Real pull = 1e4 / (fire.initialTimeStep(*net) * fire.initialTimeStep(*net));
    net->setExternalForces({{k, (row.uphill ? -pull : pull) * diagonal}});
    net->computeForces();
    Real P = 0;
    for (Index i = 0; i < net->numNodes(); ++i) P += net->force[i].dot(net->vel[i]);
    ASSERT_EQ(P < 0, row.uphill);
    fire.dmax = row.dmax;
    try {
      fire.run(*net, 5);
      FAIL() << "no instability reported";
    } catch (const InstabilityError& e) {
      EXPECT_EQ(e.node(), k);
      EXPECT_EQ(e.step(), 0);
      EXPECT_NE(std::string(e.what()).find("would move"), std::string::npos) << e.what();
    }
    const Real tol = 1e-12 * (1 + maxAbs(good));
    for (Index i = 0; i < net->numNodes(); ++i) {
      ASSERT_LT((net->pos[i] - good[i]).lpNorm<Eigen::Infinity>(), tol) << "node " << i;
      ASSERT_EQ(net->vel[i], Vec3::Zero()) << "node " << i;
    }
  }
}

// During a run the integrators report bounds on their drifts, and the neighbour list skips its
// staleness pass while they prove it fresh. A skipped check that should have rebuilt the list
// would lose pairs and change the forces: the same fast, unrelaxed network run in one call
// (bounds used) and in one-step calls (every step checks) must give the same bits, and the
// one call must actually have skipped checks.
TEST(Relaxation, DriftBoundsSkipNeighbourChecksWithoutChangingTrajectories) {
  for (Engine engine : {Engine::Fire, Engine::QuenchedVerlet}) {
    SCOPED_TRACE(engineName(engine));
    auto a = randomNetwork(60, 10, 0.3, 17, FiberParams());
    auto b = randomNetwork(60, 10, 0.3, 17, FiberParams());
    const Index steps = 300;
    const Index checks0 = a->numNeighborChecks(), builds0 = a->neighbors().numBuilds();
    if (engine == Engine::Fire) {
      FireIntegrator fa, fb;
      fa.tolerance = fb.tolerance = 1e-300;
      fa.run(*a, steps);
      for (Index k = 0; k < steps; ++k) fb.run(*b, 1);
    } else {
      QuenchedVerletIntegrator q;
      q.run(*a, steps);
      for (Index k = 0; k < steps; ++k) q.run(*b, 1);
    }
    EXPECT_GT(a->neighbors().numBuilds() - builds0, 3) << "the lists did not go stale: nothing tested";
    EXPECT_LT(a->numNeighborChecks() - checks0, steps / 2) << "the drift bounds skipped no check";
    for (Index i = 0; i < a->numNodes(); ++i) ASSERT_EQ(a->pos[i], b->pos[i]) << "node " << i;
  }
}

// With a fixed budget on several threads, quenched Verlet runs the steps between list checks
// in one parallel region on a split of the nodes with private position copies, the threads
// exchanging their boundary nodes after every step (ThreadDomains). Any slip there (a ghost
// not refreshed, a boundary node read from the old step, a staleness pass that misses nodes,
// a step counted twice) changes the trajectory: the split run must give the bits of the same
// run on the shared arrays and of the one-thread run, with the same list builds and checks,
// on a fast unrelaxed network whose list goes stale many times (rebuilds, and checks made by
// the threads inside the split run).
namespace {

/// What a split and a shared run must agree on: positions, velocities, the residual and steps
/// of every run() call, the instability reported, the list builds and checks.
struct SplitRun {
  std::vector<Vec3> pos, vel;
  std::vector<Real> residuals;
  std::vector<Index> steps;
  Index builds = 0, checks = 0;
  std::string error;
  std::vector<std::pair<Index, Index>> list;  // the listed pairs i < j at the end (split runs renumber
                                               // the list; one thread's is a half list)
};

/// The pairs i < j of the network's list, in list order.
std::vector<std::pair<Index, Index>> upperPairs(const FiberNetwork& net) {
  std::vector<std::pair<Index, Index>> p;
  const auto& off = net.neighbors().offsets();
  const auto& nb = net.neighbors().neighbors();
  for (Index i = 0; i < net.numNodes(); ++i)
    for (std::uint64_t k = off[i]; k < off[i + 1]; ++k)
      if (static_cast<Index>(nb[k]) > i) p.emplace_back(i, nb[k]);
  return p;
}

/// `calls` run() calls of `integrator` on threads threads, on randomNetwork(160, 20, 0.3, seed)
/// after fireFirst default FIRE steps.
template <class Integrator>
SplitRun splitRun(int threads, Integrator integrator, Index steps, int calls, unsigned seed, Index fireFirst = 0,
                  HalfListSums sums = HalfListSums::Auto) {
  const int before = omp_get_max_threads();
  omp_set_num_threads(threads);
  auto net = randomNetwork(160, 20, 0.3, seed, FiberParams());
  variants::setHalfListSums(*net, sums);
  if (fireFirst > 0) FireIntegrator().run(*net, fireFirst);
  const Index builds0 = net->neighbors().numBuilds(), checks0 = net->numNeighborChecks();
  SplitRun r;
  try {
    for (int call = 0; call < calls; ++call) {  // (FIRE's state carries over between calls)
      const RelaxResult res = integrator.run(*net, steps);
      r.residuals.push_back(res.residual);
      r.steps.push_back(res.steps);
    }
  } catch (const InstabilityError& e) {
    r.error = e.what();
  }
  omp_set_num_threads(before);
  r.pos = net->pos;
  r.vel = net->vel;
  r.builds = net->neighbors().numBuilds() - builds0;
  r.checks = net->numNeighborChecks() - checks0;
  r.list = upperPairs(*net);
  return r;
}

void expectSameRun(const SplitRun& a, const SplitRun& b) {
  EXPECT_EQ(a.residuals, b.residuals);
  EXPECT_EQ(a.steps, b.steps);
  EXPECT_EQ(a.error, b.error);
  EXPECT_EQ(a.builds, b.builds);
  EXPECT_EQ(a.checks, b.checks);
  EXPECT_TRUE(a.list == b.list) << "the neighbour lists differ at the end";
  for (std::size_t i = 0; i < a.pos.size(); ++i) {
    ASSERT_EQ(a.pos[i], b.pos[i]) << "node " << i;
    ASSERT_EQ(a.vel[i], b.vel[i]) << "node " << i;
  }
}

SplitRun runQv(int threads, bool split, Index steps, Real dtFactor, bool quench, Index fireFirst = 0,
               std::vector<double> shares = {}, HalfListSums sums = HalfListSums::Auto) {
  QuenchedVerletIntegrator q;
  q.splitSteps = split;
  q.threadShares = shares;
  q.dtFactor = dtFactor;
  q.quench = quench;
  return splitRun(threads, q, steps, 1, 5, fireFirst, sums);
}

SplitRun runFire(int threads, bool split, Real dmax, Real tolerance, Index steps, Real dtFactor = 0.16,
                 Index fireFirst = 0, std::vector<double> shares = {}, HalfListSums sums = HalfListSums::Auto) {
  FireIntegrator f;
  f.splitSteps = split;
  f.threadShares = shares;
  f.dmax = dmax;
  f.tolerance = tolerance;
  f.dtFactor = dtFactor;
  return splitRun(threads, f, steps, 2, 9, fireFirst, sums);
}

// The two ways of summing a half list's pair forces (HalfListSums), each forced.
constexpr HalfListSums kBothHalfListSums[] = {HalfListSums::PerBlock, HalfListSums::Dense};
const char* name(HalfListSums h) { return h == HalfListSums::PerBlock ? "PerBlock" : "Dense"; }

}  // namespace

// The split's private copies and the list renumbered into them (ThreadDomains) give the
// forces of the shared arrays bitwise, thread by thread, also for two coincident nodes of
// different threads (each a ghost of the other's thread): the Hertz pass pushes those apart
// along x in the direction given by the order of the two nodes, which the places of the
// ghosts must keep. After release() the list holds its node indices again. The shared
// arrays' forces are those of one thread (through a half list, each pair's force given to
// both nodes, in either of the two ways of HalfListSums) and of two threads (the full list,
// blocks in parallel): the same bits. A one-thread pass counts the touching pairs (for
// HalfListSums::Auto) as a brute-force count over all pairs does.
TEST(Relaxation, SplitDomainsGiveTheForcesOfTheSharedArraysBitwise) {
  const int before = omp_get_max_threads();
  auto net = randomNetwork(160, 20, 0.3, 5, FiberParams());
  FireIntegrator().run(*net, 50);
  const Index n = net->numNodes(), a = 10, b = n - 10;  // fibers 0 and 159
  const Vec3 shift = net->pos[a] - net->pos[b];
  for (Index j = net->fiberOffsets()[159]; j < n; ++j) net->pos[j] += shift;
  net->pos[b] = net->pos[a];
  omp_set_num_threads(1);
  std::vector<std::vector<Vec3>> one;
  for (HalfListSums h : kBothHalfListSums) {
    variants::setHalfListSums(*net, h);
    for (Vec3& f : net->force) f.setConstant(std::numeric_limits<Real>::quiet_NaN());  // (none read)
    net->computeForces();
    ASSERT_TRUE(net->neighbors().half());
    one.push_back(net->force);
  }
  Index touching = 0;  // pairs closer than D, consecutive ones excluded
  const Real D2 = net->params().D * net->params().D;
  for (Index i = 0; i < n; ++i)
    for (Index j = i + 1; j < n; ++j)
      if (!consecutive(i, j, net->links()) && net->cell().minImage(net->pos[j] - net->pos[i]).squaredNorm() < D2)
        ++touching;
  EXPECT_EQ(net->forcePassState().touching, touching);
  EXPECT_GT(touching, kDenseTouching * n) << "Auto would take PerBlock here";
  variants::setHalfListSums(*net, HalfListSums::Auto);
  omp_set_num_threads(2);
  net->computeForces();
  omp_set_num_threads(before);
  ASSERT_FALSE(net->neighbors().half());
  const std::vector<Vec3> shared = net->force;
  for (std::size_t w = 0; w < one.size(); ++w)
    for (Index i = 0; i < n; ++i)
      ASSERT_EQ(one[w][i], shared[i]) << "node " << i << ": the half list's forces differ, " << name(kBothHalfListSums[w]);
  const std::vector<std::uint32_t> list = net->neighbors().neighbors();
  // the push of the coincident pair (1.25 K_I / D each, opposite) dominates their x forces
  const Real push = 1.25 * net->params().KI / net->params().D;
  ASSERT_LT(shared[a][0] * shared[b][0], 0) << "no coincident push";
  ASSERT_GT(std::min(std::abs(shared[a][0]), std::abs(shared[b][0])), 0.5 * push) << "no coincident push";
  for (int threads : {2, 3}) {
    SCOPED_TRACE(std::to_string(threads) + " threads");
    ThreadDomains domains;
    domains.plan(*net, threads, 1, 2);
    ASSERT_NE(domains.firstNode(1), 0);
    ASSERT_TRUE(domains.firstNode(1) > a && domains.endNode(0) <= b) << "a and b on one thread: nothing tested";
    for (Vec3& f : net->force) f.setZero();
    for (int t = 0; t < threads; ++t) {
      domains.load(t, *net);
      computeForcesOnBlocks(*net, domains.firstBlock(t), domains.endBlock(t), domains.view(t));
    }
    domains.release();
    for (Index i = 0; i < n; ++i) ASSERT_EQ(net->force[i], shared[i]) << "node " << i;
    EXPECT_TRUE(net->neighbors().neighbors() == list) << "the list was not given back its node indices";
  }
}

// In a sheared (triclinic) cell, whose minimum image the Hertz pass takes in its general
// form: the two ways of summing a half list (HalfListSums) and two threads' full list give
// the same forces bitwise.
TEST(Relaxation, HalfListSumsAgreeInAShearedCell) {
  const int before = omp_get_max_threads();
  auto net = randomNetwork(160, 20, 0.35, 7, FiberParams());
  Mat3 h = net->cell().hSize();
  h(0, 1) = 0.3 * h(0, 0);
  h(1, 2) = -0.2 * h(1, 1);
  net->deformCell(h, AffineMode::Nodes);
  ASSERT_FALSE(net->cell().isOrthorhombic());
  FireIntegrator().run(*net, 100);
  omp_set_num_threads(1);
  std::vector<std::vector<Vec3>> one;
  for (HalfListSums w : kBothHalfListSums) {
    variants::setHalfListSums(*net, w);
    net->computeForces();
    ASSERT_TRUE(net->neighbors().half());
    one.push_back(net->force);
  }
  EXPECT_GT(net->forcePassState().touching, 0) << "no pair touches: nothing compared";
  omp_set_num_threads(2);
  net->computeForces();
  omp_set_num_threads(before);
  ASSERT_FALSE(net->neighbors().half());
  for (std::size_t w = 0; w < one.size(); ++w)
    for (Index i = 0; i < net->numNodes(); ++i)
      ASSERT_EQ(one[w][i], net->force[i]) << "node " << i << ", " << name(kBothHalfListSums[w]);
}

TEST(Relaxation, SplitThreadRunsGiveTheTrajectoryOfTheSharedArraysBitwise) {
  const SplitRun one = runQv(1, true, 600, 0.16, true);
  ASSERT_GE(one.pos.size(), static_cast<std::size_t>(3 * kParallelMinNodes / 2));
  EXPECT_GT(one.builds, 3) << "the list did not go stale: the rebuilds are not tested";
  EXPECT_GT(one.checks, one.builds + 10) << "no check found the list fresh: those are not tested";
  for (int threads : {2, 3}) {
    SCOPED_TRACE(std::to_string(threads) + " threads");
    expectSameRun(one, runQv(threads, false, 600, 0.16, true));
    expectSameRun(one, runQv(threads, true, 600, 0.16, true));
  }
  for (HalfListSums h : kBothHalfListSums) {
    SCOPED_TRACE(std::string("one thread, ") + name(h));
    expectSameRun(one, runQv(1, true, 600, 0.16, true, 0, {}, h));
  }
  // the work split by measured speeds (threadShares): any split gives the same bits, also the
  // most lopsided one a rebalance can make (the smallest share is a fifth of an equal one)
  for (const std::vector<double>& shares : {std::vector<double>{0.9, 0.1}, std::vector<double>{0.1, 0.9}}) {
    SCOPED_TRACE("shares " + std::to_string(shares[0]) + " / " + std::to_string(shares[1]));
    expectSameRun(one, runQv(2, true, 600, 0.16, true, 0, shares));
  }
}

// An instability found inside the split run (plain Verlet from a partly relaxed network with a
// step just beyond the stability limit, dtFactor 0.25: an oscillation grows for about 160
// steps until a node would jump) is reported at the same step, for the same node, with the
// state left as the shared arrays leave it.
TEST(Relaxation, SplitThreadRunsReportAnInstabilityAsTheSharedArraysDo) {
  const SplitRun one = runQv(1, true, 3000, 0.25, false, 300);
  ASSERT_NE(one.error.find("instability at step"), std::string::npos) << "the run was stable: nothing tested";
  ASSERT_EQ(one.error.find("at step 0:"), std::string::npos) << "unstable at once: the split run is not tested";
  for (HalfListSums h : kBothHalfListSums) {
    SCOPED_TRACE(std::string("one thread, ") + name(h));
    expectSameRun(one, runQv(1, true, 3000, 0.25, false, 300, {}, h));
  }
  for (int threads : {2, 3}) {
    SCOPED_TRACE(std::to_string(threads) + " threads");
    expectSameRun(one, runQv(threads, true, 3000, 0.25, false, 300));
  }
  // The state kept is that of the last good step, bit for bit in the positions (the drifts of
  // the failing step went to the other buffer): a run of exactly that many steps ends there
  // (and reports the same instability: the check looks ahead to the coming drift).
  const Index step = std::stol(one.error.substr(one.error.find("instability at step") + 20));
  ASSERT_GT(step, 0);
  const SplitRun replay = runQv(1, true, step, 0.25, false, 300);
  EXPECT_EQ(replay.error, one.error);
  for (std::size_t i = 0; i < one.pos.size(); ++i) {
    ASSERT_EQ(one.pos[i], replay.pos[i]) << "node " << i;
    ASSERT_LT((one.vel[i] - replay.vel[i]).norm(), 1e-12 * (1 + replay.vel[i].norm())) << "node " << i;
  }
}

// FIRE takes the same split runs (two barriers per step; back-offs, list checks and rebuilds,
// instabilities and convergence handled inside or by the loop around them): the same bits as
// the shared arrays and as one thread, builds, checks, steps and the FIRE state included, on an
// unrelaxed network (many back-offs and rebuilds) run to convergence in two calls.
// The fixed-budget steps that update in place (with external forces or fixed nodes, and the
// steps after list rebuilds in split runs) keep the positions of the last good step bit for
// bit at an instability too, as the direct steps do: their drifts are made only once every
// node passed. (They had been undone by x -= h v, to round-off, so that a split run whose
// instability fell in such a step left other bits than one thread.) Plain Verlet just beyond
// the stability limit on a partly relaxed network, with one (zero) external force: an
// oscillation grows until a node would jump; a run of exactly that many steps ends there.
TEST(Relaxation, InPlaceStepsKeepTheLastGoodPositionsAtAnInstability) {
  auto runTo = [](Index steps, std::string& error) {
    auto net = randomNetwork(160, 20, 0.3, 5, FiberParams());
    FireIntegrator().run(*net, 300);
    net->setExternalForces({{7, Vec3::Zero()}});  // (not direct: the in-place steps)
    QuenchedVerletIntegrator q;
    q.dtFactor = 0.25;
    q.quench = false;
    try {
      q.run(*net, steps);
    } catch (const InstabilityError& e) {
      error = e.what();
    }
    return net;
  };
  std::string error, replayError;
  const auto net = runTo(3000, error);
  ASSERT_NE(error.find("instability at step"), std::string::npos) << "the run was stable: nothing tested";
  const Index step = std::stol(error.substr(error.find("instability at step") + 20));
  ASSERT_GT(step, 0);
  const auto replay = runTo(step, replayError);
  EXPECT_EQ(replayError, error);
  for (Index i = 0; i < net->numNodes(); ++i) {
    ASSERT_EQ(net->pos[i], replay->pos[i]) << "node " << i;
    ASSERT_LT((net->vel[i] - replay->vel[i]).norm(), 1e-12 * (1 + replay->vel[i].norm())) << "node " << i;
  }
}

// The direct steps (forces handed to the update block by block, both halves of the update in
// one pass: kickQuenchDrift with AVX-512) and the in-place steps (one zero external force: the
// two passes, kickQuench then driftBlock) meet the same instability: the same step, node and
// message, the same positions bit for bit (those of the last good step) and the same
// velocities (the kicks of the failing step undone alike), and where runs of one step each
// meet it. One thread and two; alpha = 21 leaves the last nodes of the last block to the two
// passes in the direct steps too.
TEST(Relaxation, DirectAndInPlaceStepsMeetTheSameInstability) {
  const int before = omp_get_max_threads();
  for (int threads : {1, 2})
    for (Index alpha : {20, 21}) {
      omp_set_num_threads(threads);
      SCOPED_TRACE(std::to_string(threads) + " threads, alpha " + std::to_string(alpha));
      QuenchedVerletIntegrator q;
      q.dtFactor = 0.25;
      q.quench = false;
      q.splitSteps = false;  // (the split runs are compared with these steps elsewhere)
      auto runOn = [&q](FiberNetwork& net, Index steps) {
        try {
          q.run(net, steps);
        } catch (const InstabilityError& e) {
          return std::string(e.what());
        }
        return std::string();
      };
      auto start = [alpha](bool inPlace) {
        auto net = randomNetwork(160, alpha, 0.3, 5, FiberParams());
        FireIntegrator().run(*net, 300);
        if (inPlace) net->setExternalForces({{7, Vec3::Zero()}});
        return net;
      };
      const auto a = start(false), b = start(true);
      const std::string direct = runOn(*a, 3000), inPlace = runOn(*b, 3000);
      ASSERT_NE(direct.find("instability at step"), std::string::npos) << "the run was stable: nothing tested";
      ASSERT_EQ(direct.find("at step 0:"), std::string::npos) << "unstable at once: the steps are not tested";
      EXPECT_EQ(direct, inPlace);
      // An account of the instability that takes neither pass's node-by-node drift: runs of
      // one step each (a run's last step only kicks and checks the coming drift) meet it after
      // the same number of steps, at the same node, with the same drift.
      const auto c = start(false);
      Index steps = 0;
      std::string single;
      while (steps < 3000 && (single = runOn(*c, 1)).empty()) ++steps;
      ASSERT_NE(single.find("instability at step 1:"), std::string::npos) << single;
      const std::size_t at = direct.find("instability at step ") + 20;
      EXPECT_EQ(std::to_string(steps + 1), direct.substr(at, direct.find(':', at) - at));
      EXPECT_EQ(single.substr(single.find(": node ")), direct.substr(direct.find(": node ")));
      for (Index i = 0; i < a->numNodes(); ++i) {
        ASSERT_EQ(a->pos[i], b->pos[i]) << "node " << i;
        ASSERT_EQ(a->vel[i], b->vel[i]) << "node " << i;
      }
    }
  omp_set_num_threads(before);
}

TEST(Relaxation, SplitThreadFireGivesTheMinimisationOfTheSharedArraysBitwise) {
  const SplitRun one = runFire(1, true, 0.1, 1e-3, 1500);
  ASSERT_EQ(one.steps.size(), 2u);
  EXPECT_LT(one.residuals[1], 1e-3) << "not converged in the second call: convergence inside a split run untested";
  EXPECT_GT(one.steps[0] + one.steps[1], 200);
  EXPECT_GT(one.builds, 3) << "the list did not go stale: the rebuilds are not tested";
  EXPECT_GT(one.checks, one.builds + 10) << "no check found the list fresh: those are not tested";
  for (int threads : {2, 3}) {
    SCOPED_TRACE(std::to_string(threads) + " threads");
    expectSameRun(one, runFire(threads, false, 0.1, 1e-3, 1500));
    expectSameRun(one, runFire(threads, true, 0.1, 1e-3, 1500));
  }
  for (HalfListSums h : kBothHalfListSums) {
    SCOPED_TRACE(std::string("one thread, ") + name(h));
    expectSameRun(one, runFire(1, true, 0.1, 1e-3, 1500, 0.16, 0, {}, h));
  }
  // the work split by measured speeds (threadShares): any split gives the same bits
  for (const std::vector<double>& shares : {std::vector<double>{0.9, 0.1}, std::vector<double>{0.1, 0.9}}) {
    SCOPED_TRACE("shares " + std::to_string(shares[0]) + " / " + std::to_string(shares[1]));
    expectSameRun(one, runFire(2, true, 0.1, 1e-3, 1500, 0.16, 0, shares));
  }
}

// With dmax = 1 and a time step 1.8 times the default, FIRE asks a node to jump more than D/2
// a few steps into the run (after 300 default FIRE steps): reported at the same step for the
// same node, the positions restored as the shared arrays restore them.
TEST(Relaxation, SplitThreadFireReportsAnInstabilityAsTheSharedArraysDo) {
  const SplitRun one = runFire(1, true, 1.0, 1e-6, 3000, 0.5, 300);
  ASSERT_NE(one.error.find("instability at step"), std::string::npos) << "no instability: nothing tested";
  ASSERT_EQ(one.error.find("at step 0:"), std::string::npos) << "unstable at once: the split run is not tested";
  for (int threads : {2, 3}) {
    SCOPED_TRACE(std::to_string(threads) + " threads");
    expectSameRun(one, runFire(threads, false, 1.0, 1e-6, 3000, 0.5, 300));
    expectSameRun(one, runFire(threads, true, 1.0, 1e-6, 3000, 0.5, 300));
  }
}

// A run called from inside a parallel region (a user's or a host program's threads, nesting
// off) is given a team of one thread for its split runs while it was planned for more: it then
// takes every step on the shared arrays, with the bits of a one-thread run (FIRE with its list
// rebuilds, then quenched Verlet), in every calling thread.
TEST(Relaxation, RunsGivenASmallerTeamThanPlannedTakeTheSharedSteps) {
  const int before = omp_get_max_threads();
  const int levels = omp_get_max_active_levels();
  auto net = randomNetwork(160, 20, 0.3, 5, FiberParams());
  auto relax = [](FiberNetwork& w) {
    FireIntegrator f;
    f.tolerance = 1e-6;
    const RelaxResult r = f.run(w, 400);
    QuenchedVerletIntegrator().run(w, 200);
    return r.steps;
  };
  omp_set_num_threads(1);
  FiberNetwork one = *net;
  const Index steps = relax(one);
  const Index builds = one.neighbors().numBuilds();
  ASSERT_GT(builds, 5) << "few list builds: the rebuilds are not tested";
  omp_set_num_threads(2);
  omp_set_max_active_levels(1);
  std::vector<FiberNetwork> copies(2, *net);
  std::vector<Index> got(2, -1);
  int team = 0;
#pragma omp parallel num_threads(2)
  {
    const int t = omp_get_thread_num();
    if (t == 0) team = omp_get_num_threads();
    got[t] = relax(copies[t]);
  }
  omp_set_max_active_levels(levels);
  omp_set_num_threads(before);
  ASSERT_EQ(team, 2) << "no outer team: the smaller inner team is not tested";
  for (int t = 0; t < 2; ++t) {
    SCOPED_TRACE("calling thread " + std::to_string(t));
    EXPECT_EQ(got[t], steps);
    EXPECT_EQ(copies[t].neighbors().numBuilds(), builds);
    for (Index i = 0; i < one.numNodes(); ++i) {
      ASSERT_EQ(copies[t].pos[i], one.pos[i]) << "node " << i;
      ASSERT_EQ(copies[t].vel[i], one.vel[i]) << "node " << i;
    }
  }
}
