// bench_batch_env: batched environment throughput against the memory-bandwidth roofline.
//
// BM_triad is STREAM's triad a = b + s c over arrays far larger than the caches; its bytes
// per second, counted as STREAM counts them (3 x 4 bytes per element, no write-allocate),
// are the roofline. BM_toyhop reports the bytes one ToyHop step reads and writes per agent,
// counted the same way, as a fraction of the triad measured on the same thread count in the
// same run (counter roofline_frac). At 1k and 64k agents the working set fits in cache, so
// the fraction may exceed 1.

#include "batch_env/toyhop.hpp"
#include "bench/support/measure.hpp"
#include "simd/parallel.hpp"

#include <benchmark/benchmark.h>

#include <string>

using namespace mas;

namespace {

constexpr std::size_t kTriadElems = std::size_t{1} << 25;  // 128 MiB per array
constexpr std::size_t kTriadChunk = std::size_t{1} << 16;

struct Triad {
  simd::Arena arena;
  simd::MatView a, b, c;
  Triad() {
    a = arena.alloc<float>(1, kTriadElems);
    b = arena.alloc<float>(1, kTriadElems);
    c = arena.alloc<float>(1, kTriadElems);
    std::fill(b.data, b.data + kTriadElems, 1.0f);
    std::fill(c.data, c.data + kTriadElems, 2.0f);
  }
  // a = b + s c; lanes = elements
  void run(float s) {
    simd::parallel_chunks(kTriadElems, kTriadChunk, [&](std::size_t, std::size_t lo, std::size_t hi) {
      const simd::Batch scale(s);
      for (std::size_t i = lo; i < hi; i += simd::kLanes)
        simd::store(a.data + i, xsimd::fma(scale, simd::load(c.data + i), simd::load(b.data + i)));
    });
  }
  static constexpr double kBytes = 3.0 * sizeof(float) * kTriadElems;
};

Triad& triad() {
  static Triad t;
  return t;
}

double triad_bytes_per_s(int threads) {
  return bench::cached("triad" + std::to_string(threads), [&] {
    return Triad::kBytes / bench::in_arena(threads, [&] {
             return bench::seconds_per_call([&] { triad().run(3.0f); }, 0.2, 5);
           });
  });
}

void BM_triad(benchmark::State& state) {
  const int threads = static_cast<int>(state.range(0));
  Triad& t = triad();
  bench::in_arena(threads, [&] {
    for (auto _ : state) t.run(3.0f);
  });
  state.SetBytesProcessed(static_cast<int64_t>(Triad::kBytes * static_cast<double>(state.iterations())));
}
BENCHMARK(BM_triad)->Arg(1)->Arg(2)->UseRealTime()->Unit(benchmark::kMillisecond);

// Bytes one ToyHop step moves per agent: it loads x, y, step, return and the two actions,
// and stores final_obs (2), reward, terminated, truncated, episode_return, episode_length,
// obs (2) and the four state fields.
constexpr double kToyHopBytesPerAgentStep = (6 + 13) * sizeof(float);

void BM_toyhop(benchmark::State& state) {
  const std::size_t agents = static_cast<std::size_t>(state.range(0));
  const int threads = static_cast<int>(state.range(1));
  env::ToyHopConfig config;
  config.num_agents = agents;
  env::ToyHop toyhop(config);
  env::StepOutput out(toyhop.spec(), agents);
  simd::Arena arena;
  simd::MatView actions = arena.alloc<float>(2, agents);
  for (std::size_t i = 0; i < agents; ++i) {
    actions(0, i) = 0.01f * static_cast<float>(i % 7);
    actions(1, i) = 1.0f;
  }
  toyhop.reset(0, out);
  const double roofline = triad_bytes_per_s(threads);
  const double seconds = bench::in_arena(threads, [&] {
    bench::Stopwatch watch;
    for (auto _ : state) {
      toyhop.step(actions, out);
      benchmark::ClobberMemory();
    }
    return watch.seconds();
  });
  const double agent_steps = static_cast<double>(agents) * static_cast<double>(state.iterations());
  const double bytes_per_s = agent_steps * kToyHopBytesPerAgentStep / seconds;
  state.SetItemsProcessed(static_cast<int64_t>(agent_steps));
  state.counters["GBps"] = bytes_per_s / 1e9;
  state.counters["roofline_GBps"] = roofline / 1e9;
  state.counters["roofline_frac"] = bytes_per_s / roofline;
}
BENCHMARK(BM_toyhop)
    ->ArgsProduct({{1 << 10, 1 << 16, 1 << 20}, {1, 2}})
    ->ArgNames({"agents", "threads"})
    ->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
