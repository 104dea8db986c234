#include "core/Contacts.hpp"

#include <algorithm>
#include <limits>  // (cross-link: closest pair)
#include <numeric>
#include <unordered_map>

namespace yadefiber {

namespace {

struct UnionFind {
  std::vector<Index> parent;
  explicit UnionFind(Index n) : parent(n) { std::iota(parent.begin(), parent.end(), 0); }
  Index find(Index a) {
    while (parent[a] != a) a = parent[a] = parent[parent[a]];
    return a;
  }
  void unite(Index a, Index b) {
    a = find(a);
    b = find(b);
    if (a != b) parent[std::max(a, b)] = std::min(a, b);  // root = lowest pair index
  }
};

}  // namespace

ContactStats countContacts(FiberNetwork& net, Real dEff) {
  const Real D = net.params().D;
  if (!(std::isfinite(dEff) && dEff > 0 && dEff <= D))
    throwBadParameter("effectiveDiameter", formatReal(dEff), "must be in (0, D] with D = " + formatReal(D));
  net.updateNeighbors();
  const auto& nbOff = net.neighbors().offsets();
  const auto& nb = net.neighbors().neighbors();
  const PeriodicCell& cell = net.cell();
  const Index n = net.numNodes();
  const Real d2 = dEff * dEff;
  // 1. close pairs, i < j, in ascending (i, j) order
  std::vector<std::pair<Index, Index>> pairs;
  for (Index i = 0; i < n; ++i)
    for (std::uint64_t k = nbOff[i]; k < nbOff[i + 1]; ++k) {
      const Index j = nb[k];
      if (j > i && cell.minImage(net.pos[j] - net.pos[i]).squaredNorm() < d2) pairs.emplace_back(i, j);
    }
  std::unordered_map<std::uint64_t, Index> index;
  index.reserve(pairs.size() * 2);
  auto key = [n](Index i, Index j) { return static_cast<std::uint64_t>(i) * static_cast<std::uint64_t>(n) + j; };
  for (std::size_t p = 0; p < pairs.size(); ++p) index.emplace(key(pairs[p].first, pairs[p].second), p);
  // 2. unite pairs adjacent along both fibers
  UnionFind uf(static_cast<Index>(pairs.size()));
  std::vector<Index> fI(pairs.size()), fJ(pairs.size());
  for (std::size_t p = 0; p < pairs.size(); ++p) {
    fI[p] = net.fiberOf(pairs[p].first);
    fJ[p] = net.fiberOf(pairs[p].second);
  }
  for (std::size_t p = 0; p < pairs.size(); ++p) {
    const auto [i, j] = pairs[p];
    for (int di = -1; di <= 1; ++di)
      for (int dj = -1; dj <= 1; ++dj) {
        const Index k = i + di, l = j + dj;
        if ((di == 0 && dj == 0) || k < 0 || l < 0 || k >= n || l >= n) continue;
        const Index a = std::min(k, l), b = std::max(k, l);
        auto it = index.find(key(a, b));
        if (it == index.end()) continue;
        const std::size_t q = it->second;
        // same pair of fibers, matched in the same roles
        if (net.fiberOf(k) == fI[p] && net.fiberOf(l) == fJ[p] && fI[q] == fI[p] && fJ[q] == fJ[p])
          uf.unite(static_cast<Index>(p), static_cast<Index>(q));
      }
  }
  ContactStats s;
  s.numClosePairs = static_cast<Index>(pairs.size());
  s.perFiberCounts.assign(net.numFibers(), 0);
  std::vector<Index> size(pairs.size(), 0);
  for (std::size_t p = 0; p < pairs.size(); ++p) ++size[uf.find(static_cast<Index>(p))];
  // cross-link: each contact's closest pair (the first in (i, j) order among equal distances)
  std::vector<std::size_t> closest(pairs.size());
  std::vector<Real> closestR2(pairs.size(), std::numeric_limits<Real>::infinity());
  for (std::size_t p = 0; p < pairs.size(); ++p) {
    const std::size_t root = static_cast<std::size_t>(uf.find(static_cast<Index>(p)));
    const Real r2 = cell.minImage(net.pos[pairs[p].second] - net.pos[pairs[p].first]).squaredNorm();
    if (r2 < closestR2[root]) {
      closestR2[root] = r2;
      closest[root] = p;
    }
  }
  for (std::size_t p = 0; p < pairs.size(); ++p) {
    if (uf.find(static_cast<Index>(p)) != static_cast<Index>(p)) continue;
    s.contacts.push_back(Contact{pairs[p].first, pairs[p].second, fI[p], fJ[p], size[p],
                                 pairs[closest[p]].first, pairs[closest[p]].second});  // (cross-link: closest pair)
    ++s.perFiberCounts[fI[p]];
    ++s.perFiberCounts[fJ[p]];
  }
  s.numContacts = static_cast<Index>(s.contacts.size());
  s.perFiber = 2.0 * static_cast<Real>(s.numContacts) / static_cast<Real>(net.numFibers());
  return s;
}

Real maxStretchStrain(const FiberNetwork& net) {
  const Real D = net.params().D;
  Real m = 0;
  for (Index f = 0; f < net.numFibers(); ++f)
    for (Index i = net.fiberOffsets()[f]; i + 1 < net.fiberOffsets()[f + 1]; ++i)
      m = std::max(m, std::abs((net.pos[i + 1] - net.pos[i]).norm() / D - 1));
  return m;
}

}  // namespace yadefiber
