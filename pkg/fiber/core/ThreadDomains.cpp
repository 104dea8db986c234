#include "ThreadDomains.hpp"

#include <algorithm>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

namespace yadefiber {

void ThreadDomains::plan(const FiberNetwork& net, int numThreads) {
  const Index n = net.numNodes(), T = numThreads, nBlocks = (n + kForceBlock - 1) / kForceBlock;
  const std::uint64_t* off = net.neighbors().offsets().data();
  const std::uint32_t* nb = net.neighbors().neighbors().data();
  d_.assign(T, Domain());
  for (Index t = 0; t < T; ++t) {
    Domain& d = d_[t];
    d.b0 = nBlocks * t / T;
    d.b1 = nBlocks * (t + 1) / T;
    d.lo = std::min(n, d.b0 * kForceBlock);
    d.hi = std::min(n, d.b1 * kForceBlock);
    d.base = d.lo - 2;
  }
  auto ownerOf = [this](Index j) {
    int t = 0;
    while (j >= d_[t].hi) ++t;
    return t;
  };
  // the ghosts of every thread, and which nodes every thread must export
  exportSlot_.assign(n, -1);
  std::vector<std::int32_t> slotOf(n, -1);
  std::vector<Index> ghostNodes;
  for (Index t = 0; t < T; ++t) {
    Domain& d = d_[t];
    if (d.lo == d.hi) continue;
    const Index halo = d.hi + 2 - d.base;  // slots of the own nodes and the two on either side
    ghostNodes.clear();
    Index extra = 0;  // ghosts beyond the two nodes on either side
    auto need = [&](Index j) {
      if (slotOf[j] >= 0) return;
      const bool near = j >= d.base && j < d.hi + 2;
      slotOf[j] = static_cast<std::int32_t>(near ? j - d.base : halo + extra++);
      ghostNodes.push_back(j);
    };
    for (Index j = std::max<Index>(0, d.base); j < d.lo; ++j) need(j);
    for (Index j = d.hi; j < std::min(n, d.hi + 2); ++j) need(j);
    d.partners.resize(off[d.hi] - off[d.lo]);
    for (std::uint64_t k = off[d.lo]; k < off[d.hi]; ++k) {
      const Index j = nb[k];
      if (j >= d.lo && j < d.hi) {
        d.partners[k - off[d.lo]] = static_cast<std::uint32_t>(j - d.base);
      } else {
        need(j);
        d.partners[k - off[d.lo]] = static_cast<std::uint32_t>(slotOf[j]);
      }
    }
    d.first = off[d.lo];
    d.P.assign(3 * (halo + extra), 0);
    d.ghosts.clear();
    for (Index j : ghostNodes) {
      d.ghosts.push_back(Ghost{static_cast<std::uint32_t>(slotOf[j]), static_cast<std::uint32_t>(j), ownerOf(j)});
      exportSlot_[j] = 0;  // exported (its place below)
      slotOf[j] = -1;
    }
  }
  for (Index t = 0; t < T; ++t) d_[t].exported.clear();
  for (Index j = 0; j < n; ++j)
    if (exportSlot_[j] >= 0) {
      Domain& o = d_[ownerOf(j)];
      exportSlot_[j] = static_cast<std::int32_t>(o.exported.size());
      o.exported.push_back(static_cast<std::uint32_t>(j));
    }
  for (Index t = 0; t < T; ++t) {
    Domain& d = d_[t];
    // ghosts by owner and place in its exports: the buffers are read in order
    for (Ghost& g : d.ghosts) g.source = static_cast<std::uint32_t>(exportSlot_[g.source]);
    std::sort(d.ghosts.begin(), d.ghosts.end(), [](const Ghost& a, const Ghost& b) {
      return a.owner != b.owner ? a.owner < b.owner : a.source < b.source;
    });
    d.exportStore.assign(8 * d.exported.size() + 8, 0);
    const auto at = reinterpret_cast<std::uintptr_t>(d.exportStore.data());
    d.exports = d.exportStore.data() + ((64 - at % 64) % 64) / sizeof(Real);
  }
  numThreads_ = numThreads;
  build_ = net.neighbors().numBuilds();
  n_ = n;
}

PositionView ThreadDomains::view(int t) const {
  const Domain& d = d_[t];
  return PositionView{d.P.data(), d.base, d.partners.data(), d.first};
}

void ThreadDomains::load(int t, const FiberNetwork& net) {
  Domain& d = d_[t];
  const Real* X = net.pos.data()->data();
  const Index n = net.numNodes();
  for (Index j = std::max<Index>(0, d.base); j < std::min(n, d.hi + 2); ++j)
    for (int c = 0; c < 3; ++c) d.P[3 * (j - d.base) + c] = X[3 * j + c];
  for (const Ghost& g : d.ghosts) {
    const Index j = d_[g.owner].exported[g.source];
    for (int c = 0; c < 3; ++c) d.P[3 * g.slot + c] = X[3 * j + c];
  }
}

void ThreadDomains::store(int t, FiberNetwork& net) const {
  const Domain& d = d_[t];
  Real* X = net.pos.data()->data();
  for (Index i = d.lo; i < d.hi; ++i)
    for (int c = 0; c < 3; ++c) X[3 * i + c] = d.P[3 * (i - d.base) + c];
}

void ThreadDomains::publish(int t, int parity) {
  Domain& d = d_[t];
  const std::size_t m = d.exported.size();
  Real* out = d.exports + 4 * m * static_cast<std::size_t>(parity);
  for (std::size_t q = 0; q < m; ++q) {
    const Real* p = d.P.data() + 3 * (static_cast<Index>(d.exported[q]) - d.base);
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
    Real* dst = d.P.data() + 3 * g.slot;
    dst[0] = src[0];
    dst[1] = src[1];
    dst[2] = src[2];
  }
}

std::size_t ThreadDomains::bytes() const {
  std::size_t b = exportSlot_.capacity() * sizeof(std::int32_t);
  for (const Domain& d : d_)
    b += d.P.capacity() * sizeof(Real) + d.partners.capacity() * sizeof(std::uint32_t) +
         d.ghosts.capacity() * sizeof(Ghost) + d.exported.capacity() * sizeof(std::uint32_t) +
         d.exportStore.capacity() * sizeof(Real);
  return b;
}

}  // namespace yadefiber
