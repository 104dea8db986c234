// The block force pass against the laws: its bookkeeping (bond and triple slots, fiber ends
// anywhere in a vector of lanes and at block boundaries, the atan series and the atan2
// recomputation) gives every node exactly the terms of law::Stretch and law::Bend, summed in
// the documented order.
#include "core/FiberNetwork.hpp"
#include "forces/ForceLaws.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

using namespace yadefiber;

namespace {

law::V3<Real> sub(const Vec3& a, const Vec3& b) { return law::v3(a - b); }

}  // namespace

// Every kind of slot: fibers of 1 to 12 nodes and long ones, nearly straight triples (the
// series), bent ones beyond the series (atan2), folded ones (p.q < 0), exactly straight ones,
// coincident consecutive nodes, and a last block that is not a multiple of eight nodes. The
// geometry is counted, so that no kind goes untested. K_I = 0: the Hertz terms are zeros.
TEST(ForcePass, BondedForcesAreTheLawsTermsInOrder) {
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<Real> u(-1, 1);
  std::vector<Vec3> pos;
  std::vector<Index> off{0};
  int straight = 0, series = 0, beyond = 0, folded = 0, coincident = 0;
  for (int f = 0; pos.size() < 1400; ++f) {
    const Index len = f % 13 == 12 ? 60 : 1 + f % 12;
    Vec3 x(20 * u(rng) + 20, 20 * u(rng) + 20, 20 * u(rng) + 20), dir = Vec3(u(rng), u(rng), u(rng)).normalized();
    for (Index k = 0; k < len; ++k) {
      pos.push_back(x);
      const int kind = (f + static_cast<int>(k)) % 9;
      Vec3 next = dir;
      if (kind == 1) next = (dir + 1e-3 * Vec3(u(rng), u(rng), u(rng))).normalized();  // series
      if (kind == 2) next = (dir + 0.5 * Vec3(u(rng), u(rng), u(rng))).normalized();   // beyond
      if (kind == 3) next = (-dir + 0.3 * Vec3(u(rng), u(rng), u(rng))).normalized();  // folded
      const Real length = kind == 4 ? 0.0 : 1 + 0.1 * u(rng);                           // coincident
      const Real c = next.dot(dir);
      if (k + 1 < len && k > 0) {
        if (kind == 4) ++coincident;
        else if (kind == 0) ++straight;
        else if (c < 0) ++folded;
        else if (c > std::cos(0.12)) ++series;
        else ++beyond;
      }
      x += length * next;
      if (length > 0) dir = next;
    }
    off.push_back(static_cast<Index>(pos.size()));
  }
  ASSERT_NE(pos.size() % 8, 0u);
  EXPECT_GT(straight, 10);
  EXPECT_GT(series, 10);
  EXPECT_GT(beyond, 10);
  EXPECT_GT(folded, 10);
  EXPECT_GT(coincident, 10);
  FiberParams p;
  p.KS = 1.7;
  p.KB = 0.6;
  p.KI = 0;
  FiberNetwork net(PeriodicCell(40 * Mat3::Identity()), pos, off, p);
  net.computeForces();

  // node i gets +s of bond i-1, -s of bond i, fb of triple i-1, -(fa + fb) of triple i and fa
  // of triple i+1, in this order (zero where the term does not exist)
  const law::Stretch stretch(p.D, p.KS);
  const law::Bend bend(p.KB);
  const law::V3<Real> zero{0, 0, 0};
  const Index n = net.numNodes();
  std::vector<law::V3<Real>> s(n, zero), fa(n, zero), fb(n, zero);  // bond i (i, i+1), triple at i
  for (Index f = 0; f < net.numFibers(); ++f)
    for (Index i = off[f]; i + 1 < off[f + 1]; ++i) {
      const law::V3<Real> b = sub(pos[i + 1], pos[i]);
      s[i] = stretch(b, law::dot(b, b), true).fj;
      if (i == off[f]) continue;
      const law::V3<Real> a = sub(pos[i], pos[i - 1]);
      const law::Bend::Term<Real, bool> t =
          bend(a, b, law::Bend::geometry(a, b), stretch(a, law::dot(a, a), true).ir2,
               stretch(b, law::dot(b, b), true).ir2, true);
      fa[i] = t.fa;
      fb[i] = t.fb;
    }
  auto at = [n](const std::vector<law::V3<Real>>& v, Index i) { return i >= 0 && i < n ? v[i] : law::V3<Real>{0, 0, 0}; };
  Index differ = 0;
  for (Index i = 0; i < n; ++i) {
    const law::V3<Real> s0 = at(s, i - 1), s1 = at(s, i), b0 = at(fb, i - 1), a1 = at(fa, i), b1 = at(fb, i),
                        a2 = at(fa, i + 1);
    const Vec3 expected((((s0.x - s1.x) + b0.x) - (a1.x + b1.x)) + a2.x, (((s0.y - s1.y) + b0.y) - (a1.y + b1.y)) + a2.y,
                        (((s0.z - s1.z) + b0.z) - (a1.z + b1.z)) + a2.z);
    if (!(expected == net.force[i]) && ++differ <= 5)
      ADD_FAILURE() << "node " << i << ": the pass " << net.force[i].transpose() << ", the laws " << expected.transpose();
  }
  EXPECT_EQ(differ, 0);
}
