// yade-fiber: a split of the nodes over threads with private position copies, for steps run
// inside one parallel region.
#pragma once

#include <algorithm>

#include "core/FiberNetwork.hpp"
#include "forces/ForcePass.hpp"
#include "parallel/TeamBarrier.hpp"

namespace yadefiber {

/// Each of T threads owns a contiguous range of whole force blocks (of about equal cost) and keeps a private copy
/// of the positions its force pass reads: its own nodes, the two nodes on either side (bonded
/// terms) and its Hertz partners owned by other threads (ghosts). After its update a thread
/// publishes the nodes other threads read to an export buffer, with streaming stores; after a
/// barrier every thread copies its ghosts from those buffers.
///
/// Why: on a machine where a cache line takes hundreds of nanoseconds to pass between cores,
/// the shared position array made each step pay twice for every line one thread wrote and the
/// other read (its invalidation, then its transfer), scattered over the array. The exports are
/// a few contiguous kilobytes instead, and no line of the private copies is ever shared.
///
/// The copies hold the same bits as the network's positions, the force pass takes the same
/// blocks and the same list order: forces and trajectories are those of the shared arrays.
///
/// The list entries of a thread's nodes are renumbered in place, for the run, from node
/// indices to places in its copy (no second list is held): the ghosts below its nodes first
/// (ascending), then its nodes with the two on either side, then the ghosts above, so that the
/// order of two places is the order of their nodes (the Hertz pass pushes coincident nodes
/// apart by that order). release() gives the list back its node indices; in between, the
/// network's forces must not be computed (a list build in between is fine: it is not touched,
/// and builds in memory of its own while the copies hold the network's scratch block).
///
/// All copies and export buffers of a plan are one block borrowed from the network's
/// ScratchArena, which the list builds borrow in between (an integrator's run keeps it).
///
/// With two buffers, every thread keeps two copies of the same layout: the force pass reads
/// the current one while the update writes the drifted own nodes into the other (an
/// integrator that updates each block as soon as its forces are known, while later blocks
/// still read the positions of the step); flip() then makes the other one current, publish()
/// and refresh() work on the current one.
class ThreadDomains {
 public:
  /// Plan for numThreads threads from the network's current neighbour list; every domain
  /// boundary is a multiple of `granule` blocks (for passes over larger blocks), and there must
  /// be at least numThreads such groups; one or two position buffers per thread. Thread t gets
  /// about the fraction shares[t] of the estimated cost (equal parts when shares is empty).
  void plan(FiberNetwork& net, int numThreads, Index granule = 1, int buffers = 1,
            const std::vector<double>& shares = {});
  ThreadDomains() = default;
  ThreadDomains(const ThreadDomains&) = delete;
  ThreadDomains& operator=(const ThreadDomains&) = delete;
  ~ThreadDomains() { restoreList(); }
  /// The estimated cost of thread t's domain (in the plan's units: 3 per node, 1 per entry).
  double cost(int t) const { return d_[t].cost; }

  /// Load balance by measured speeds. The cores of a machine need not be equally fast (those
  /// of a virtual machine vary over the day) and the cost estimate is rough, so each thread
  /// times its own part of the steps (barriers excluded) and reports it: thread t took
  /// `seconds` for `steps` steps of its domain.
  void timed(int t, double seconds, Index steps) {
    busy_[t] += seconds;
    work_[t] += d_[t].cost * static_cast<double>(steps);
  }
  /// After a split run (one thread): once every thread was timed for kBalanceSeconds, if the
  /// slowest took more than 1 + kImbalance times the mean, `shares` (the integrator's, kept
  /// between runs) become proportional to the measured speeds, none below a fifth of an equal
  /// share (a thread descheduled for a while keeps enough work to be timed again), and the plan
  /// is dropped; the timings start again. Which thread takes which nodes does not change the
  /// results.
  void rebalance(std::vector<double>& shares);
  static constexpr double kImbalance = 0.03, kBalanceSeconds = 2e-3;
  /// Whether the plan was made for this list build, thread count, granule and buffer count.
  bool matches(const FiberNetwork& net, int numThreads, Index granule = 1, int buffers = 1) const {
    return numThreads == numThreads_ && granule == granule_ && buffers == buffers_ &&
           net.neighbors().numBuilds() == build_ && net.numNodes() == n_ && !net.neighbors().empty();
  }
  int numThreads() const { return numThreads_; }

  /// For thread t: its blocks [b0, b1) and nodes [lo, hi).
  Index firstBlock(int t) const { return d_[t].b0; }
  Index endBlock(int t) const { return d_[t].b1; }
  Index firstNode(int t) const { return d_[t].lo; }
  Index endNode(int t) const { return d_[t].hi; }
  /// Thread t's view of its current copy; its own node i is at ownPositions(t) + 3 (i - lo).
  PositionView view(int t) const;
  Real* ownPositions(int t) { return own(t, d_[t].cur); }
  /// With two buffers: where thread t's own nodes are in the other copy.
  Real* otherOwnPositions(int t) { return own(t, d_[t].cur ^ 1); }
  /// With two buffers: thread t makes its other copy the current one.
  void flip(int t) { d_[t].cur ^= 1; }

  /// Thread t: fill its first copy from the network's positions (all of it: own nodes and
  /// ghosts) and make it the current one.
  void load(int t, const FiberNetwork& net);
  /// Thread t: write its own nodes back to the network's positions (from the current copy).
  void store(int t, FiberNetwork& net) const;
  /// Thread t: publish its exported nodes to buffer `parity` (0 or 1).
  void publish(int t, int parity);
  /// Thread t, after a barrier that follows every thread's publish(parity): refresh its ghosts.
  void refresh(int t, int parity);
  /// Every thread of the split run's team: the barrier of its steps (TeamBarrier).
  void barrier() { barrier_.arriveAndWait(); }

  /// The network's drift bound (FiberNetwork::listFreshWithin) during a split run: every
  /// thread keeps a copy, the same bits as the network's, which thread 0 keeps up to date.
  struct Bound {
    Real moved, checked, limit;  // reports since the last check; its top-two sum; the limit
  };
  static Bound bound(const FiberNetwork& net) {
    return Bound{net.movedSinceCheck(), net.checkedTop2(), net.freshLimit()};
  }
  /// Thread t: a drift bound reported for this step (thread 0 reports it to the network too).
  static void report(int t, FiberNetwork& net, Bound& b, Real maxMove) {
    b.moved += maxMove;
    if (t == 0) net.addDisplacement(maxMove);
  }
  /// Thread t, called by every thread of the team before its force pass: the step's
  /// updateNeighbors. While the bound holds it only counts the call; else the threads make the
  /// staleness pass over their own nodes (one barrier) and a fresh list renews the bound.
  /// False when the list is stale (the same answer in every thread): the split run must end
  /// before the step, so that the shared path rebuilds the list.
  bool updateNeighbors(int t, FiberNetwork& net, Bound& b);

  /// Bytes held (for memory accounting), and the most held at once since construction.
  std::size_t bytes() const;
  std::size_t peakBytes() const { return std::max(peak_, bytes()); }
  /// Frees the plan's arrays (the timings of rebalance stay). A plan serves until the list is
  /// rebuilt, so a split run that ended on a stale list releases it: the list build's scratch
  /// is then not held together with the private copies.
  void release();
  /// For a split run that ended on a stale list: frees the private copies and the export
  /// buffers (so that the build's scratch is not held together with them), keeping only what
  /// restoring the list needs, and rebuilds the network's list (net.updateNeighbors()), which
  /// overwrites the renumbered entries: release() after it has nothing to restore (it still
  /// restores a list that was not rebuilt, e.g. when the build threw). Saves the restoring pass
  /// over the entries at every rebuild of a run.
  void rebuildList(FiberNetwork& net);

 private:
  struct Ghost {
    std::uint32_t slot;    // place in the private copy (node index units)
    std::uint32_t source;  // place in the exports of the owning thread, over both parities
    int owner;
  };
  struct Domain {
    Index b0 = 0, b1 = 0, lo = 0, hi = 0;
    Index base = 0;                        // the node of slot 0 would be: node lo - 2 - below
    Index below = 0;                       // ghosts below node lo - 2 (slots 0 .. below - 1)
    Index rangeSlots() const { return hi - lo + 4; }  // then nodes lo - 2 .. hi + 1, then the ghosts above
    double cost = 0;
    std::uint64_t first = 0, end = 0;      // the list entries of nodes lo .. hi-1
    Real* P[2] = {nullptr, nullptr};       // private positions, 3 per slot (P[1]: two buffers only)
    Index pad = 0;                         // doubles before slot 0: the own nodes 16-byte aligned
    std::size_t copyDoubles = 0;           // of each copy, pad included
    Real* copy(int b) { return P[b] + pad; }
    const Real* copy(int b) const { return P[b] + pad; }
    int cur = 0;                           // the current copy
    std::vector<std::uint32_t> far;        // the nodes of the ghost slots below, then above, the range
    std::vector<Ghost> ghosts;
    std::vector<std::uint32_t> exported;   // own nodes other threads read, ascending
    Real* exports = nullptr;               // 2 parities x 4 doubles per exported node, 64-byte aligned
  };
  struct alignas(64) CheckSlot {  // a thread's part of a staleness pass, on a line of its own
    NeighborList::Displacements d;
  };
  std::vector<Domain> d_;
  // every domain's copies and exports, in one block borrowed from the network's scratch arena
  // (the list builds borrow it in between: ScratchArena)
  ScratchArena::Lease copies_;
  std::vector<CheckSlot> checks_;
  TeamBarrier barrier_;
  std::vector<double> busy_, work_;       // per thread: seconds and cost timed since the last rebalance
  /// A set of nodes lo .. lo + size - 1 as a bitmap, with the number of members before every
  /// word: members are marked without a branch, listed in ascending order by a scan of the
  /// words, and the rank of a member (its place in that order) is one popcount.
  class NodeBits {
   public:
    void reset(Index lo, Index size) {
      lo_ = lo;
      bits_.assign((size + 63) / 64, 0);
    }
    void mark(Index j, bool on) {
      const Index k = j - lo_;
      bits_[k >> 6] |= static_cast<std::uint64_t>(on) << (k & 63);
    }
    Index countAndRank();  // the ranks of the words (after marking); the number of members
    Index rank(Index j) const {
      const Index k = j - lo_;
      return before_[k >> 6] + __builtin_popcountll(bits_[k >> 6] & ((std::uint64_t(1) << (k & 63)) - 1));
    }
    void members(std::vector<std::uint32_t>& out) const;  // appended, ascending
    std::size_t bytes() const { return bits_.capacity() * 8 + before_.capacity() * 4; }

   private:
    Index lo_ = 0;
    std::vector<std::uint64_t> bits_;
    std::vector<std::uint32_t> before_;
  };
  // the plan's scratch, per domain: its partners beyond its range; its exports
  std::vector<NodeBits> farBits_, exportBits_;
  int numThreads_ = 0, buffers_ = 1;
  Index granule_ = 1;
  Real* own(int t, int b) { return d_[t].copy(b) + 3 * (d_[t].lo - d_[t].base); }
  Index build_ = -1, n_ = 0;
  std::size_t peak_ = 0;
  // while the list is renumbered: its network and build (a list built since holds node indices)
  FiberNetwork* renumbered_ = nullptr;
  Index renumberedBuild_ = -1;
  void restoreList();
};

/// An integrator's run's account of the scratch that its neighbour-list builds and its split
/// runs (ThreadDomains) use: from construction to the end of the run the network's scratch
/// block is held (kept between the two borrowers, freed at the end), and the peaks of both
/// count from construction.
class RunScratch {
 public:
  explicit RunScratch(FiberNetwork& net) : net_(net), hold_(net.scratchArena()) {
    net_.takeListScratchPeak();
    net_.scratchArena().takePeak();
  }
  /// The most of that scratch held at once since construction: the block, which the two borrow
  /// in turn, and the larger of the two's other scratch (the split runs' copies are given back
  /// before a list build).
  std::size_t peakBytes(const ThreadDomains& domains) {
    return net_.scratchArena().takePeak() + std::max(domains.peakBytes(), net_.takeListScratchPeak());
  }

 private:
  FiberNetwork& net_;
  ScratchArena::Hold hold_;
};

}  // namespace yadefiber
