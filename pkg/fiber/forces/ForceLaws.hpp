// yade-fiber: the three force laws of the bead-chain model (Eq. 1 of the reference paper,
// Rodney, Fivel & Dendievel, PRL 95, 108004, 2005), each written once.
//
//   E = sum_bonds   K_S/2 (1 - r/D)^2                 (Stretch)
//     + sum_triples K_B/2 (theta - pi)^2              (Bend)
//     + sum_pairs   K_I/2 H(D - r) (1 - r/D)^(5/2)    (Hertz)
//     + sum_links   K_X/2 ((r - r0)/D)^2               (crossLink: the permanent bonds made
//                                                       by FiberNetwork.crossLink, not in Eq. 1)
//
// Each law is a struct built from the model parameters whose call operator takes the
// geometry of one term and returns its energy and forces: no container, no topology. Every
// pass calls it: the block force pass (BondedForces.cpp, HertzForces.hpp), whose loops the
// compiler vectorizes, and the energy/virial pass (Observables.cpp). Energies are in the unit
// of the stiffnesses K_S, K_B, K_I; forces in K / D.
//
// The call operators are templated on the lane type R, the type of one coordinate, and its mask
// type M: Real and bool, or simd::D8 and simd::M8, eight lanes in an AVX-512 register
// (forces/simd/LaneAvx512.hpp, the bonded pass's forces/simd/BondedAvx512.hpp). A lane type
// provides what the laws use, each lane rounded as Real is: + - * / between lanes and with a
// Real (broadcast) either side, unary -, construction from a Real, the comparisons < <= > >=
// giving an M with & and !, and, found by argument-dependent lookup, sqrt, atan2 and the lane
// functions below (fmadd, fmsub, fnmadd, select). The laws never convert a mask to bool.
//
// Rounding is part of the law: products that are added are written as fused multiply-adds
// (fmadd), which round once, when the target has FMA; without FMA the plain expressions. A
// law thus gives the same bits for the same geometry in every pass and every lane type, and
// the compiler's contraction has nothing left to change in it.
#pragma once

#include "core/Types.hpp"

#include <cmath>

namespace yadefiber {
namespace law {

// ---- lane operations for R = Real ----------------------------------------------------------

// (the laws call sqrt and atan2 unqualified: std's for Real, a lane type's by its namespace)
using std::atan2;
using std::sqrt;

/// a b + c, rounded once where the target has FMA.
inline Real fmadd(Real a, Real b, Real c) {
#if defined(__FMA__) || defined(FP_FAST_FMA)
  return std::fma(a, b, c);
#else
  return a * b + c;
#endif
}
/// a b - c.
inline Real fmsub(Real a, Real b, Real c) { return fmadd(a, b, -c); }
/// c - a b.
inline Real fnmadd(Real a, Real b, Real c) { return fmadd(-a, b, c); }
/// a where m holds, else b (for a SIMD lane type, lane by lane under the mask m).
inline Real select(bool m, Real a, Real b) { return m ? a : b; }

/// A 3-vector of lane values.
template <class R>
struct V3 {
  R x, y, z;
};
inline V3<Real> v3(const Vec3& v) { return {v[0], v[1], v[2]}; }
inline Vec3 vec3(const V3<Real>& v) { return Vec3(v.x, v.y, v.z); }

/// a.b = a_x b_x + a_y b_y + a_z b_z, rounded as fma(a_z, b_z, fma(a_x, b_x, a_y b_y)).
template <class R>
inline R dot(const V3<R>& a, const V3<R>& b) {
  return fmadd(a.z, b.z, fmadd(a.x, b.x, a.y * b.y));
}
/// a x b, each component rounded as fma(a_1, b_2, -(a_2 b_1)).
template <class R>
inline V3<R> cross(const V3<R>& a, const V3<R>& b) {
  return {fmsub(a.y, b.z, a.z * b.y), fmsub(a.z, b.x, a.x * b.z), fmsub(a.x, b.y, a.y * b.x)};
}
template <class R>
inline V3<R> scaled(R g, const V3<R>& v) {
  return {g * v.x, g * v.y, g * v.z};
}

// ---- stretch ---------------------------------------------------------------------------

/// Stretch spring between consecutive nodes i, j = i + 1 of a fiber, with the bond vector
/// p = x_j - x_i, r = |p|:
///   E = K_S/2 (1 - r/D)^2,   F_j = -dE/dx_j = K_S/D^2 (D - r) p/r,   F_i = -F_j.
/// Coincident nodes (r = 0) get F_j = K_S/D along +x (the fixed direction: finite,
/// deterministic, momentum-conserving) instead of NaN. 1/r = r/r^2: one division, whose
/// 1/r^2 the bending law of the bond's triples reuses.
/// Parameters: D (length), K_S (energy).
struct Stretch {
  Real D, KS, kS, kS2;
  Stretch(Real D_, Real KS_) : D(D_), KS(KS_), kS(KS_ / D_), kS2(KS_ / (D_ * D_)) {}

  template <class R>
  struct Term {
    V3<R> fj;  ///< the force on j
    R ir2;     ///< 1/r^2
    R energy;
  };
  /// The term of bond p with r2 = |p|^2 (law::dot in the force pass); where `exists` does not
  /// hold (no bond: the last node of a fiber and the first of the next), zero force.
  template <class R, class M>
  Term<R> operator()(const V3<R>& p, R r2, M exists) const {
    const R r = sqrt(r2), ir2 = 1 / r2;
    const R g = kS2 * (D - r) * (r * ir2);
    const M along = exists & (r > 0);
    const R zero = R(0);
    const V3<R> fj{select(along, g * p.x, select(exists, R(kS), zero)), select(along, g * p.y, zero),
                   select(along, g * p.z, zero)};
    const R delta = 1 - r / D;
    return {fj, ir2, 0.5 * KS * delta * delta};
  }
};

// ---- bending ---------------------------------------------------------------------------

/// atan(t) = t (1 + t^2 P(t^2)) for |t| <= kAtanSeriesMaxT: the Taylor series to t^19, whose
/// truncation error t^21/21 < 2^-63 t is below double round-off. kAtanTail holds P's
/// coefficients, highest power first, for Horner's rule.
constexpr Real kAtanSeriesMaxT = 0.125;
constexpr Real kAtanTail[] = {-1.0 / 19, 1.0 / 17, -1.0 / 15, 1.0 / 13, -1.0 / 11, 1.0 / 9, -1.0 / 7, 1.0 / 5, -1.0 / 3};
/// P(t2) by Horner's rule, written out (a loop of fused steps is not unrolled before the
/// vectorizer sees it).
template <class R>
inline R atanSeriesTail(R t2) {
  R p = R(kAtanTail[0]);
  p = fmadd(p, t2, R(kAtanTail[1]));
  p = fmadd(p, t2, R(kAtanTail[2]));
  p = fmadd(p, t2, R(kAtanTail[3]));
  p = fmadd(p, t2, R(kAtanTail[4]));
  p = fmadd(p, t2, R(kAtanTail[5]));
  p = fmadd(p, t2, R(kAtanTail[6]));
  p = fmadd(p, t2, R(kAtanTail[7]));
  return fmadd(p, t2, R(kAtanTail[8]));
}

/// Angular spring at the middle node c of a consecutive triple (c-1, c, c+1) with the bond
/// vectors p = x_c - x_{c-1}, q = x_{c+1} - x_c:
///   E = K_B/2 phi^2,   phi = pi - theta = atan2(|p x q|, p.q) in [0, pi],
/// theta the angle at c. With m = p x q, y = |m|, x = p.q and c = K_B phi / y:
///   F_{c-1} = fa = c/|p|^2 p x m,   F_{c+1} = fb = c/|q|^2 q x m,   F_c = -(fa + fb)
/// (|fa| = K_B phi/|p|: finite for a folded triple). An exactly straight triple (m = 0) has
/// zero force; an exactly folded one (theta = 0, a cusp of E) is given zero force too.
///
/// phi = atan2(y, x) is accurate for every angle (no acos near +-1). A triple within the
/// series, 0 <= t = y/x <= kAtanSeriesMaxT (nearly straight: nearly every triple of a
/// network near equilibrium), takes phi = t (1 + t^2 P(t^2)) with t^2 = y^2/x^2, hence
/// c = K_B (1 + t^2 P(t^2)) / x: one division and no square root, branch-free, so that a
/// loop over triples vectorizes. The others need atan2: a call made with beyondSeries false
/// takes the series in every lane and flags those (Term::beyond), to be computed again with
/// beyondSeries true.
/// Parameters: K_B (energy).
struct Bend {
  Real KB;
  explicit Bend(Real KB_) : KB(KB_) {}

  template <class R, class M>
  struct Term {
    V3<R> fa, fb;  ///< the forces on c-1 and c+1
    M beyond;      ///< (beyondSeries false) the triple is beyond the series: this term is not its own
    R energy;
  };
  /// The products of the bonds the law needs: m = p x q, y2 = |m|^2, x = p.q.
  template <class R>
  struct Geometry {
    V3<R> m;
    R y2, x;
  };
  template <class R>
  static Geometry<R> geometry(const V3<R>& p, const V3<R>& q) {
    const V3<R> m = cross(p, q);
    return {m, dot(m, m), dot(p, q)};
  }
  /// The term of the triple with bonds p, q, their products g (geometry(p, q) in the force
  /// pass) and ir2p = 1/|p|^2, ir2q = 1/|q|^2 (those of Stretch); where `exists` does not hold
  /// (no triple: c is a fiber end), zero force.
  template <class R, class M>
  Term<R, M> operator()(const V3<R>& p, const V3<R>& q, const Geometry<R>& g, R ir2p, R ir2q, M exists,
                        bool beyondSeries) const {
    const R ix = 1 / g.x, t2 = g.y2 * (ix * ix);
    const M within = (g.x > 0) & (t2 <= kAtanSeriesMaxT * kAtanSeriesMaxT);
    R c, phi;
    if (beyondSeries) {
      const R y = sqrt(g.y2);
      phi = atan2(y, g.x);
      c = KB * phi / y;
    } else {
      const R s = fmadd(t2, atanSeriesTail(t2), R(1));  // phi / t
      c = KB * s * ix;
      phi = (sqrt(g.y2) * ix) * s;
    }
    const M use = exists & (g.y2 > 0);
    const R zero = R(0);
    const R ga = select(use, c * ir2p, zero), gb = select(use, c * ir2q, zero);
    const M beyond = exists & !within;
    return {scaled(ga, cross(p, g.m)), scaled(gb, cross(q, g.m)), beyond, 0.5 * KB * phi * phi};
  }
  /// The term, with the series or atan2 as the triple needs (one lane).
  Term<Real, bool> operator()(const V3<Real>& p, const V3<Real>& q, const Geometry<Real>& g, Real ir2p, Real ir2q,
                              bool exists) const {
    const Term<Real, bool> t = (*this)(p, q, g, ir2p, ir2q, exists, false);
    return t.beyond ? (*this)(p, q, g, ir2p, ir2q, exists, true) : t;
  }
};

// ---- Hertz -----------------------------------------------------------------------------

/// The direction (+1 or -1) in which the Hertz law pushes node j of a coincident pair
/// (r = 0) along x, from the numbers (or places, in node order) of j and of its partner i:
/// opposite for the pair's two entries (i, j) and (j, i) of a full list, or both nodes would
/// get the same push.
inline Real coincidentPush(std::uint32_t j, std::uint32_t i) { return j < i ? -1 : 1; }

/// Hertz repulsion between non-consecutive nodes i, j with d = x_j - x_i (minimum image),
/// r = |d| < D:
///   E = K_I/2 (1 - r/D)^(5/2),   F_j = -dE/dx_j = (5/4) K_I/D (1 - r/D)^(3/2) d/r,
///   F_i = -F_j;   zero for r >= D (the caller's test: the law takes touching pairs only).
/// A coincident pair (r = 0) pushes j along x, in the direction `push` (+1 or -1,
/// coincidentPush).
/// Parameters: D (length), K_I (energy).
struct Hertz {
  Real D, KI, invD, coef;
  Hertz(Real D_, Real KI_) : D(D_), KI(KI_), invD(1 / D_), coef(1.25 * KI_ / D_) {}

  template <class R>
  struct Term {
    V3<R> fj;  ///< the force on j
    R energy;
  };
  template <class R>
  Term<R> operator()(const V3<R>& d, R r2, R push) const {
    const R r = sqrt(r2), delta = fnmadd(r, R(invD), R(1));  // delta >= 0: r <= D
    const R sd = sqrt(delta);
    const R g = coef * delta * sd;
    const auto apart = r > 0;
    const R ir = select(apart, 1 / r, R(0));
    const V3<R> fj{select(apart, g * (d.x * ir), g * push), g * (d.y * ir), g * (d.z * ir)};
    return {fj, 0.5 * KI * delta * delta * sd};
  }
};

// ---- the laws on Vec3 (one lane): the energy/virial pass and the tests ------------------
// The energies of a straight, unstretched fiber (a generated network: about 1e-24) are
// rounding noise of the bond geometry: 1 - r/D and |p x q| cancel. These forms round r^2 and
// p x q as the energy pass always has (Eigen's sum of squares; the cross product as the
// compiler had contracted Eigen's), so that the energies keep their bits; the forces they
// return are the force pass's law, within its rounding.

/// a x b, rounded as the energy pass's has been (see above).
inline Vec3 energyPassCross(const Vec3& a, const Vec3& b) {
  return Vec3(fnmadd(a[2], b[1], a[1] * b[2]), fnmadd(a[0], b[2], a[2] * b[0]), fmsub(a[0], b[1], a[1] * b[0]));
}

/// Stretch of bond d = x_j - x_i: the force on j to fj; returns E.
inline Real stretch(const Vec3& d, Real D, Real KS, Vec3& fj) {
  const Stretch::Term<Real> t = Stretch(D, KS)(v3(d), d.squaredNorm(), true);
  fj = vec3(t.fj);
  return t.energy;
}
/// Bending of the triple (i-1, i, i+1) with a = x_{i-1} - x_i, b = x_{i+1} - x_i: the forces
/// on i-1 (fa) and i+1 (fb); returns E.
inline Real bend(const Vec3& a, const Vec3& b, Real KB, Vec3& fa, Vec3& fb) {
  const V3<Real> p = v3(-a), q = v3(b), m = v3(-energyPassCross(a, b));  // m = p x q
  const Bend::Geometry<Real> g{m, dot(m, m), dot(p, q)};
  const Bend::Term<Real, bool> t = Bend(KB)(p, q, g, 1 / dot(p, p), 1 / dot(q, q), true);
  fa = vec3(t.fa);
  fb = vec3(t.fb);
  return t.energy;
}
/// Hertz of the pair d = x_j - x_i, r2 = |d|^2: the force on j to fj (zero for r >= D; +x
/// for coincident nodes); returns E (0 for r >= D).
inline Real hertz(const Vec3& d, Real r2, Real D, Real KI, Vec3& fj) {
  if (!(r2 < D * D)) {
    fj.setZero();
    return 0;
  }
  const Hertz::Term<Real> t = Hertz(D, KI)(v3(d), r2, Real(1));
  fj = vec3(t.fj);
  return t.energy;
}

// ---- cross-links ---------------------------------------------------------------------

/// Cross-link between nodes i, j with d = minImage(x_j - x_i) and rest length r0:
///   E = K_X/2 ((r - r0)/D)^2.
/// Writes the force on j to fj (the force on i is -fj); returns E. Coincident nodes (r = 0)
/// are pushed apart along +x (a fixed direction: finite and momentum-conserving).
/// F_j = g d with g = -K_X (r - r0)/(D^2 r): one division per bond (the force pass computes
/// every bond twice, once for each node).
inline Real crossLink(const Vec3& d, Real r0, Real D, Real KX, Vec3& fj) {
  const Real r = d.norm();
  const Real delta = (r - r0) / D;
  if (r > 0) fj = (-KX * (r - r0) / (D * D * r)) * d;
  else fj = Vec3(KX * r0 / (D * D), 0, 0);
  return 0.5 * KX * delta * delta;
}

}  // namespace law
}  // namespace yadefiber
