// yade-fiber: the block force pass and FiberNetwork::computeForces.
//
// Forces (every step) are computed over fixed blocks of kBlock consecutive nodes: for each
// block its bonded forces (BondedForces.cpp), then the Hertz pairs of the full neighbour list
// (HertzForces.hpp; node i adds only to its own force). A block writes only its own nodes,
// and the block boundaries do not depend on the thread count: the forces are bitwise
// identical for any thread count and schedule. A pass on one thread may take a half list
// instead (each pair once, its force given to both nodes in the full list's order; see
// hertzForces and HalfListSums): the same bits.
//
// Energies and the virial (asked for rarely: energy(), stress(), pressure()) are summed in a
// separate pass per fiber (Observables.cpp), then over fibers in fiber order: also
// independent of the thread count.
#include "forces/BlockPasses.hpp"
#include "forces/CrossLinkForces.hpp"
#include "forces/HertzForces.hpp"
#include "forces/Observables.hpp"

#include <algorithm>
#include <stdexcept>

namespace yadefiber {

namespace {

/// The block's forces s.g (nodes lo .. lo + m - 1) to out[3 k ..], three per node.
inline void storeBlockForces(const BlockScratch& s, Index m, Real* out) {
  for (Index k = 0; k < m; ++k) {
    out[3 * k] = s.gx[k];
    out[3 * k + 1] = s.gy[k];
    out[3 * k + 2] = s.gz[k];
  }
}

/// The forces owed to the nodes of block b (lo ..) added to their bonded forces s.g, in the
/// order they were found; the block's list emptied (its storage kept).
inline void settleOwed(OwedForces& o, Index b, Index lo, BlockScratch& s) {
  std::vector<OwedForces::Entry>& v = o.toBlock[b];
  for (const OwedForces::Entry& x : v) {
    const Index k = static_cast<Index>(x.node) - lo;
    s.gx[k] += x.f[0];
    s.gy[k] += x.f[1];
    s.gz[k] += x.f[2];
  }
  v.clear();
}

/// Forces on the nodes of blocks b0 .. b1-1 (the calling thread's share), to the sink.
template <bool Ortho>
void forcesOnBlocks(FiberNetwork& net, Index b0, Index b1, const PositionView& view, const BlockSink& sink) {
  const MinImage<Ortho> minImage(net.cell());
  const Index n = net.numNodes();
  BlockScratch s;
  PairScratch c;
  // In networks of at least kLargeNetworkNodes the next block's positions and list entries
  // (partners, owner bytes) are prefetched before this block is computed. The hardware
  // prefetcher sees each array read in bursts of one block, a microsecond apart, and runs too
  // little ahead. (In networks that fit in L2 it costs more than it saves.)
  const bool large = n >= kLargeNetworkNodes;
  const std::uint64_t* nbOff = net.neighbors().offsets().data();
  const std::uint8_t* own = net.neighbors().owners().data();
  const bool crossLinked = !net.crossLinks.empty();  // their forces follow the Hertz pairs'
  // a half list: one pass over all blocks in order (a thread's share of a full list else)
  OwedForces* owed = nullptr;
  ForcePassState& state = net.forcePassState();
  if (net.neighbors().half()) {
    const Index nBlocks = (n + kBlock - 1) / kBlock;
    if (b0 != 0 || b1 != nBlocks || view.base != 0)
      throw std::logic_error("force pass over a half neighbour list: not one pass over all blocks");
    const HalfListSums how = state.halfListSums;
    const bool dense = how == HalfListSums::Dense ||
                       (how == HalfListSums::Auto &&
                        (state.touching < 0 || static_cast<Real>(state.touching) >= kDenseTouching * static_cast<Real>(n)));
    state.touching = -1;  // (unknown after a pass that threw)
    if (dense) {
      // the bonded forces of all nodes, then the blocks' Hertz forces added to them
      // (hertzForces), the block handed on as soon as its own pairs are in: every later pair
      // gives only to nodes beyond the block
      Real* const G = net.force.data()->data();
      for (Index b = b0; b < b1; ++b) {
        const Index lo = b * kBlock, hi = std::min(n, lo + kBlock);
        bondedForces(net, view, lo, hi, s);
        storeBlockForces(s, hi - lo, G + 3 * lo);
      }
      for (Index b = b0; b < b1; ++b) {
        const Index lo = b * kBlock, hi = std::min(n, lo + kBlock);
        hertzForces(net, minImage, view, lo, hi, s, c, nullptr, G);
        if (crossLinked) addCrossLinkForces(net, view, lo, hi, G + 3 * lo, G + 3 * lo + 1, G + 3 * lo + 2, 3);
        if (sink.fn) sink.fn(sink.ctx, lo, hi, G + 3 * lo);
      }
      state.touching = c.touching;
      return;
    }
    owed = &state.owed;
    owed->toBlock.resize(nBlocks);
    for (auto& v : owed->toBlock) v.clear();  // (empty but after a pass that threw)
  }
  for (Index b = b0; b < b1; ++b) {
    const Index lo = b * kBlock, hi = std::min(n, lo + kBlock);
    if (large && b + 1 < b1) {
      const Index nhi = std::min(n, hi + kBlock);
      const Real* Xb = view.X + 3 * (hi - view.base);
      for (Index k = 0; k < 3 * (nhi - hi); k += 8) __builtin_prefetch(Xb + k);
      const std::uint64_t e0 = nbOff[hi], e1 = nbOff[nhi];
      for (std::uint64_t k = e0; k < e1; k += 16) __builtin_prefetch(view.partners + (k - view.firstEntry));
      for (std::uint64_t k = e0; k < e1; k += 64) __builtin_prefetch(own + k);
    }
    bondedForces(net, view, lo, hi, s);
    if (owed) settleOwed(*owed, b, lo, s);
    hertzForces(net, minImage, view, lo, hi, s, c, owed, nullptr);
    if (crossLinked) addCrossLinkForces(net, view, lo, hi, s.gx, s.gy, s.gz, 1);
    storeBlockForces(s, hi - lo, sink.fn ? s.f : net.force.data()->data() + 3 * lo);
    if (sink.fn) sink.fn(sink.ctx, lo, hi, s.f);
  }
  if (owed) state.touching = c.touching;
}

/// Forces on all nodes, parallel over blocks: each thread takes a contiguous range of blocks,
/// the same at every step and the same as the integrators' static passes over the nodes, so
/// the positions it reads for the bonded terms and the forces it writes stay in its core's
/// cache (a dynamic schedule would move them between cores); with the fibers in spatial
/// order (FiberNetwork::sortFibers) most of the Hertz partners are its own too.
template <bool Ortho>
void evaluateForces(FiberNetwork& net) {
  const Index n = net.numNodes(), nBlocks = (n + kBlock - 1) / kBlock;
  const PositionView view{net.pos.data()->data(), 0, net.neighbors().neighbors().data(), 0,
                          net.neighbors().neighbors().size()};
#pragma omp parallel if (n >= kParallelMinNodes && !net.neighbors().half())
  {
    const auto [t, nt] = teamPlace();
    forcesOnBlocks<Ortho>(net, nBlocks * t / nt, nBlocks * (t + 1) / nt, view, BlockSink());
  }
}

}  // namespace

void computeForcesOnBlocks(FiberNetwork& net, Index b0, Index b1, const PositionView& view, const BlockSink& sink) {
  if (net.cell().isOrthorhombic()) forcesOnBlocks<true>(net, b0, b1, view, sink);
  else forcesOnBlocks<false>(net, b0, b1, view, sink);
}

void FiberNetwork::computeForces(Energies* energies, Mat3* virial, std::vector<Energies>* perFiber) {
  updateNeighbors();
  const bool acc = energies || virial || perFiber;
  const bool ortho = cell_.isOrthorhombic();
  if (ortho) evaluateForces<true>(*this);
  else evaluateForces<false>(*this);
  applyConstraints();
  if (!acc) return;
  fiberEnergiesAndVirial(*this, scratch_);
  const Index nf = numFibers();
  Energies e;
  Mat3 W = Mat3::Zero();
  if (perFiber) perFiber->resize(nf);
  for (Index f = 0; f < nf; ++f) {
    const Real* s = &scratch_[12 * f];
    e.stretch += s[0];
    e.bend += s[1];
    e.contact += s[2];
    for (int k = 0; k < 9; ++k) W.data()[k] += s[3 + k];
    if (perFiber) (*perFiber)[f] = Energies{s[0], s[1], s[2]};
  }
  if (!crossLinks.empty()) addCrossLinkEnergyAndVirial(*this, e.crosslink, W, perFiber);
  if (energies) *energies = e;
  if (virial) *virial = W;
}

}  // namespace yadefiber
