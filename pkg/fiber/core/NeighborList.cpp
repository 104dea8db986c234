#include "NeighborList.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace yadefiber {

std::size_t NeighborList::bytes() const {
  return offsets_.capacity() * sizeof(std::uint64_t) + neighbors_.capacity() * sizeof(std::uint32_t) +
         (binStart_.capacity() + binNodes_.capacity() + nodeBin_.capacity()) * sizeof(std::uint32_t) +
         pos0_.capacity() * sizeof(Vec3);
}

bool NeighborList::needsRebuild(const std::vector<Vec3>& pos, const PeriodicCell& cell) const {
  if (offsets_.empty() || pos.size() != pos0_.size() || cell.hSize() != h0_) return true;
  const Real lim2 = 0.25 * skin_ * skin_;
  const Index n = static_cast<Index>(pos.size());
  int stale = 0;
#pragma omp parallel for schedule(static) reduction(| : stale) if (n >= kParallelMinNodes)
  for (Index i = 0; i < n; ++i) {
    // also catches NaN positions: !(x < lim) is true for NaN
    if (!((pos[i] - pos0_[i]).squaredNorm() <= lim2)) stale = 1;
  }
  return stale != 0;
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
  nodeBin_.resize(n);
  // 1. bin every node by its wrapped fractional coordinates
#pragma omp parallel for schedule(static) if (n >= kParallelMinNodes)
  for (Index i = 0; i < n; ++i) {
    Vec3 s = cell.fractional(pos[i]);
    int b[3];
    for (int k = 0; k < 3; ++k) {
      const Real f = s[k] - std::floor(s[k]);
      b[k] = std::min(static_cast<int>(f * nb[k]), nb[k] - 1);
      if (b[k] < 0) b[k] = 0;  // NaN guard; NaN positions are rejected before forces anyway
    }
    nodeBin_[i] = static_cast<std::uint32_t>((b[2] * nb[1] + b[1]) * nb[0] + b[0]);
  }
  // 2. counting sort: nodes of a bin in ascending index order (deterministic)
  binStart_.assign(nBins + 1, 0);
  for (Index i = 0; i < n; ++i) ++binStart_[nodeBin_[i] + 1];
  for (std::size_t b = 0; b < nBins; ++b) binStart_[b + 1] += binStart_[b];
  binNodes_.resize(n);
  {
    std::vector<std::uint32_t> fill(binStart_.begin(), binStart_.end() - 1);
    for (Index i = 0; i < n; ++i) binNodes_[fill[nodeBin_[i]]++] = static_cast<std::uint32_t>(i);
  }
  // 3. for each node, scan the 27 surrounding bins (two passes: count, then fill)
  auto scan = [&](Index i, auto&& emit) {
    const std::uint32_t bi = nodeBin_[i];
    const int bx = bi % nb[0], by = (bi / nb[0]) % nb[1], bz = bi / (nb[0] * nb[1]);
    for (int dz = -1; dz <= 1; ++dz) {
      const int z = (bz + dz + nb[2]) % nb[2];
      for (int dy = -1; dy <= 1; ++dy) {
        const int y = (by + dy + nb[1]) % nb[1];
        for (int dx = -1; dx <= 1; ++dx) {
          const int x = (bx + dx + nb[0]) % nb[0];
          const std::size_t b = (static_cast<std::size_t>(z) * nb[1] + y) * nb[0] + x;
          for (std::uint32_t k = binStart_[b]; k < binStart_[b + 1]; ++k) {
            const Index j = binNodes_[k];
            if (j == i || consecutive(i, j, links)) continue;
            if (cell.minImage(pos[j] - pos[i]).squaredNorm() < rl2) emit(j);
          }
        }
      }
    }
  };
  offsets_.assign(n + 1, 0);
  std::vector<std::uint32_t> count(n, 0);
#pragma omp parallel for schedule(static) if (n >= kParallelMinNodes)
  for (Index i = 0; i < n; ++i) {
    std::uint32_t c = 0;
    scan(i, [&](Index) { ++c; });
    count[i] = c;
  }
  for (Index i = 0; i < n; ++i) offsets_[i + 1] = offsets_[i] + count[i];
  neighbors_.resize(offsets_[n]);
#pragma omp parallel for schedule(static) if (n >= kParallelMinNodes)
  for (Index i = 0; i < n; ++i) {
    std::uint64_t k = offsets_[i];
    scan(i, [&](Index j) { neighbors_[k++] = static_cast<std::uint32_t>(j); });
    // ascending order: the force sum then does not depend on the bin layout
    std::sort(neighbors_.begin() + offsets_[i], neighbors_.begin() + offsets_[i + 1]);
  }
}

}  // namespace yadefiber
