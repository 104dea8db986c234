// yade-fiber: Verlet neighbour list with skin, built from a cell list (O(N)).
#pragma once

#include "core/PeriodicCell.hpp"
#include "parallel/ScratchArena.hpp"

namespace yadefiber {

/// Full (both directions) Verlet list of node pairs closer than cutoff + skin, excluding
/// consecutive nodes of the same fiber. Full lists let every thread write only the force of
/// its own nodes, so forces are identical for any thread count.
///
/// Built by binning wrapped fractional coordinates into nb_k >= 3 bins along each cell
/// vector, bin width >= cutoff + skin measured perpendicular to the faces, so the 27-bin
/// stencil holds every partner even in a sheared cell. The grid is padded by a layer of ghost
/// bins holding the periodic images of the bins on the opposite faces, so that every node's
/// 27 bins are nine contiguous ranges at fixed offsets; the candidates are tested by SIMD
/// code when the build targets AVX-512 or AVX2, by a scalar loop otherwise (same list).
/// Cells too small for three bins fall back to the O(N^2) loop (same result). The list is
/// stale once the two largest node displacements since the build add up to more than the
/// skin, or the cell matrix changed.
class NeighborList {
 public:
  /// links[i]: bit 0 set when node i has a predecessor on its fiber, bit 1 a successor. The
  /// binned positions are borrowed from arena when one is given (ScratchArena). half: list
  /// only the partners j > i of every node i (each pair once), for a force pass that takes
  /// the blocks in order on one thread and gives each pair's force to both of its nodes.
  void build(const std::vector<Vec3>& pos, const PeriodicCell& cell, const std::vector<std::uint8_t>& links,
             Real cutoff, Real skin, ScratchArena* arena = nullptr, bool half = false);
  /// Fresh: usable. Moved: nodes moved too far. Reset: never built, other nodes or a new cell.
  enum class Staleness { Fresh, Moved, Reset };
  /// top2, when given and the list is Fresh, receives the sum of the two largest
  /// displacements since the build (at most skin()).
  Staleness staleness(const std::vector<Vec3>& pos, const PeriodicCell& cell, Real* top2 = nullptr) const;
  /// The staleness pass in parts (for threads that each hold some of the positions): the two
  /// largest squared displacements since the build and whether any exceeds the skin, of the
  /// nodes lo .. hi-1 with positions X[3 (i - base) ..]; parts combine with add() in any
  /// order, and judge() gives staleness()'s answer for a list that is not Reset.
  struct Displacements {
    Real m1 = 0, m2 = 0;
    bool far = false;
    void add(const Displacements& o);
  };
  void displacements(const Real* X, Index base, Index lo, Index hi, Displacements& d) const;
  Staleness judge(const Displacements& d, Real* top2 = nullptr) const;

  /// Neighbours of node i are neighbors()[offsets()[i] .. offsets()[i+1]-1].
  const std::vector<std::uint64_t>& offsets() const { return offsets_; }
  const std::vector<std::uint32_t>& neighbors() const { return neighbors_; }
  /// The entries, writable: for ThreadDomains alone, which renumbers them for a split run and
  /// gives them back.
  std::uint32_t* entriesToRenumber() { return neighbors_.data(); }
  /// The low 8 bits of the owner i of every entry k (offsets()[i] <= k < offsets()[i+1]): a
  /// loop over the entries of at most 256 nodes lo, lo+1, ... finds the owner of entry k as
  /// lo + (owners()[k] - lo) mod 256, at one byte per entry.
  const std::vector<std::uint8_t>& owners() const { return owners_; }
  Real listCutoff() const { return cutoff_ + skin_; }
  Real skin() const { return skin_; }
  Index numBuilds() const { return numBuilds_; }
  /// Whether the list holds only the partners j > i of every node i (build's half).
  bool half() const { return half_; }
  bool usedCellList() const { return usedCells_; }
  /// The bins of the cell list of n nodes along the three cell vectors, for perpendicular
  /// widths `widths` and list range rl = cutoff + skin: as many as fit (bin width >= rl), at
  /// most 1024 per axis, and then fewer along the longest axes until the grid padded by its
  /// ghost layer, (nb_0 + 2)(nb_1 + 2)(nb_2 + 2), holds at most maxPaddedBins(n) bins; fewer
  /// than 3 along an axis: no cell list (the O(N^2) loop). Memory and time of a build are thus
  /// bounded by the nodes, not by the cell volume (a few nodes in a huge cell take a few wide
  /// bins), and the list is the same for any bin count.
  static Eigen::Vector3i binCounts(const Vec3& widths, Real rl, Index n);
  /// The most padded bins of a cell list of n nodes: kBinsPerNode per node, at least
  /// kMinPaddedBins. (Networks from relative density 0.03 up have fewer bins per node than
  /// kBinsPerNode in a large cell, about 0.36 / rho at the default skin: the cap leaves their
  /// bins as they were.)
  static std::uint64_t maxPaddedBins(Index n) {
    return std::max<std::uint64_t>(kMinPaddedBins, kBinsPerNode * static_cast<std::uint64_t>(std::max<Index>(n, 0)));
  }
  static constexpr std::uint64_t kBinsPerNode = 16, kMinPaddedBins = 4096;
  bool empty() const { return offsets_.empty(); }
  /// Bytes held by the list (for memory accounting).
  std::size_t bytes() const;
  /// The most bytes of transient scratch (bins, binned positions, per-thread buffers) one
  /// build held, over the builds since the last call; that scratch is freed at the end of
  /// every build, so that it is never held together with an integrator's split-run copies.
  std::size_t takeScratchPeak() {
    const std::size_t p = scratchPeak_;
    scratchPeak_ = 0;
    return p;
  }

 private:
  void buildBrute(const std::vector<Vec3>& pos, const PeriodicCell& cell,
                  const std::vector<std::uint8_t>& links, Real rl2, bool half);
  void buildCells(const std::vector<Vec3>& pos, const PeriodicCell& cell,
                  const std::vector<std::uint8_t>& links, Real rl, const Eigen::Vector3i& nb, ScratchArena* arena,
                  bool half);

  std::vector<std::uint64_t> offsets_;
  std::vector<std::uint32_t> neighbors_;
  std::vector<std::uint8_t> owners_;
  std::vector<Vec3> pos0_;  // positions at the build (during buildCells: the wrapped ones)
  static constexpr Index kRebuildBlock = 512;  // nodes per block of staleness()
  mutable std::vector<Real> blockTop2_;  // scratch of staleness: two largest d^2 and far, per block
  Mat3 h0_ = Mat3::Zero();
  Real cutoff_ = 0, skin_ = 0;
  Index numBuilds_ = 0;
  std::size_t scratchPeak_ = 0;
  bool usedCells_ = false;
  bool half_ = false;
};

/// True when nodes i and j (i != j) are consecutive on one fiber, i.e. excluded from the
/// non-bonded interaction.
inline bool consecutive(Index i, Index j, const std::vector<std::uint8_t>& links) {
  return (j == i + 1 && (links[i] & 2)) || (j == i - 1 && (links[i] & 1));
}

}  // namespace yadefiber
