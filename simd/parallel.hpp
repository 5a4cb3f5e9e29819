#pragma once
// Deterministic parallel loops over agents.
//
// [0, n) is cut into chunks of a fixed number of lanes; chunk boundaries depend on n and the
// chunk size only, never on the thread count, and a reduction keeps one partial per chunk
// that the caller adds in chunk order. So every result is bitwise the same on 1 or 2 threads.

#include "simd/layout.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/partitioner.h>

#include <algorithm>
#include <cstddef>

namespace mas::simd {

// Agents per chunk: big enough to amortise a task (~tens of microseconds of work for the
// cheapest environment), small enough that a 1k-agent batch still splits across 2 cores.
inline constexpr std::size_t kDefaultChunk = 512;

inline std::size_t chunk_count(std::size_t n, std::size_t chunk) {
  return (n + chunk - 1) / chunk;
}

// body(chunk_index, begin, end) for every chunk, in parallel; chunk must be a multiple of
// kLanes so that every chunk but the last starts and ends on register boundaries.
template <class Body>
void parallel_chunks(std::size_t n, std::size_t chunk, Body&& body) {
  assert(chunk > 0 && chunk % kLanes == 0);
  const std::size_t chunks = chunk_count(n, chunk);
  tbb::parallel_for(
      tbb::blocked_range<std::size_t>(0, chunks, 1),
      [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t c = r.begin(); c != r.end(); ++c)
          body(c, c * chunk, std::min(n, (c + 1) * chunk));
      },
      tbb::simple_partitioner());
}

// body(task) for task in [0, tasks), in parallel, one task at a time per thread. For work
// whose split is fixed by the caller (network members x sample chunks, say). With
// parallel = false the tasks run in order on the calling thread: the same results, without
// waking another thread for work smaller than the wake-up.
template <class Body>
void parallel_tasks(std::size_t tasks, Body&& body, bool parallel = true) {
  if (!parallel || tasks <= 1) {
    for (std::size_t t = 0; t < tasks; ++t)
      body(t);
    return;
  }
  tbb::parallel_for(
      tbb::blocked_range<std::size_t>(0, tasks, 1),
      [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t t = r.begin(); t != r.end(); ++t)
          body(t);
      },
      tbb::simple_partitioner());
}

}  // namespace mas::simd
