// yade-fiber: the block force pass, for the integrators that run it on their own threads or
// hand its forces straight to their update (FiberNetwork::computeForces runs it over all
// blocks).
//
// Forces are computed over fixed blocks of kForceBlock consecutive nodes. A block writes only
// its own nodes, and the block boundaries do not depend on the thread count: the forces are
// bitwise identical for any thread count and schedule (ForcePass.cpp).
#pragma once

#include "core/FiberNetwork.hpp"

namespace yadefiber {

/// Nodes per block of the force pass (its block boundaries do not depend on the thread count).
constexpr Index kForceBlock = 128;

/// Where the force pass of a range of blocks reads positions: node j at X[3 (j - base)] for
/// the nodes of the blocks and the two on either side, and the partner of list entry k
/// (firstEntry <= k < endEntry) at X[3 partners[k - firstEntry]]. The network's own view is
/// X = pos, base 0, partners = the list's; a thread of a domain split (ThreadDomains) reads a
/// private copy instead.
struct PositionView {
  const Real* X;
  Index base;
  const std::uint32_t* partners;
  std::uint64_t firstEntry, endEntry;
};

/// Where the force pass of computeForcesOnBlocks puts the forces of each block: into
/// net.force (fn null), or handed to fn(ctx, lo, hi, F) with the forces of the nodes
/// lo .. hi-1 at F[3 (i - lo) ..], in the block's scratch (still in L1), not stored. An
/// integrator uses the latter to update the block's nodes at once, without a second pass over
/// the node arrays. One indirect call per block of kForceBlock nodes.
struct BlockSink {
  void (*fn)(void* ctx, Index lo, Index hi, const Real* F) = nullptr;
  void* ctx = nullptr;
  /// The sink that calls f(lo, hi, F) (f must outlive it).
  template <class Fn>
  static BlockSink to(Fn& f) {
    return BlockSink{[](void* c, Index lo, Index hi, const Real* F) { (*static_cast<Fn*>(c))(lo, hi, F); }, &f};
  }
};

/// Forces (bonded and Hertz, as computeForces, without the constraints) on the nodes of the
/// blocks b0 .. b1-1 (blocks of kForceBlock nodes), positions read through view, delivered to
/// sink. For a thread that owns those blocks, inside a parallel region: no parallelism of its
/// own, the neighbour list must be fresh. Bitwise the forces of computeForces.
void computeForcesOnBlocks(FiberNetwork& net, Index b0, Index b1, const PositionView& view,
                           const BlockSink& sink = BlockSink());

}  // namespace yadefiber
