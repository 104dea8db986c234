// The barrier of the split runs' steps (TeamBarrier). The split runs themselves are tested
// against one thread, bit for bit, in test_relaxation.cpp (at 2 and 3 threads: on a two-core
// machine the latter takes the path that sleeps at once).
#include "parallel/TeamBarrier.hpp"
#include <gtest/gtest.h>
#include <omp.h>

#include <cstdlib>
#include <string>
#include <vector>

using namespace yadefiber;

namespace {

/// Rounds of: every thread writes the round's number into its slot, barrier, every thread
/// reads all slots (each must hold the round's number), barrier. Returns the wrong reads, and
/// the rounds the team made in `rounds` (-1 when the team got fewer threads than asked for).
long wrongReads(int threads, int cores, int rounds, long& made) {
  TeamBarrier barrier;
  barrier.reset(threads, cores);
  std::vector<long> slot(static_cast<std::size_t>(threads) * 16, -1);  // a line per thread
  long wrong = 0;
  made = 0;
#pragma omp parallel num_threads(threads) reduction(+ : wrong)
  {
    const int t = omp_get_thread_num();
    if (omp_get_num_threads() == threads) {
      for (int r = 0; r < rounds; ++r) {
        slot[16 * t] = r;
        barrier.arriveAndWait();
        for (int u = 0; u < threads; ++u) wrong += slot[16 * u] != r;
        barrier.arriveAndWait();
        if (t == 0) ++made;
      }
    } else if (t == 0) {
      made = -1;
    }
  }
  return wrong;
}

}  // namespace

// Every write made before the barrier is seen by every thread after it, round after round,
// whether the waiting threads spin (as many threads as cores) or sleep at once (more threads
// than cores), and the barrier serves any number of rounds (its count starts again).
TEST(TeamBarrier, EveryThreadSeesTheWritesOfEveryOtherBeforeItLeaves) {
  const int cores = omp_get_num_procs();
  for (const int threads : {2, 3, 5}) {
    // spinning where the machine has a core per thread, sleeping at once always
    for (const int asCores : {threads <= cores ? threads : 1, 1}) {
      long made = 0;
      const long wrong = wrongReads(threads, asCores, 2000, made);
      if (made < 0) GTEST_SKIP() << "the OpenMP runtime gave fewer than " << threads << " threads";
      EXPECT_EQ(made, 2000) << threads << " threads";
      EXPECT_EQ(wrong, 0) << threads << " threads, " << asCores << " cores given, " << cores << " here";
    }
  }
}

// How long a waiting thread spins: kSpinTime with a core per thread, not at all with more
// threads than cores, and as OMP_WAIT_POLICY asks (either case, as the runtimes read it);
// a barrier under either policy still holds.
TEST(TeamBarrier, SpinsAsTheMachineAndOmpWaitPolicyAsk) {
  const char* before = std::getenv("OMP_WAIT_POLICY");
  const std::string saved = before ? before : "";
  TeamBarrier b;
  unsetenv("OMP_WAIT_POLICY");
  b.reset(2, 2);
  EXPECT_EQ(b.spinTime(), TeamBarrier::Clock::duration(TeamBarrier::kSpinTime));
  b.reset(3, 2);
  EXPECT_EQ(b.spinTime(), TeamBarrier::Clock::duration::zero());
  for (const char* passive : {"PASSIVE", "passive"}) {
    setenv("OMP_WAIT_POLICY", passive, 1);
    b.reset(2, 2);
    EXPECT_EQ(b.spinTime(), TeamBarrier::Clock::duration::zero()) << passive;
  }
  for (const char* active : {"ACTIVE", "Active"}) {
    setenv("OMP_WAIT_POLICY", active, 1);
    b.reset(3, 2);
    EXPECT_EQ(b.spinTime(), TeamBarrier::Clock::duration::max()) << active;
  }
  setenv("OMP_WAIT_POLICY", "ACTIVELY", 1);  // not a policy: the default
  b.reset(2, 2);
  EXPECT_EQ(b.spinTime(), TeamBarrier::Clock::duration(TeamBarrier::kSpinTime));
  for (const char* policy : {"ACTIVE", "PASSIVE"}) {
    setenv("OMP_WAIT_POLICY", policy, 1);
    long made = 0;
    const long wrong = wrongReads(2, 2, 500, made);
    if (made >= 0) {
      EXPECT_EQ(made, 500) << policy;
      EXPECT_EQ(wrong, 0) << policy;
    }
  }
  if (before)
    setenv("OMP_WAIT_POLICY", saved.c_str(), 1);
  else
    unsetenv("OMP_WAIT_POLICY");
}
