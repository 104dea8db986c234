#include "parallel/ThreadDomains.hpp"

#include <algorithm>
#include <stdexcept>

#ifdef _OPENMP
#include <omp.h>
#endif

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

namespace yadefiber {

void ThreadDomains::plan(FiberNetwork& net, int numThreads, Index granule, int buffers,
                         const std::vector<double>& shares) {
  if (net.neighbors().half())
    throw std::logic_error("ThreadDomains::plan: the network's neighbour list is a half list (one thread's)");
  restoreList();
  const Index n = net.numNodes(), T = numThreads, nBlocks = (n + kForceBlock - 1) / kForceBlock;
  const Index g = granule, nGroups = (nBlocks + g - 1) / g;
  const std::uint64_t* off = net.neighbors().offsets().data();
  std::uint32_t* nb = net.listEntriesToRenumber();
  // Ranges of whole blocks of about equal cost: a node costs about as much as three list
  // entries (bonded terms and update against the Hertz pass). The measured speeds correct the
  // estimate (rebalance).
  auto cost = [&](Index b) {  // of blocks 0 .. b-1, in units of a third of a node
    const Index hi = std::min(n, b * kForceBlock);
    return static_cast<double>(3 * hi) + static_cast<double>(off[hi]);
  };
  peak_ = std::max(peak_, bytes());
  std::vector<Domain>(T).swap(d_);  // (fresh arrays: no capacity kept from a larger plan)
  copies_.reset();
  const double total = cost(nBlocks);
  const bool byShares = static_cast<Index>(shares.size()) == T;
  double upTo = 0;  // the shares of threads 0 .. t
  Index q = 0;      // in groups of `granule` blocks
  for (Index t = 0; t < T; ++t) {
    Domain& d = d_[t];
    d.b0 = std::min(nBlocks, q * g);
    // at least one group each, and one left for every later thread
    const Index latest = nGroups - (T - 1 - t);
    upTo += byShares ? shares[t] : 1.0 / static_cast<double>(T);
    const double target = total * upTo;
    ++q;
    while (q < latest && cost(std::min(nBlocks, q * g)) < target) ++q;
    if (t == T - 1) q = nGroups;
    d.b1 = std::min(nBlocks, q * g);
    d.lo = std::min(n, d.b0 * kForceBlock);
    d.hi = std::min(n, d.b1 * kForceBlock);
    d.cost = cost(d.b1) - cost(d.b0);
  }
  auto ownerOf = [this](Index j) {
    int t = 0;
    while (j >= d_[t].hi) ++t;
    return t;
  };
  farBits_.resize(T);
  exportBits_.resize(T);
  // In parallel, one thread per domain (the phases are separated by barriers): (1) the partner
  // slots and the ghost nodes of each domain; (2) each owner lists, in ascending order, the
  // nodes of its range that other domains read (its exports); (3) each domain finds its
  // ghosts in their owners' exports.
#pragma omp parallel num_threads(numThreads)
  {
    const auto [t, nt] = teamPlace();
    for (int u = t; u < T; u += nt) {
      Domain& d = d_[u];
      d.first = off[d.lo];
      d.end = off[d.hi];
      const Index haloLo = d.lo - 2, haloHi = d.hi + 2;  // its nodes and the two on either side
      d.base = haloLo;
      if (d.lo == d.hi) continue;
      // the partners beyond that range, each once, ascending (marked in a bitmap, then listed
      // by a scan of its words); the slots: those below the range, the range, those above
      NodeBits& far = farBits_[u];
      far.reset(0, n);
      for (std::uint64_t k = d.first; k < d.end; ++k) {
        const Index j = nb[k];
        far.mark(j, (j < haloLo) | (j >= haloHi));
      }
      const Index nFar = far.countAndRank();
      d.far.reserve(nFar);
      far.members(d.far);
      d.below = std::lower_bound(d.far.begin(), d.far.end(), static_cast<std::uint32_t>(std::max<Index>(0, haloLo))) -
                d.far.begin();
      d.base = haloLo - d.below;
      const Index inRange = d.rangeSlots();  // haloHi - haloLo
      const Index below = d.below, base = d.base;
      for (std::uint64_t k = d.first; k < d.end; ++k) {  // (no branch: rank() holds for any node)
        const Index j = nb[k], q = far.rank(j);
        nb[k] = static_cast<std::uint32_t>(j >= haloLo && j < haloHi ? j - base : (q < below ? q : q + inRange));
      }
      // the ghosts (the range's nodes of other threads and the partners beyond it) in ascending
      // order of the node, hence of owner and node: the exports are ascending in the node, so
      // their buffers are read in order
      d.ghosts.reserve(nFar + 4);
      auto ghost = [&](Index j, Index slot) {
        d.ghosts.push_back(Ghost{static_cast<std::uint32_t>(slot), static_cast<std::uint32_t>(j), ownerOf(j)});
      };
      for (Index q = 0; q < d.below; ++q) ghost(d.far[q], q);
      for (Index j = std::max<Index>(0, haloLo); j < d.lo; ++j) ghost(j, j - d.base);
      for (Index j = d.hi; j < std::min(n, haloHi); ++j) ghost(j, j - d.base);
      for (Index q = d.below; q < nFar; ++q) ghost(d.far[q], q + inRange);
      // (own nodes 16-byte aligned, for the streaming stores of an integrator's drifts)
      d.pad = (d.lo - d.base) % 2;
      d.copyDoubles = 3 * (inRange + nFar) + d.pad;
    }
#pragma omp barrier
    for (int u = t; u < T; u += nt) {
      Domain& d = d_[u];
      NodeBits& ex = exportBits_[u];
      ex.reset(d.lo, d.hi - d.lo);
      for (int v = 0; v < T; ++v)
        if (v != u)
          for (const Ghost& g : d_[v].ghosts)
            if (g.owner == u) ex.mark(g.source, true);
      d.exported.clear();
      d.exported.reserve(ex.countAndRank());
      ex.members(d.exported);
    }
#pragma omp barrier
    // (3) one block for every domain's copies and exports, each part 64-byte aligned
#pragma omp single
    {
      auto whole = [](std::size_t doubles) { return (doubles + 7) / 8 * 8; };
      std::size_t total = 0;
      for (const Domain& d : d_) total += buffers * whole(d.copyDoubles) + 8 * d.exported.size();
      Real* at = copies_.take(&net.scratchArena(), total);
      for (Domain& d : d_) {
        for (int b = 0; b < buffers; ++b, at += whole(d.copyDoubles)) d.P[b] = at;
        d.exports = at;
        at += 8 * d.exported.size();
      }
    }
    for (int u = t; u < T; u += nt) {
      Domain& d = d_[u];
      for (int b = 0; b < buffers; ++b) std::fill(d.P[b], d.P[b] + d.copyDoubles, 0.0);
      std::fill(d.exports, d.exports + 8 * d.exported.size(), 0.0);
      for (Ghost& g : d.ghosts) g.source = static_cast<std::uint32_t>(exportBits_[g.owner].rank(g.source));
    }
  }
  // the plan's scratch (bitmaps: 1.5 bits per node and thread) is not kept between plans
  std::vector<NodeBits>().swap(farBits_);
  std::vector<NodeBits>().swap(exportBits_);
  checks_.assign(T, CheckSlot());
  if (static_cast<Index>(busy_.size()) != T) {
    busy_.assign(T, 0.0);
    work_.assign(T, 0.0);
  }
  renumbered_ = &net;
  renumberedBuild_ = net.neighbors().numBuilds();
  numThreads_ = numThreads;
  int cores = 1;
#ifdef _OPENMP
  cores = omp_get_num_procs();
#endif
  barrier_.reset(numThreads, cores);
  buffers_ = buffers;
  granule_ = granule;
  build_ = net.neighbors().numBuilds();
  n_ = n;
}

Index ThreadDomains::NodeBits::countAndRank() {
  before_.resize(bits_.size());
  std::uint32_t c = 0;
  for (std::size_t w = 0; w < bits_.size(); ++w) {
    before_[w] = c;
    c += static_cast<std::uint32_t>(__builtin_popcountll(bits_[w]));
  }
  return c;
}

void ThreadDomains::NodeBits::members(std::vector<std::uint32_t>& out) const {
  for (std::size_t w = 0; w < bits_.size(); ++w)
    for (std::uint64_t b = bits_[w]; b != 0; b &= b - 1)
      out.push_back(static_cast<std::uint32_t>(lo_ + 64 * static_cast<Index>(w) + __builtin_ctzll(b)));
}

PositionView ThreadDomains::view(int t) const {
  const Domain& d = d_[t];
  return PositionView{d.copy(d.cur), d.base, renumbered_->neighbors().neighbors().data() + d.first, d.first, d.end};
}

void ThreadDomains::load(int t, const FiberNetwork& net) {
  Domain& d = d_[t];
  const Real* X = net.pos.data()->data();
  const Index n = net.numNodes();
  d.cur = 0;
  Real* P = d.copy(0);
  for (Index j = std::max<Index>(0, d.lo - 2); j < std::min(n, d.hi + 2); ++j)
    for (int c = 0; c < 3; ++c) P[3 * (j - d.base) + c] = X[3 * j + c];
  for (const Ghost& g : d.ghosts) {
    const Index j = d_[g.owner].exported[g.source];
    for (int c = 0; c < 3; ++c) P[3 * g.slot + c] = X[3 * j + c];
  }
}

void ThreadDomains::store(int t, FiberNetwork& net) const {
  const Domain& d = d_[t];
  Real* X = net.pos.data()->data();
  for (Index i = d.lo; i < d.hi; ++i)
    for (int c = 0; c < 3; ++c) X[3 * i + c] = d.copy(d.cur)[3 * (i - d.base) + c];
}

void ThreadDomains::publish(int t, int parity) {
  Domain& d = d_[t];
  const std::size_t m = d.exported.size();
  Real* out = d.exports + 4 * m * static_cast<std::size_t>(parity);
  for (std::size_t q = 0; q < m; ++q) {
    const Real* p = d.copy(d.cur) + 3 * (static_cast<Index>(d.exported[q]) - d.base);
#if defined(__SSE2__)
    // streaming stores: the lines go out of this core's cache, the reader takes them from
    // memory (in order, prefetched) instead of invalidating and fetching them one by one
    _mm_stream_pd(out + 4 * q, _mm_set_pd(p[1], p[0]));
    _mm_stream_pd(out + 4 * q + 2, _mm_set_pd(0.0, p[2]));
#else
    for (int c = 0; c < 3; ++c) out[4 * q + c] = p[c];
#endif
  }
#if defined(__SSE2__)
  _mm_sfence();  // the streaming stores are visible before the barrier that follows
#endif
}

void ThreadDomains::refresh(int t, int parity) {
  Domain& d = d_[t];
  for (const Ghost& g : d.ghosts) {
    const Domain& o = d_[g.owner];
    const Real* src = o.exports + 4 * (o.exported.size() * static_cast<std::size_t>(parity) + g.source);
    Real* dst = d.copy(d.cur) + 3 * g.slot;
    dst[0] = src[0];
    dst[1] = src[1];
    dst[2] = src[2];
  }
}

bool ThreadDomains::updateNeighbors(int t, FiberNetwork& net, Bound& b) {
  if (b.checked + 2 * b.moved <= b.limit) {  // (listFreshWithin's test)
    if (t == 0) net.updateNeighbors();        // the bound holds: only counts the call
    return true;
  }
  const NeighborList& list = net.neighbors();
  const Domain& d = d_[t];
  NeighborList::Displacements mine;
  list.displacements(d.copy(d.cur), d.base, d.lo, d.hi, mine);
  checks_[t].d = mine;
  barrier();
  NeighborList::Displacements all;
  for (const CheckSlot& c : checks_) all.add(c.d);
  Real top2 = 0;
  if (list.judge(all, &top2) != NeighborList::Staleness::Fresh) return false;
  if (t == 0) net.recordFreshCheck(top2);
  b.checked = top2;
  b.moved = 0;
  return true;
}

void ThreadDomains::rebalance(std::vector<double>& shares) {
  const std::size_t T = busy_.size();
  if (T == 0 || *std::min_element(busy_.begin(), busy_.end()) < kBalanceSeconds) return;
  double mean = 0, longest = 0;
  for (double b : busy_) {
    mean += b / static_cast<double>(T);
    longest = std::max(longest, b);
  }
  if (longest > (1 + kImbalance) * mean) {
    shares.resize(T);
    double sum = 0, clamped = 0;
    for (std::size_t u = 0; u < T; ++u) sum += shares[u] = work_[u] / busy_[u];
    for (std::size_t u = 0; u < T; ++u) clamped += shares[u] = std::max(shares[u] / sum, 0.2 / static_cast<double>(T));
    for (double& s : shares) s /= clamped;
    build_ = -1;  // plan again
  }
  std::fill(busy_.begin(), busy_.end(), 0.0);
  std::fill(work_.begin(), work_.end(), 0.0);
}

void ThreadDomains::restoreList() {
  FiberNetwork* const net = renumbered_;
  renumbered_ = nullptr;
  if (!net || net->neighbors().numBuilds() != renumberedBuild_) return;  // (a list built since: node indices)
  std::uint32_t* const nb = net->listEntriesToRenumber();
  const int T = static_cast<int>(d_.size());
#pragma omp parallel for num_threads(T) schedule(static, 1) if (T > 1 && n_ >= kParallelMinNodes)
  for (int u = 0; u < T; ++u) {
    const Domain& d = d_[u];
    const std::uint32_t below = static_cast<std::uint32_t>(d.below), inRange = static_cast<std::uint32_t>(d.rangeSlots());
    for (std::uint64_t k = d.first; k < d.end; ++k) {
      const std::uint32_t slot = nb[k];
      nb[k] = slot < below ? d.far[slot]
              : slot < below + inRange ? static_cast<std::uint32_t>(slot + d.base)
                                       : d.far[slot - inRange];
    }
  }
}

void ThreadDomains::rebuildList(FiberNetwork& net) {
  peak_ = std::max(peak_, bytes());
  copies_.reset();
  for (Domain& d : d_) {
    d.P[0] = d.P[1] = d.exports = nullptr;
    std::vector<Ghost>().swap(d.ghosts);
    std::vector<std::uint32_t>().swap(d.exported);
  }
  build_ = -1;
  net.updateNeighbors();
}

void ThreadDomains::release() {
  peak_ = std::max(peak_, bytes());
  restoreList();
  copies_.reset();
  for (Domain& d : d_) d = Domain();
  build_ = -1;
}

std::size_t ThreadDomains::bytes() const {
  std::size_t b = 0;
  for (const auto& v : farBits_) b += v.bytes();
  for (const auto& v : exportBits_) b += v.bytes();
  b += copies_.ownBytes();
  for (const Domain& d : d_)
    b += d.far.capacity() * sizeof(std::uint32_t) + d.ghosts.capacity() * sizeof(Ghost) +
         d.exported.capacity() * sizeof(std::uint32_t);
  return b;
}

}  // namespace yadefiber
