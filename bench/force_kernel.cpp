// Force-evaluation micro-benchmark: a random network (default 400 fibers x 20 nodes at
// rho = 0.23, seed 1) relaxed by FIRE for 2000 steps, then `evals` calls of computeForces()
// without energies (the integrators' call). Prints ns per node-evaluation and a checksum of
// the forces, to compare builds. Built as BUILD/force_kernel; instruction counts need a build
// valgrind can run (cmake -DFIBER_NATIVE=OFF -DCMAKE_CXX_FLAGS=-march=x86-64-v3):
//
//   OMP_NUM_THREADS=1 valgrind --tool=callgrind --toggle-collect='*evaluateForces*' BUILD/force_kernel
//
// Arguments: [nFibers] [alpha] [density] [evals].
#include "relax/FireIntegrator.hpp"
#include "core/NetworkGenerator.hpp"

#include <chrono>
#include <cstdio>
#include <cstdlib>

using namespace yadefiber;

int main(int argc, char** argv) {
  const Index nFibers = argc > 1 ? std::atol(argv[1]) : 400;
  const Index alpha = argc > 2 ? std::atol(argv[2]) : 20;
  const Real density = argc > 3 ? std::atof(argv[3]) : 0.23;
  const Index evals = argc > 4 ? std::atol(argv[4]) : 300;
  auto net = randomNetwork(nFibers, alpha, density, 1, FiberParams());
  FireIntegrator fire;
  fire.run(*net, 2000);
  net->computeForces();
  const auto t0 = std::chrono::steady_clock::now();
  for (Index k = 0; k < evals; ++k) net->computeForces();
  const Real wall = std::chrono::duration<Real>(std::chrono::steady_clock::now() - t0).count();
  Real sum = 0;
  for (const Vec3& f : net->force) sum += f.cwiseAbs().sum();
  Energies e;
  net->computeForces(&e);
  std::printf("nodes %ld  pairs/node %.3f  ns/node-eval %.2f  sum|F| %.17g  E %.17g %.17g %.17g\n",
              static_cast<long>(net->numNodes()),
              static_cast<double>(net->neighbors().neighbors().size()) / static_cast<double>(net->numNodes()),
              1e9 * wall / (static_cast<Real>(evals) * static_cast<Real>(net->numNodes())), sum, e.stretch, e.bend,
              e.contact);
  return 0;
}
