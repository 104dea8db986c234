// The block force pass against the laws: its bookkeeping (bond and triple slots, fiber ends
// anywhere in a vector of lanes and at block boundaries, the atan series and the atan2
// recomputation) gives every node exactly the terms of law::Stretch and law::Bend, summed in
// the documented order. The laws with the AVX-512 lane type give in each lane the bits they
// give for Real.
#include "core/FiberNetwork.hpp"
#include "forces/ForceLaws.hpp"
#include "forces/simd/LaneAvx512.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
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

// Each law with the lane type simd::D8 against the law for Real on each lane's geometry, bit for
// bit (every value of the terms: forces, 1/r^2, energies, the beyond-series mask): random bonds
// and pairs, and the hard ones (coincident nodes, exactly straight and folded triples, triples
// beyond the series, bonds and triples that do not exist). Bend both ways: the series in every
// lane (beyondSeries false) and atan2 (true).
TEST(ForceLaws, Avx512LaneTypeGivesTheScalarBits) {
#if !defined(YADEFIBER_FF_AVX512)
  GTEST_SKIP() << "built without AVX-512";
#else
  using simd::D8;
  using simd::M8;
  std::mt19937_64 rng(13);
  std::uniform_real_distribution<Real> u(-1, 1);
  const law::Stretch stretch(1, 1.7);
  const law::Bend bend(0.6);
  const law::Hertz hertz(1, 2.3);
  auto same = [](Real a, Real b) { return std::memcmp(&a, &b, sizeof(Real)) == 0; };
  auto lanes = [](const Real (&v)[8]) { return D8(_mm512_loadu_pd(v)); };
  auto lane = [](D8 a, int l) {
    alignas(64) Real v[8];
    _mm512_store_pd(v, a.v);
    return v[l];
  };
  auto sameV3 = [&](const law::V3<D8>& a, const law::V3<Real>& b, int l) {
    return same(lane(a.x, l), b.x) && same(lane(a.y, l), b.y) && same(lane(a.z, l), b.z);
  };
  Index differ = 0;
  for (int group = 0; group < 64; ++group) {
    Real p[3][8], q[3][8], push[8];
    std::uint8_t exists = 0;
    for (int l = 0; l < 8; ++l) {
      const int kind = (group + l) % 8;
      Vec3 a(u(rng), u(rng), u(rng)), b = a + 0.3 * Vec3(u(rng), u(rng), u(rng));  // bent, mostly beyond
      if (kind == 1) b = a + 1e-3 * Vec3(u(rng), u(rng), u(rng));                      // the series
      if (kind == 2) a = Vec3::Zero();                                                   // coincident
      if (kind == 3) a = b = Vec3(1, -2, 3);                                              // exactly straight
      if (kind == 4) {  // exactly folded
        b = Vec3(-1, 0, 2);
        a = -b;
      }
      if (kind == 5) a = b = Vec3::Zero();
      for (int k = 0; k < 3; ++k) {
        p[k][l] = a[k];
        q[k][l] = b[k];
      }
      push[l] = l % 2 ? 1 : -1;
      if (kind != 6) exists |= static_cast<std::uint8_t>(1u << l);
    }
    const law::V3<D8> P{lanes(p[0]), lanes(p[1]), lanes(p[2])}, Q{lanes(q[0]), lanes(q[1]), lanes(q[2])};
    const M8 E{exists};
    const law::Stretch::Term<D8> sp = stretch(P, law::dot(P, P), E), sq = stretch(Q, law::dot(Q, Q), E);
    const law::Bend::Geometry<D8> g = law::Bend::geometry(P, Q);
    const law::V3<D8> H{0.3 * Q.x, 0.3 * Q.y, 0.3 * Q.z};  // (touching: r < D)
    const law::Hertz::Term<D8> h = hertz(H, law::dot(H, H), lanes(push));
    for (bool beyondSeries : {false, true}) {
      const law::Bend::Term<D8, M8> t = bend(P, Q, g, sp.ir2, sq.ir2, E, beyondSeries);
      for (int l = 0; l < 8; ++l) {
        const law::V3<Real> pl{p[0][l], p[1][l], p[2][l]}, ql{q[0][l], q[1][l], q[2][l]};
        const bool el = (exists >> l) & 1;
        const law::Stretch::Term<Real> spl = stretch(pl, law::dot(pl, pl), el), sql = stretch(ql, law::dot(ql, ql), el);
        const law::Bend::Term<Real, bool> tl =
            bend(pl, ql, law::Bend::geometry(pl, ql), spl.ir2, sql.ir2, el, beyondSeries);
        const law::V3<Real> hq{0.3 * ql.x, 0.3 * ql.y, 0.3 * ql.z};
        const law::Hertz::Term<Real> hl = hertz(hq, law::dot(hq, hq), push[l]);
        const bool ok = sameV3(sp.fj, spl.fj, l) && same(lane(sp.ir2, l), spl.ir2) && same(lane(sp.energy, l), spl.energy) &&
                        sameV3(t.fa, tl.fa, l) && sameV3(t.fb, tl.fb, l) && same(lane(t.energy, l), tl.energy) &&
                        ((t.beyond.bits >> l) & 1) == tl.beyond && sameV3(h.fj, hl.fj, l) && same(lane(h.energy, l), hl.energy);
        if (!ok && ++differ <= 5)
          ADD_FAILURE() << "group " << group << " lane " << l << (beyondSeries ? " (atan2)" : " (series)");
      }
    }
  }
  EXPECT_EQ(differ, 0);
#endif
}
