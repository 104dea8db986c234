// yade-fiber: the energies by term and the configurational virial, per fiber.
//
// Virial W = sum_k x_k (x) F_k written in translation-invariant form:
//   bond (i, j=i+1), d = x_j - x_i:          d (x) F_j
//   triple (i-1, i, i+1), a, b from x_i:     a (x) F_{i-1} + b (x) F_{i+1}
//   pair (i, j), d = minImage(x_j - x_i):    d (x) F_j   (counted once, for i < j)
// so that P = tr(W)/(3V) = -dE/dV for an affine deformation of all nodes.
#include "forces/Observables.hpp"

#include "forces/ForceLaws.hpp"
#include "forces/MinImage.hpp"

namespace yadefiber {

namespace {

template <bool Ortho>
void evaluate(const FiberNetwork& net, std::vector<Real>& acc) {
  const FiberParams& p = net.params();
  const MinImage<Ortho> minImage(net.cell());
  const std::vector<Index>& off = net.fiberOffsets();
  const auto& nbOff = net.neighbors().offsets();
  const auto& nb = net.neighbors().neighbors();
  const Vec3* x = net.pos.data();
  const Index nf = net.numFibers();
  const Real D = p.D, D2 = D * D, KS = p.KS, KB = p.KB, KI = p.KI;

#pragma omp parallel for schedule(dynamic, 4) if (net.numNodes() >= kParallelMinNodes)
  for (Index f = 0; f < nf; ++f) {
    const Index a = off[f], b = off[f + 1];
    Real eS = 0, eB = 0, eC = 0;
    Mat3 W = Mat3::Zero();
    // stretch: consecutive pairs
    for (Index i = a; i + 1 < b; ++i) {
      const Vec3 d = x[i + 1] - x[i];
      Vec3 fj;
      eS += law::stretch(d, D, KS, fj);
      W.noalias() += d * fj.transpose();
    }
    // bending: consecutive triples, angle at the middle node
    for (Index i = a + 1; i + 1 < b; ++i) {
      const Vec3 u = x[i - 1] - x[i], v = x[i + 1] - x[i];
      Vec3 fu, fv;
      eB += law::bend(u, v, KB, fu, fv);
      W.noalias() += u * fu.transpose() + v * fv.transpose();
    }
    // Hertz: every listed pair once (i < j)
    for (Index i = a; i < b; ++i) {
      for (std::uint64_t k = nbOff[i]; k < nbOff[i + 1]; ++k) {
        const Index j = nb[k];
        if (j < i) continue;
        const Vec3 d = minImage(x[j] - x[i]);
        const Real r2 = d.squaredNorm();
        if (r2 >= D2) continue;
        Vec3 fj;
        eC += law::hertz(d, r2, D, KI, fj);
        W.noalias() += d * fj.transpose();
      }
    }
    Real* s = &acc[12 * f];
    s[0] = eS;
    s[1] = eB;
    s[2] = eC;
    for (int k = 0; k < 9; ++k) s[3 + k] = W.data()[k];
  }
}

}  // namespace

void fiberEnergiesAndVirial(const FiberNetwork& net, std::vector<Real>& acc) {
  acc.resize(12 * net.numFibers());
  if (net.cell().isOrthorhombic()) evaluate<true>(net, acc);
  else evaluate<false>(net, acc);
}

}  // namespace yadefiber
