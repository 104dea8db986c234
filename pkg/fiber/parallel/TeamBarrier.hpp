// yade-fiber: the barrier of the split runs' steps.
#pragma once

#include <atomic>
#include <cctype>
#include <chrono>
#include <condition_variable>
#include <cstdlib>
#include <mutex>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

namespace yadefiber {

/// A barrier for the threads of one parallel region that all take the same sequence of
/// barriers (the split runs' steps: one to three per step). Every thread arrives (one atomic
/// increment); the last one resets the count and opens the next generation, for which the
/// others wait. Arriving releases, leaving acquires: what a thread wrote before it arrived is
/// visible to every thread after it leaves (streaming stores need their own _mm_sfence first,
/// as before any barrier).
///
/// Why not `#pragma omp barrier`: libgomp's costs several times this one's, and a split run's
/// step of a small network is short enough for that to show (FIRE's has up to three barriers).
///
/// A waiting thread spins (with the pause hint) for up to kSpinTime, then sleeps until the
/// last thread wakes it; with more team threads than the machine has cores, it sleeps at once.
/// OMP_WAIT_POLICY is honoured as the OpenMP runtime honours it: PASSIVE sleeps at once, ACTIVE
/// spins until the barrier opens. The spin outlasts a time slice, as libgomp's does (300,000
/// turns of its wait loop by default, 100 with more threads than cores): on a loaded machine
/// the thread waited for may lose its core to another process for a slice, and a waiter that
/// slept early then woke late at every such step.
class TeamBarrier {
 public:
  using Clock = std::chrono::steady_clock;
  /// How long a waiting thread spins before it sleeps by default (in time, not in turns: the
  /// length of a pause differs several-fold between processor models).
  static constexpr std::chrono::microseconds kSpinTime{5000};

  /// For a team of `threads` threads on a machine with `cores` hardware threads (and the
  /// environment's OMP_WAIT_POLICY). Not while a thread waits.
  void reset(int threads, int cores) {
    threads_ = threads;
    const char* policy = std::getenv("OMP_WAIT_POLICY");
    auto is = [policy](const char* word) {  // (case-insensitive, as the runtimes read it)
      if (!policy) return false;
      std::size_t k = 0;
      for (; word[k]; ++k)
        if (std::toupper(static_cast<unsigned char>(policy[k])) != word[k]) return false;
      return policy[k] == 0;
    };
    if (is("ACTIVE"))
      spin_ = Clock::duration::max();
    else if (is("PASSIVE") || threads > cores)
      spin_ = Clock::duration::zero();
    else
      spin_ = kSpinTime;
    count_.store(0, std::memory_order_relaxed);
  }
  /// How long a waiting thread of this team spins before it sleeps (set by reset).
  Clock::duration spinTime() const { return spin_; }

  /// Thread of the team: wait until every thread of the team has arrived.
  void arriveAndWait() {
    const unsigned g = generation_.load(std::memory_order_acquire);
    if (count_.fetch_add(1, std::memory_order_acq_rel) == threads_ - 1) {
      count_.store(0, std::memory_order_relaxed);
      generation_.store(g + 1, std::memory_order_seq_cst);
      // A sleeper counts itself before it looks at the generation (both seq_cst): it saw the
      // new one, or it is counted here. Taking the lock orders this wake after its look.
      if (sleepers_.load(std::memory_order_seq_cst) > 0) {
        { std::lock_guard<std::mutex> lock(mutex_); }
        wake_.notify_all();
      }
      return;
    }
    if (spin_.count() > 0) {
      const Clock::time_point start = Clock::now();
      for (unsigned k = 1; generation_.load(std::memory_order_acquire) == g; ++k) {
#if defined(__SSE2__)
        _mm_pause();
#endif
        if (k % 256 == 0 && Clock::now() - start >= spin_) break;
      }
    }
    if (generation_.load(std::memory_order_acquire) != g) return;
    sleepers_.fetch_add(1, std::memory_order_seq_cst);
    {
      std::unique_lock<std::mutex> lock(mutex_);
      wake_.wait(lock, [&] { return generation_.load(std::memory_order_seq_cst) != g; });
    }
    sleepers_.fetch_sub(1, std::memory_order_relaxed);
  }

 private:
  int threads_ = 1;
  Clock::duration spin_ = kSpinTime;
  alignas(64) std::atomic<int> count_{0};
  alignas(64) std::atomic<unsigned> generation_{0};
  alignas(64) std::atomic<int> sleepers_{0};
  std::mutex mutex_;
  std::condition_variable wake_;
};

}  // namespace yadefiber
