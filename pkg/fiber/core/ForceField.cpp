// yade-fiber: the force engine. Loops over the topology (bonds, triples) and the neighbour
// list and accumulates the force laws of ForceLaws.hpp.
//
// Parallel over fibers: a fiber's bonded terms touch only its own nodes, and the full
// neighbour list lets node i add only to its own force, so no two threads write the same
// node and every node sums its terms in a fixed order. Energies and the virial are summed
// per fiber, then over fibers in fiber order. The result is bitwise identical for any
// thread count and schedule.
//
// Virial W = sum_k x_k (x) F_k written in translation-invariant form:
//   bond (i, j=i+1), d = x_j - x_i:          d (x) F_j
//   triple (i-1, i, i+1), a, b from x_i:     a (x) F_{i-1} + b (x) F_{i+1}
//   pair (i, j), d = minImage(x_j - x_i):    d (x) F_j   (counted once, for i < j)
// so that P = tr(W)/(3V) = -dE/dV for an affine deformation of all nodes.
#include "FiberNetwork.hpp"
#include "ForceLaws.hpp"

namespace yadefiber {

namespace {

template <bool Accumulate, bool Ortho>
void evaluate(FiberNetwork& net, std::vector<Real>& acc) {
  const FiberParams& p = net.params();
  const PeriodicCell& cell = net.cell();
  const std::vector<Index>& off = net.fiberOffsets();
  const auto& nbOff = net.neighbors().offsets();
  const auto& nb = net.neighbors().neighbors();
  const Vec3* x = net.pos.data();
  Vec3* F = net.force.data();
  const Index nf = net.numFibers();
  const Real D = p.D, D2 = D * D, KS = p.KS, KB = p.KB, KI = p.KI;
  const Vec3 L = cell.hSize().diagonal(), invL = L.cwiseInverse();

  auto minImage = [&](const Vec3& d) -> Vec3 {
    if constexpr (Ortho) {
      return Vec3(d[0] - L[0] * std::nearbyint(d[0] * invL[0]), d[1] - L[1] * std::nearbyint(d[1] * invL[1]),
                  d[2] - L[2] * std::nearbyint(d[2] * invL[2]));
    } else {
      return cell.minImage(d);
    }
  };

#pragma omp parallel for schedule(dynamic, 4) if (net.numNodes() >= kParallelMinNodes)
  for (Index f = 0; f < nf; ++f) {
    const Index a = off[f], b = off[f + 1];
    Real eS = 0, eB = 0, eC = 0;
    Mat3 W = Mat3::Zero();
    for (Index i = a; i < b; ++i) F[i].setZero();
    // stretch: consecutive pairs
    for (Index i = a; i + 1 < b; ++i) {
      const Vec3 d = x[i + 1] - x[i];
      Vec3 fj;
      const Real e = law::stretch(d, D, KS, fj);
      F[i + 1] += fj;
      F[i] -= fj;
      if constexpr (Accumulate) {
        eS += e;
        W.noalias() += d * fj.transpose();
      }
    }
    // bending: consecutive triples, angle at the middle node
    for (Index i = a + 1; i + 1 < b; ++i) {
      const Vec3 u = x[i - 1] - x[i], v = x[i + 1] - x[i];
      Vec3 fu, fv;
      const Real e = law::bend(u, v, KB, fu, fv);
      F[i - 1] += fu;
      F[i + 1] += fv;
      F[i] -= fu + fv;
      if constexpr (Accumulate) {
        eB += e;
        W.noalias() += u * fu.transpose() + v * fv.transpose();
      }
    }
    // Hertz: every listed (non-consecutive) pair, full list
    for (Index i = a; i < b; ++i) {
      const Vec3 xi = x[i];
      Vec3 fi = Vec3::Zero();
      for (std::uint64_t k = nbOff[i]; k < nbOff[i + 1]; ++k) {
        const Index j = nb[k];
        const Vec3 d = minImage(x[j] - xi);
        const Real r2 = d.squaredNorm();
        if (r2 >= D2) continue;
        Vec3 fj;
        const Real e = law::hertz(d, r2, D, KI, fj);
        // coincident nodes: the law's fixed +x direction must flip with the pair's order,
        // or both nodes (each visiting the pair in the full list) get the same push
        if (r2 == 0 && j < i) fj = -fj;
        fi -= fj;
        if constexpr (Accumulate) {
          if (i < j) {
            eC += e;
            W.noalias() += d * fj.transpose();
          }
        }
      }
      F[i] += fi;
    }
    if constexpr (Accumulate) {
      Real* s = &acc[12 * f];
      s[0] = eS;
      s[1] = eB;
      s[2] = eC;
      for (int k = 0; k < 9; ++k) s[3 + k] = W.data()[k];
    }
  }
}

}  // namespace

void FiberNetwork::computeForces(Energies* energies, Mat3* virial, std::vector<Energies>* perFiber) {
  updateNeighbors();
  const bool acc = energies || virial || perFiber;
  const Index nf = numFibers();
  if (acc) scratch_.resize(12 * nf);
  const bool ortho = cell_.isOrthorhombic();
  if (acc) {
    if (ortho) evaluate<true, true>(*this, scratch_);
    else evaluate<true, false>(*this, scratch_);
  } else {
    if (ortho) evaluate<false, true>(*this, scratch_);
    else evaluate<false, false>(*this, scratch_);
  }
  applyConstraints();
  if (!acc) return;
  Energies e;
  Mat3 W = Mat3::Zero();
  if (perFiber) perFiber->resize(nf);
  for (Index f = 0; f < nf; ++f) {
    const Real* s = &scratch_[12 * f];
    e.stretch += s[0];
    e.bend += s[1];
    e.contact += s[2];
    for (int k = 0; k < 9; ++k) W.data()[k] += s[3 + k];
    if (perFiber) (*perFiber)[f] = Energies{s[0], s[1], s[2]};
  }
  if (energies) *energies = e;
  if (virial) *virial = W;
}

}  // namespace yadefiber
