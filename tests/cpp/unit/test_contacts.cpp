// Unit tests of countContacts (Contacts.hpp) on hand-built configurations whose contact
// count is known by construction. Tier: unit.
#include "core/Contacts.hpp"

#include <gtest/gtest.h>

using namespace yadefiber;

namespace {

/// n nodes from `start`, spaced D = 1 along `dir`.
std::vector<Vec3> line(const Vec3& start, const Vec3& dir, Index n) {
  std::vector<Vec3> v;
  for (Index k = 0; k < n; ++k) v.push_back(start + static_cast<Real>(k) * dir.normalized());
  return v;
}

/// Hairpin of 11 nodes: arm 0..4 along +x at y = 0, a turn node, arm 6..10 back along -x at
/// y = gap; node k faces node 10 - k at distance gap (k = 0..4, including (4, 6) two apart).
std::vector<Vec3> hairpin(const Vec3& o, Real gap) {
  std::vector<Vec3> v = line(o, Vec3::UnitX(), 5);
  v.push_back(o + Vec3(4 + std::sqrt(1 - 0.25 * gap * gap), 0.5 * gap, 0));
  for (Index k = 0; k < 5; ++k) v.push_back(o + Vec3(4 - k, gap, 0));
  return v;
}

struct ContactRow {
  const char* name;
  std::vector<std::vector<Vec3>> fibers;  // D = 1, cell edge 20
  Index contacts, closePairs;
  std::vector<Index> perFiber;
};

}  // namespace

TEST(Contacts, HandBuiltConfigurations) {
  const Vec3 c(10, 10, 10);
  const Vec3 X = Vec3::UnitX(), Y = Vec3::UnitY(), Z = Vec3::UnitZ();
  auto parallel = [&](Index k) {
    // B (k nodes) lies 0.9 D beside nodes 1..k of A (8 nodes): k close pairs, one contact
    return std::vector<std::vector<Vec3>>{line(c, X, 8), line(c + X + 0.9 * Y, X, k)};
  };
  const ContactRow rows[] = {
      {"one crossing, node on node", {line(c - 2 * X, X, 5), line(c - 2 * Y + 0.9 * Z, Y, 5)}, 1, 1, {1, 1}},
      // B's nodes straddle A's node 2: A2-B2 and A2-B3 at sqrt(0.25 + 0.09) D, one contact
      {"one crossing, two close pairs", {line(c - 2 * X, X, 5), line(c - 2.5 * Y + 0.3 * Z, Y, 6)}, 1, 2, {1, 1}},
      {"parallel, touching along 1 node", parallel(1), 1, 1, {1, 1}},
      {"parallel, touching along 3 nodes", parallel(3), 1, 3, {1, 1}},
      {"parallel, touching along 6 nodes", parallel(6), 1, 6, {1, 1}},
      {"fiber touching two others",
       {line(c - 4 * X, X, 9), line(c - 3 * X - 2 * Y + 0.9 * Z, Y, 5), line(c + 3 * X - 2 * Y - 0.9 * Z, Y, 5)},
       2, 2, {2, 1, 1}},
      {"crossing at 0.995 D (counted, < 0.996 D)", {line(c - 2 * X, X, 5), line(c - 2 * Y + 0.995 * Z, Y, 5)}, 1, 1, {1, 1}},
      {"crossing at 0.997 D (not counted)", {line(c - 2 * X, X, 5), line(c - 2 * Y + 0.997 * Z, Y, 5)}, 0, 0, {0, 0}},
      // A along y at x = 19.55, B along z at x = 0.45: minimum-image distance 0.9 D
      {"across the periodic boundary", {line(Vec3(19.55, 8, 10), Y, 5), line(Vec3(0.45, 10, 8), Z, 5)}, 1, 1, {1, 1}},
      // the same, B given unwrapped one cell further (x = 20.45)
      {"across the boundary, unwrapped", {line(Vec3(19.55, 8, 10), Y, 5), line(Vec3(20.45, 10, 8), Z, 5)}, 1, 1, {1, 1}},
      {"folded fiber touching itself", {hairpin(c, 0.9)}, 1, 5, {2}},
      {"hairpin with open arms (gap 1.2)", {hairpin(c, 1.2)}, 0, 0, {0}},
      {"far apart", {line(c, X, 5), line(c + 3 * Z, X, 5)}, 0, 0, {0, 0}},
  };
  for (const auto& row : rows) {
    SCOPED_TRACE(row.name);
    std::vector<Vec3> pos;
    std::vector<Index> off{0};
    for (const auto& f : row.fibers) {
      pos.insert(pos.end(), f.begin(), f.end());
      off.push_back(static_cast<Index>(pos.size()));
    }
    FiberParams p;
    FiberNetwork net(PeriodicCell(20 * Mat3::Identity()), pos, off, p);
    const ContactStats s = countContacts(net, 0.996);
    EXPECT_EQ(s.numContacts, row.contacts);
    EXPECT_EQ(s.numClosePairs, row.closePairs);
    EXPECT_EQ(s.perFiberCounts, row.perFiber);
    EXPECT_EQ(static_cast<Index>(s.contacts.size()), row.contacts);
    EXPECT_DOUBLE_EQ(s.perFiber, 2.0 * row.contacts / static_cast<Real>(row.fibers.size()));
    Index grouped = 0;
    for (const auto& ct : s.contacts) grouped += ct.numPairs;
    EXPECT_EQ(grouped, row.closePairs);
  }
}

TEST(Contacts, RejectsBadEffectiveDiameter) {
  FiberParams p;
  FiberNetwork net(PeriodicCell(10 * Mat3::Identity()), {Vec3(1, 1, 1), Vec3(2, 1, 1)}, {0, 2}, p);
  EXPECT_THROW(countContacts(net, 0.0), std::invalid_argument);
  EXPECT_THROW(countContacts(net, 1.5), std::invalid_argument);
  EXPECT_NO_THROW(countContacts(net, 1.0));
}

TEST(Contacts, MaxStretchStrain) {
  FiberParams p;
  FiberNetwork net(PeriodicCell(10 * Mat3::Identity()), {Vec3(1, 1, 1), Vec3(2.1, 1, 1), Vec3(2.1, 1.95, 1)},
                   {0, 3}, p);
  EXPECT_NEAR(maxStretchStrain(net), 0.1, 1e-12);
}
