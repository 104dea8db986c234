// yade-fiber: the Hertz forces of one block of the force pass, over the block's entries of the
// neighbour list (law::Hertz for the touching pairs).
//
// Included by forces/ForcePass.cpp alone, its functions internal to that translation unit: the
// block driver then inlines hertzForces, and each of its three calls (a full list, a half list
// with forces owed, a half list summed in place) is compiled with its own owed and G known,
// without their tests in the loops (docs/PERFORMANCE.md, "The whole restructure", has what
// compiling it apart cost).
#pragma once

#include "forces/BlockPasses.hpp"
#include "forces/ForceLaws.hpp"

#include <algorithm>

#include "forces/simd/Avx512.hpp"
#if defined(YADEFIBER_FF_AVX512)
// the AVX-512 forms of the data movement (without: portable loops, the same forces)
#include "forces/simd/HertzAvx512.hpp"
#endif

namespace yadefiber {

namespace {

/// Pass (b) of the Hertz pass: the chunk's touching entries e < ne (r2 < D2), in list order,
/// with AVX-512 packed into c.tOwner, c.tPartner, c.fx, c.fy, c.fz (d), c.tr2 and c.tSign (-1 where the
/// partner's place cp[e] lies below the owner's, ownerBase + c.owner[e]; places are in node
/// order; law::coincidentPush); returns their number. The law's pass then reads consecutive
/// values instead of gathering six per touching entry through its place. Without a branch:
/// whether a listed pair touches is a coin toss near the transition. With AVX-512, eight
/// entries at a time by compresses under the comparison mask (cheaper than the scalar loop,
/// whose write index advances by r2 < D2); without, only their places, in c.sel, through
/// which the law's pass then reads (packing in the scalar loop cost more than it saved there).
/// The same selection (a NaN r2 touches in neither).
template <bool Partners>
inline Index compactTouching(PairScratch& c, Index ne, Real D2, const std::uint32_t* cp, std::uint32_t ownerBase) {
  Index m = 0, e = 0;
#if defined(YADEFIBER_FF_AVX512)
  e = simd::packTouching<Partners>(c, ne, D2, cp, ownerBase, m);
#endif
  // the rest (all entries without AVX-512): their places in c.sel; with AVX-512 then their
  // values packed as above (without, the law's pass reads them through c.sel: a separate
  // packing pass cost more than it saved)
  const Index m0 = m;
  for (; e < ne; ++e) {
    c.sel[m] = static_cast<std::int32_t>(e);
    m += c.r2[e] < D2;
  }
#if defined(YADEFIBER_FF_AVX512)
#pragma omp simd
  for (Index q = m0; q < m; ++q) {
    const Index k = c.sel[q];
    c.tOwner[q] = c.owner[k];
    if constexpr (Partners) c.tPartner[q] = cp[k];
    c.fx[q] = c.dx[k];
    c.fy[q] = c.dy[k];
    c.fz[q] = c.dz[k];
    c.tr2[q] = c.r2[k];
    c.tSign[q] = law::coincidentPush(cp[k], ownerBase + static_cast<std::uint32_t>(c.owner[k]));
  }
#else
  (void)cp;
  (void)ownerBase;
  (void)m0;
#endif
  return m;
}

/// The owners' positions of the chunk's entries e < ne into c.ox, c.oy, c.oz, from the
/// block's (s.xs, ys, zs: the same values as the network's). With AVX-512, eight entries at a
/// time: their owners mostly lie within 16 consecutive nodes (entries come in owner order,
/// several per node in dense networks), whose positions are two loads per coordinate and
/// one permute, cheaper than a gather from the positions; else a gather.
inline void ownerPositions(const BlockScratch& s, PairScratch& c, Index ne) {
  Index e = 0;
#if defined(YADEFIBER_FF_AVX512)
  e = simd::ownerPositions(s, c, ne);
#endif
#pragma omp simd
  for (Index k = e; k < ne; ++k) {
    c.ox[k] = s.xs[c.owner[k] + 2];
    c.oy[k] = s.ys[c.owner[k] + 2];
    c.oz[k] = s.zs[c.owner[k] + 2];
  }
}

/// The positions of the nodes at places cp[e] (X[3 cp[e]] ..), e < ne, into x, y, z: the
/// partners' of a chunk's entries, and with HalfListSums::Dense the owners'. With AVX-512,
/// eight entries at a time: each node's x, y, z by one masked load of four lanes (the mask
/// keeps the load within the array), and a transpose in registers, where the compiler's
/// gather makes 24 loads and as many inserts.
inline void positionsAt(const Real* X, const std::uint32_t* cp, Real* x, Real* y, Real* z, Index ne) {
  Index e = 0;
#if defined(YADEFIBER_FF_AVX512)
  e = simd::positionsAt(X, cp, x, y, z, ne);
#endif
  for (; e < ne; ++e) {
    const Real* p = X + 3 * static_cast<std::int64_t>(cp[e]);
    x[e] = p[0];
    y[e] = p[1];
    z[e] = p[2];
  }
}

/// Owe node j (of a later block) the force f (OwedForces), after those found before.
inline void owe(OwedForces& o, Index j, Real fx, Real fy, Real fz) {
  std::vector<OwedForces::Entry>& v = o.toBlock[j / kBlock];
  OwedForces::Entry& e = v.emplace_back();  // (fields stored one by one: an entry built aside
  e.node = static_cast<std::uint32_t>(j);   //  and copied whole is read back as one wide load
  e.f[0] = fx;                              //  that waits for its narrow stores)
  e.f[1] = fy;
  e.f[2] = fz;
}


/// Forces on the nodes lo .. hi-1: their bonded force s.g minus the Hertz forces of every
/// listed (non-consecutive) pair of the full list, in list order, into s.g. The full list
/// lets each node write only its own force.
///
/// The block's entries are taken in chunks of consecutive entries (the owner of each from
/// the list: no loop per node, whose few and varying trips would be mispredicted), in four
/// passes: (a) the pair vectors and r^2 of all entries, vectorized (with AVX-512 the owners'
/// positions taken from the block's, ownerPositions, and the partners' loaded by
/// positionsAt; else gathered); (b) the touching entries (r < D) compacted without a
/// branch (whether a listed pair touches is a coin toss near the transition: a branch on it
/// would be mispredicted often), with AVX-512 packed; (c) the law for them, vectorized; (d) each
/// node subtracts its pairs' forces, in list order (so the forces do not depend on the
/// chunking). With a half list (one thread, the
/// blocks in order) each pair's force goes to both nodes: with owed not null
/// (HalfListSums::PerBlock), the partner's owed to its block when that comes later; with G
/// not null (HalfListSums::Dense) to both nodes' forces there (node i at G[3 i ..], which holds
/// every node's bonded force before the first block), s.g then unused.
template <bool Ortho>
void hertzForces(FiberNetwork& net, const MinImage<Ortho>& minImage, const PositionView& view, Index lo, Index hi,
                 BlockScratch& s, PairScratch& c, OwedForces* owed, Real* G) {
  const std::uint64_t* nbOff = net.neighbors().offsets().data();
  const std::uint8_t* own = net.neighbors().owners().data();  // owner i = lo + (own - lo) mod 256
  const Real D = net.params().D, D2 = D * D;
  const law::Hertz hertz(D, net.params().KI);
  const Real* X = view.X;  // node j at X[3 (j - base)], the partner of entry k at X[3 partners[k - firstEntry]]
  const Index base = view.base;
  const std::uint8_t lo8 = static_cast<std::uint8_t>(lo);
  static_assert(kBlock <= 256, "owners are found from their low 8 bits");
  // Networks of at least kLargeNetworkNodes prefetch the Hertz partners' positions. In smaller
  // ones the positions stay in cache and the prefetches only cost issue slots.
  const bool prefetch = net.numNodes() >= kLargeNetworkNodes;
  const Real L0 = minImage.L[0], L1 = minImage.L[1], L2 = minImage.L[2];
  const Real iL0 = minImage.invL[0], iL1 = minImage.invL[1], iL2 = minImage.invL[2];
  for (std::uint64_t k0 = nbOff[lo], kEnd = nbOff[hi]; k0 < kEnd; k0 += kPairChunk) {
    const std::uint8_t* const co = own + k0;
    const std::uint32_t* const cp = view.partners + (k0 - view.firstEntry);  // partner's place in X
    const Index ne = static_cast<Index>(std::min<std::uint64_t>(kPairChunk, kEnd - k0));
    // partners are scattered over the node array (in large networks their loads set the
    // cost): those of the next chunk's entries (maybe the next blocks') are prefetched while
    // this one is computed, each entry's once (per-block windows would overlap, and prefetch
    // the partners of a block's entries about twice)
    if (prefetch) {
      const std::uint64_t n1 = std::min<std::uint64_t>(view.endEntry, k0 + 2 * kPairChunk);
      for (std::uint64_t k = std::max(c.prefetchedTo, k0 + kPairChunk); k < n1; ++k)
        __builtin_prefetch(X + 3 * static_cast<std::int64_t>(view.partners[k - view.firstEntry]));
      c.prefetchedTo = std::max(c.prefetchedTo, n1);
    }
    // (a)
#pragma omp simd
    for (Index e = 0; e < ne; ++e) c.owner[e] = static_cast<std::uint8_t>(co[e] - lo8);
    if constexpr (Ortho) {
      // the minimum image of x_j - x_i and its r^2 into entry e
      auto pairVector = [&c, L0, L1, L2, iL0, iL1, iL2](Index e, Real dx, Real dy, Real dz) {
        dx -= L0 * std::nearbyint(dx * iL0);
        dy -= L1 * std::nearbyint(dy * iL1);
        dz -= L2 * std::nearbyint(dz * iL2);
        c.dx[e] = dx;
        c.dy[e] = dy;
        c.dz[e] = dz;
        c.r2[e] = law::dot(law::V3<Real>{dx, dy, dz}, law::V3<Real>{dx, dy, dz});
      };
#if defined(YADEFIBER_FF_AVX512)
      if (G) {  // (no block positions: gathered from X, like the partners')
#pragma omp simd
        for (Index e = 0; e < ne; ++e) c.ownerPlace[e] = static_cast<std::uint32_t>(lo - base + c.owner[e]);
        positionsAt(X, c.ownerPlace, c.ox, c.oy, c.oz, ne);
      } else {
        ownerPositions(s, c, ne);
      }
      positionsAt(X, cp, c.dx, c.dy, c.dz, ne);
#pragma omp simd
      for (Index e = 0; e < ne; ++e) pairVector(e, c.dx[e] - c.ox[e], c.dy[e] - c.oy[e], c.dz[e] - c.oz[e]);
#else
      // (without AVX-512 the compiler's gathers, straight from the positions: there the two
      //  passes above cost more than they save)
#pragma omp simd
      for (Index e = 0; e < ne; ++e) {
        const std::int64_t i = lo - base + c.owner[e], j = cp[e];
        pairVector(e, X[3 * j] - X[3 * i], X[3 * j + 1] - X[3 * i + 1], X[3 * j + 2] - X[3 * i + 2]);
      }
#endif
    } else {
      for (Index e = 0; e < ne; ++e) {
        const Real* xi = X + 3 * (lo - base + c.owner[e]);
        const Real* xj = X + 3 * static_cast<std::int64_t>(cp[e]);
        const Vec3 d = minImage(Vec3(xj[0] - xi[0], xj[1] - xi[1], xj[2] - xi[2]));
        c.dx[e] = d[0];
        c.dy[e] = d[1];
        c.dz[e] = d[2];
        c.r2[e] = d.squaredNorm();
      }
    }
    // (b)
    const Index m = owed || G ? compactTouching<true>(c, ne, D2, cp, static_cast<std::uint32_t>(lo - base))
                              : compactTouching<false>(c, ne, D2, cp, static_cast<std::uint32_t>(lo - base));
    c.touching += m;
    // (c) the law (law::Hertz); coincident nodes (r = 0) are pushed along +x or -x
    //     (law::coincidentPush)
    auto pairForce = [&c, &hertz](Index q, Real r2, Real dx, Real dy, Real dz, Real sign) {
      const law::Hertz::Term<Real> t = hertz(law::V3<Real>{dx, dy, dz}, r2, sign);
      c.fx[q] = t.fj.x;
      c.fy[q] = t.fj.y;
      c.fz[q] = t.fj.z;
    };
#if defined(YADEFIBER_FF_AVX512)
#pragma omp simd
    for (Index q = 0; q < m; ++q) pairForce(q, c.tr2[q], c.fx[q], c.fy[q], c.fz[q], c.tSign[q]);
    auto ownerOf = [&c](Index q) { return c.tOwner[q]; };  // of touching entry q
    auto partnerOf = [&c](Index q) { return c.tPartner[q]; };
#else
#pragma omp simd
    for (Index q = 0; q < m; ++q) {
      const Index e = c.sel[q];
      pairForce(q, c.r2[e], c.dx[e], c.dy[e], c.dz[e], law::coincidentPush(cp[e], static_cast<std::uint32_t>(lo - base + c.owner[e])));
    }
    auto ownerOf = [&c](Index q) { return c.owner[c.sel[q]]; };
    auto partnerOf = [&c, cp](Index q) { return cp[c.sel[q]]; };
#endif
    // (d) in list order. With a half list the pair's force also goes to the partner j > i
    // (g_j - (-f) = g_j + f exactly: the full list's entry of j gives -f bitwise, since d and
    // the law are odd in d), at once when j is in the block, else owed to j's block. Every
    // node thus gets its pairs in the full list's order: the lower partners ascending (owed
    // ones from earlier blocks first), then its own entries.
    if (G) {  // (the full list's order as below; the partner j > i in any block, G[3 j] += f)
      for (Index q = 0; q < m; ++q) {
        Real* const gi = G + 3 * (lo + ownerOf(q));
        Real* const gj = G + 3 * (static_cast<Index>(partnerOf(q)) + base);
        gi[0] -= c.fx[q];
        gi[1] -= c.fy[q];
        gi[2] -= c.fz[q];
        gj[0] += c.fx[q];
        gj[1] += c.fy[q];
        gj[2] += c.fz[q];
      }
      continue;
    }
    for (Index q = 0; q < m; ++q) {
      const Index a = ownerOf(q);
      s.gx[a] -= c.fx[q];
      s.gy[a] -= c.fy[q];
      s.gz[a] -= c.fz[q];
      if (!owed) continue;
      const Index j = static_cast<Index>(partnerOf(q)) + base;
      if (j < hi) {
        s.gx[j - lo] += c.fx[q];
        s.gy[j - lo] += c.fy[q];
        s.gz[j - lo] += c.fz[q];
      } else {
        owe(*owed, j, c.fx[q], c.fy[q], c.fz[q]);
      }
    }
  }
}

}  // namespace
}  // namespace yadefiber
