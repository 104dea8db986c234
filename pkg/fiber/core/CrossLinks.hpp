// yade-fiber: cross-links, permanent bonds between node pairs of touching fibers (the bond
// store and how bonds are made from contacts; their forces are in forces/CrossLinkForces.hpp).
#pragma once

#include "core/Types.hpp"

#include <cstdint>
#include <vector>

namespace yadefiber {

class FiberNetwork;

/// One cross-link: nodes i < j and the rest length r0 (length; the distance at creation).
struct CrossLink {
  Index i, j;
  Real r0;
};

/// The cross-links of a network: a list of bonds sharing one stiffness K_X (energy), and for
/// the force pass the same bonds seen from each node (compressed rows: node i's entries are
/// nodeBegin()[i] .. nodeBegin()[i+1]-1, each the other node and the bond's rest length, in
/// ascending order of the other node). A node sums its own bonds' forces in that order, so that
/// its force does not depend on which thread computes it or on the blocks' order. A network
/// without cross-links holds empty arrays (empty() is the force pass's only test).
///
/// Energy of a bond (see law::crossLink): E = K_X/2 ((r - r0)/D)^2, r the minimum-image
/// distance of its nodes, the stretch law's form K_S/2 (1 - r/D)^2 with the rest length r0.
class CrossLinks {
 public:
  bool empty() const { return bonds_.empty(); }
  Index size() const { return static_cast<Index>(bonds_.size()); }
  const std::vector<CrossLink>& bonds() const { return bonds_; }
  /// The bonds' stiffness K_X (energy, finite and >= 0; default 1).
  Real KX() const { return KX_; }
  void setKX(Real KX);
  /// Replace the bonds of a network of numNodes nodes. Each bond is validated (0 <= i < j <
  /// numNodes, r0 finite and >= 0) and no node pair may be bonded twice (std::invalid_argument
  /// naming the bond). Kept in the given order, which is the order of energies and the virial.
  void assign(std::vector<CrossLink> bonds, Index numNodes);
  /// Add bonds (validated as assign); those between a node pair already bonded are skipped.
  /// Returns how many were added.
  Index add(const std::vector<CrossLink>& bonds, Index numNodes);
  void clear();
  /// Follow a renumbering of the nodes (new node of old node k: newOf[k]).
  void renumber(const std::vector<Index>& newOf);

  /// Node i's bonds: entries nodeBegin()[i] .. nodeBegin()[i+1]-1 of partners() and
  /// restLengths() (nodeBegin() is empty when there is no bond).
  const std::vector<std::uint64_t>& nodeBegin() const { return nodeBegin_; }
  const std::vector<Index>& partners() const { return partner_; }
  const std::vector<Real>& restLengths() const { return rest_; }
  /// Bytes held by the bonds and their per-node rows (for memory accounting).
  std::size_t bytes() const {
    return bonds_.capacity() * sizeof(CrossLink) + nodeBegin_.capacity() * sizeof(std::uint64_t) +
           partner_.capacity() * sizeof(Index) + rest_.capacity() * sizeof(Real);
  }

 private:
  std::vector<CrossLink> bonds_;
  Real KX_ = 1;
  std::vector<std::uint64_t> nodeBegin_;
  std::vector<Index> partner_;
  std::vector<Real> rest_;
  void buildRows(Index numNodes);
};

/// Turn contacts of the network into cross-links (added to net.crossLinks; returns how many
/// were made). The contacts are those of countContacts(net, effectiveDiameter) (Contacts.hpp):
/// one per fiber-fiber contact, however many close node pairs make it. Each chosen contact is
/// bonded by its closest node pair (Contact::closestI, closestJ), with the rest length their
/// minimum-image distance now. fraction in [0, 1]: round(fraction C) of the C contacts, drawn
/// uniformly without replacement by a 64-bit Mersenne twister seeded with seed (the same
/// choice on every machine); fraction 1 takes all of them (the seed is then not used).
/// selfContacts: whether contacts of a fiber with itself (a fold touching the fiber) are
/// candidates too (they count in C when they are). A contact whose pair is already bonded is
/// skipped. Validates fraction (in [0, 1]) and effectiveDiameter (in (0, D]).
Index crossLinkContacts(FiberNetwork& net, Real fraction, std::uint64_t seed, Real effectiveDiameter,
                        bool selfContacts = true);

}  // namespace yadefiber
