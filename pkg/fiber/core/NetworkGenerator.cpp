#include "core/NetworkGenerator.hpp"

#include <cmath>
#include <random>
#include <sstream>

namespace yadefiber {

Real cubeEdgeForDensity(Index nFibers, Index alpha, Real density, Real D) {
  const Real v = M_PI * D * D * D * (3.0 * static_cast<Real>(alpha) - 1.0) / 12.0 *
                 static_cast<Real>(nFibers) / density;
  return std::cbrt(v);
}

namespace {

/// Uniform grid of placed nodes in the cubic periodic box, bins of edge >= D, for the
/// overlap test of random sequential addition. At most about NeighborList::maxPaddedBins of
/// the nodes to place (wider bins in a dilute box), so that memory follows the nodes, not
/// the box volume.
class PlacementGrid {
 public:
  PlacementGrid(Real edge, Real D, Index numNodes) : edge_(edge), D2_(D * D) {
    const Real most = std::cbrt(static_cast<Real>(NeighborList::maxPaddedBins(numNodes)));
    nb_ = std::max(1, static_cast<int>(std::min(most, std::floor(edge / D))));
    bins_.resize(static_cast<std::size_t>(nb_) * nb_ * nb_);
  }
  bool overlaps(const Vec3& x) const {
    const int nbEff = nb_ < 3 ? 1 : 3;  // tiny boxes: scan everything once
    Eigen::Vector3i b = bin(x);
    for (int dz = 0; dz < nbEff; ++dz)
      for (int dy = 0; dy < nbEff; ++dy)
        for (int dx = 0; dx < nbEff; ++dx) {
          const int sx = nb_ < 3 ? 0 : (b[0] + dx - 1 + nb_) % nb_, sy = nb_ < 3 ? 0 : (b[1] + dy - 1 + nb_) % nb_,
                    sz = nb_ < 3 ? 0 : (b[2] + dz - 1 + nb_) % nb_;
          if (nb_ < 3) {
            for (const auto& cell : bins_)
              for (const Vec3& y : cell)
                if (minImage(y - x).squaredNorm() < D2_) return true;
            return false;
          }
          for (const Vec3& y : bins_[(static_cast<std::size_t>(sz) * nb_ + sy) * nb_ + sx])
            if (minImage(y - x).squaredNorm() < D2_) return true;
        }
    return false;
  }
  void add(const Vec3& x) {
    const Eigen::Vector3i b = bin(x);
    bins_[(static_cast<std::size_t>(b[2]) * nb_ + b[1]) * nb_ + b[0]].push_back(x);
  }

 private:
  Eigen::Vector3i bin(const Vec3& x) const {
    Eigen::Vector3i b;
    for (int k = 0; k < 3; ++k) {
      const Real s = x[k] / edge_ - std::floor(x[k] / edge_);
      b[k] = std::min(nb_ - 1, std::max(0, static_cast<int>(s * nb_)));
    }
    return b;
  }
  Vec3 minImage(Vec3 d) const {
    for (int k = 0; k < 3; ++k) d[k] -= edge_ * std::nearbyint(d[k] / edge_);
    return d;
  }
  Real edge_, D2_;
  int nb_;
  std::vector<std::vector<Vec3>> bins_;
};

}  // namespace

std::shared_ptr<FiberNetwork> randomNetwork(Index nFibers, Index alpha, Real density,
                                            std::uint64_t seed, const FiberParams& params, bool overlap,
                                            Index maxAttempts) {
  params.validate();
  if (nFibers < 1) throwBadParameter("nFibers", std::to_string(nFibers), "must be an integer >= 1");
  if (alpha < 2) throwBadParameter("alpha", std::to_string(alpha), "must be an integer >= 2 (nodes per fiber)");
  if (!(std::isfinite(density) && density > 0 && density < 1))
    throwBadParameter("density", formatReal(density), "must be in (0, 1)");
  // refused before any allocation: more nodes than a network can number, or than memory holds
  if (alpha > FiberNetwork::kMaxNodes || nFibers > FiberNetwork::kMaxNodes / alpha) {
    std::ostringstream o;
    o.precision(4);
    o << "gives nFibers x alpha = " << static_cast<double>(nFibers) * static_cast<double>(alpha)
      << " nodes, more than the " << FiberNetwork::kMaxNodes
      << " a network can number (32-bit node numbers in the neighbour list); they would need at least "
      << static_cast<double>(nFibers) * static_cast<double>(alpha) * FiberNetwork::kMinBytesPerNode / 1e9 << " GB";
    throwBadParameter("nFibers", std::to_string(nFibers), o.str());
  }
  FiberNetwork::requireFeasibleSize("nFibers", std::to_string(nFibers) + " (alpha = " + std::to_string(alpha) + ")",
                                    nFibers * alpha);
  const Real edge = cubeEdgeForDensity(nFibers, alpha, density, params.D);
  if (!(params.D < 0.5 * edge))
    throwBadParameter("density", formatReal(density),
                      "gives a cell of edge " + formatReal(edge) + " < 2 D = " + formatReal(2 * params.D) +
                          ", too small for the minimum-image convention; use more fibers or a lower density");
  std::mt19937_64 rng(seed);
  auto uniform = [&rng]() { return static_cast<Real>(rng() >> 11) * 0x1.0p-53; };  // [0, 1)
  std::vector<Vec3> pos;
  pos.reserve(static_cast<std::size_t>(nFibers * alpha));
  std::vector<Index> off(1, 0);
  if (maxAttempts < 1) throwBadParameter("maxAttempts", std::to_string(maxAttempts), "must be >= 1");
  PlacementGrid grid(edge, params.D, overlap ? 0 : nFibers * alpha);
  std::vector<Vec3> trial(alpha);
  for (Index f = 0; f < nFibers; ++f) {
    for (Index attempt = 0;; ++attempt) {
      if (attempt >= maxAttempts)
        throwBadParameter("density", formatReal(density),
                          "is too high for non-overlapping random placement: fiber " + std::to_string(f) +
                              " found no free place in " + std::to_string(maxAttempts) +
                              " draws; use overlap=True or a lower density");
      const Vec3 c(edge * uniform(), edge * uniform(), edge * uniform());
      const Real z = 2 * uniform() - 1, phi = 2 * M_PI * uniform();
      const Real rxy = std::sqrt(std::max<Real>(0, 1 - z * z));
      const Vec3 u(rxy * std::cos(phi), rxy * std::sin(phi), z);
      bool free = true;
      for (Index k = 0; k < alpha; ++k) {
        trial[k] = c + (static_cast<Real>(k) - 0.5 * static_cast<Real>(alpha - 1)) * params.D * u;
        if (!overlap && grid.overlaps(trial[k])) {
          free = false;
          break;
        }
      }
      if (!free) continue;
      for (Index k = 0; k < alpha; ++k) {
        pos.push_back(trial[k]);
        if (!overlap) grid.add(trial[k]);
      }
      break;
    }
    off.push_back(off.back() + alpha);
  }
  auto net = std::make_shared<FiberNetwork>(PeriodicCell(edge * Mat3::Identity()), std::move(pos), std::move(off),
                                            params);
  net->sortFibers();
  return net;
}

}  // namespace yadefiber
