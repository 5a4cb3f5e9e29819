// bench_simd: throughput of the counter-based RNG, the samplers and the vector math, each
// against its scalar peer measured in the same run (counters vs_*).

#include "bench/support/measure.hpp"
#include "simd/parallel.hpp"
#include "simd/random.hpp"
#include "simd/vmath.hpp"

#include <benchmark/benchmark.h>

#include <cmath>
#include <random>
#include <vector>

using namespace mas;
using namespace mas::simd;

namespace {

constexpr Rng kRng{12345};

constexpr uint32_t kPeerBlocks = 65536;

// The scalar reference one block at a time, as a loop the compiler must not vectorise.
__attribute__((optimize("no-tree-vectorize"))) uint32_t philox_ref_loop_scalar() {
  uint32_t acc = 0;
  for (uint32_t i = 0; i < kPeerBlocks; ++i)
    acc ^= ref::philox4x32_10({i, 0, 7, 0}, kRng.key())[0];
  return acc;
}
// The same loop as GCC compiles it by default: it vectorises this easy case itself.
uint32_t philox_ref_loop_autovec() {
  uint32_t acc = 0;
  for (uint32_t i = 0; i < kPeerBlocks; ++i)
    acc ^= ref::philox4x32_10({i, 0, 7, 0}, kRng.key())[0];
  return acc;
}
double philox_ref_seconds_per_block(bool autovec) {
  return bench::seconds_per_call([&] {
           benchmark::DoNotOptimize(autovec ? philox_ref_loop_autovec() : philox_ref_loop_scalar());
         }) /
         kPeerBlocks;
}

// Philox blocks: one block = four 32-bit words for one stream, written as 4 uniform floats.
void BM_philox_blocks(benchmark::State& state) {
  const std::size_t lanes = static_cast<std::size_t>(state.range(0));
  const int threads = static_cast<int>(state.range(1));
  Arena arena;
  MatView out = arena.alloc<float>(4, lanes);
  uint32_t step = 0;
  const double seconds = bench::in_arena(threads, [&] {
    bench::Stopwatch watch;
    for (auto _ : state) {
      parallel_chunks(lanes, 4096, [&](std::size_t, std::size_t b, std::size_t e) {
        fill_uniform(kRng, {0, step}, out.cols_range(b, e), static_cast<uint32_t>(b));
      });
      ++step;
      benchmark::DoNotOptimize(out.data);
    }
    return watch.seconds();
  });
  const double scalar_s =
      bench::cached("philox_scalar", [] { return philox_ref_seconds_per_block(false); });
  const double autovec_s =
      bench::cached("philox_autovec", [] { return philox_ref_seconds_per_block(true); });
  const double blocks = static_cast<double>(lanes) * static_cast<double>(state.iterations());
  state.SetItemsProcessed(static_cast<int64_t>(blocks));
  state.counters["Gwords_per_s"] = 4.0 * blocks / seconds / 1e9;
  state.counters["vs_scalar"] = scalar_s * blocks / seconds;
  state.counters["vs_autovec"] = autovec_s * blocks / seconds;
}
BENCHMARK(BM_philox_blocks)->ArgsProduct({{1 << 16, 1 << 20}, {1, 2}})->UseRealTime();

// std::mt19937 + uniform_real_distribution: what a C++ user reaches for.
double mt19937_seconds_per_float() {
  return bench::cached("mt19937", [] {
    std::mt19937 gen(1);
    std::uniform_real_distribution<float> u(0.0f, 1.0f);
    std::vector<float> out(65536);
    return bench::seconds_per_call([&] {
             for (float& x : out)
               x = u(gen);
             benchmark::DoNotOptimize(out.data());
           }) /
           65536.0;
  });
}

template <int Kind>
void BM_sampler(benchmark::State& state) {
  const std::size_t lanes = static_cast<std::size_t>(state.range(0));
  Arena arena;
  MatView out = arena.alloc<float>(4, lanes);
  uint32_t step = 0;
  bench::Stopwatch watch;
  for (auto _ : state) {
    if constexpr (Kind == 0) fill_uniform(kRng, {0, step}, out);
    if constexpr (Kind == 1) fill_normal(kRng, {0, step}, out);
    if constexpr (Kind == 2) fill_gamma(kRng, {0, step}, 1.0f, 0.17f, out);
    if constexpr (Kind == 3) fill_gamma(kRng, {0, step}, 0.3f, 1.0f, out);
    ++step;
    benchmark::DoNotOptimize(out.data);
  }
  const double seconds = watch.seconds();
  const double draws = 4.0 * static_cast<double>(lanes) * static_cast<double>(state.iterations());
  state.SetItemsProcessed(static_cast<int64_t>(draws));
  const double ref_s = bench::cached("sampler_ref" + std::to_string(Kind), [&] {
    return bench::seconds_per_call([&] {
             float acc = 0;
             for (uint32_t i = 0; i < 4096; ++i) {
               if constexpr (Kind == 0) acc += ref::uniform(kRng, {0, 1}, i, i & 3);
               if constexpr (Kind == 1) acc += ref::normal(kRng, {0, 1}, i, i & 3);
               if constexpr (Kind == 2) acc += ref::gamma(kRng, {0, 1}, 1.0f, 0.17f, i, i & 3);
               if constexpr (Kind == 3) acc += ref::gamma(kRng, {0, 1}, 0.3f, 1.0f, i, i & 3);
             }
             benchmark::DoNotOptimize(acc);
           }) /
           4096.0;
  });
  state.counters["vs_scalar"] = ref_s * draws / seconds;
  state.counters["vs_mt19937"] = mt19937_seconds_per_float() * draws / seconds;
}
BENCHMARK(BM_sampler<0>)->Name("BM_uniform")->Arg(1 << 16)->UseRealTime();
BENCHMARK(BM_sampler<1>)->Name("BM_normal")->Arg(1 << 16)->UseRealTime();
BENCHMARK(BM_sampler<2>)->Name("BM_gamma_k1")->Arg(1 << 16)->UseRealTime();
BENCHMARK(BM_sampler<3>)->Name("BM_gamma_k0.3")->Arg(1 << 16)->UseRealTime();

// Vector math over an L2-resident array, against the same libm call per element.
template <class VecOp, class ScalarOp>
void run_vmath(benchmark::State& state, VecOp vec, ScalarOp scalar, float lo, float hi) {
  const std::size_t n = static_cast<std::size_t>(state.range(0));
  std::vector<float> x(n), y(n);
  for (std::size_t i = 0; i < n; ++i)
    x[i] = lo + (hi - lo) * static_cast<float>(i) / static_cast<float>(n);
  bench::Stopwatch watch;
  for (auto _ : state) {
    transform(x.data(), y.data(), n, vec);
    benchmark::DoNotOptimize(y.data());
  }
  const double seconds = watch.seconds();
  const double libm_s = bench::seconds_per_call(
      [&] {
        for (std::size_t i = 0; i < n; ++i)
          y[i] = scalar(x[i]);
        benchmark::DoNotOptimize(y.data());
      },
      0.05, 3);
  const double values = static_cast<double>(n) * static_cast<double>(state.iterations());
  state.SetItemsProcessed(static_cast<int64_t>(values));
  state.counters["vs_libm"] = libm_s * static_cast<double>(state.iterations()) / seconds;
}

#define MAS_VMATH_BENCH(name, vec_expr, scalar_expr, lo, hi)                                   \
  void BM_##name(benchmark::State& state) {                                                    \
    run_vmath(                                                                                 \
        state, [](Batch v) { return vec_expr; }, [](float s) { return scalar_expr; }, lo, hi); \
  }                                                                                            \
  BENCHMARK(BM_##name)->Arg(1 << 14)->UseRealTime()

MAS_VMATH_BENCH(exp, xsimd::exp(v), std::exp(s), -20.0f, 20.0f);
MAS_VMATH_BENCH(log, xsimd::log(v), std::log(s), 1e-3f, 1e3f);
MAS_VMATH_BENCH(log1p, xsimd::log1p(v), std::log1p(s), -0.5f, 10.0f);
MAS_VMATH_BENCH(tanh, xsimd::tanh(v), std::tanh(s), -5.0f, 5.0f);
MAS_VMATH_BENCH(sin, xsimd::sin(v), std::sin(s), -3.2f, 3.2f);
MAS_VMATH_BENCH(cos, xsimd::cos(v), std::cos(s), -3.2f, 3.2f);
MAS_VMATH_BENCH(softplus, softplus(v), ref::softplus(s), -20.0f, 20.0f);

}  // namespace

BENCHMARK_MAIN();
