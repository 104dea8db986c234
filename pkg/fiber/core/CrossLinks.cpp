#include "core/CrossLinks.hpp"

#include "core/Contacts.hpp"
#include "core/FiberNetwork.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <set>

namespace yadefiber {

void CrossLinks::setKX(Real KX) { requireNonNegative("KX", KX); KX_ = KX; }

namespace {

void validateBond(const CrossLink& b, std::size_t k, Index numNodes) {
  const std::string name = "crossLinks[" + std::to_string(k) + "]";
  if (!(b.i >= 0 && b.i < b.j && b.j < numNodes))
    throwBadParameter(name, "(" + std::to_string(b.i) + ", " + std::to_string(b.j) + ")",
                      "must join nodes i < j in [0, " + std::to_string(numNodes) + ")");
  if (!(std::isfinite(b.r0) && b.r0 >= 0))
    throwBadParameter(name + " rest length", formatReal(b.r0), "must be finite and >= 0");
}

}  // namespace

void CrossLinks::assign(std::vector<CrossLink> bonds, Index numNodes) {
  std::set<std::pair<Index, Index>> seen;
  for (std::size_t k = 0; k < bonds.size(); ++k) {
    validateBond(bonds[k], k, numNodes);
    if (!seen.emplace(bonds[k].i, bonds[k].j).second)
      throwBadParameter("crossLinks[" + std::to_string(k) + "]",
                        "(" + std::to_string(bonds[k].i) + ", " + std::to_string(bonds[k].j) + ")",
                        "bonds a node pair bonded already: at most one cross-link per node pair");
  }
  bonds_ = std::move(bonds);
  buildRows(numNodes);
}

Index CrossLinks::add(const std::vector<CrossLink>& bonds, Index numNodes) {
  for (std::size_t k = 0; k < bonds.size(); ++k) validateBond(bonds[k], k, numNodes);
  std::set<std::pair<Index, Index>> seen;
  for (const CrossLink& b : bonds_) seen.emplace(b.i, b.j);
  Index added = 0;
  for (const CrossLink& b : bonds)
    if (seen.emplace(b.i, b.j).second) {
      bonds_.push_back(b);
      ++added;
    }
  buildRows(numNodes);
  return added;
}

void CrossLinks::clear() {
  bonds_.clear();
  bonds_.shrink_to_fit();
  nodeBegin_ = {};
  partner_ = {};
  rest_ = {};
}

void CrossLinks::renumber(const std::vector<Index>& newOf) {
  if (bonds_.empty()) return;
  for (CrossLink& b : bonds_) {
    const Index i = newOf[b.i], j = newOf[b.j];
    b.i = std::min(i, j);
    b.j = std::max(i, j);
  }
  buildRows(static_cast<Index>(newOf.size()));
}

// Each bond appears in the rows of both its nodes; a row is sorted by the other node (node
// pairs are unique, so the order is total).
void CrossLinks::buildRows(Index numNodes) {
  if (bonds_.empty()) {
    clear();
    return;
  }
  nodeBegin_.assign(numNodes + 1, 0);
  for (const CrossLink& b : bonds_) {
    ++nodeBegin_[b.i + 1];
    ++nodeBegin_[b.j + 1];
  }
  for (Index i = 0; i < numNodes; ++i) nodeBegin_[i + 1] += nodeBegin_[i];
  partner_.assign(2 * bonds_.size(), 0);
  rest_.assign(2 * bonds_.size(), 0);
  std::vector<std::uint64_t> next(nodeBegin_.begin(), nodeBegin_.end() - 1);
  for (const CrossLink& b : bonds_) {
    partner_[next[b.i]] = b.j;
    rest_[next[b.i]++] = b.r0;
    partner_[next[b.j]] = b.i;
    rest_[next[b.j]++] = b.r0;
  }
  std::vector<std::pair<Index, Real>> row;
  for (Index i = 0; i < numNodes; ++i) {
    const std::uint64_t a = nodeBegin_[i], e = nodeBegin_[i + 1];
    if (e - a < 2) continue;
    row.clear();
    for (std::uint64_t k = a; k < e; ++k) row.emplace_back(partner_[k], rest_[k]);
    std::sort(row.begin(), row.end(), [](const auto& x, const auto& y) { return x.first < y.first; });
    for (std::uint64_t k = a; k < e; ++k) {
      partner_[k] = row[k - a].first;
      rest_[k] = row[k - a].second;
    }
  }
}

Index crossLinkContacts(FiberNetwork& net, Real fraction, std::uint64_t seed, Real dEff, bool selfContacts) {
  if (!(std::isfinite(fraction) && fraction >= 0 && fraction <= 1))
    throwBadParameter("fraction", formatReal(fraction), "must be in [0, 1] (the share of the contacts bonded)");
  const ContactStats stats = countContacts(net, dEff);  // (validates effectiveDiameter)
  std::vector<const Contact*> candidates;
  for (const Contact& c : stats.contacts)
    if (selfContacts || c.fiberI != c.fiberJ) candidates.push_back(&c);
  const std::size_t C = candidates.size();
  const std::size_t take = fraction >= 1 ? C : static_cast<std::size_t>(std::llround(fraction * static_cast<Real>(C)));
  // Partial Fisher-Yates shuffle: the first `take` places end up a uniform sample without
  // replacement. The integer in [0, m) is drawn by rejection from the generator's 64 bits (not
  // std::uniform_int_distribution, whose algorithm the standard leaves to the library), so
  // the choice is the same on every machine.
  std::vector<std::size_t> order(C);
  for (std::size_t k = 0; k < C; ++k) order[k] = k;
  if (take < C) {
    std::mt19937_64 rng(seed);
    auto below = [&rng](std::uint64_t m) {
      const std::uint64_t limit = std::numeric_limits<std::uint64_t>::max() - std::numeric_limits<std::uint64_t>::max() % m;
      std::uint64_t u;
      do u = rng();
      while (u >= limit);
      return u % m;
    };
    for (std::size_t k = 0; k < take; ++k) std::swap(order[k], order[k + below(C - k)]);
    std::sort(order.begin(), order.begin() + static_cast<std::ptrdiff_t>(take));  // bonds in contact order
  }
  std::vector<CrossLink> bonds;
  bonds.reserve(take);
  for (std::size_t k = 0; k < take; ++k) {
    const Contact& c = *candidates[order[k]];
    const Real r0 = net.cell().minImage(net.pos[c.closestJ] - net.pos[c.closestI]).norm();
    bonds.push_back(CrossLink{c.closestI, c.closestJ, r0});
  }
  return net.crossLinks.add(bonds, net.numNodes());
}

}  // namespace yadefiber
