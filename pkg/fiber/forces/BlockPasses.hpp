// yade-fiber: the passes of the force pass over one block of nodes (bonded, Hertz) and the
// scratch they share. Internal to forces/: the driver is ForcePass.cpp.
#pragma once

#include "forces/ForcePass.hpp"
#include "forces/MinImage.hpp"

namespace yadefiber {

/// Nodes per block (kForceBlock). The block's scratch (24 arrays of about kBlock doubles,
/// 25 KB) lives on the stack of the thread and stays in L1. The per-block costs (loop
/// prologues and epilogues, scheduling) are about 500 instructions, which 128 nodes amortise;
/// 256 would no longer fit a 32 KB L1.
constexpr Index kBlock = kForceBlock;

/// Scratch of one block of nodes lo .. hi-1 (hi - lo <= kBlock), structure of arrays.
/// Bond slot k holds bond j = lo - 2 + k (nodes j, j+1), k = 0 .. kBlock + 2; triple slot k
/// holds the triple centred at c = lo - 1 + k, k = 0 .. kBlock + 1, whose bonds are the slots
/// k and k + 1. Node lo + k then sums bond slots k + 1, k + 2 and triple slots k .. k + 2.
struct BlockScratch {
  static constexpr Index kBonds = kBlock + 3, kTriples = kBlock + 2;
  // positions of the nodes lo - 2 .. hi + 1 (node slot k: node lo - 2 + k)
  // (padded by 16: the Hertz pass loads windows of 16 slots from an owner's)
  alignas(64) Real xs[kBonds + 17], ys[kBonds + 17], zs[kBonds + 17];
  // bond vector p = x_{j+1} - x_j, 1/|p|^2, the stretch force on node j+1 (-s on node j)
  alignas(64) Real px[kBonds], py[kBonds], pz[kBonds], ir2[kBonds];
  alignas(64) Real sx[kBonds], sy[kBonds], sz[kBonds];
  // 1 where the bond slot joins two nodes of one fiber (links bit 2 of node j: it has a
  // successor), else 0; triple slot k is bent where both its bonds k, k+1 are. 64-bit, not
  // the network's bytes: mixed with doubles, bytes make the vectorizer unpack 32 lanes at once.
  alignas(64) std::int64_t bonded[kBonds];
  // the forces of the triple on its first (fa) and last (fb) node (-(fa + fb) on the middle
  // one); 1 where the triple is beyond the series (computed again with atan2), else 0
  alignas(64) Real slow[kTriples];
  alignas(64) Real fax[kTriples], fay[kTriples], faz[kTriples], fbx[kTriples], fby[kTriples], fbz[kTriples];
  // bonded force on node lo + k; then, the Hertz forces subtracted, its force (and at
  // f[3 k ..] for a sink)
  alignas(64) Real gx[kBlock], gy[kBlock], gz[kBlock];
  alignas(64) Real f[3 * kBlock];
};

/// List entries per chunk of the Hertz pass: the chunk's scratch (15 arrays, 27 KB) stays in
/// cache beside the block's.
constexpr Index kPairChunk = 256;

/// Scratch of one chunk of consecutive list entries, structure of arrays: the pair vector
/// d = minImage(x_j - x_i), r^2 and the owner i (its place in the block) of every entry; then
/// the touching entries (r < D), packed: their owners and partners' places, d (overwritten by
/// the force on j), r^2 and the direction (+1 or -1) in which a coincident pair pushes; sel:
/// places, for packing without AVX-512.
struct PairScratch {
  alignas(64) Real dx[kPairChunk], dy[kPairChunk], dz[kPairChunk], r2[kPairChunk];
  alignas(64) std::int32_t owner[kPairChunk], tOwner[kPairChunk], sel[kPairChunk];
  alignas(64) std::uint32_t tPartner[kPairChunk];
  alignas(64) Real fx[kPairChunk], fy[kPairChunk], fz[kPairChunk], tr2[kPairChunk], tSign[kPairChunk];
  alignas(64) Real ox[kPairChunk], oy[kPairChunk], oz[kPairChunk];  // the owner's position
  alignas(64) std::uint32_t ownerPlace[kPairChunk];  // (HalfListSums::Dense) the owner's place in X
  std::uint64_t prefetchedTo = 0;  // large networks: the entries whose partners were prefetched end here
  Index touching = 0;              // the touching entries of the chunks so far
};

/// Bonded (stretch and bending) forces on the nodes lo .. hi-1 into s.gx, s.gy, s.gz
/// (BondedForces.cpp).
void bondedForces(const FiberNetwork& net, const PositionView& view, Index lo, Index hi, BlockScratch& s);

/// The Hertz pass of a block, hertzForces, is in HertzForces.hpp (included by ForcePass.cpp).

}  // namespace yadefiber
