#include "NetworkGenerator.hpp"

#include <cmath>
#include <random>

namespace yadefiber {

Real cubeEdgeForDensity(Index nFibers, Index alpha, Real density, Real D) {
  const Real v = M_PI * D * D * D * (3.0 * static_cast<Real>(alpha) - 1.0) / 12.0 *
                 static_cast<Real>(nFibers) / density;
  return std::cbrt(v);
}

std::shared_ptr<FiberNetwork> randomNetwork(Index nFibers, Index alpha, Real density,
                                            std::uint64_t seed, const FiberParams& params) {
  params.validate();
  if (nFibers < 1) throwBadParameter("nFibers", std::to_string(nFibers), "must be an integer >= 1");
  if (alpha < 2) throwBadParameter("alpha", std::to_string(alpha), "must be an integer >= 2 (nodes per fiber)");
  if (!(std::isfinite(density) && density > 0 && density < 1))
    throwBadParameter("density", formatReal(density), "must be in (0, 1)");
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
  for (Index f = 0; f < nFibers; ++f) {
    const Vec3 c(edge * uniform(), edge * uniform(), edge * uniform());
    const Real z = 2 * uniform() - 1, phi = 2 * M_PI * uniform();
    const Real rxy = std::sqrt(std::max<Real>(0, 1 - z * z));
    const Vec3 u(rxy * std::cos(phi), rxy * std::sin(phi), z);
    for (Index k = 0; k < alpha; ++k)
      pos.push_back(c + (static_cast<Real>(k) - 0.5 * static_cast<Real>(alpha - 1)) * params.D * u);
    off.push_back(off.back() + alpha);
  }
  return std::make_shared<FiberNetwork>(PeriodicCell(edge * Mat3::Identity()), std::move(pos), std::move(off),
                                        params);
}

}  // namespace yadefiber
