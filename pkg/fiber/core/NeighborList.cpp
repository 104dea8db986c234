#include "NeighborList.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#ifdef _OPENMP
#include <omp.h>
#endif

namespace yadefiber {

std::size_t NeighborList::bytes() const {
  return offsets_.capacity() * sizeof(std::uint64_t) + neighbors_.capacity() * sizeof(std::uint32_t) +
         (binStart_.capacity() + binNodes_.capacity() + nodeBin_.capacity() + nodeRank_.capacity()) *
             sizeof(std::uint32_t) +
         (pos0_.capacity() + binPos_.capacity()) * sizeof(Vec3);
}

namespace {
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

NeighborList::Staleness NeighborList::staleness(const std::vector<Vec3>& pos, const PeriodicCell& cell) const {
  if (offsets_.empty() || pos.size() != pos0_.size() || cell.hSize() != h0_) return Staleness::Reset;
  // A pair missing from the list can come closer than the cutoff only if the two nodes moved
  // by more than the skin together since the build, so the list is stale once the two
  // largest displacements add up to more than the skin (one fast node alone may move a
  // whole skin, not only half of it).
  const Index n = static_cast<Index>(pos.size());
  const Index nBlocks = (n + kRebuildBlock - 1) / kRebuildBlock;
  if (static_cast<Index>(blockTop2_.size()) < 2 * nBlocks) blockTop2_.resize(2 * nBlocks);
  int bad = 0;
#pragma omp parallel for schedule(static) reduction(| : bad) if (n >= kParallelMinNodes)
  for (Index b = 0; b < nBlocks; ++b) {
    Real m1 = 0, m2 = 0;
    for (Index i = b * kRebuildBlock; i < std::min(n, (b + 1) * kRebuildBlock); ++i) {
      const Real d2 = (pos[i] - pos0_[i]).squaredNorm();
      if (!(d2 <= skin_ * skin_)) bad = 1;  // also catches NaN positions
      keepTwoLargest(d2, m1, m2);
    }
    blockTop2_[2 * b] = m1;
    blockTop2_[2 * b + 1] = m2;
  }
  if (bad) return Staleness::Moved;
  Real m1 = 0, m2 = 0;
  for (Index k = 0; k < 2 * nBlocks; ++k) keepTwoLargest(blockTop2_[k], m1, m2);
  return std::sqrt(m1) + std::sqrt(m2) > skin_ ? Staleness::Moved : Staleness::Fresh;
}

void NeighborList::build(const std::vector<Vec3>& pos, const PeriodicCell& cell,
                         const std::vector<std::uint8_t>& links, Real cutoff, Real skin) {
  cell.requireCutoff(cutoff, "interaction cutoff D");
  if (pos.size() >= std::numeric_limits<std::uint32_t>::max())
    throwBadParameter("number of nodes", std::to_string(pos.size()), "must be below 2^32 - 1");
  // shrink the skin when the cell is small, so that cutoff + skin < minWidth/2 keeps the
  // minimum image unique for every listed pair
  const Real maxSkin = 0.999 * (0.5 * cell.minWidth() - cutoff);
  cutoff_ = cutoff;
  skin_ = std::max<Real>(0, std::min(skin, maxSkin));
  const Real rl = cutoff_ + skin_;
  Eigen::Vector3i nb;
  for (int k = 0; k < 3; ++k) {
    const Real m = std::floor(cell.perpendicularWidths()[k] / rl);
    nb[k] = static_cast<int>(std::min<Real>(m, 1024));
  }
  usedCells_ = nb.minCoeff() >= 3;
  if (usedCells_)
    buildCells(pos, cell, links, rl, nb);
  else
    buildBrute(pos, cell, links, rl * rl);
  pos0_ = pos;
  h0_ = cell.hSize();
  ++numBuilds_;
}

void NeighborList::buildBrute(const std::vector<Vec3>& pos, const PeriodicCell& cell,
                              const std::vector<std::uint8_t>& links, Real rl2) {
  const Index n = static_cast<Index>(pos.size());
  offsets_.assign(n + 1, 0);
  std::vector<std::uint32_t> count(n, 0);
#pragma omp parallel for schedule(dynamic, 64) if (n >= kParallelMinNodes)
  for (Index i = 0; i < n; ++i) {
    std::uint32_t c = 0;
    for (Index j = 0; j < n; ++j) {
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
    for (Index j = 0; j < n; ++j) {
      if (j == i || consecutive(i, j, links)) continue;
      if (cell.minImage(pos[j] - pos[i]).squaredNorm() < rl2) neighbors_[k++] = static_cast<std::uint32_t>(j);
    }
  }
}

void NeighborList::buildCells(const std::vector<Vec3>& pos, const PeriodicCell& cell,
                              const std::vector<std::uint8_t>& links, Real rl,
                              const Eigen::Vector3i& nb) {
  const Index n = static_cast<Index>(pos.size());
  const std::size_t nBins = static_cast<std::size_t>(nb[0]) * nb[1] * nb[2];
  const Real rl2 = rl * rl;
  const bool parallel = n >= kParallelMinNodes;
  nodeBin_.resize(n);
  nodeRank_.resize(n);
  // wrapped fractional coordinates of node i, in [0, 1) (NaN positions are rejected before)
  auto fractional = [&](Index i) {
    Vec3 s = cell.fractional(pos[i]);
    for (int k = 0; k < 3; ++k) s[k] -= std::floor(s[k]);
    return s;
  };
  // 1. bin every node by its wrapped fractional coordinates
#pragma omp parallel for schedule(static) if (parallel)
  for (Index i = 0; i < n; ++i) {
    const Vec3 s = fractional(i);
    int b[3];
    for (int k = 0; k < 3; ++k) b[k] = std::max(0, std::min(static_cast<int>(s[k] * nb[k]), nb[k] - 1));
    nodeBin_[i] = static_cast<std::uint32_t>((b[2] * nb[1] + b[1]) * nb[0] + b[0]);
  }
  // 2. counting sort: nodes of a bin in ascending index order (deterministic); their wrapped
  //    positions are stored in bin order, so that a bin's candidates are read contiguously
  binStart_.assign(nBins + 1, 0);
  for (Index i = 0; i < n; ++i) ++binStart_[nodeBin_[i] + 1];
  for (std::size_t b = 0; b < nBins; ++b) binStart_[b + 1] += binStart_[b];
  binNodes_.resize(n);
  binPos_.resize(n);
  {
    std::vector<std::uint32_t> fill(binStart_.begin(), binStart_.end() - 1);
    for (Index i = 0; i < n; ++i) {
      const std::uint32_t k = fill[nodeBin_[i]]++;
      binNodes_[k] = static_cast<std::uint32_t>(i);
      nodeRank_[i] = k;
    }
  }
#pragma omp parallel for schedule(static) if (parallel)
  for (Index k = 0; k < n; ++k) binPos_[k] = cell.hSize() * fractional(binNodes_[k]);
  // 3. for each node, scan the 27 surrounding bins. A bin index that wraps around the cell
  //    carries the image shift h * (sx, sy, sz): with nb >= 3 bins of width >= rl, that image is
  //    the only one closer than rl, hence the minimum image (no rounding per candidate).
  const Mat3& h = cell.hSize();
  auto wrapBin = [](int v, int m, int& shift) {
    shift = v < 0 ? -1 : (v >= m ? 1 : 0);
    return v - shift * m;
  };
  auto scan = [&](Index i, std::vector<std::uint32_t>& out) {
    const std::uint32_t bi = nodeBin_[i];
    const int bx = bi % nb[0], by = (bi / nb[0]) % nb[1], bz = bi / (nb[0] * nb[1]);
    const Vec3 pi = binPos_[nodeRank_[i]];
    for (int dz = -1; dz <= 1; ++dz) {
      int sz;
      const int z = wrapBin(bz + dz, nb[2], sz);
      for (int dy = -1; dy <= 1; ++dy) {
        int sy;
        const int y = wrapBin(by + dy, nb[1], sy);
        const Vec3 shiftYZ = static_cast<Real>(sy) * h.col(1) + static_cast<Real>(sz) * h.col(2) - pi;
        const std::size_t row = (static_cast<std::size_t>(z) * nb[1] + y) * nb[0];
        auto candidates = [&](std::uint32_t k0, std::uint32_t k1, const Vec3& shift) {
          for (std::uint32_t k = k0; k < k1; ++k) {
            if ((binPos_[k] + shift).squaredNorm() >= rl2) continue;
            const Index j = binNodes_[k];
            if (j == i || consecutive(i, j, links)) continue;
            out.push_back(static_cast<std::uint32_t>(j));
          }
        };
        if (bx >= 1 && bx + 1 < nb[0]) {
          // the three bins x-1, x, x+1 of the row are contiguous in bin order: one range
          candidates(binStart_[row + bx - 1], binStart_[row + bx + 2], shiftYZ);
        } else {
          for (int dx = -1; dx <= 1; ++dx) {
            int sx;
            const int x = wrapBin(bx + dx, nb[0], sx);
            candidates(binStart_[row + x], binStart_[row + x + 1], shiftYZ + static_cast<Real>(sx) * h.col(0));
          }
        }
      }
    }
  };
  // one pass: each thread lists a contiguous range of nodes into its own buffer (reserved
  // from the previous list's size), then copies it into place once the offsets are known and
  // frees it (the list is held once); identical lists for any thread count
  offsets_.assign(n + 1, 0);
  const std::size_t lastPairs = neighbors_.size();
  int nThreads = 1;
#ifdef _OPENMP
  if (parallel) nThreads = omp_get_max_threads();
#endif
  std::vector<std::vector<std::uint32_t>> lists(nThreads);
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
    buf.reserve(static_cast<std::size_t>(1.1 * static_cast<double>(lastPairs) * static_cast<double>(hi - lo) /
                                          static_cast<double>(std::max<Index>(n, 1))) + 64);
    for (Index i = lo; i < hi; ++i) {
      const std::size_t first = buf.size();
      scan(i, buf);
      // ascending order: the force sum then does not depend on the bin layout
      std::sort(buf.begin() + first, buf.end());
      offsets_[i + 1] = buf.size() - first;
    }
#pragma omp barrier
#pragma omp single
    {
      used = nt;
      for (Index i = 0; i < n; ++i) offsets_[i + 1] += offsets_[i];
      if (nt > 1) {
        neighbors_.clear();
        neighbors_.shrink_to_fit();
        neighbors_.resize(offsets_[n]);
      }
    }
    if (nt > 1) {
      std::copy(buf.begin(), buf.end(), neighbors_.begin() + offsets_[lo]);
      std::vector<std::uint32_t>().swap(buf);
    }
  }
  if (used == 1) neighbors_.swap(lists[0]);  // a single range is the list itself
}

}  // namespace yadefiber
