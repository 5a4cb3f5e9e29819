// bench_mas: one full learner update (twin critics and their targets, actor, alpha, Polyak)
// at HalfCheetah shapes (obs 17, act 6, 2 x 256, batch 256) and ToyHop shapes, against the
// machine's FMA peak measured in the same run (counter peak_frac), on 1 and 2 threads; and
// the ToyHop trainer loop's transitions and updates per second.

#include "bench/support/bf16_peaks.hpp"
#include "bench/support/measure.hpp"
#include "mas/replay.hpp"
#include "mas/sac.hpp"
#include "mas/trainer.hpp"
#include "simd/random.hpp"

#include <benchmark/benchmark.h>
#include <tbb/parallel_for.h>

#include <string>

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
                std::vector<std::size_t> hidden, AlphaMode mode, nn::Precision precision) {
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
  c.batch = 256;
  c.mode = mode;
  c.alpha = mode == AlphaMode::kSampled ? AlphaDistSpec{AlphaKind::kUniform, 0.0f, 2.0f}
                                        : AlphaDistSpec{AlphaKind::kFixed, 0.2f};
  SacLearner learner(c, 1, 16);
  ReplayBuffer buffer(obs, act, 4096);
  {
    simd::Arena arena;
    simd::MatView o = arena.alloc<float>(obs, 4096), a = arena.alloc<float>(act, 4096),
                  r = arena.alloc<float>(1, 4096), o2 = arena.alloc<float>(obs, 4096),
                  d = arena.alloc<float>(1, 4096);
    simd::fill_normal(simd::Rng{1}, {1, 0}, o);
    simd::fill_uniform(simd::Rng{1}, {2, 0}, a);
    simd::fill_normal(simd::Rng{1}, {3, 0}, r);
    simd::fill_normal(simd::Rng{1}, {4, 0}, o2);
    buffer.add(o, a, r, o2, d, 4096);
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
  const double flops = 2.0 * per_sample * 256 * double(state.iterations());
  state.counters["ms_per_update"] = seconds / double(state.iterations()) * 1e3;
  state.counters["GFLOPs"] = flops / seconds / 1e9;
  const double peak = precision == nn::Precision::kBf16
                          ? bench::bf16_peak_flops(threads, nn::best_bf16_unit())
                          : bench::fma_peak_flops(threads);
  state.counters["peak_frac"] = flops / seconds / peak;
}

void BM_update_halfcheetah_mas(benchmark::State& s, nn::Precision p) {
  run_update(s, 17, 6, {256, 256}, AlphaMode::kSampled, p);
}
void BM_update_halfcheetah_sacv1(benchmark::State& s, nn::Precision p) {
  run_update(s, 17, 6, {256, 256}, AlphaMode::kLearned, p);
}
void BM_update_toyhop_mas(benchmark::State& s, nn::Precision p) {
  run_update(s, 2, 2, {64, 64}, AlphaMode::kSampled, p);
}
#define MAS_UPDATE_BENCH(name)                        \
  BENCHMARK_CAPTURE(name, fp32, nn::Precision::kFp32) \
      ->Arg(1)                                        \
      ->Arg(2)                                        \
      ->ArgName("threads")                            \
      ->UseRealTime()                                 \
      ->Unit(benchmark::kMillisecond);                \
  BENCHMARK_CAPTURE(name, bf16, nn::Precision::kBf16) \
      ->Arg(1)                                        \
      ->Arg(2)                                        \
      ->ArgName("threads")                            \
      ->UseRealTime()                                 \
      ->Unit(benchmark::kMillisecond)
MAS_UPDATE_BENCH(BM_update_halfcheetah_mas);
MAS_UPDATE_BENCH(BM_update_halfcheetah_sacv1);
MAS_UPDATE_BENCH(BM_update_toyhop_mas);

// The ToyHop trainer loop as configs/toyhop runs it (16 agents, replay ratio 1, 64 x 64
// networks): batched environment steps with their gradient updates, evaluation excluded.
void BM_trainer_toyhop(benchmark::State& state) {
  const int threads = static_cast<int>(state.range(0));
  TrainConfig c;
  c.num_agents = 16;
  c.total_steps = uint64_t{1} << 40;
  c.warmup_steps = 512;
  c.eval_every = uint64_t{1} << 40;
  c.replay_capacity = 100000;
  c.sac.hidden = {64, 64};
  c.sac.mode = AlphaMode::kSampled;
  c.sac.alpha = {AlphaKind::kUniform, 0.0f, 2.0f};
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
  state.counters["env_steps_per_s"] = double(trainer.env_steps() - steps0) / seconds;
  state.counters["updates_per_s"] = double(trainer.updates() - updates0) / seconds;
}
BENCHMARK(BM_trainer_toyhop)->Arg(1)->Arg(2)->ArgName("threads")->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
