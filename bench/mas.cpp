// bench_mas_core: one full learner update (twin critics and their targets, actor, alpha,
// Polyak) at the network shapes of every environment's configs (ToyHop 64 x 64, the car
// 128 x 128, Reach and HalfCheetah 256 x 256; batch 256), MAS and SACV1, fp32 and bf16, on 1
// and 2 threads, against the matching peak measured in the same run (counters GFLOPs,
// peak_frac); the car's MAS update at the scaling study's larger batches (1024 to 8192,
// docs/results/scaling.md: per-sample cost against batch); and one trainer step of each
// environment's MAS config (transitions and updates per second). bench/torch_update.py runs the
// same updates in eager PyTorch and reports vs_torch from this binary's JSON output.

#include "app/config.hpp"
#include "bench/support/bf16_peaks.hpp"
#include "bench/support/measure.hpp"
#include "mas/replay.hpp"
#include "mas/sac.hpp"
#include "mas/trainer.hpp"
#include "simd/random.hpp"

#include <benchmark/benchmark.h>
#include <fmt/core.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <string>
#include <utility>
#include <vector>

using namespace mas;

namespace {

// Multiply-adds of one dense pass over a network, per sample.
double macs(std::size_t in, const std::vector<std::size_t>& hidden, std::size_t out) {
  double m = 0;
  std::size_t prev = in;
  for (std::size_t h : hidden) {
    m += double(prev) * double(h);
    prev = h;
  }
  return m + double(prev) * double(out);
}

void run_update(benchmark::State& state, std::size_t obs, std::size_t act,
                std::vector<std::size_t> hidden, AlphaMode mode, nn::Precision precision,
                std::size_t batch) {
  const int threads = static_cast<int>(state.range(0));
  if (nn::effective_precision(precision) != precision) {
    state.SkipWithError("bf16 is not available on this build or CPU");
    return;
  }
  SacConfig c;
  c.precision = precision;
  c.obs_dim = obs;
  c.act_dim = act;
  c.hidden = hidden;
  c.batch = batch;
  c.mode = mode;
  c.alpha = mode == AlphaMode::kSampled ? AlphaDistSpec{AlphaKind::kUniform, 0.0f, 2.0f}
                                        : AlphaDistSpec{AlphaKind::kFixed, 0.2f};
  SacLearner learner(c, 1, 16);
  const std::size_t stored = std::max<std::size_t>(4096, 2 * batch);
  ReplayBuffer buffer(obs, act, stored);
  {
    simd::Arena arena;
    simd::MatView o = arena.alloc<float>(obs, stored), a = arena.alloc<float>(act, stored),
                  r = arena.alloc<float>(1, stored), o2 = arena.alloc<float>(obs, stored),
                  d = arena.alloc<float>(1, stored);
    simd::fill_normal(simd::Rng{1}, {1, 0}, o);
    simd::fill_uniform(simd::Rng{1}, {2, 0}, a);
    simd::fill_normal(simd::Rng{1}, {3, 0}, r);
    simd::fill_normal(simd::Rng{1}, {4, 0}, o2);
    buffer.add(o, a, r, o2, d, stored);
  }
  uint32_t u = 0;
  const double seconds = bench::in_arena(threads, [&] {
    bench::Stopwatch watch;
    for (auto _ : state)
      benchmark::DoNotOptimize(learner.update(buffer, u++));
    return watch.seconds();
  });
  // Multiply-adds per sample, A = one actor pass, Q = one critic pass (x2 for the twins):
  //   target   actor forward on s' (A), twin target forward (2Q)
  //   critic   twin forward (2Q), dW (2Q), dX (2Q)
  //   actor    actor forward (A), twin forward (2Q), twin dX to the action (2Q), dW (A), dX (A)
  // = 4A + 12Q, counting the first layers' dX too (a slight overcount).
  const std::size_t cond = mode == AlphaMode::kSampled ? 1 : 0;
  const double a_m = macs(obs + cond, hidden, 2 * act), q_m = macs(obs + act + cond, hidden, 1);
  const double per_sample = 4 * a_m + 12 * q_m;
  const double flops = 2.0 * per_sample * double(batch) * double(state.iterations());
  state.counters["ms_per_update"] = seconds / double(state.iterations()) * 1e3;
  state.counters["us_per_sample"] = seconds / double(state.iterations()) / double(batch) * 1e6;
  state.counters["GFLOPs"] = flops / seconds / 1e9;
  const double peak = precision == nn::Precision::kBf16
                          ? bench::bf16_peak_flops(threads, nn::best_bf16_unit())
                          : bench::fma_peak_flops(threads);
  state.counters["peak_frac"] = flops / seconds / peak;
}

// The networks of every environment's configs (configs/<env>/*.toml): observation and action
// sizes, hidden widths; batch 256 everywhere.
struct Shape {
  const char* env;
  std::size_t obs, act;
  std::vector<std::size_t> hidden;
};
const std::vector<Shape>& shapes() {
  static const std::vector<Shape> all = {{"toyhop", 2, 2, {64, 64}},
                                         {"car", 5, 2, {128, 128}},
                                         {"reach", 9, 3, {256, 256}},
                                         {"halfcheetah", 17, 6, {256, 256}}};
  return all;
}

// One trainer step as configs/<env>/mas1.toml runs it: a batched environment step of every
// agent and the gradient updates it pays for (evaluation excluded), from a replay buffer
// that holds the warm-up's transitions.
void run_trainer(benchmark::State& state, const std::string& env, nn::Precision precision) {
  const int threads = static_cast<int>(state.range(0));
  if (nn::effective_precision(precision) != precision) {
    state.SkipWithError("bf16 is not available on this build or CPU");
    return;
  }
  TrainConfig c = load_config(std::string(MAS_SOURCE_DIR) + "/configs/" + env + "/mas1.toml",
                              {"run.total_steps=1099511627776", "run.eval_every=1099511627776",
                               "run.warmup_steps=1024", "run.replay_capacity=100000"});
  c.sac.precision = precision;
  Trainer trainer(c);
  while (trainer.updates() == 0)
    trainer.step();
  const uint64_t steps0 = trainer.env_steps(), updates0 = trainer.updates();
  const double seconds = bench::in_arena(threads, [&] {
    bench::Stopwatch watch;
    for (auto _ : state)
      trainer.step();
    return watch.seconds();
  });
  state.counters["ms_per_step"] = seconds / double(state.iterations()) * 1e3;
  state.counters["env_steps_per_s"] = double(trainer.env_steps() - steps0) / seconds;
  state.counters["updates_per_s"] = double(trainer.updates() - updates0) / seconds;
}

// Registers update/<env>/<algo>/<precision>/threads:N for every shape (batch 256),
// update/car/mas/<precision>/batch:B/threads:N, and trainer/<env>/<precision>/threads:N.
void register_benchmarks() {
  const std::pair<const char*, nn::Precision> precisions[] = {{"fp32", nn::Precision::kFp32},
                                                              {"bf16", nn::Precision::kBf16}};
  const std::pair<const char*, AlphaMode> algos[] = {{"mas", AlphaMode::kSampled},
                                                     {"sacv1", AlphaMode::kLearned}};
  for (const Shape& shape : shapes())
    for (const auto& [algo, mode] : algos)
      for (const auto& [pname, precision] : precisions)
        benchmark::RegisterBenchmark(
            fmt::format("update/{}/{}/{}", shape.env, algo, pname).c_str(),
            [shape, mode = mode, precision = precision](benchmark::State& s) {
              run_update(s, shape.obs, shape.act, shape.hidden, mode, precision, 256);
            })
            ->Arg(1)
            ->Arg(2)
            ->ArgName("threads")
            ->UseRealTime()
            ->Unit(benchmark::kMillisecond);
  const Shape& car = shapes()[1];
  for (const auto& [pname, precision] : precisions)
    for (const std::size_t batch : {1024, 4096, 8192})
      benchmark::RegisterBenchmark(fmt::format("update/car/mas/{}/batch:{}", pname, batch).c_str(),
                                   [car, precision = precision, batch](benchmark::State& s) {
                                     run_update(s, car.obs, car.act, car.hidden,
                                                AlphaMode::kSampled, precision, batch);
                                   })
          ->Arg(1)
          ->Arg(2)
          ->ArgName("threads")
          ->UseRealTime()
          ->Unit(benchmark::kMillisecond);
  for (const Shape& shape : shapes())
    for (const auto& [pname, precision] : precisions)
      benchmark::RegisterBenchmark(fmt::format("trainer/{}/{}", shape.env, pname).c_str(),
                                   [env = std::string(shape.env), precision = precision](
                                       benchmark::State& s) { run_trainer(s, env, precision); })
          ->Arg(1)
          ->Arg(2)
          ->ArgName("threads")
          ->UseRealTime()
          ->Unit(benchmark::kMillisecond);
}

}  // namespace

int main(int argc, char** argv) {
  register_benchmarks();
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
