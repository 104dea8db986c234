#include "neighbors/NeighborList.hpp"
#include "neighbors/CandidateScan.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>

#ifdef _OPENMP
#include <omp.h>
#endif

namespace yadefiber {

std::size_t NeighborList::bytes() const {
  return offsets_.capacity() * sizeof(std::uint64_t) + neighbors_.capacity() * sizeof(std::uint32_t) +
         owners_.capacity() + pos0_.capacity() * sizeof(Vec3);
}

namespace {
/// Storage that grew beyond what the list now needs (a list of a transient, faster or denser
/// state) is given back: trimmed to 1.1 times the size when over 1.125 times it (and a few
/// kB), so that a list that grows a little at the next build is not reallocated.
template <class T>
void trimCapacity(std::vector<T>& v) {
  const std::size_t n = v.size(), slack = 8192 / sizeof(T);
  if (v.capacity() <= n + n / 8 + slack) return;
  std::vector<T> trimmed;
  trimmed.reserve(n + n / 10 + slack / 2);
  trimmed.assign(v.begin(), v.end());
  v.swap(trimmed);
}

/// m1 >= m2: the two largest values seen so far, updated with v.
inline void keepTwoLargest(Real v, Real& m1, Real& m2) {
  if (v > m1) {
    m2 = m1;
    m1 = v;
  } else if (v > m2) {
    m2 = v;
  }
}
}  // namespace

Eigen::Vector3i NeighborList::binCounts(const Vec3& widths, Real rl, Index n) {
  // as many bins as fit (width >= rl), at most 1024 per axis (bin numbers fit 32 bits)
  Eigen::Vector3i nb;
  for (int k = 0; k < 3; ++k) nb[k] = static_cast<int>(std::min<Real>(std::floor(widths[k] / rl), 1024));
  if (nb.minCoeff() < 3) return nb;  // (the O(N^2) loop: no bins)
  // then wider bins along the axis with the most until the padded grid holds at most
  // maxPaddedBins(n): fewer bins are wider than rl, which the stencil allows, and list the
  // same pairs in the same order
  const std::uint64_t cap = maxPaddedBins(n);
  auto padded = [&nb]() {
    return static_cast<std::uint64_t>(nb[0] + 2) * static_cast<std::uint64_t>(nb[1] + 2) *
           static_cast<std::uint64_t>(nb[2] + 2);
  };
  while (padded() > cap) {
    int k = 0;
    for (int j = 1; j < 3; ++j)
      if (nb[j] > nb[k]) k = j;
    if (nb[k] <= 3) break;  // (cap >= 5^3: not reached)
    nb[k] = std::max(3, nb[k] - std::max(1, nb[k] / 8));
  }
  return nb;
}

NeighborList::Staleness NeighborList::staleness(const std::vector<Vec3>& pos, const PeriodicCell& cell,
                                                Real* top2) const {
  if (offsets_.empty() || pos.size() != pos0_.size() || cell.hSize() != h0_) return Staleness::Reset;
  const Index n = static_cast<Index>(pos.size());
  const Index nBlocks = (n + kRebuildBlock - 1) / kRebuildBlock;
  if (static_cast<Index>(blockTop2_.size()) < 3 * nBlocks) blockTop2_.resize(3 * nBlocks);
  const Real* X = pos.data()->data();
#pragma omp parallel for schedule(static) if (n >= kParallelMinNodes)
  for (Index b = 0; b < nBlocks; ++b) {
    Displacements d;
    displacements(X, 0, b * kRebuildBlock, std::min(n, (b + 1) * kRebuildBlock), d);
    blockTop2_[3 * b] = d.m1;
    blockTop2_[3 * b + 1] = d.m2;
    blockTop2_[3 * b + 2] = d.far ? 1 : 0;
  }
  Displacements all;
  for (Index b = 0; b < nBlocks; ++b) all.add(Displacements{blockTop2_[3 * b], blockTop2_[3 * b + 1], blockTop2_[3 * b + 2] != 0});
  return judge(all, top2);
}

void NeighborList::displacements(const Real* X, Index base, Index lo, Index hi, Displacements& d) const {
  const Real s2 = skin_ * skin_;
  for (Index i = lo; i < hi; ++i) {
    const Real* x = X + 3 * (i - base);
    const Real dx = x[0] - pos0_[i][0], dy = x[1] - pos0_[i][1], dz = x[2] - pos0_[i][2];
    const Real d2 = dx * dx + dy * dy + dz * dz;
    if (!(d2 <= s2)) d.far = true;  // also catches NaN positions
    keepTwoLargest(d2, d.m1, d.m2);
  }
}

void NeighborList::Displacements::add(const Displacements& o) {
  keepTwoLargest(o.m1, m1, m2);
  keepTwoLargest(o.m2, m1, m2);
  far = far || o.far;
}

NeighborList::Staleness NeighborList::judge(const Displacements& d, Real* top2) const {
  // A pair missing from the list can come closer than the cutoff only if the two nodes moved
  // by more than the skin together since the build, so the list is stale once the two
  // largest displacements add up to more than the skin (one fast node alone may move a
  // whole skin, not only half of it).
  if (d.far) return Staleness::Moved;
  const Real sum = std::sqrt(d.m1) + std::sqrt(d.m2);
  if (sum > skin_) return Staleness::Moved;
  if (top2) *top2 = sum;
  return Staleness::Fresh;
}

void NeighborList::build(const std::vector<Vec3>& pos, const PeriodicCell& cell,
                         const std::vector<std::uint8_t>& links, Real cutoff, Real skin, ScratchArena* arena,
                         bool half) {
  cell.requireCutoff(cutoff, "interaction cutoff D");
  if (pos.size() >= std::numeric_limits<std::uint32_t>::max())
    throwBadParameter("number of nodes", std::to_string(pos.size()), "must be below 2^32 - 1");
  // shrink the skin when the cell is small, so that cutoff + skin < minWidth/2 keeps the
  // minimum image unique for every listed pair
  const Real maxSkin = 0.999 * (0.5 * cell.minWidth() - cutoff);
  cutoff_ = cutoff;
  skin_ = std::max<Real>(0, std::min(skin, maxSkin));
  const Real rl = cutoff_ + skin_;
  const Eigen::Vector3i nb = binCounts(cell.perpendicularWidths(), rl, static_cast<Index>(pos.size()));
  usedCells_ = nb.minCoeff() >= 3;
  if (usedCells_)
    buildCells(pos, cell, links, rl, nb, arena, half);
  else
    buildBrute(pos, cell, links, rl * rl, half);
  half_ = half;
  // the owner of every entry, for loops over all entries of a node range (no inner loop per
  // node, whose few and varying trips would be mispredicted)
  const Index n = static_cast<Index>(pos.size());
  owners_.resize(neighbors_.size());
  trimCapacity(owners_);
#pragma omp parallel for schedule(static) if (n >= kParallelMinNodes)
  for (Index i = 0; i < n; ++i)
    std::fill(owners_.begin() + offsets_[i], owners_.begin() + offsets_[i + 1], static_cast<std::uint8_t>(i));
  pos0_ = pos;
  h0_ = cell.hSize();
  ++numBuilds_;
}

void NeighborList::buildBrute(const std::vector<Vec3>& pos, const PeriodicCell& cell,
                              const std::vector<std::uint8_t>& links, Real rl2, bool half) {
  const Index n = static_cast<Index>(pos.size());
  offsets_.assign(n + 1, 0);
  std::vector<std::uint32_t> count(n, 0);
#pragma omp parallel for schedule(dynamic, 64) if (n >= kParallelMinNodes)
  for (Index i = 0; i < n; ++i) {
    std::uint32_t c = 0;
    for (Index j = half ? i + 1 : 0; j < n; ++j) {
      if (j == i || consecutive(i, j, links)) continue;
      if (cell.minImage(pos[j] - pos[i]).squaredNorm() < rl2) ++c;
    }
    count[i] = c;
  }
  for (Index i = 0; i < n; ++i) offsets_[i + 1] = offsets_[i] + count[i];
  neighbors_.resize(offsets_[n]);
#pragma omp parallel for schedule(dynamic, 64) if (n >= kParallelMinNodes)
  for (Index i = 0; i < n; ++i) {
    std::uint64_t k = offsets_[i];
    for (Index j = half ? i + 1 : 0; j < n; ++j) {
      if (j == i || consecutive(i, j, links)) continue;
      if (cell.minImage(pos[j] - pos[i]).squaredNorm() < rl2) neighbors_[k++] = static_cast<std::uint32_t>(j);
    }
  }
}

namespace {

using scan::BinArrays;
using scan::Excluded;
using scan::kBinPad;
using scan::best::CandidateScan;
using scan::best::finishPartners;
using scan::best::kSlack;

/// Scans the 27 bins around bin b for node i (test holds its position): nine ranges, one per
/// row of bins along the first cell vector (the bins x-1, x, x+1 of a row are contiguous in
/// bin order), rows row and layers layer bins apart. All arguments by value, so that the
/// stores of the scan, which may alias anything, do not force them to be reloaded.
inline std::uint32_t* scanBins(BinArrays a, const std::uint32_t* start, std::size_t b, std::ptrdiff_t row,
                               std::ptrdiff_t layer, const CandidateScan& test, std::uint32_t* out) {
  const std::ptrdiff_t offset[9] = {-layer - row, -layer, -layer + row, -row, 0, row, layer - row, layer, layer + row};
  for (const std::ptrdiff_t o : offset) out = test.scan(a, start[b + o - 1], start[b + o + 2], out);
  return out;
}

}  // namespace

void NeighborList::buildCells(const std::vector<Vec3>& pos, const PeriodicCell& cell,
                              const std::vector<std::uint8_t>& links, Real rl,
                              const Eigen::Vector3i& nb, ScratchArena* arena, bool half) {
  const Index n = static_cast<Index>(pos.size());
  const bool parallel = n >= kParallelMinNodes;
  const Mat3& h = cell.hSize();
  // The bins form a grid of nb[0] x nb[1] x nb[2] inside the cell, padded by one layer of
  // ghost bins on every side: a ghost bin holds copies of the nodes of the bin at its wrapped
  // index, their positions shifted by the cell vectors h (sx, sy, sz) it wrapped by. With
  // nb >= 3 bins of width >= rl, that image is the only one closer than rl, hence the minimum
  // image (no rounding per candidate), and every node's 27 surrounding bins are at fixed
  // offsets from its own bin. The copies add about 6/nb of the nodes (30 % at nb = 20).
  const Eigen::Vector3i np = nb + Eigen::Vector3i::Constant(2);
  const std::size_t nPadded = static_cast<std::size_t>(np[0]) * np[1] * np[2];
  auto padded = [&](int x, int y, int z) { return (static_cast<std::size_t>(z) * np[1] + y) * np[0] + x; };
  // Per-node scratch until the list is written: offsets_[i + 1] holds the bin of node i
  // (lower 32 bits) and its rank in the bin (upper 32 bits), pos0_[i] its wrapped position
  // (build() overwrites pos0_ next).
  offsets_.resize(n + 1);
  offsets_[0] = 0;
  pos0_.resize(n);
  constexpr std::uint64_t kBinBits = 0xFFFFFFFFu;
  // 1. bin every node by its wrapped fractional coordinates s in [0, 1) (NaN positions are
  //    rejected before)
#pragma omp parallel for schedule(static) if (parallel)
  for (Index i = 0; i < n; ++i) {
    Vec3 s = cell.fractional(pos[i]);
    int b[3];
    for (int k = 0; k < 3; ++k) {
      s[k] -= std::floor(s[k]);
      b[k] = std::max(0, std::min(static_cast<int>(s[k] * nb[k]), nb[k] - 1));
    }
    offsets_[i + 1] = padded(b[0] + 1, b[1] + 1, b[2] + 1);
    pos0_[i] = h * s;
  }
  // The ghost bins as blocks of consecutive bins, in an order where the source of a block
  // is complete when the block is copied: the two ghost bins of every row (x), then the two
  // ghost rows of every layer (y; their ghost bins included), then the two ghost layers (z).
  // f(dst, src, count, axis, sign): the count bins from dst copy those from src, shifted by
  // sign h_axis.
  auto forEachGhostBlock = [&](auto&& f) {
    for (int z = 1; z <= nb[2]; ++z)
      for (int y = 1; y <= nb[1]; ++y) {
        f(padded(0, y, z), padded(nb[0], y, z), 1, 0, -1);
        f(padded(np[0] - 1, y, z), padded(1, y, z), 1, 0, 1);
      }
    for (int z = 1; z <= nb[2]; ++z) {
      f(padded(0, 0, z), padded(0, nb[1], z), np[0], 1, -1);
      f(padded(0, np[1] - 1, z), padded(0, 1, z), np[0], 1, 1);
    }
    const std::size_t layer = static_cast<std::size_t>(np[0]) * np[1];
    f(padded(0, 0, 0), padded(0, 0, nb[2]), layer, 2, -1);
    f(padded(0, 0, np[2] - 1), padded(0, 0, 1), layer, 2, 1);
  };
  // 2. counting sort: binStart[b + 1] counts the nodes of bin b, each node's rank in its bin
  //    is the count before it (nodes of a bin in ascending index order: deterministic); ghost
  //    bins count as their sources; running sums then give the start of every bin. The
  //    wrapped positions are stored in bin order, so that a bin's candidates are read
  //    contiguously, as three arrays x, y, z for the vector loop; ghost bins copy theirs.
  // (build scratch, freed or given back at the end of the build: the start of every bin of
  // the padded grid, the nodes and their wrapped positions in bin order, ghosts included)
  std::vector<std::uint32_t> binStart(nPadded + 1, 0), binNodes;
  ScratchArena::Lease binPositions;
  for (Index i = 0; i < n; ++i) offsets_[i + 1] |= static_cast<std::uint64_t>(binStart[offsets_[i + 1] + 1]++) << 32;
  forEachGhostBlock([&](std::size_t dst, std::size_t src, std::size_t count, int, int) {
    std::copy_n(binStart.begin() + src + 1, count, binStart.begin() + dst + 1);
  });
  std::uint32_t maxBin = 0;  // the fullest bin
  std::uint64_t nEntries = 0;
  for (std::size_t b = 0; b < nPadded; ++b) {
    maxBin = std::max(maxBin, binStart[b + 1]);
    nEntries += binStart[b + 1];
    binStart[b + 1] = static_cast<std::uint32_t>(nEntries);
  }
  if (nEntries + kBinPad >= std::numeric_limits<std::uint32_t>::max()) {
    offsets_.clear();  // no list
    throwBadParameter(
        "number of nodes", std::to_string(n),
        "with the periodic copies of the cell list (" + std::to_string(nEntries) + ") must be below 2^32 - 8");
  }
  binNodes.resize(nEntries + kBinPad);
  // three arrays of nEntries + kBinPad, each 64-byte aligned, the pads zero (read, not used)
  const std::size_t stride = (nEntries + kBinPad + 7) / 8 * 8;
  Real* const binX = binPositions.take(arena, 3 * stride);
  Real* const binY = binX + stride;
  Real* const binZ = binY + stride;
  for (Real* a : {binX, binY, binZ}) std::fill(a + nEntries, a + stride, 0.0);
  // (in parallel only in large networks: the threads' nodes share bins, and in a small one
  //  most lines of the binned arrays are written by both, each passing between the cores;
  //  two threads / one: 8000 nodes 0.059 / 0.020 ms, 1e5 0.79 / 0.66, 1e6 9.6 / 18.0)
#pragma omp parallel for schedule(static) if (n >= kLargeNetworkNodes)
  for (Index i = 0; i < n; ++i) {
    const std::uint64_t b = offsets_[i + 1] & kBinBits;
    const std::uint32_t k = binStart[b] + static_cast<std::uint32_t>(offsets_[i + 1] >> 32);
    offsets_[i + 1] = b;
    binNodes[k] = static_cast<std::uint32_t>(i);
    binX[k] = pos0_[i][0];
    binY[k] = pos0_[i][1];
    binZ[k] = pos0_[i][2];
  }
  forEachGhostBlock([&](std::size_t dst, std::size_t src, std::size_t count, int axis, int sign) {
    const Vec3 shift = static_cast<Real>(sign) * h.col(axis);
    for (std::uint32_t k = binStart[dst], j = binStart[src]; j < binStart[src + count]; ++k, ++j) {
      binNodes[k] = binNodes[j];
      binX[k] = binX[j] + shift[0];
      binY[k] = binY[j] + shift[1];
      binZ[k] = binZ[j] + shift[2];
    }
  });
  const BinArrays bins{binX, binY, binZ, binNodes.data()};
  // 3. the candidates of node i: the nodes of the 27 bins around its own (scanBins), their
  //    separation from i their position minus x_i.
  const std::uint32_t* const start = binStart.data();
  const std::ptrdiff_t row = np[0], layer = static_cast<std::ptrdiff_t>(np[0]) * np[1];
  // room the two steps need for node i: its candidates (a bound on its partners) and kSlack
  auto room = [&](Index i) {
    std::size_t c = kSlack;
    for (std::ptrdiff_t dz = -layer; dz <= layer; dz += layer)
      for (std::ptrdiff_t dy = -row; dy <= row; dy += row) {
        const std::size_t b = offsets_[i + 1] + dz + dy;
        c += start[b + 2] - start[b - 1];
      }
    return c;
  };
  const std::size_t maxRoom = 27 * static_cast<std::size_t>(maxBin) + kSlack;
  // 4. one pass: each thread lists a contiguous range of nodes into its own buffer (scan,
  //    then finishPartners). The buffer is kept as large as its storage and grown when a
  //    node's candidates might not fit; thread 0 reuses the previous list's storage and so
  //    writes its part in place, the others copy theirs into place once the offsets are known
  //    and free it (the list is held once); identical lists for any thread count.
  const std::size_t lastPairs = neighbors_.size();
  int nThreads = 1;
#ifdef _OPENMP
  if (parallel) nThreads = omp_get_max_threads();
#endif
  std::vector<std::vector<std::uint32_t>> lists(nThreads);
  std::vector<std::size_t> bufferBytes(nThreads, 0);  // of the threads' own buffers (t > 0)
  lists[0].swap(neighbors_);
  int used = 1;
#pragma omp parallel num_threads(nThreads) if (parallel)
  {
    int t = 0, nt = 1;
#ifdef _OPENMP
    t = omp_get_thread_num();
    nt = omp_get_num_threads();
#endif
    const Index lo = n * t / nt, hi = n * (t + 1) / nt;
    std::vector<std::uint32_t>& buf = lists[t];
    auto grow = [&buf](std::size_t need) {
      if (need > buf.capacity()) buf.reserve(need + need / 4);
      buf.resize(buf.capacity());
    };
    grow(static_cast<std::size_t>(1.1 * static_cast<double>(lastPairs) * static_cast<double>(hi - lo) /
                                  static_cast<double>(std::max<Index>(n, 1))) + 64);
    std::size_t fill = 0;
    CandidateScan test(rl * rl);
    for (Index i = lo; i < hi; ++i) {
      // 27 times the fullest bin bounds every node's room; the exact room only near the end
      if (fill + maxRoom > buf.size() && fill + room(i) > buf.size()) grow(fill + room(i));
      std::uint32_t* const first = buf.data() + fill;
      const std::uint8_t l = links[i];
      // (a half list excludes every j <= i as well: the interval [0, i or i + 1])
      const std::uint32_t ui = static_cast<std::uint32_t>(i), next = (l >> 1) & 1;
      const Excluded ex = half ? Excluded{0, ui + next} : Excluded{ui - (l & 1), (l & 1) + next};
      test.setShift(-pos0_[i]);
      std::uint32_t* const last = scanBins(bins, start, offsets_[i + 1], row, layer, test, first);
      const std::size_t k = finishPartners(first, static_cast<std::size_t>(last - first), ex);
      offsets_[i + 1] = k;
      fill += k;
    }
    buf.resize(fill);
#pragma omp barrier
#pragma omp single
    {
      used = nt;
      for (Index i = 0; i < n; ++i) offsets_[i + 1] += offsets_[i];
      if (nt > 1) {
        neighbors_.swap(lists[0]);
        neighbors_.resize(offsets_[n]);
      }
    }
    if (nt > 1 && t > 0) {
      std::copy(buf.begin(), buf.end(), neighbors_.begin() + offsets_[lo]);
      bufferBytes[t] = buf.capacity() * sizeof(std::uint32_t);
      std::vector<std::uint32_t>().swap(buf);
    }
  }
  if (used == 1) neighbors_.swap(lists[0]);  // a single range is the list itself
  // the storage is reused by the next build, which asks for 1.1 times this list
  trimCapacity(neighbors_);
  std::size_t scratch = binStart.capacity() * sizeof(std::uint32_t) + binNodes.capacity() * sizeof(std::uint32_t) +
                        binPositions.ownBytes();
  for (const std::size_t b : bufferBytes) scratch += b;
  scratchPeak_ = std::max(scratchPeak_, scratch);
}

}  // namespace yadefiber
