#pragma once
// Cores a caller lends a run's gradient updates while it has no other use for them: a sweep
// of two jobs on two cores trains each run on one, and the last run in flight, once the other
// job has nothing left to claim, takes both.
//
// The loan is an arena of the lent threads. Once open() is called, the Trainer runs its
// updates in it (and nothing else: the environment steps stay on the caller's arena), and
// SacLearner's ThreadChoice times whether the extra threads pay. Results do not depend on
// it: every update is bitwise the same on any number of threads.

#include <atomic>

#include <tbb/task_arena.h>

namespace mas {

class CoreLoan {
 public:
  // threads: the arena's concurrency, the caller's own thread included.
  explicit CoreLoan(int threads) : arena_(threads) {}
  CoreLoan(const CoreLoan&) = delete;
  CoreLoan& operator=(const CoreLoan&) = delete;

  // From any thread: the updates that begin after this run on the loan's threads. A loan
  // once open stays open.
  void open() { open_.store(true, std::memory_order_relaxed); }
  bool is_open() const { return open_.load(std::memory_order_relaxed); }
  tbb::task_arena& arena() { return arena_; }

 private:
  tbb::task_arena arena_;
  std::atomic<bool> open_{false};
};

}  // namespace mas
