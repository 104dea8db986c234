#include "parallel/SplitRun.hpp"

#ifdef _OPENMP
#include <omp.h>
#endif
#if defined(__SSE2__)
#include <emmintrin.h>
#endif

namespace yadefiber {

SplitRuns::SplitRuns(FiberNetwork& net, bool wanted, Index granule, int buffers, std::vector<double>& shares)
    : net_(net), shares_(shares), scratch_(net), granule_(granule), buffers_(buffers) {
#ifdef _OPENMP
  numThreads_ = omp_get_max_threads();
#endif
  const Index n = net.numNodes(), groups = ((n + kForceBlock - 1) / kForceBlock + granule - 1) / granule;
  // (a cross-linked network runs on the shared arrays: a bond's partner may lie anywhere, outside
  // a thread's private copy)
  on_ = wanted && numThreads_ > 1 && n >= kParallelMinNodes && groups >= numThreads_ && net.fixedNodes().empty() &&
        net.externalForces().empty() && net.crossLinks.empty();
  if (on_) slots_.resize(2 * numThreads_);
}

void SharedNodes::storeFence() {
#if defined(__SSE2__)
  _mm_sfence();
#endif
}

void SplitRuns::prepare() {
  if (!domains_.matches(net_, numThreads_, granule_, buffers_))
    domains_.plan(net_, numThreads_, granule_, buffers_, shares_);
}

void SplitRuns::finish(bool started) {
  if (stale_) domains_.rebuildList(net_);  // (without restoring the renumbered entries first)
  domains_.release();                      // the plan serves one list build: spent either way
  if (started) domains_.rebalance(shares_);
}

}  // namespace yadefiber
