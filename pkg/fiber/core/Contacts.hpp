// yade-fiber: contact counting (the reference's contacts per fiber).
#pragma once

#include "core/FiberNetwork.hpp"

#include <array>

namespace yadefiber {

/// One contact: the lowest-index close node pair (i < j) that represents it, its fibers,
/// and how many close node pairs it groups; closestI < closestJ: its closest node pair (the
/// lowest-index one among equally close pairs), the pair a cross-link bonds (CrossLinks.hpp).
struct Contact {
  Index i, j, fiberI, fiberJ, numPairs;
  Index closestI = -1, closestJ = -1;  // (cross-link: the pair crossLinkContacts bonds)
};

struct ContactStats {
  Index numContacts = 0;    ///< C: distinct contacts (self-contacts included)
  Index numClosePairs = 0;  ///< non-consecutive node pairs closer than the effective diameter
  Real perFiber = 0;        ///< z = 2 C / N_F: every contact counts for both its fibers
  std::vector<Index> perFiberCounts;  ///< contacts each fiber takes part in (self: 2)
  std::vector<Contact> contacts;
};

/// Contacts of the network, per the rule:
///  1. a close pair is a non-consecutive node pair (i, j) with minimum-image distance
///     r < effectiveDiameter (default 0.996 D in the reference);
///  2. two close pairs (i, j) and (k, l), i < j, k < l, belong to one contact when fiber(i) =
///     fiber(k), fiber(j) = fiber(l), |i - k| <= 1 and |j - l| <= 1 (adjacent along both
///     fibers), and the relation is closed transitively (union-find). The same rule applies
///     to pairs of one fiber (a fold or loop touching itself).
/// Each fiber-fiber contact then counts once whatever the number of node pairs that make it.
ContactStats countContacts(FiberNetwork& net, Real effectiveDiameter);

/// Largest |r/D - 1| over consecutive node pairs.
Real maxStretchStrain(const FiberNetwork& net);

}  // namespace yadefiber
