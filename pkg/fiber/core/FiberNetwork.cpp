#include "core/FiberNetwork.hpp"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <sstream>

namespace yadefiber {

void FiberParams::validate() const {
  requirePositive("D", D);
  requireNonNegative("KS", KS);
  requireNonNegative("KB", KB);
  requireNonNegative("KI", KI);
  requirePositive("mass", mass);
  if (!(KS > 0 || KB > 0 || KI > 0))
    throwBadParameter("KS, KB, KI", "all 0", "at least one stiffness must be > 0");
}

Real FiberParams::forceScaleK() const { return KB > 0 ? KB : std::max(KS, KI); }

FiberNetwork::FiberNetwork(const PeriodicCell& cell, std::vector<Vec3> p,
                           std::vector<Index> fiberOffsets, const FiberParams& params)
    : pos(std::move(p)), cell_(cell), params_(params), offsets_(std::move(fiberOffsets)) {
  params_.validate();
  const Index n = static_cast<Index>(pos.size());
  if (n > kMaxNodes) requireFeasibleSize("pos", "of " + std::to_string(n) + " rows", n);
  if (offsets_.size() < 2)
    throwBadParameter("fiberOffsets", "of length " + std::to_string(offsets_.size()),
                      "needs at least 2 entries (one fiber): [0, n_0, n_0 + n_1, ..., N]");
  if (offsets_.front() != 0 || offsets_.back() != n)
    throwBadParameter("fiberOffsets", "[" + std::to_string(offsets_.front()) + ", ..., " +
                                          std::to_string(offsets_.back()) + "]",
                      "must start at 0 and end at the number of nodes " + std::to_string(n));
  for (std::size_t f = 0; f + 1 < offsets_.size(); ++f)
    if (offsets_[f + 1] - offsets_[f] < 1)
      throwBadParameter("fiberOffsets", "with fiber " + std::to_string(f) + " of " +
                                            std::to_string(offsets_[f + 1] - offsets_[f]) + " nodes",
                        "must be strictly increasing (every fiber has >= 1 node)");
  for (Index i = 0; i < n; ++i)
    if (!pos[i].allFinite())
      throwBadParameter("pos", "with a non-finite row " + std::to_string(i), "positions must be finite");
  links_.assign(n, 0);
  for (Index f = 0; f + 1 < static_cast<Index>(offsets_.size()); ++f)
    for (Index i = offsets_[f]; i < offsets_[f + 1]; ++i)
      links_[i] = static_cast<std::uint8_t>((i > offsets_[f] ? 1 : 0) | (i + 1 < offsets_[f + 1] ? 2 : 0));
  vel.assign(n, Vec3::Zero());
  force.assign(n, Vec3::Zero());
  skin_ = listSkin_ = 0.3 * params_.D;
  cell_.requireCutoff(params_.D, "interaction cutoff D");
  requireValidState();
}

Index FiberNetwork::fiberOf(Index i) const {
  return static_cast<Index>(std::upper_bound(offsets_.begin(), offsets_.end(), i) - offsets_.begin()) - 1;
}

void FiberNetwork::setParams(const FiberParams& p) {
  p.validate();
  cell_.requireCutoff(p.D, "interaction cutoff D");
  const bool dChanged = p.D != params_.D;
  params_ = p;
  if (dChanged) {
    skin_ = listSkin_ = 0.3 * p.D;
    nlist_ = NeighborList();
  }
}

void FiberNetwork::setSkin(Real s) {
  requireNonNegative("skin", s);
  skin_ = s;
  listSkin_ = s;
  nlist_ = NeighborList();
}

Vec3 FiberNetwork::fiberCentre(Index f) const {
  Vec3 c = Vec3::Zero();
  for (Index i = offsets_[f]; i < offsets_[f + 1]; ++i) c += pos[i];
  return c / static_cast<Real>(offsets_[f + 1] - offsets_[f]);
}

void FiberNetwork::deformCell(const Mat3& hNew, AffineMode mode) {
  PeriodicCell next(hNew);  // validates
  next.requireCutoff(params_.D, "interaction cutoff D");
  if (mode != AffineMode::None) requireValidState();  // (a NaN would spread over its fiber)
  const Mat3 F = hNew * cell_.invHSize();  // affine map x -> F x
  const Index nf = numFibers();
  if (mode == AffineMode::Nodes) {
#pragma omp parallel for schedule(static) if (numNodes() >= kParallelMinNodes)
    for (Index i = 0; i < numNodes(); ++i) pos[i] = F * pos[i];
  } else if (mode == AffineMode::FiberCentres) {
#pragma omp parallel for schedule(static) if (numNodes() >= kParallelMinNodes)
    for (Index f = 0; f < nf; ++f) {
      const Vec3 c = fiberCentre(f);
      const Vec3 shift = F * c - c;
      for (Index i = offsets_[f]; i < offsets_[f + 1]; ++i) pos[i] += shift;
    }
  }
  cell_ = next;
}

Real FiberNetwork::density() const {
  const Real D = params_.D;
  Real vol = 0;
  for (Index f = 0; f < numFibers(); ++f)
    vol += M_PI * D * D * D * (3.0 * static_cast<Real>(fiberSize(f)) - 1.0) / 12.0;
  return vol / cell_.volume();
}

Real FiberNetwork::kineticEnergy() const {
  const Index n = numNodes();
  const Index block = 4096;
  std::vector<Real> scratch;
  const Real s = deterministicSum((n + block - 1) / block, scratch, [&](Index b) {
    Real e = 0;
    for (Index i = b * block; i < std::min(n, (b + 1) * block); ++i) e += vel[i].squaredNorm();
    return e;
  });
  return 0.5 * params_.mass * s;
}

void FiberNetwork::updateNeighbors(bool forceRebuild) {
  NeighborList::Staleness st = NeighborList::Staleness::Reset;
  const bool half = halfListWanted();  // a list of the other kind is Reset
  if (!forceRebuild) {
    if (listFreshWithin(checkedTop2_, moved_)) {
      ++checksSinceBuild_;
      return;
    }
    Real top2 = 0;
    st = nlist_.half() == half ? nlist_.staleness(pos, cell_, &top2) : NeighborList::Staleness::Reset;
    if (st == NeighborList::Staleness::Fresh) {
      recordFreshCheck(top2);
      return;
    }
    ++numChecks_;
  }
  ++checksSinceBuild_;
  requireFiniteState();
  // adaptive skin: widen the list when fast nodes made it stale within a few evaluations,
  // narrow it back towards the set skin when it lasted long (forces do not depend on the
  // skin: pairs beyond D are skipped and every node's list is in ascending order)
  if (adaptiveSkin_ && st == NeighborList::Staleness::Moved) {
    const Real widest = std::max(skin_, kMaxAdaptiveSkin * params_.D);
    if (checksSinceBuild_ < kFastRebuild)
      listSkin_ = std::min(widest, kSkinGrowth * listSkin_);
    else if (checksSinceBuild_ > kSlowRebuild)
      listSkin_ = std::max(skin_, listSkin_ / kSkinGrowth);
  }
  nlist_.build(pos, cell_, links_, params_.D, listSkin_, &arena_, half);
  checksSinceBuild_ = 0;
  checkedTop2_ = moved_ = 0;
  boundKnown_ = tracking_;
}

void FiberNetwork::trackDisplacements(bool on) {
  tracking_ = on;
  boundKnown_ = false;
  checkedTop2_ = moved_ = 0;
}

void FiberNetwork::setAdaptiveSkin(bool on) {
  adaptiveSkin_ = on;
  listSkin_ = skin_;
  nlist_ = NeighborList();
}

namespace {
/// The 21 low bits of v spread to every third bit (bit k to bit 3k).
std::uint64_t spreadBits(std::uint64_t v) {
  v &= 0x1fffff;
  v = (v | v << 32) & 0x1f00000000ffffULL;
  v = (v | v << 16) & 0x1f0000ff0000ffULL;
  v = (v | v << 8) & 0x100f00f00f00f00fULL;
  v = (v | v << 4) & 0x10c30c30c30c30c3ULL;
  v = (v | v << 2) & 0x1249249249249249ULL;
  return v;
}
}  // namespace

std::vector<Index> FiberNetwork::sortFibers() {
  requireValidState();
  const Index nf = numFibers();
  std::vector<std::uint64_t> key(nf);
  constexpr Real kCells = 1 << 21;
  for (Index f = 0; f < nf; ++f) {
    Vec3 s = cell_.fractional(fiberCentre(f));
    std::uint64_t b[3];
    for (int k = 0; k < 3; ++k) {
      s[k] -= std::floor(s[k]);
      b[k] = static_cast<std::uint64_t>(std::min(kCells - 1, std::max<Real>(0, s[k] * kCells)));
    }
    key[f] = spreadBits(b[0]) << 2 | spreadBits(b[1]) << 1 | spreadBits(b[2]);
  }
  std::vector<Index> order(nf);
  for (Index f = 0; f < nf; ++f) order[f] = f;
  std::stable_sort(order.begin(), order.end(), [&key](Index a, Index b) { return key[a] < key[b]; });
  // new node index of every old node, then every per-node array in the new order
  std::vector<Index> newOff(1, 0), newOf(numNodes());
  for (Index f : order) {
    for (Index i = offsets_[f]; i < offsets_[f + 1]; ++i) newOf[i] = newOff.back() + (i - offsets_[f]);
    newOff.push_back(newOff.back() + fiberSize(f));
  }
  // in place: numpy views of pos and vel (Python) keep pointing at the network's memory
  auto permute = [&newOf](auto& v) {
    const std::remove_reference_t<decltype(v)> old(v);
    for (std::size_t i = 0; i < v.size(); ++i) v[newOf[i]] = old[i];
  };
  permute(pos);
  permute(vel);
  permute(force);
  permute(links_);
  offsets_.swap(newOff);
  for (Index& i : fixed_) i = newOf[i];
  for (auto& e : external_) e.first = newOf[e.first];
  crossLinks.renumber(newOf);  // cross-link: bonds follow their nodes
  nlist_ = NeighborList();
  return order;
}

void FiberNetwork::requireFiniteState() const {
  for (Index i = 0; i < numNodes(); ++i) {
    if (!pos[i].allFinite())
      throwBadParameter("pos", "with a non-finite row " + std::to_string(i) + " (fiber " +
                                   std::to_string(fiberOf(i)) + ")",
                        "positions must be finite");
    if (!vel[i].allFinite())
      throwBadParameter("vel", "with a non-finite row " + std::to_string(i) + " (fiber " + std::to_string(fiberOf(i)) + ")",
                        "velocities must be finite");
  }
}

void FiberNetwork::requireValidState(Index lo, Index hi) const {
  if (hi < 0) hi = numNodes();
  const Mat3& hInv = cell_.invHSize();
  for (Index i = lo; i < hi; ++i) {
    const Vec3 s = hInv * pos[i];
    if (pos[i].allFinite() && vel[i].allFinite() && s.cwiseAbs().maxCoeff() <= kMaxCellImages) continue;
    requireFiniteState();  // (names the first non-finite node)
    std::ostringstream o;
    o.precision(6);
    o << "with row " << i << " (fiber " << fiberOf(i) << ") at (" << formatReal(pos[i][0]) << ", "
      << formatReal(pos[i][1]) << ", " << formatReal(pos[i][2]) << "), " << s.cwiseAbs().maxCoeff()
      << " cell images from the cell at the origin";
    throwBadParameter("pos", o.str(),
                      "every node must lie within 2^20 = 1048576 cell images of it (fractional coordinates "
                      "|s_k| <= 2^20, s = hSize^-1 x): beyond, the unwrapped coordinates lose the precision "
                      "of separations and bond lengths");
  }
}

void FiberNetwork::requireFeasibleSize(const std::string& name, const std::string& value, Index numNodes) {
  if (numNodes > kMaxNodes)
    throwBadParameter(name, value,
                      "gives " + std::to_string(numNodes) + " nodes, more than the " + std::to_string(kMaxNodes) +
                          " a network can number (32-bit node numbers in the neighbour list)");
  const double need = static_cast<double>(numNodes) * kMinBytesPerNode;
  const long pages = sysconf(_SC_PHYS_PAGES), pageSize = sysconf(_SC_PAGE_SIZE);
  const double have = pages > 0 && pageSize > 0 ? static_cast<double>(pages) * static_cast<double>(pageSize) : 0;
  if (have > 0 && need > have) {
    std::ostringstream o;
    o.precision(3);
    o << "gives " << numNodes << " nodes, which need at least " << need / 1e9 << " GB (" << kMinBytesPerNode
      << " B per node) where this machine has " << have / 1e9 << " GB of memory";
    throwBadParameter(name, value, o.str());
  }
}

void FiberNetwork::setFixedNodes(std::vector<Index> nodes) {
  for (Index i : nodes)
    if (i < 0 || i >= numNodes())
      throwBadParameter("fixedNodes", "with node " + std::to_string(i), "node indices must be in [0, " + std::to_string(numNodes()) + ")");
  fixed_ = std::move(nodes);
  for (Index i : fixed_) vel[i].setZero();
}

void FiberNetwork::setExternalForces(std::vector<std::pair<Index, Vec3>> forces) {
  for (const auto& [i, f] : forces) {
    if (i < 0 || i >= numNodes())
      throwBadParameter("externalForces", "with node " + std::to_string(i), "node indices must be in [0, " + std::to_string(numNodes()) + ")");
    requireFinite("externalForces[" + std::to_string(i) + "]", f);
  }
  external_ = std::move(forces);
}

void FiberNetwork::applyConstraints() {
  for (const auto& [i, f] : external_) force[i] += f;
  for (Index i : fixed_) {
    force[i].setZero();
    vel[i].setZero();
  }
}

Mat3 FiberNetwork::stress() {
  Mat3 w;
  computeForces(nullptr, &w);
  return -w / cell_.volume();
}

Real FiberNetwork::pressure() {
  Mat3 w;
  computeForces(nullptr, &w);
  return w.trace() / (3.0 * cell_.volume());
}

}  // namespace yadefiber
