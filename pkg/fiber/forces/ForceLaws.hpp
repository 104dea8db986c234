// yade-fiber: the three force laws of the bead-chain model (Eq. 1 of the reference paper,
// Rodney, Fivel & Dendievel, PRL 95, 108004, 2005).
//
// Each law is a pure function: geometry in, energy out, forces written to the arguments.
// No container, no topology. Energies are in the unit of the stiffnesses K_S, K_B, K_I;
// forces in K / D.
#pragma once

#include "core/Types.hpp"

#include <cmath>

namespace yadefiber {
namespace law {

/// Unit vector of d; for d = 0 (coincident nodes) the fixed direction +x, so that the
/// force stays finite, deterministic and momentum-conserving instead of NaN.
inline Vec3 safeDirection(const Vec3& d, Real r) {
  return r > 0 ? Vec3(d / r) : Vec3::UnitX();
}

/// Stretch spring between consecutive nodes i, j = i + 1 with d = x_j - x_i:
///   E = K_S/2 (1 - r/D)^2,   r = |d|.
/// Writes the force on node j to fj (the force on i is -fj); returns E.
inline Real stretch(const Vec3& d, Real D, Real KS, Vec3& fj) {
  const Real r = d.norm();
  const Real delta = 1 - r / D;
  // F_j = -dE/dr d^ = K_S (1 - r/D) / D d^
  fj = (KS * delta / D) * safeDirection(d, r);
  return 0.5 * KS * delta * delta;
}

/// Angular spring at the middle node of a consecutive triple (i-1, i, i+1), with
/// a = x_{i-1} - x_i and b = x_{i+1} - x_i:
///   E = K_B/2 (theta - pi)^2,   theta = angle(a, b) in [0, pi].
/// Writes the forces on i-1 (fa) and i+1 (fb); the middle node gets -(fa + fb). Returns E.
///
/// Robust formulation: phi = pi - theta = atan2(|a x b|, -a.b) is accurate for every angle
/// (no acos near +-1). With n = (a x b)/|a x b| the in-plane unit vectors perpendicular to a
/// and b are e_a = n x a^, e_b = b^ x n, and d(theta)/dx_{i-1} = -e_a/|a|,
/// d(theta)/dx_{i+1} = -e_b/|b|, hence
///   fa = -K_B phi e_a / |a|,   fb = -K_B phi e_b / |b|.
/// These stay finite for a folded triple (|fa| = K_B phi/|a|). An exactly straight triple
/// (a x b = 0) has zero force; an exactly folded one (theta = 0) is a cusp of E, given zero
/// force too.
/// phi = atan2(y, x) for y >= 0. Nearly straight triples (0 <= y <= x/8, the common case in
/// a relaxed network) take the Taylor series of atan(t), t = y/x, to t^19: its truncation error
/// t^21/21 < 2^-63 t is below double round-off, and it costs a division and ten fused
/// multiply-adds instead of a libm call (a third of the force evaluation otherwise).
/// The series alone (|t| <= 1/8), branch-free so that loops over many triples vectorize.
/// atanSeries(t) = t + t^3 P(t^2): P(t^2) alone (for phi/t without a division by t).
/// Its coefficients, highest power first, for Horner's rule (with FMA the compiler fuses each
/// step p t2 + c, as the AVX-512 bonded pass of ForceField.cpp writes it).
/// The series' range, |t| <= kAtanSeriesMaxT (the bonded passes test t^2 against its square).
constexpr Real kAtanSeriesMaxT = 0.125;
constexpr Real kAtanTail[] = {-1.0 / 19, 1.0 / 17, -1.0 / 15, 1.0 / 13, -1.0 / 11, 1.0 / 9, -1.0 / 7, 1.0 / 5, -1.0 / 3};
inline Real atanSeriesTail(Real t2) {
  Real p = kAtanTail[0];
  for (int k = 1; k < 9; ++k) p = p * t2 + kAtanTail[k];
  return p;
}

inline Real atanSeries(Real t) {
  const Real t2 = t * t;
  return t + t * t2 * atanSeriesTail(t2);
}

inline Real deflectionAngle(Real y, Real x) {
  if (x > 0 && y <= kAtanSeriesMaxT * x) return atanSeries(y / x);
  return std::atan2(y, x);
}

inline Real bend(const Vec3& a, const Vec3& b, Real KB, Vec3& fa, Vec3& fb) {
  const Vec3 c = a.cross(b);
  const Real s = c.norm();
  const Real phi = deflectionAngle(s, -a.dot(b));
  if (!(s > 0)) {
    fa.setZero();
    fb.setZero();
    return 0.5 * KB * phi * phi;
  }
  const Vec3 n = c / s;
  const Real la2 = a.squaredNorm(), lb2 = b.squaredNorm();
  fa = (-KB * phi / la2) * n.cross(a);  // -K_B phi/|a| * (n x a/|a|)
  fb = (-KB * phi / lb2) * b.cross(n);  // -K_B phi/|b| * (b/|b| x n)
  return 0.5 * KB * phi * phi;
}

/// Hertz repulsion between non-consecutive nodes i, j with d = x_j - x_i:
///   E = K_I/2 H(D - r) (1 - r/D)^(5/2).
/// Returns E (0 for r >= D) and writes the force on j (zero for r >= D).
inline Real hertz(const Vec3& d, Real r2, Real D, Real KI, Vec3& fj) {
  if (!(r2 < D * D)) {
    fj.setZero();
    return 0;
  }
  const Real r = std::sqrt(r2);
  const Real delta = 1 - r / D;
  const Real sq = std::sqrt(delta);
  // F_j = -dE/dr d^ = (5/4) K_I / D (1 - r/D)^(3/2) d^
  fj = (1.25 * KI / D * delta * sq) * safeDirection(d, r);
  return 0.5 * KI * delta * delta * sq;
}

}  // namespace law
}  // namespace yadefiber
