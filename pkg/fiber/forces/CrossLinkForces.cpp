#include "forces/CrossLinkForces.hpp"

#include <stdexcept>

namespace yadefiber {

void addCrossLinkForces(const FiberNetwork& net, const PositionView& view, Index lo, Index hi, Real* gx, Real* gy,
                        Real* gz, Index stride) {
  const CrossLinks& xl = net.crossLinks;
  if (xl.empty()) return;
  if (view.base != 0)
    throw std::logic_error("cross-link forces: the positions' view does not show every node (a split run's copy)");
  const std::uint64_t* begin = xl.nodeBegin().data();
  const Index* partner = xl.partners().data();
  const Real* r0 = xl.restLengths().data();
  const Real* X = view.X;
  const PeriodicCell& cell = net.cell();
  const Real D = net.params().D, KX = xl.KX();
  for (Index i = lo; i < hi; ++i) {
    const std::uint64_t a = begin[i], e = begin[i + 1];
    if (a == e) continue;
    const Index k = (i - lo) * stride;
    for (std::uint64_t q = a; q < e; ++q) {
      // the bond's lower node first: both nodes compute the same d and law, bit for bit
      const Index j = partner[q], b0 = std::min(i, j), b1 = std::max(i, j);
      const Vec3 d = cell.minImage(Vec3(X[3 * b1] - X[3 * b0], X[3 * b1 + 1] - X[3 * b0 + 1], X[3 * b1 + 2] - X[3 * b0 + 2]));
      Vec3 f;
      law::crossLink(d, r0[q], D, KX, f);
      if (i == b0) f = -f;
      gx[k] += f[0];
      gy[k] += f[1];
      gz[k] += f[2];
    }
  }
}

void addCrossLinkEnergyAndVirial(const FiberNetwork& net, Real& energy, Mat3& W, std::vector<Energies>* perFiber) {
  const CrossLinks& xl = net.crossLinks;
  const Real D = net.params().D, KX = xl.KX();
  Real E = 0;
  for (const CrossLink& b : xl.bonds()) {
    const Vec3 d = net.cell().minImage(net.pos[b.j] - net.pos[b.i]);
    Vec3 f;
    const Real e = law::crossLink(d, b.r0, D, KX, f);
    E += e;
    W.noalias() += d * f.transpose();
    if (perFiber) {
      (*perFiber)[net.fiberOf(b.i)].crosslink += 0.5 * e;
      (*perFiber)[net.fiberOf(b.j)].crosslink += 0.5 * e;
    }
  }
  energy += E;
}

}  // namespace yadefiber
