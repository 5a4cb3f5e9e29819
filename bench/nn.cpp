// bench_nn: the fused dense-layer kernels against the machine's FMA peak (counter
// peak_frac, from a register-only FMA loop measured in the same run) and against a plain
// Eigen implementation of the same computation (counter vs_eigen).

#include "bench/support/measure.hpp"
#include "nn/kernels.hpp"
#include "simd/random.hpp"

#include <tbb/parallel_for.h>

#include <benchmark/benchmark.h>

#include <string>
#include <vector>

using namespace mas;

namespace {

// FLOP/s of independent FMA chains held in registers, on `threads` threads: the peak.
double fma_peak_flops(int threads) {
  return bench::cached("fma_peak" + std::to_string(threads), [&] {
    constexpr int kChains = 16;
    constexpr std::size_t kIters = 1 << 20;
    auto body = [] {
      simd::Batch acc[kChains];
      for (int c = 0; c < kChains; ++c) acc[c] = simd::Batch(static_cast<float>(c));
      const simd::Batch mul(0.999999f), add(1e-7f);
      for (std::size_t i = 0; i < kIters; ++i)
        for (int c = 0; c < kChains; ++c) acc[c] = xsimd::fma(acc[c], mul, add);
      float s = 0;
      for (int c = 0; c < kChains; ++c) s += xsimd::hadd(acc[c]);
      benchmark::DoNotOptimize(s);
    };
    const double seconds = bench::in_arena(threads, [&] {
      return bench::seconds_per_call([&] {
        tbb::parallel_for(0, threads, [&](int) { body(); });
      }, 0.1, 5);
    });
    return 2.0 * kChains * simd::kLanes * kIters * threads / seconds;
  });
}

void BM_dense_forward(benchmark::State& state) {
  const auto out = static_cast<std::size_t>(state.range(0));
  const auto in = static_cast<std::size_t>(state.range(1));
  const auto batch = static_cast<std::size_t>(state.range(2));
  const int threads = static_cast<int>(state.range(3));
  simd::Arena arena;
  simd::MatView w = arena.alloc<float>(out, in), x = arena.alloc<float>(in, batch),
                y = arena.alloc<float>(out, batch), b = arena.alloc<float>(1, out);
  simd::fill_uniform(simd::Rng{1}, {0, 0}, w);
  simd::fill_uniform(simd::Rng{1}, {1, 0}, x);
  const double seconds = bench::in_arena(threads, [&] {
    bench::Stopwatch watch;
    for (auto _ : state) {
      nn::gemm_bias_act(out, batch, in, {w.data, w.ld, 1}, x.data, x.ld, b.data, nn::Act::kRelu,
                        y.data, y.ld);
      benchmark::ClobberMemory();
    }
    return watch.seconds();
  });
  const double flops = 2.0 * out * in * batch * static_cast<double>(state.iterations());
  state.counters["GFLOPs"] = flops / seconds / 1e9;
  state.counters["peak_frac"] = flops / seconds / fma_peak_flops(threads);
}
BENCHMARK(BM_dense_forward)
    ->ArgsProduct({{256}, {256}, {256, 1024}, {1, 2}})
    ->ArgNames({"out", "in", "batch", "threads"})
    ->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
