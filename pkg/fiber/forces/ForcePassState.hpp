// yade-fiber: what the force pass keeps in the scene between passes over a half neighbour
// list (the scene owns it, so that a pass allocates nothing and a copy of the scene is whole).
#pragma once

#include "core/Types.hpp"

#include <cstdint>
#include <vector>

namespace yadefiber {

/// The forces a force pass over a half neighbour list (each pair listed once, at its lower
/// node) owes the upper nodes of the pairs in blocks it has not computed yet: per target block
/// of kForceBlock nodes, (node, force) in the order the pass found them, which is the
/// ascending order of the lower nodes.
struct OwedForces {
  struct Entry {
    Entry() {}  // (no zeroing: emplace_back() of an aggregate stored zeros before the fields)
    std::uint32_t node;
    Real f[3];
  };
  std::vector<std::vector<Entry>> toBlock;
  std::size_t bytes() const {
    std::size_t b = toBlock.capacity() * sizeof(std::vector<Entry>);
    for (const auto& v : toBlock) b += v.capacity() * sizeof(Entry);
    return b;
  }
};

/// How a force pass over a half neighbour list (one thread: FiberNetwork::halfListWanted)
/// gives each pair's force to the pair's upper node j. PerBlock: to j's block at once when j
/// lies in the pass's current block, else owed to it (OwedForces), and the block adds what it
/// is owed to its bonded forces before its own pairs. Dense: the bonded forces of all nodes
/// first, into the network's force array, then every block's pairs added there, to both nodes
/// at once. Each gives every node its terms in the full list's order, hence the same bits.
/// Dense pays a pass over a network-sized array and PerBlock a stored entry per touching
/// pair owed (and their storage: up to 32 B per node), so Auto takes PerBlock when the last
/// pass counted fewer than kDenseTouching touching pairs per node, else (also before any
/// pass counted them) Dense. (The equivalence tests force either: forces/ForcePassVariants.hpp.)
enum class HalfListSums { Auto, PerBlock, Dense };
/// Auto's threshold, touching pairs per node: about where the two ways take equal time
/// (docs/PERFORMANCE.md).
constexpr Real kDenseTouching = 0.15;

/// Which form of the bonded pass of a block runs (BondedForces.cpp). Auto: the AVX-512 pass
/// where the build has it (forces/simd/BondedAvx512.hpp), else the loops; Loops: the portable
/// loops, the reference. The same bits either way (the equivalence tests force either:
/// forces/ForcePassVariants.hpp).
enum class BondedPass { Auto, Loops };

struct ForcePassState {
  OwedForces owed;
  /// The touching pairs (r < D) the last pass over a half list found, either way (-1: none yet).
  Index touching = -1;
  HalfListSums halfListSums = HalfListSums::Auto;
  BondedPass bondedPass = BondedPass::Auto;
  std::size_t bytes() const { return owed.bytes(); }
};

}  // namespace yadefiber
