#pragma once
// Helpers for measuring a peer or a limit inside the benchmark binary that reports against
// it, so that every ratio compares two figures taken on the same machine in the same run.

#include "simd/layout.hpp"

#include <benchmark/benchmark.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstddef>
#include <map>
#include <string>
#include <thread>
#include <utility>
#include <vector>

namespace mas::bench {

// Best seconds per call of f over `rounds` rounds of at least `min_seconds` each: the
// best round is the one least disturbed by the rest of the machine.
template <class F>
double seconds_per_call(F&& f, double min_seconds = 0.1, int rounds = 5) {
  using Clock = std::chrono::steady_clock;
  f();  // warm caches and page tables
  double best = 1e300;
  for (int r = 0; r < rounds; ++r) {
    std::size_t calls = 0;
    const auto start = Clock::now();
    double elapsed = 0.0;
    do {
      f();
      ++calls;
      elapsed = std::chrono::duration<double>(Clock::now() - start).count();
    } while (elapsed < min_seconds);
    best = std::min(best, elapsed / static_cast<double>(calls));
  }
  return best;
}

// Measures once per key and process, then returns the cached figure.
template <class F>
double cached(const std::string& key, F&& measure) {
  static std::map<std::string, double> cache;
  auto it = cache.find(key);
  if (it == cache.end()) it = cache.emplace(key, measure()).first;
  return it->second;
}

// Wall seconds of a benchmark's timing loop, for counters that are ratios of rates:
//   Stopwatch watch;  for (auto _ : state) {...}  const double s = watch.seconds();
class Stopwatch {
 public:
  double seconds() const {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  }

 private:
  std::chrono::steady_clock::time_point start_ = std::chrono::steady_clock::now();
};

// Runs f inside a TBB arena of exactly `threads` threads.
template <class F>
auto in_arena(int threads, F&& f) {
  tbb::task_arena arena(threads);
  return arena.execute(std::forward<F>(f));
}

// FLOP/s of body() -- a register-only loop of flops_per_call FLOPs -- run on `threads`
// threads at once, best of 5 rounds of at least round_seconds.
template <class Body>
double register_loop_flops(int threads, double flops_per_call, Body&& body,
                           double round_seconds = 0.1) {
  const double seconds = in_arena(threads, [&] {
    return seconds_per_call([&] { tbb::parallel_for(0, threads, [&](int) { body(); }); },
                            round_seconds, 5);
  });
  return flops_per_call * threads / seconds;
}

// FLOP/s of independent FMA chains held in registers, on `threads` threads, measured now.
inline double fma_loop_flops(int threads, double round_seconds = 0.1) {
  constexpr int kChains = 16;
  constexpr std::size_t kIters = 1 << 18;
  return register_loop_flops(
      threads, 2.0 * kChains * simd::kLanes * kIters,
      [] {
        simd::Batch acc[kChains];
        for (int c = 0; c < kChains; ++c)
          acc[c] = simd::Batch(static_cast<float>(c));
        const simd::Batch mul(0.999999f), add(1e-7f);
        for (std::size_t i = 0; i < kIters; ++i)
          for (int c = 0; c < kChains; ++c)
            acc[c] = simd::fma(acc[c], mul, add);
        float s = 0;
        for (int c = 0; c < kChains; ++c)
          s += xsimd::hadd(acc[c]);
        benchmark::DoNotOptimize(s);
      },
      round_seconds);
}

// The machine's fp32 compute peak on `threads` threads, measured once per process.
inline double fma_peak_flops(int threads) {
  return cached("fma_peak" + std::to_string(threads), [&] { return fma_loop_flops(threads); });
}

// How many cores' worth of FMA throughput `threads` threads get now: their register loop's
// FLOP/s against one thread's, each the best of 5 rounds of 10 ms (not cached), so a vCPU
// withheld for a whole round shows and a shorter gap may not. A virtual machine's host may
// lend its second vCPU only part of the time; a 2-thread figure stands for two cores only
// where this, taken before and after it, is near 2 (through docs/perf.md's 2026-12-24
// section it stayed 1.97-2.00, while core_round_trip_ns moved).
inline double cores_available(int threads) {
  return fma_loop_flops(threads, 0.01) / fma_loop_flops(1, 0.01);
}

// Nanoseconds for a cache line to go from one thread to another and back, two unpinned
// threads spinning on one atomic (median of 5 rounds of 20,000 round trips): about 100 ns
// between cores that share an L3, several hundred as between dies, where a host may place two
// vCPUs. It tells the placement when it is measured, not during an earlier benchmark. 0 with
// fewer than 2 hardware threads.
inline double core_round_trip_ns() {
  if (std::thread::hardware_concurrency() < 2) return 0.0;
  constexpr int kTrips = 20000;
  std::vector<double> rounds;
  for (int round = 0; round < 5; ++round) {
    alignas(64) std::atomic<int> flag{0};
    std::thread echo([&] {
      for (int i = 0; i < kTrips; ++i) {
        while (flag.load(std::memory_order_acquire) != 2 * i + 1) {
        }
        flag.store(2 * i + 2, std::memory_order_release);
      }
    });
    const auto start = std::chrono::steady_clock::now();
    for (int i = 0; i < kTrips; ++i) {
      flag.store(2 * i + 1, std::memory_order_release);
      while (flag.load(std::memory_order_acquire) != 2 * i + 2) {
      }
    }
    const double s =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    echo.join();
    rounds.push_back(s / kTrips * 1e9);
  }
  std::sort(rounds.begin(), rounds.end());
  return rounds[rounds.size() / 2];
}

}  // namespace mas::bench
