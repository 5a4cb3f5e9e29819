#pragma once
// Runs a callable under an explicit TBB thread limit, for tests that compare 1 and 2 threads
// within one process.

#include <tbb/task_arena.h>

#include <utility>

namespace mas::test {

template <class F>
auto with_threads(int threads, F&& f) {
  tbb::task_arena arena(threads);
  return arena.execute(std::forward<F>(f));
}

}  // namespace mas::test
