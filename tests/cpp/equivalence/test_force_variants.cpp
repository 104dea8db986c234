// The block force pass against the laws, and its forms against each other: the bookkeeping
// of the bonded pass (bond and triple slots, fiber ends anywhere in a vector of lanes and at
// block boundaries, the atan series and the atan2 recomputation) gives every node exactly the
// terms of law::Stretch and law::Bend, summed in the documented order, in the loops and in
// the AVX-512 pass; and the two give the same bits on every kind of slot. The laws with the
// AVX-512 lane type give in each lane the bits they give for Real.
#include "core/FiberNetwork.hpp"
#include "core/NetworkGenerator.hpp"
#include "forces/BlockPasses.hpp"
#include "forces/ForceLaws.hpp"
#include "forces/ForcePassVariants.hpp"
#include "forces/simd/LaneAvx512.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <memory>
#include <random>
#include <string>

using namespace yadefiber;

namespace {

law::V3<Real> sub(const Vec3& a, const Vec3& b) { return law::v3(a - b); }

const char* passName(BondedPass b) { return b == BondedPass::Loops ? "loops" : "default pass"; }

/// Nodes and fiber offsets.
struct Chains {
  std::vector<Vec3> pos;
  std::vector<Index> off{0};
  void fiber(const std::vector<Vec3>& nodes) {
    pos.insert(pos.end(), nodes.begin(), nodes.end());
    off.push_back(static_cast<Index>(pos.size()));
  }
};

/// Every kind of slot: fibers of 1 to 12 nodes and long ones, nearly straight triples (the
/// series), bent ones beyond the series (atan2), folded ones (p.q < 0), exactly straight ones,
/// coincident consecutive nodes, and a last block that is not a multiple of eight nodes. The
/// geometry is counted, so that no kind goes untested.
Chains hardSlots() {
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<Real> u(-1, 1);
  Chains c;
  int straight = 0, series = 0, beyond = 0, folded = 0, coincident = 0;
  for (int f = 0; c.pos.size() < 1400; ++f) {
    const Index len = f % 13 == 12 ? 60 : 1 + f % 12;
    Vec3 x(20 * u(rng) + 20, 20 * u(rng) + 20, 20 * u(rng) + 20), dir = Vec3(u(rng), u(rng), u(rng)).normalized();
    std::vector<Vec3> nodes;
    for (Index k = 0; k < len; ++k) {
      nodes.push_back(x);
      const int kind = (f + static_cast<int>(k)) % 9;
      Vec3 next = dir;
      if (kind == 1) next = (dir + 1e-3 * Vec3(u(rng), u(rng), u(rng))).normalized();  // series
      if (kind == 2) next = (dir + 0.5 * Vec3(u(rng), u(rng), u(rng))).normalized();   // beyond
      if (kind == 3) next = (-dir + 0.3 * Vec3(u(rng), u(rng), u(rng))).normalized();  // folded
      const Real length = kind == 4 ? 0.0 : 1 + 0.1 * u(rng);                           // coincident
      const Real cs = next.dot(dir);
      if (k + 1 < len && k > 0) {
        if (kind == 4) ++coincident;
        else if (kind == 0) ++straight;
        else if (cs < 0) ++folded;
        else if (cs > std::cos(0.12)) ++series;
        else ++beyond;
      }
      x += length * next;
      if (length > 0) dir = next;
    }
    c.fiber(nodes);
  }
  EXPECT_NE(c.pos.size() % 8, 0u);
  EXPECT_GT(straight, 10);
  EXPECT_GT(series, 10);
  EXPECT_GT(beyond, 10);
  EXPECT_GT(folded, 10);
  EXPECT_GT(coincident, 10);
  return c;
}

FiberParams bondedOnly() {
  FiberParams p;
  p.KS = 1.7;
  p.KB = 0.6;
  p.KI = 0;
  return p;
}

/// The bonded forces of every block (bondedForces, in the chosen form) of the network, the
/// block scratch filled with NaN before each block (a value the pass did not write would show).
std::vector<Real> blockBondedForces(FiberNetwork& net, BondedPass pass) {
  variants::setBondedPass(net, pass);
  const PositionView view{net.pos.data()->data(), 0, nullptr, 0, 0};
  auto s = std::make_unique<BlockScratch>();
  const Index n = net.numNodes();
  std::vector<Real> g;
  for (Index lo = 0; lo < n; lo += kBlock) {
    const Index hi = std::min(n, lo + kBlock);
    std::memset(static_cast<void*>(s.get()), 0xff, sizeof(BlockScratch));
    bondedForces(net, view, lo, hi, *s);
    g.insert(g.end(), s->gx, s->gx + (hi - lo));
    g.insert(g.end(), s->gy, s->gy + (hi - lo));
    g.insert(g.end(), s->gz, s->gz + (hi - lo));
  }
  variants::setBondedPass(net, BondedPass::Auto);
  return g;
}

/// Nodes at which the forms differ in a bit (the first few reported).
Index bitsDiffer(const std::vector<Real>& a, const std::vector<Real>& b, const std::string& what) {
  EXPECT_EQ(a.size(), b.size()) << what;
  Index differ = 0;
  for (std::size_t k = 0; k < std::min(a.size(), b.size()); ++k)
    if (std::memcmp(&a[k], &b[k], sizeof(Real)) != 0 && ++differ <= 5)
      ADD_FAILURE() << what << ", value " << k << ": the loops " << a[k] << ", the AVX-512 pass " << b[k];
  return differ;
}

}  // namespace

// Each form of the bonded pass (the loops, and the default: the AVX-512 pass where built) on the
// hard slots. K_I = 0: the Hertz terms are zeros.
TEST(ForcePass, BondedForcesAreTheLawsTermsInOrder) {
  const Chains c = hardSlots();
  const std::vector<Vec3>& pos = c.pos;
  const std::vector<Index>& off = c.off;
  const FiberParams p = bondedOnly();
  FiberNetwork net(PeriodicCell(40 * Mat3::Identity()), pos, off, p);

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
  for (BondedPass pass : {BondedPass::Auto, BondedPass::Loops}) {
    SCOPED_TRACE(passName(pass));
    variants::setBondedPass(net, pass);
    net.computeForces();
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
}

// The AVX-512 bonded pass against the loops, bit for bit (memcmp: signed zeros count), block by
// block, on networks with every kind of slot: the hard slots above; fibers of one node at the
// start and end of the network and of a block; networks of 1 to 17 nodes and last blocks of
// every size modulo 8; coincident nodes (r = 0), one and two in a row; exactly straight and
// exactly folded triples (p x q = 0 exactly: integer coordinates), along the axes and
// diagonals in both directions; zigzags beyond the series in all eight lanes of a vector.
TEST(ForcePass, Avx512BondedPassGivesTheLoopsBits) {
  if (!variants::kBondedPassAvx512) GTEST_SKIP() << "built without AVX-512: the loops only";
  std::vector<std::pair<std::string, Chains>> cases;
  cases.emplace_back("hard slots", hardSlots());
  for (Index n : {1, 2, 3, 5, 8, 9, 16, 17}) {  // one fiber of n nodes, bent beyond the series
    Chains c;
    std::vector<Vec3> nodes;
    for (Index k = 0; k < n; ++k) nodes.emplace_back(0.9 * k, 0.5 * (k % 2), 0.1 * k * k);
    c.fiber(nodes);
    cases.emplace_back("one fiber of " + std::to_string(n) + " nodes", c);
  }
  {  // exactly straight and exactly folded triples, coincident nodes, isolated nodes
    Chains c;
    c.fiber({Vec3(1, 1, 1)});
    const std::vector<Vec3> dirs{Vec3(1, 0, 0), Vec3(0, -1, 0),  Vec3(0, 0, 1),  Vec3(-1, 0, 0),
                                 Vec3(1, 2, -3), Vec3(-2, -1, 1), Vec3(0, 3, 4), Vec3(-1, -1, -1)};
    Vec3 x0(5, 5, 5);
    for (std::size_t d = 0; d < dirs.size(); ++d) {
      const Vec3 p = dirs[d];
      std::vector<Vec3> straight, folded, coincident;
      for (int k = 0; k < 7; ++k) straight.push_back(x0 + k * p);
      for (int k = 0; k < 9; ++k) folded.push_back(x0 + (k % 2) * p);
      for (int k = 0; k < 6 + static_cast<int>(d); ++k) coincident.push_back(x0 + (k / 2 + (k > 3 ? 1 : 0)) * p);
      c.fiber(straight);
      c.fiber(folded);
      c.fiber({x0});
      c.fiber(coincident);
      x0 += Vec3(1, 2, 3);
    }
    c.fiber({Vec3(2, 2, 2), Vec3(2, 2, 2), Vec3(2, 2, 2)});  // three coincident: p = q = 0
    c.fiber({Vec3(3, 3, 3)});
    cases.emplace_back("straight, folded, coincident", c);
  }
  {  // zigzags: every triple beyond the series, also the sharply bent (~170 degrees)
    std::mt19937_64 rng(3);
    std::uniform_real_distribution<Real> u(-1, 1);
    Chains c;
    for (int f = 0; f < 40; ++f) {
      std::vector<Vec3> nodes;
      Vec3 x(10 + u(rng), 10 + u(rng), 10 + u(rng));
      for (int k = 0; k < 3 + f; ++k) {
        nodes.push_back(x);
        const Real sharp = f % 2 ? 0.1 : 1.0;
        x += Vec3(k % 2 ? sharp : -sharp, 1 + 0.3 * u(rng), 0.2 * u(rng));
      }
      c.fiber(nodes);
    }
    cases.emplace_back("zigzags", c);
  }
  for (Index last = 1; last <= 16; ++last) {  // two full blocks and a last block of `last` nodes,
    Chains c;                                  // single nodes at the block boundaries
    std::mt19937_64 rng(static_cast<std::uint64_t>(last));
    std::uniform_real_distribution<Real> u(-1, 1);
    const Index n = 2 * kBlock + last;
    std::vector<Vec3> nodes;
    for (Index i = 0; i < n; ++i) {
      nodes.emplace_back(0.95 * static_cast<Real>(i) + 0.2 * u(rng), 0.3 * u(rng), 0.3 * u(rng));
      const bool end = i + 1 == n || i + 1 == kBlock || i + 1 == kBlock + 1 || (i + 2) % 11 == 0;
      if (end) {
        c.fiber(nodes);
        nodes.clear();
      }
    }
    cases.emplace_back("last block of " + std::to_string(last) + " nodes", c);
  }
  const FiberParams p = bondedOnly();
  for (auto& [name, c] : cases) {
    SCOPED_TRACE(name);
    FiberNetwork net(PeriodicCell(40 * Mat3::Identity()), c.pos, c.off, p);
    const std::vector<Real> loops = blockBondedForces(net, BondedPass::Loops);
    const std::vector<Real> simd = blockBondedForces(net, BondedPass::Auto);
    EXPECT_EQ(bitsDiffer(loops, simd, name), 0);
  }
}

// The whole force pass (bonded and Hertz) of a random network at alpha = 50, its nodes moved
// off the straight lines (triples in and beyond the series, touching pairs), in both forms.
TEST(ForcePass, Avx512BondedPassGivesTheLoopsForcesOnARandomNetwork) {
  if (!variants::kBondedPassAvx512) GTEST_SKIP() << "built without AVX-512: the loops only";
  auto net = randomNetwork(60, 50, 0.3, 5, FiberParams());
  std::mt19937_64 rng(11);
  std::normal_distribution<Real> g(0, 0.08);
  for (Vec3& x : net->pos) x += Vec3(g(rng), g(rng), g(rng));
  std::vector<Real> forces[2];
  for (BondedPass pass : {BondedPass::Loops, BondedPass::Auto}) {
    variants::setBondedPass(*net, pass);
    net->computeForces();
    std::vector<Real>& to = forces[pass == BondedPass::Auto ? 1 : 0];
    for (const Vec3& f : net->force) to.insert(to.end(), f.data(), f.data() + 3);
  }
  Real fmax = 0;
  for (Real f : forces[0]) fmax = std::max(fmax, std::abs(f));
  EXPECT_GT(fmax, 0.1);  // (forces that are not all zeros)
  EXPECT_EQ(bitsDiffer(forces[0], forces[1], "random network"), 0);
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
