// Unit tests of the relaxation engines (FireIntegrator, QuenchedVerletIntegrator) on
// problems with analytic answers: the clamped cantilever of the reference, a bent fiber
// relaxing straight, two crossing fibers pressed together. Tier: unit (< 1 s each).
#include "relax/FireIntegrator.hpp"
#include "core/NetworkGenerator.hpp"
#include "relax/QuenchedVerletIntegrator.hpp"
#include "parallel/ThreadDomains.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <omp.h>
#include <string>

using namespace yadefiber;

namespace {

enum class Engine { Fire, QuenchedVerlet };
const char* engineName(Engine e) { return e == Engine::Fire ? "FIRE" : "QuenchedVerlet"; }

RelaxResult relax(FiberNetwork& net, Engine engine, Real tolerance, Index maxSteps) {
  if (engine == Engine::Fire) {
    // dt0 (dtFactor 0.16) is 0.8 of the Verlet limit 0.5 sqrt(m D^2/K_B) of the bending
    // stencil, so dt_max must stay below 1.25 dt0 (we use 1.2; with the former default 2.5
    // FIRE oscillated between unstable steps and restarts). alphaStart = 0.02 instead of 0.25:
    // with 0.25 the mixing over-damps the slow bending mode and FIRE reached only 13 % of the
    // alpha = 50 deflection in 1e5 steps (measured with dt_max = 1.2 dt0 as well). With these
    // settings it converges in about 600 / 1300 / 6100 steps for alpha = 10 / 20 / 50.
    FireIntegrator fire;
    fire.dtMaxRatio = 1.2;
    fire.alphaStart = 0.02;
    fire.tolerance = tolerance;
    return fire.run(net, maxSteps);
  }
  QuenchedVerletIntegrator qv;
  qv.tolerance = tolerance;
  return qv.run(net, maxSteps);
}

FiberNetwork singleFiber(const std::vector<Vec3>& pos, Real edge, const FiberParams& p) {
  return FiberNetwork(PeriodicCell(edge * Mat3::Identity()), pos, {0, static_cast<Index>(pos.size())}, p);
}

// ---------------------------------------------------------------------------------------
// Cantilever. Nodes: a held ghost g at x = -D, the clamp node 0 (held) at x = 0 and the
// free nodes 1 .. alpha-1 at x = k D; a transverse force F on node alpha - 1.
//
// Discrete solution (small deflection, inextensible bonds): the angular spring at node k
// (k = 0 .. alpha-2) carries the bending moment F (alpha - 1 - k) D, so it turns the chain
// by phi_k = F D (alpha - 1 - k) / K_B. The tip deflection is the sum of the segment slopes
// times D:  delta = D sum_{k=0}^{alpha-2} (alpha - 1 - k) phi_k = F D^2/K_B sum_{j=1}^{n} j^2
// with n = alpha - 1, i.e. delta = F D^2/K_B n (n + 1)(2n + 1)/6.
// The reference's formula F L^3/(3 kappa) with kappa = K_B D/((1 - D/L)(1 - D/2L)) is
// F D^2/K_B m (m - 1)(2m - 1)/6 with m = L/D; the two agree exactly for m = n + 1 = alpha,
// i.e. L = alpha D is the length from the ghost to the tip (alpha segments: the ghost
// segment plus the alpha - 1 bonds of the alpha nodes). The formula is then exact to
// first order in F; what is left are the geometric nonlinearity, O((delta/L)^2), and the
// bond stretch, O(F/K_S). We load to delta = L/100, so both stay far below 1 %, and keep
// K_S = K_B (no need for a stiff bond; a large K_S would only shrink the time step).
struct CantileverRow {
  Index alpha;
  Engine engine;
};

Real cantileverKappa(Real KB, Real D, Real L) { return KB * D / ((1 - D / L) * (1 - D / (2 * L))); }

/// Relaxes the cantilever and returns the tip deflection and the expected one.
std::pair<Real, Real> cantilever(Index alpha, Engine engine, std::vector<Vec3>* finalPos = nullptr) {
  FiberParams p;  // D = K_S = K_B = K_I = 1
  const Real D = p.D, L = alpha * D, kappa = cantileverKappa(p.KB, D, L);
  const Real expected = 0.01 * L;
  const Real F = 3 * kappa * expected / (L * L * L);
  std::vector<Vec3> pos;
  const Vec3 o(2, 5, 5);
  for (Index k = -1; k < alpha; ++k) pos.push_back(o + static_cast<Real>(k) * D * Vec3::UnitX());
  FiberNetwork net = singleFiber(pos, alpha + 10.0, p);
  net.setFixedNodes({0, 1});
  const Index tip = alpha;
  net.setExternalForces({{tip, Vec3(0, F, 0)}});
  // residual 1e-4 of the load: the deflection error is about residual / F of delta
  const RelaxResult r = relax(net, engine, 1e-4 * F * D / p.KB, 400000);
  EXPECT_TRUE(r.converged) << "steps " << r.steps << " residual " << r.residual;
  if (finalPos) *finalPos = net.pos;
  EXPECT_EQ(net.pos[0], pos[0]);
  EXPECT_EQ(net.pos[1], pos[1]);
  return {net.pos[tip].y() - o.y(), expected};
}

}  // namespace

TEST(Cantilever, DiscreteSolutionEqualsReferenceFormulaWithLEqualsAlphaD) {
  for (Index alpha : {2, 10, 20, 50}) {
    const Real n = alpha - 1, L = alpha;
    const Real discrete = n * (n + 1) * (2 * n + 1) / 6;    // delta K_B / (F D^2)
    const Real formula = L * L * L / (3 * cantileverKappa(1, 1, L));
    EXPECT_NEAR(discrete, formula, 1e-12 * formula) << "alpha " << alpha;
  }
}

TEST(Cantilever, DeflectionEqualsFL3Over3Kappa) {
  const CantileverRow rows[] = {{10, Engine::Fire}, {20, Engine::Fire}, {50, Engine::Fire},
                                {10, Engine::QuenchedVerlet}};
  for (const auto& row : rows) {
    SCOPED_TRACE(std::string(engineName(row.engine)) + ", alpha = " + std::to_string(row.alpha));
    const auto [delta, expected] = cantilever(row.alpha, row.engine);
    EXPECT_NEAR(delta, expected, 0.01 * expected) << "delta / expected = " << delta / expected;
  }
}

// ---------------------------------------------------------------------------------------
TEST(Relaxation, BentFiberRelaxesStraight) {
  for (Engine engine : {Engine::Fire, Engine::QuenchedVerlet}) {
    SCOPED_TRACE(engineName(engine));
    // 10 nodes on an arc of radius 4 D with chords D: every triple bent by 2 asin(1/8)
    FiberParams p;
    std::vector<Vec3> pos;
    const Real R = 4, dphi = 2 * std::asin(0.5 / R);
    for (int k = 0; k < 10; ++k) pos.push_back(Vec3(10 + R * std::cos(k * dphi), 10 + R * std::sin(k * dphi), 10));
    FiberNetwork net = singleFiber(pos, 20, p);
    Energies e0;
    net.computeForces(&e0);
    ASSERT_NEAR(e0.bend, 8 * 0.5 * p.KB * dphi * dphi, 1e-12);
    const RelaxResult r = relax(net, engine, 1e-8, 200000);
    EXPECT_TRUE(r.converged) << "steps " << r.steps << " residual " << r.residual;
    Energies e;
    net.computeForces(&e);
    EXPECT_LT(e.total(), 1e-14);
    for (int i = 1; i + 1 < 10; ++i) {
      const Vec3 a = net.pos[i - 1] - net.pos[i], b = net.pos[i + 1] - net.pos[i];
      const Real theta = std::atan2(a.cross(b).norm(), a.dot(b));
      EXPECT_NEAR(theta, M_PI, 1e-6) << "node " << i;
      EXPECT_NEAR(b.norm(), p.D, 1e-7);
    }
  }
}

TEST(Relaxation, FireAndQuenchedVerletAgreeAtConvergence) {
  std::vector<Vec3> fire, qv;
  cantilever(10, Engine::Fire, &fire);
  cantilever(10, Engine::QuenchedVerlet, &qv);
  ASSERT_EQ(fire.size(), qv.size());
  const Real delta = 0.01 * 10;
  for (std::size_t i = 0; i < fire.size(); ++i)
    EXPECT_LT((fire[i] - qv[i]).norm(), 1e-3 * delta) << "node " << i;
}

// ---------------------------------------------------------------------------------------
// Two crossing fibers pressed together. A (4 nodes along x, x = -1.5 .. 1.5 D) is held;
// B (4 nodes along y) lies across it with its middle nodes B1, B2 at y = -+l/2 straddling A,
// height z above A's axis; each of B1, B2 is pushed down by P/2. By symmetry B1 touches A1
// and A2 (at x = -+D/2) at the distance r = sqrt(D^2/4 + l^2/4 + z^2) and the balance of
// B1 reads, with the Hertz force f(r) = (5/4) K_I/D (1 - r/D)^(3/2):
//   z:  2 f(r) z / r = P / 2                       (Hertz force = applied load)
//   y:  2 f(r) (l/2) / r = K_S (l/D - 1) / D       (the B1-B2 bond takes the spreading)
// B0, B3 carry no load: they stay in line at distance D. Solved below by Newton's method.
namespace {

struct Crossing {
  Real z, l;
};

Crossing crossingBalance(Real P, const FiberParams& p) {
  const Real D = p.D;
  auto residual = [&](Real z, Real l) {
    const Real r = std::sqrt(0.25 * D * D + 0.25 * l * l + z * z);
    const Real f = 1.25 * p.KI / D * std::pow(std::max<Real>(0, 1 - r / D), 1.5);
    return Eigen::Vector2d(2 * f * z / r - 0.5 * P, f * l / r - p.KS * (l / D - 1) / D);
  };
  Eigen::Vector2d x(0.69 * D, D);
  for (int it = 0; it < 100; ++it) {
    const Eigen::Vector2d g = residual(x[0], x[1]);
    Eigen::Matrix2d J;
    const Real h = 1e-7 * D;
    J.col(0) = (residual(x[0] + h, x[1]) - residual(x[0] - h, x[1])) / (2 * h);
    J.col(1) = (residual(x[0], x[1] + h) - residual(x[0], x[1] - h)) / (2 * h);
    x -= J.partialPivLu().solve(g);
  }
  EXPECT_LT(residual(x[0], x[1]).norm(), 1e-13);
  return {x[0], x[1]};
}

}  // namespace

TEST(Relaxation, CrossingFibersPressedTogetherReachHertzBalance) {
  FiberParams p;
  p.KS = 2;
  p.KI = 1.5;
  const Real P = 0.02, D = p.D;
  const Crossing expected = crossingBalance(P, p);
  ASSERT_GT(expected.l, D);
  ASSERT_LT(expected.z, std::sqrt(0.5) * D);
  std::vector<Vec3> finals[2];
  for (Engine engine : {Engine::Fire, Engine::QuenchedVerlet}) {
    SCOPED_TRACE(engineName(engine));
    const Vec3 c(6, 6, 6);
    std::vector<Vec3> pos;
    for (int k = 0; k < 4; ++k) pos.push_back(c + Vec3((k - 1.5) * D, 0, 0));
    for (int k = 0; k < 4; ++k) pos.push_back(c + Vec3(0, (k - 1.5) * D, 0.72 * D));  // not yet touching
    FiberNetwork net(PeriodicCell(12 * Mat3::Identity()), pos, {0, 4, 8}, p);
    net.setFixedNodes({0, 1, 2, 3});
    net.setExternalForces({{5, Vec3(0, 0, -0.5 * P)}, {6, Vec3(0, 0, -0.5 * P)}});
    const RelaxResult r = relax(net, engine, 1e-10, 200000);
    EXPECT_TRUE(r.converged) << "steps " << r.steps << " residual " << r.residual;
    const Real z = 0.5 * (net.pos[5].z() + net.pos[6].z()) - c.z();
    const Real l = (net.pos[6] - net.pos[5]).norm();
    EXPECT_NEAR(z, expected.z, 1e-7 * D);
    EXPECT_NEAR(l, expected.l, 1e-7 * D);
    // Hertz force on B (own evaluation over all A-B node pairs) balances the load
    Vec3 hertzOnB = Vec3::Zero();
    for (int i = 0; i < 4; ++i)
      for (int j = 4; j < 8; ++j) {
        const Vec3 d = net.pos[j] - net.pos[i];
        const Real rr = d.norm();
        if (rr < D) hertzOnB += 1.25 * p.KI / D * std::pow(1 - rr / D, 1.5) * d / rr;
      }
    EXPECT_NEAR(hertzOnB.z(), P, 1e-8);
    EXPECT_NEAR(hertzOnB.x(), 0, 1e-12);
    EXPECT_NEAR(hertzOnB.y(), 0, 1e-8);
    finals[engine == Engine::Fire ? 0 : 1] = net.pos;
  }
  for (int i = 0; i < 8; ++i) EXPECT_LT((finals[0][i] - finals[1][i]).norm(), 1e-7 * D) << "node " << i;
}
