// yade-fiber: the scene object, a network of bead-chain fibers in a periodic cell.
#pragma once

#include "core/CrossLinks.hpp"
#include "core/PeriodicCell.hpp"
#include "forces/ForcePassState.hpp"
#include "neighbors/NeighborList.hpp"

namespace yadefiber {

/// Model parameters (Eq. 1 of the reference). Energies in units of the stiffnesses.
struct FiberParams {
  Real D = 1;     ///< bead diameter = rest spacing of consecutive nodes
  Real KS = 1;    ///< stretch stiffness K_S (energy)
  Real KB = 1;    ///< bending stiffness K_B (energy)
  Real KI = 1;    ///< Hertz interaction stiffness K_I (energy)
  Real mass = 1;  ///< mass of one node
  void validate() const;
  /// Stiffness used to make forces dimensionless: K_B, or max(K_S, K_I) when K_B = 0.
  Real forceScaleK() const;
};

/// Energies split by term of Eq. 1, and the cross-links' (CrossLinkForces.hpp).
struct Energies {
  Real stretch = 0, bend = 0, contact = 0;
  Real crosslink = 0;  // cross-link energy (0 without cross-links)
  Real total() const { return stretch + bend + contact + crosslink; }
};

/// How nodes follow a change of the cell matrix (see FiberNetwork::deformCell).
enum class AffineMode {
  FiberCentres,  ///< each fiber translated rigidly; its centre of mass follows the affine map
  Nodes,         ///< every node follows the affine map (fibers deform with the cell)
  None           ///< nodes stay where they are
};

/// A network of fibers: contiguous node ranges of a structure-of-arrays node store
/// (positions, velocities, forces; one mass for all nodes). Fiber f owns the nodes
/// fiberOffsets[f] .. fiberOffsets[f+1]-1. Positions are unwrapped: a fiber is a continuous
/// chain even when it crosses the periodic boundary or is longer than the cell, so bonded
/// terms need no minimum image; non-bonded pairs use the minimum image.
class FiberNetwork {
 public:
  FiberNetwork(const PeriodicCell& cell, std::vector<Vec3> pos, std::vector<Index> fiberOffsets,
               const FiberParams& params);

  Index numNodes() const { return static_cast<Index>(pos.size()); }
  Index numFibers() const { return static_cast<Index>(offsets_.size()) - 1; }
  const std::vector<Index>& fiberOffsets() const { return offsets_; }
  Index fiberSize(Index f) const { return offsets_[f + 1] - offsets_[f]; }
  /// Fiber owning node i (binary search).
  Index fiberOf(Index i) const;
  const std::vector<std::uint8_t>& links() const { return links_; }

  const FiberParams& params() const { return params_; }
  void setParams(const FiberParams& p);
  const PeriodicCell& cell() const { return cell_; }
  /// Replace the cell matrix and move the nodes per mode.
  void deformCell(const Mat3& hNew, AffineMode mode);
  /// Centre of mass of fiber f (unwrapped).
  Vec3 fiberCentre(Index f) const;

  /// Verlet skin set by the user (default 0.3 D); shrunk automatically in small cells.
  Real skin() const { return skin_; }
  void setSkin(Real s);
  /// Adaptive skin (default on): a list that went stale in fewer than kFastRebuild force
  /// evaluations is rebuilt with a skin kSkinGrowth times wider (up to kMaxAdaptiveSkin D),
  /// one that lasted more than kSlowRebuild with a narrower one (down to skin()). The skin in
  /// use is neighbors().skin(). Forces and trajectories do not depend on it. kSlowRebuild is
  /// short enough that the wide skin of a transient (FIRE's first steps) is given back soon
  /// after it; kMaxAdaptiveSkin bounds the list's entries per node, and with them the memory
  /// of the list and of the split runs' copies (docs/PERFORMANCE.md has the measurements).
  bool adaptiveSkin() const { return adaptiveSkin_; }
  void setAdaptiveSkin(bool on);
  static constexpr Index kFastRebuild = 10, kSlowRebuild = 25;
  static constexpr Real kSkinGrowth = 1.25, kMaxAdaptiveSkin = 0.6;
  /// Rebuild the neighbour list if it is stale (or always when force is true).
  void updateNeighbors(bool force = false);
  /// Displacement bound, for an integrator that alone moves the nodes during its run: while
  /// tracking is on, it reports after every move the largest distance any node moved
  /// (addDisplacement; infinity when unknown). Every node then moved at most the sum of the
  /// reports since the last staleness check, so the two largest displacements since the build
  /// are at most the exact sum found by that check plus twice the reports: while that stays
  /// within the skin, updateNeighbors skips its pass over the nodes. Switching tracking on or
  /// off forgets the bound (the next update checks).
  void trackDisplacements(bool on);
  void addDisplacement(Real maxMove) { moved_ += maxMove; }
  /// The sum of the reports since the last staleness check, and that check's top-two sum.
  Real movedSinceCheck() const { return moved_; }
  Real checkedTop2() const { return checkedTop2_; }
  /// Whether updateNeighbors would skip its pass over the nodes, were the last check's top-two
  /// sum `top2` and the reports since it to sum to `moved` (the bound alone: no node is read).
  bool listFreshWithin(Real top2, Real moved) const {
    return boundKnown_ && nlist_.half() == halfListWanted() && top2 + 2 * moved <= freshLimit();
  }
  /// The list kind a force pass started here takes: a half list (NeighborList::build's half)
  /// when the pass runs on one thread (passOnOneThread) over fewer than kLargeNetworkNodes,
  /// which then gives every pair's force to both nodes; else the full list, whose blocks
  /// threads compute independently (and whose pass over a large network reads no forces owed
  /// from far blocks). updateNeighbors rebuilds a list of the other kind.
  bool halfListWanted() const { return numNodes() < kLargeNetworkNodes && passOnOneThread(numNodes()); }
  /// The largest top2 + 2 moved that listFreshWithin accepts (slack 1e-9: the bound is exact
  /// arithmetic, positions are rounded at every step).
  Real freshLimit() const { return (1 - 1e-9) * nlist_.skin(); }
  /// Record a call of updateNeighbors whose pass over the nodes found the list fresh, with the
  /// top-two sum `top2`: updateNeighbors's own record, and that of an integrator whose threads
  /// hold the positions and made the pass themselves (ThreadDomains).
  void recordFreshCheck(Real top2) {
    ++checksSinceBuild_;
    ++numChecks_;
    checkedTop2_ = top2;
    moved_ = 0;
    boundKnown_ = tracking_;
  }
  /// Staleness passes over the nodes made by updateNeighbors (those the bound skipped excluded).
  Index numNeighborChecks() const { return numChecks_; }
  const NeighborList& neighbors() const { return nlist_; }
  /// NeighborList::takeScratchPeak of the network's list (the builds since the last call).
  std::size_t takeListScratchPeak() { return nlist_.takeScratchPeak(); }
  /// NeighborList::entriesToRenumber of the network's list (ThreadDomains only).
  std::uint32_t* listEntriesToRenumber() { return nlist_.entriesToRenumber(); }

  /// Relative density rho = pi D^3 (3 alpha - 1)/12 N_F / V generalised to any lengths:
  /// sum over fibers of the capped-cylinder volume pi D^2/4 (n - 1/3) D, divided by V.
  Real density() const;
  Real kineticEnergy() const;

  /// Evaluate forces into `force`. When wanted, also the energies by term, the
  /// configurational virial W = sum over interactions of r (x) F (pair and triple forms, see
  /// forces/Observables.cpp) and the per-fiber energies. Rebuilds the neighbour list when stale.
  /// (The force pass: forces/ForcePass.cpp.)
  void computeForces(Energies* energies = nullptr, Mat3* virial = nullptr,
                     std::vector<Energies>* perFiber = nullptr);
  /// Virial stress with YADE's sign convention (compression negative): sigma = -W / V.
  Mat3 stress();
  /// Pressure P = tr(W) / (3V) = -dE/dV under affine deformation (positive in compression).
  Real pressure();

  /// Nodes held in place (clamps): their force is set to zero after every evaluation, so
  /// the integrators never move them (their velocity is zeroed too).
  void setFixedNodes(std::vector<Index> nodes);
  const std::vector<Index>& fixedNodes() const { return fixed_; }
  /// Constant external forces on single nodes (e.g. a cantilever load), added to the
  /// model forces; they do not enter energy() or the virial.
  void setExternalForces(std::vector<std::pair<Index, Vec3>> forces);
  const std::vector<std::pair<Index, Vec3>>& externalForces() const { return external_; }

  /// Renumber the fibers in Morton (Z-curve) order of their wrapped centres, so that fibers
  /// close in space are close in memory: the Hertz partners of a node are then mostly in
  /// cache, and with a static split of the nodes over threads mostly on the same thread.
  /// Nodes keep their order within a fiber; velocities, forces, fixed nodes and external
  /// forces follow their nodes. Returns the order: new fiber f is old fiber order[f].
  std::vector<Index> sortFibers();

  /// Reject non-finite positions/velocities with a clear error naming the node (the check of
  /// a neighbour-list build).
  void requireFiniteState() const;
  /// The check of every public entry point that reads the state (one pass over the nodes per
  /// call, never per step of a run): requireFiniteState, and every node within kMaxCellImages
  /// cell images of the cell at the origin, |s_k| <= kMaxCellImages for its fractional
  /// coordinates s = hSize^-1 x (std::invalid_argument naming the node and the bound). Positions
  /// are unwrapped, so a coordinate carries its cell image in its high bits: at 2^20 images its
  /// rounding step is 2^-32 of the cell vector (2.3e-10 of it), and far beyond, separations and
  /// the squares of bond lengths lose every bit or overflow (a node at x = 1e155 gives inf and
  /// NaN energies). A network's chains span at most their length; runs move a node less than
  /// D/2 per step. Nodes lo .. hi-1 only when given (a fiber's centre reads only its nodes).
  void requireValidState(Index lo = 0, Index hi = -1) const;
  static constexpr Real kMaxCellImages = 1048576;  // 2^20
  /// The node numbering limit: the neighbour list stores node numbers in 32 bits (2^32 - 1 is
  /// the sorting networks' sentinel).
  static constexpr Index kMaxNodes = (Index(1) << 32) - 2;
  /// A lower bound on the bytes a network needs per node, for refusing sizes up front: the
  /// node arrays (positions, velocities, forces: 72), the neighbour list's positions at the
  /// build, offsets and owner bytes (33) and a few partners (4 each, 16 at least).
  static constexpr Index kMinBytesPerNode = 121;
  /// Refuse numNodes nodes up front (std::invalid_argument naming `name` = value) when they
  /// exceed kMaxNodes or their kMinBytesPerNode per node the machine's physical memory.
  static void requireFeasibleSize(const std::string& name, const std::string& value, Index numNodes);

  // Structure-of-arrays node data (public for the engines; sizes never change).
  std::vector<Vec3> pos, vel, force;
  /// cross-link: the permanent bonds (CrossLinks.hpp; empty by default), in the forces,
  /// energies and virial of computeForces and computeForcesOnBlocks. They validate their node
  /// numbers against numNodes() themselves (CrossLinks::assign, add).
  CrossLinks crossLinks;

  /// What the force pass keeps between passes over a half list (forces/ForcePassState.hpp).
  ForcePassState& forcePassState() { return forcePass_; }
  const ForcePassState& forcePassState() const { return forcePass_; }
  /// Scratch lent in turn to the list builds and the integrators' split runs (ScratchArena).
  ScratchArena& scratchArena() { return arena_; }

 private:
  PeriodicCell cell_;
  FiberParams params_;
  std::vector<Index> offsets_;
  std::vector<std::uint8_t> links_;
  NeighborList nlist_;
  Real skin_, listSkin_;
  bool adaptiveSkin_ = true;
  Index checksSinceBuild_ = 0;
  bool tracking_ = false, boundKnown_ = false;
  Index numChecks_ = 0;
  Real checkedTop2_ = 0, moved_ = 0;  // top-two displacement sum at the last check; reports since
  std::vector<Real> scratch_;
  ForcePassState forcePass_;
  ScratchArena arena_;
  std::vector<Index> fixed_;
  std::vector<std::pair<Index, Vec3>> external_;
  void applyConstraints();
};

/// Displacement tracking for the lifetime of an integrator's run (also when it throws).
class DisplacementTracking {
 public:
  explicit DisplacementTracking(FiberNetwork& net) : net_(net) { net_.trackDisplacements(true); }
  ~DisplacementTracking() { net_.trackDisplacements(false); }
  DisplacementTracking(const DisplacementTracking&) = delete;
  DisplacementTracking& operator=(const DisplacementTracking&) = delete;

 private:
  FiberNetwork& net_;
};

/// Sum f(b) for blocks b = 0..nBlocks-1 computed in parallel and added in block order, so
/// the result does not depend on the thread count or schedule.
template <class F>
Real deterministicSum(Index nBlocks, std::vector<Real>& scratch, F&& f) {
  if (static_cast<Index>(scratch.size()) < nBlocks) scratch.resize(nBlocks);
#pragma omp parallel for schedule(static) if (nBlocks > 1)
  for (Index b = 0; b < nBlocks; ++b) scratch[b] = f(b);
  Real s = 0;
  for (Index b = 0; b < nBlocks; ++b) s += scratch[b];
  return s;
}

}  // namespace yadefiber
