// yade-fiber: scratch memory lent in turn to the neighbour-list builds and the split runs.
#pragma once

#include <algorithm>
#include <cstdint>
#include <vector>

#include "core/Types.hpp"

namespace yadefiber {

/// One block of scratch memory that a network lends in turn to its neighbour-list builds (the
/// binned positions) and to the private copies of its integrators' split runs (ThreadDomains),
/// which are never held at once. While an integrator's run holds the arena (Hold), the block
/// is kept between lendings instead of freed.
///
/// Why: glibc gives blocks of its mmap threshold (128 KB and more) back to the system when they
/// are freed, so a run that freed its copies before every list build and allocated them again
/// after it paid for the first touch of every page of them at every build (the zero fill of the
/// copies faulted in their pages). The block is as large as the larger of the two uses; the
/// most memory held at once grows only by the build's other scratch, held beside it (its bins'
/// starts and nodes, a thread's part of the list).
class ScratchArena {
 public:
  ScratchArena() = default;
  /// A copy (of a network) starts without scratch.
  ScratchArena(const ScratchArena&) {}
  ScratchArena& operator=(const ScratchArena&) { return *this; }

  /// At least n doubles, 64-byte aligned, their values unspecified; nullptr while the block is
  /// lent (the caller then uses memory of its own). The block grows without copying its values.
  Real* take(std::size_t n) {
    if (lent_) return nullptr;
    if (v_.size() < n + kAlign) {
      std::vector<Real>().swap(v_);  // (freed first: never the old and the new block at once)
      v_.resize(n + kAlign);
      ++allocations_;
      peak_ = std::max(peak_, bytes());
    }
    lent_ = true;
    return aligned(v_.data());
  }
  /// The borrower is done with the block: it is freed unless the arena is held.
  void giveBack() {
    lent_ = false;
    freeIfIdle();
  }
  /// How many blocks were allocated since construction (a copy starts at 0).
  std::size_t allocations() const { return allocations_; }
  /// Bytes of the block (kept or lent).
  std::size_t bytes() const { return v_.capacity() * sizeof(Real); }
  /// The largest block since the last call (for memory accounting: the borrowers count only
  /// memory of their own).
  std::size_t takePeak() {
    const std::size_t p = std::max(peak_, bytes());
    peak_ = 0;
    return p;
  }

  /// Memory borrowed for a while: from an arena when one is given and its block is not lent,
  /// else memory of its own; given back (or freed) by reset() and at destruction.
  class Lease {
   public:
    Lease() = default;
    Lease(const Lease&) = delete;
    Lease& operator=(const Lease&) = delete;
    ~Lease() { reset(); }
    /// n doubles, 64-byte aligned, their values unspecified (what the lease held before is
    /// given back first).
    Real* take(ScratchArena* arena, std::size_t n) {
      reset();
      if (Real* p = arena ? arena->take(n) : nullptr) {
        from_ = arena;
        return p;
      }
      own_.resize(n + kAlign);
      return aligned(own_.data());
    }
    void reset() {
      if (from_) from_->giveBack();
      from_ = nullptr;
      std::vector<Real>().swap(own_);
    }
    /// Bytes of its own (0 while it borrows the arena's block, which the arena accounts for).
    std::size_t ownBytes() const { return own_.capacity() * sizeof(Real); }

   private:
    ScratchArena* from_ = nullptr;
    std::vector<Real> own_;
  };

  /// While a Hold exists, a block given back is kept for the next borrower; the last Hold
  /// frees it (unless it is lent).
  class Hold {
   public:
    explicit Hold(ScratchArena& a) : a_(a) { ++a_.holds_; }
    Hold(const Hold&) = delete;
    Hold& operator=(const Hold&) = delete;
    ~Hold() {
      --a_.holds_;
      a_.freeIfIdle();
    }

   private:
    ScratchArena& a_;
  };

 private:
  static constexpr std::size_t kAlign = 8;  // doubles: 64 bytes
  static Real* aligned(Real* p) {
    const auto at = reinterpret_cast<std::uintptr_t>(p) / sizeof(Real);
    return p + (kAlign - at % kAlign) % kAlign;
  }
  void freeIfIdle() {  // neither held nor lent: the block is freed
    if (holds_ == 0 && !lent_) std::vector<Real>().swap(v_);
  }
  std::vector<Real> v_;
  std::size_t peak_ = 0, allocations_ = 0;
  bool lent_ = false;
  int holds_ = 0;
};

}  // namespace yadefiber
