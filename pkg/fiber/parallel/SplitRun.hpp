// yade-fiber: how an integrator's step runs on threads. The integrator writes its step once, as
// a function template over the nodes it is given; the step runs on SharedNodes (every pass a
// parallel loop over the network's arrays) or on a SplitPart (one thread's nodes during a split
// run: a run of steps inside one parallel region, on private position copies, ThreadDomains).
#pragma once

#include "parallel/ThreadDomains.hpp"

#include <chrono>
#include <cstring>
#include <type_traits>

namespace yadefiber {

/// The nodes of a step on the shared arrays: each pass over the nodes is a parallel loop over
/// blocks (static schedule, serial below kParallelMinNodes); the force evaluation is
/// computeForces(), or with handOver the force pass hands each block's forces to the step's
/// update (forcesThen) and the drifts go to a second position buffer, swapped in by flip(). The
/// team operations of SplitPart are no-ops here, so that one step function serves both.
class SharedNodes {
 public:
  /// handOver: no fixed nodes or external forces (computeForces applies them after the pass).
  explicit SharedNodes(FiberNetwork& net, bool handOver = false)
      : net_(net), handOver_(handOver), own_(net.pos.data()), spare_(handOver ? net.numNodes() : 0) {}
  /// The positions end in the network's own array (also when a step throws).
  ~SharedNodes() {
    if (net_.pos.data() == own_) return;
    std::swap(net_.pos, spare_);
    std::copy(spare_.begin(), spare_.end(), net_.pos.begin());
  }
  SharedNodes(const SharedNodes&) = delete;
  SharedNodes& operator=(const SharedNodes&) = delete;

  static constexpr bool leader() { return true; }
  /// f(b, lo, hi, X) for every block b of `block` nodes lo .. hi-1, X the position of node lo,
  /// in parallel over the blocks; returns when all are done.
  template <class F>
  void forBlocks(Index block, F&& f) {
    const Index n = net_.numNodes(), nb = (n + block - 1) / block;
    Real* X = net_.pos.data()->data();
#pragma omp parallel for schedule(static) if (n >= kParallelMinNodes)
    for (Index b = 0; b < nb; ++b) f(b, b * block, std::min(n, (b + 1) * block), X + 3 * b * block);
  }
  /// After a pass whose block results the step reads (forBlocks has joined already); with a
  /// value: its sum over the threads (here already the sum over all nodes).
  void join() {}
  template <class S>
  S join(const S& s) { return s; }
  /// After a pass that moved the nodes: they are where every thread reads them.
  void share() {}
  template <class S>
  S share(const S& s) { return s; }
  /// The step's drift bound: no node moved more than maxMove (the list's freshness).
  void reportMove(Real maxMove) { net_.addDisplacement(maxMove); }
  /// The moved positions of other threads' nodes (the ghosts): the network's own.
  void refresh() {}
  /// The step's updateNeighbors: computeForces() makes it.
  bool checkNeighbors() { return true; }
  /// F = F(x), stored in net.force (with the constraints and external forces).
  void forces() { net_.computeForces(); }

  /// F = F(x) and the step's update of every block, its stats summed (S::add, an order-free
  /// sum; S::bad counts the nodes whose drift is refused). u.whole(lo, hi, F, Xc, Xn) updates the nodes lo .. hi-1 from their forces F and
  /// positions Xc, the drifts into Xn (when `next`: a drift follows the kick). Handed over: in
  /// the force pass, as each block's forces are known, into the second buffer (flip() swaps it
  /// in). Else on the stored forces, in place, in two passes: u.first(lo, hi, F) everything
  /// but the drift, then with the sum of all, u.second(lo, hi, F, Xc, Xn, bad) the drifts, into
  /// the positions when no node is bad, else into a scratch block, so that a refused step
  /// leaves the positions exactly.
  template <class S, class U>
  S forcesThen(U& u, bool next) {
    const Index n = net_.numNodes();
    S all;
    if (handOver_) {
      net_.updateNeighbors();
      const Real* Xc = net_.pos.data()->data();
      Real* Xn = spare_.data()->data();
      const auto& nb = net_.neighbors().neighbors();
      const PositionView view{Xc, 0, nb.data(), 0, nb.size()};
      const Index nForceBlocks = (n + kForceBlock - 1) / kForceBlock;
#pragma omp parallel if (n >= kParallelMinNodes && !net_.neighbors().half())
      {
        const auto [t, nt] = teamPlace();
        S mine;
        auto finish = [&](Index lo, Index hi, const Real* F) { mine.add(u.whole(lo, hi, F, Xc + 3 * lo, Xn + 3 * lo)); };
        computeForcesOnBlocks(net_, nForceBlocks * t / nt, nForceBlocks * (t + 1) / nt, view, BlockSink::to(finish));
        storeFence();  // (streamed drifts, before other threads read them)
#pragma omp critical(sharedNodesSum)
        all.add(mine);
      }
      return all;
    }
    net_.computeForces();
    const Real* F = net_.force.data()->data();
    const Index nb = (n + kUpdateBlock - 1) / kUpdateBlock;
    if (next && blockBad_.empty()) blockBad_.resize(nb);
#pragma omp parallel if (n >= kParallelMinNodes)
    {
      S mine;
#pragma omp for schedule(static)
      for (Index b = 0; b < nb; ++b) {
        const Index lo = b * kUpdateBlock, hi = std::min(n, lo + kUpdateBlock);
        const S st = u.first(lo, hi, F + 3 * lo);
        if (next) blockBad_[b] = st.bad;
        mine.add(st);
      }
#pragma omp critical(sharedNodesSum)
      all.add(mine);
    }
    if (next) {
      Real* X = net_.pos.data()->data();
#pragma omp parallel for schedule(static) if (n >= kParallelMinNodes)
      for (Index b = 0; b < nb; ++b) {
        const Index lo = b * kUpdateBlock, hi = std::min(n, lo + kUpdateBlock);
        Real scratch[3 * kUpdateBlock];
        u.second(lo, hi, F + 3 * lo, X + 3 * lo, all.bad == 0 ? X + 3 * lo : scratch, blockBad_[b]);
      }
    }
    return all;
  }
  /// Handed over: the second buffer becomes the positions (again: the step is undone).
  void flip() {
    if (handOver_) std::swap(net_.pos, spare_);
  }
  std::size_t bytes() const { return spare_.capacity() * sizeof(Vec3) + blockBad_.capacity() * sizeof(Index); }

  /// Nodes per block of the in-place update passes: a block's positions, velocities and
  /// forces (18 KB) stay in L1 between its passes.
  static constexpr Index kUpdateBlock = 256;

 private:
  static void storeFence();
  FiberNetwork& net_;
  const bool handOver_;
  const Vec3* const own_;  // the network's own position array
  std::vector<Vec3> spare_;
  std::vector<Index> blockBad_;  // the in-place passes: per block, the nodes whose drift is refused
};

class SplitRuns;

/// One thread's nodes during a split run: its whole blocks [firstNode, endNode), its private
/// position copy (node i at positions() + 3 (i - firstNode)), the network's velocities and forces.
/// The team operations synchronise the threads: a step calls them in the same order in every
/// thread (its decisions come from sums over all nodes, the same in every thread).
class SplitPart {
 public:
  /// A slot of a thread's part of a sum, on a cache line of its own.
  struct alignas(64) Slot {
    unsigned char bytes[64];
  };
  SplitPart(ThreadDomains& domains, FiberNetwork& net, int t, const ThreadDomains::Bound& bound, bool& stale,
            Slot* slots)
      : d_(domains), net_(net), t_(t), bound_(bound), stale_(stale), lo_(domains.firstNode(t)),
        hi_(domains.endNode(t)), slots_(slots) {
    d_.load(t_, net_);
  }
  /// At the end of the run: its nodes back to the network, its time to the load balance.
  ~SplitPart() {
    d_.store(t_, net_);
    d_.timed(t_, seconds_, steps_);
  }
  SplitPart(const SplitPart&) = delete;
  SplitPart& operator=(const SplitPart&) = delete;

  bool leader() const { return t_ == 0; }
  /// f(b, lo, hi, X) for this thread's blocks b of `block` nodes (its domain is made of whole
  /// blocks: the granule of SplitRuns), X the position of node lo in its current copy.
  template <class F>
  void forBlocks(Index block, F&& f) {
    const auto start = Clock::now();
    const Index n = net_.numNodes();
    Real* X = positions();
    for (Index b = lo_ / block; b * block < hi_; ++b) f(b, b * block, std::min(n, (b + 1) * block), X + 3 * (b * block - lo_));
    seconds_ += std::chrono::duration<double>(Clock::now() - start).count();
  }
  void join() { d_.barrier(); }
  /// The barrier, and the sum (S::add, in thread order) of every thread's value.
  template <class S>
  S join(const S& mine) {
    put(mine);
    d_.barrier();
    return gather<S>();
  }
  /// Its moved nodes that other threads read go to its exports; then the barrier.
  void share() {
    d_.publish(t_, parity_);
    d_.barrier();
  }
  template <class S>
  S share(const S& mine) {
    d_.publish(t_, parity_);
    put(mine);
    d_.barrier();
    return gather<S>();
  }
  void reportMove(Real maxMove) { ThreadDomains::report(t_, net_, bound_, maxMove); }
  /// Its ghosts from the other threads' exports (after share()).
  void refresh() {
    d_.refresh(t_, parity_);
    parity_ ^= 1;  // (the next share() may start while a slower thread still reads these)
  }
  /// The step's updateNeighbors; false: the list is stale and the split run must end before
  /// the force evaluation (the same answer in every thread; SplitRuns rebuilds the list).
  bool checkNeighbors() {
    if (d_.updateNeighbors(t_, net_, bound_)) return true;
    if (leader()) stale_ = true;
    return false;
  }
  /// F = F(x) on its blocks, stored in net.force.
  void forces() { forces(BlockSink()); }
  /// F = F(x) on its blocks, each block's forces handed to sink (BlockSink).
  void forces(const BlockSink& sink) {
    const auto start = Clock::now();
    computeForcesOnBlocks(net_, d_.firstBlock(t_), d_.endBlock(t_), d_.view(t_), sink);
    seconds_ += std::chrono::duration<double>(Clock::now() - start).count();
    ++steps_;
  }
  /// F = F(x) on its blocks and the step's update of each block as its forces are known (in
  /// the force pass, BlockSink): u.whole(lo, hi, F, Xc, Xn) from the current copy into the other
  /// one; its sum over this thread's blocks.
  template <class S, class U>
  S forcesThen(U& u, bool next) {
    S mine;
    const Real* Xc = positions();
    Real* Xn = otherPositions();
    auto finish = [&](Index lo, Index hi, const Real* F) {
      mine.add(u.whole(lo, hi, F, Xc + 3 * (lo - lo_), Xn + 3 * (lo - lo_)));
    };
    forces(BlockSink::to(finish));
    return mine;
  }
  /// Its nodes: the current copy, and with two buffers the other one (flip() swaps them).
  Index firstNode() const { return lo_; }
  Real* positions() { return d_.ownPositions(t_); }
  Real* otherPositions() { return d_.otherOwnPositions(t_); }
  void flip() { d_.flip(t_); }

 private:
  using Clock = std::chrono::steady_clock;
  ThreadDomains& d_;
  FiberNetwork& net_;
  const int t_;
  ThreadDomains::Bound bound_;  // this thread's copy of the network's drift bound
  bool& stale_;
  const Index lo_, hi_;
  template <class S>
  void put(const S& v) {
    static_assert(sizeof(S) <= sizeof(Slot) && std::is_trivially_copyable_v<S>, "a sum's value fits a slot");
    std::memcpy(slots_[parity_ * d_.numThreads() + t_].bytes, &v, sizeof(S));
  }
  template <class S>
  S gather() const {
    S all;
    for (int u = 0; u < d_.numThreads(); ++u) {
      S v;
      std::memcpy(&v, slots_[parity_ * d_.numThreads() + u].bytes, sizeof(S));
      all.add(v);
    }
    return all;
  }
  Slot* slots_;  // two per thread, by parity (a fast thread's next sum does not overwrite one still read)
  int parity_ = 0;
  double seconds_ = 0;  // its part of the steps, barriers excluded (ThreadDomains::timed)
  Index steps_ = 0;
};

/// The split runs of one integrator run(): whether they may be taken, and each run of steps
/// inside one parallel region. Not with fixed nodes or external forces (computeForces applies
/// them per step), not on one thread or for networks with fewer than kParallelMinNodes nodes
/// or fewer groups of `granule` force blocks than threads. The copies are planned for the
/// current neighbour list (ThreadDomains::plan) and released when a run ends on a stale list.
/// Same bits as the shared arrays: the same blocks, the same list order, the same arithmetic.
class SplitRuns {
 public:
  /// wanted: the integrator's splitSteps (and whatever else it needs); granule: the node passes'
  /// blocks, in force blocks; buffers: position copies per thread; shares: the integrator's
  /// thread shares (ThreadDomains::rebalance), kept between its runs.
  SplitRuns(FiberNetwork& net, bool wanted, Index granule, int buffers, std::vector<double>& shares);
  bool on() const { return on_; }
  /// On, and the neighbour list provably fresh for the coming step.
  bool ready() const { return on_ && net_.listFreshWithin(net_.checkedTop2(), net_.movedSinceCheck()); }
  int numThreads() const { return numThreads_; }

  /// Every thread of a team of numThreads() calls steps(part) with its SplitPart, which loads
  /// its copy before and stores its nodes after; steps() takes steps until one of them ends the
  /// run (all threads at the same step). False: the team was smaller, nobody stepped. After the
  /// run: the list rebuilt when it ended stale (endedStale()), the plan released, the shares
  /// rebalanced.
  template <class Steps>
  bool run(Steps&& steps) {
    prepare();
    const ThreadDomains::Bound bound0 = ThreadDomains::bound(net_);
    bool started = false;
    stale_ = false;
#pragma omp parallel num_threads(numThreads_)
    {
      const auto [t, nt] = teamPlace();
      if (nt == numThreads_) {
        if (t == 0) started = true;
        SplitPart part(domains_, net_, t, bound0, stale_, slots_.data());
        steps(part);
      }
    }
    finish(started);
    return started;
  }
  /// The last run ended because the list went stale before a force evaluation; the list has
  /// been rebuilt since, and that build was the step's updateNeighbors.
  bool endedStale() const { return stale_; }
  /// The most scratch held at once: the network's block and the larger of the copies' and the
  /// list builds' other scratch (RunScratch).
  std::size_t peakBytes() { return scratch_.peakBytes(domains_); }

 private:
  void prepare();
  void finish(bool started);
  FiberNetwork& net_;
  std::vector<double>& shares_;
  RunScratch scratch_;  // the list builds and the copies borrow one block in turn, kept for the run
  ThreadDomains domains_;
  std::vector<SplitPart::Slot> slots_;
  Index granule_;
  int buffers_, numThreads_ = 1;
  bool on_ = false, stale_ = false;
};

}  // namespace yadefiber
