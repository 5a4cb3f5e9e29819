// bench_mas_core: one full learner update (twin critics and their targets, actor, alpha,
// Polyak) at the network shapes of every environment's configs (ToyHop 64 x 64, the car
// 128 x 128, Reach and HalfCheetah 256 x 256; batch 256), MAS and SACV1, fp32 and bf16, on 1
// and 2 threads, against the matching peak measured in the same run (counters GFLOPs,
// peak_frac; on 2 threads also cores_available and core_round_trip_ns, what the machine lent
// them, and one_thread_share, the share of updates the learner chose to run on one thread),
// and the same updates stage by stage on one thread, each stage against the limit it is bound
// by (.../stages), and at 1, 2 and 3 hidden layers, for one layer's cost apart from the rest
// (.../depth); the car's MAS update at the scaling study's larger batches (1024 to 8192,
// docs/results/scaling.md: per-sample cost against batch); and one trainer step of each
// environment's MAS config (transitions and updates per second). bench/torch_update.py runs
// the same updates in eager PyTorch and reports vs_torch from this binary's JSON output. And
// the replay buffer's minibatch gather against the same gather from a feature-major store.

#include "app/config.hpp"
#include "bench/support/bf16_peaks.hpp"
#include "bench/support/measure.hpp"
#include "mas/replay.hpp"
#include "mas/rng_purpose.hpp"
#include "mas/sac.hpp"
#include "mas/trainer.hpp"
#include "simd/random.hpp"

#include <benchmark/benchmark.h>
#include <fmt/core.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <chrono>
#include <memory>
#include <string>
#include <string_view>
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

// A learner of one network shape with a replay buffer of random transitions, as every
// update benchmark times it: MAS with alpha ~ U(0, 2) or SACV1 from alpha 0.2.
struct UpdateSetup {
  UpdateSetup(std::size_t obs, std::size_t act, std::vector<std::size_t> hidden, AlphaMode mode,
              nn::Precision precision, std::size_t batch)
      : config(make_config(obs, act, std::move(hidden), mode, precision, batch)),
        learner(config, 1, 16),
        buffer(obs, act, std::max<std::size_t>(4096, 2 * batch)) {
    const std::size_t stored = buffer.capacity();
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
  static SacConfig make_config(std::size_t obs, std::size_t act, std::vector<std::size_t> hidden,
                               AlphaMode mode, nn::Precision precision, std::size_t batch) {
    SacConfig c;
    c.precision = precision;
    c.obs_dim = obs;
    c.act_dim = act;
    c.hidden = std::move(hidden);
    c.batch = batch;
    c.mode = mode;
    c.alpha = mode == AlphaMode::kSampled ? AlphaDistSpec{AlphaKind::kUniform, 0.0f, 2.0f}
                                          : AlphaDistSpec{AlphaKind::kFixed, 0.2f};
    return c;
  }

  // Multiply-adds per sample of one actor pass (A) and one pass of one critic member (Q).
  double actor_macs() const {
    return macs(config.obs_dim + cond(), config.hidden, 2 * config.act_dim);
  }
  double critic_macs() const {
    return macs(config.obs_dim + config.act_dim + cond(), config.hidden, 1);
  }
  // Multiply-adds per sample of one update, A = one actor pass, Q = one critic pass (x2 for
  // the twins):
  //   target   actor forward on s' (A), twin target forward (2Q)
  //   critic   twin forward (2Q), dW (2Q), dX (2Q)
  //   actor    actor forward (A), twin forward (2Q), twin dX to the action (2Q), dW (A), dX (A)
  // = 4A + 12Q, counting the first layers' dX too (a slight overcount).
  double update_macs() const { return 4 * actor_macs() + 12 * critic_macs(); }
  std::size_t cond() const { return config.mode == AlphaMode::kSampled ? 1 : 0; }
  // The dense products' FLOP/s peak of the learner's precision on `threads` threads.
  double peak(int threads) const {
    return config.precision == nn::Precision::kBf16
               ? bench::bf16_peak_flops(threads, nn::best_bf16_unit())
               : bench::fma_peak_flops(threads);
  }

  SacConfig config;
  SacLearner learner;
  ReplayBuffer buffer;
};

bool skip_without_bf16(benchmark::State& state, nn::Precision precision) {
  if (nn::effective_precision(precision) == precision) return false;
  state.SkipWithError("bf16 is not available on this build or CPU");
  return true;
}

void run_update(benchmark::State& state, std::size_t obs, std::size_t act,
                std::vector<std::size_t> hidden, AlphaMode mode, nn::Precision precision,
                std::size_t batch) {
  const int threads = static_cast<int>(state.range(0));
  if (skip_without_bf16(state, precision)) return;
  UpdateSetup setup(obs, act, std::move(hidden), mode, precision, batch);
  const double cores_before = threads > 1 ? bench::cores_available(threads) : 1.0;
  uint32_t u = 0;
  const double seconds = bench::in_arena(threads, [&] {
    bench::Stopwatch watch;
    for (auto _ : state)
      benchmark::DoNotOptimize(setup.learner.update(setup.buffer, u++));
    return watch.seconds();
  });
  if (threads > 1) {
    // What the threads had (bench/support/measure.hpp): the worse of before and after.
    state.counters["cores_available"] = std::min(cores_before, bench::cores_available(threads));
    state.counters["core_round_trip_ns"] = bench::core_round_trip_ns();
    // The share of updates the learner ran on one thread (mas/thread_choice.hpp: the faster
    // way as it timed them, or always where its networks are small).
    const auto [one, all] = setup.learner.one_thread_updates();
    state.counters["one_thread_share"] = double(one) / double(std::max<uint64_t>(all, 1));
  }
  const double flops = 2.0 * setup.update_macs() * double(batch) * double(state.iterations());
  state.counters["ms_per_update"] = seconds / double(state.iterations()) * 1e3;
  state.counters["us_per_sample"] = seconds / double(state.iterations()) / double(batch) * 1e6;
  state.counters["GFLOPs"] = flops / seconds / 1e9;
  state.counters["peak_frac"] = flops / seconds / setup.peak(threads);
}

// Bytes per second of one pass that reads `reads` and writes `writes` (<= reads) float
// buffers of n floats each, with one add per element: the traffic of Adam (4 read, 3
// written) or Polyak averaging (2, 1) without their arithmetic. In an update each of those
// stages touches its buffers once, after the passes over the networks have pushed them out
// of L2, so each timed pass starts after 4 MB of other writes (more than an L2, less than an
// L3): the limit those stages are held against, median of 31 passes, measured once per shape
// and process on 1 thread.
double streaming_bytes_per_s(std::size_t n, int reads, int writes) {
  return bench::cached(fmt::format("stream_{}_{}_{}", n, reads, writes), [&] {
    simd::Arena arena;
    simd::MatView buffers = arena.alloc<float>(reads, n);
    simd::MatView evict = arena.alloc<float>(1, std::size_t{1} << 20);
    std::fill(buffers.data, buffers.data + reads * buffers.ld, 1.0f);
    const float* source = buffers.row(reads - 1);
    std::vector<double> passes;
    for (int pass = 0; pass < 31; ++pass) {
      std::fill(evict.data, evict.data + evict.ld, static_cast<float>(pass));
      benchmark::ClobberMemory();
      const auto start = std::chrono::steady_clock::now();
      for (std::size_t i = 0; i < n; i += simd::kLanes) {
        const simd::Batch add = simd::load(source + i);
        for (int w = 0; w < writes; ++w)
          simd::store(buffers.row(w) + i, simd::load(buffers.row(w) + i) + add);
      }
      benchmark::ClobberMemory();
      passes.push_back(
          std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
    }
    std::sort(passes.begin(), passes.end());
    return double(sizeof(float)) * double(n) * (reads + writes) / passes[passes.size() / 2];
  });
}

// Seconds per float of one square root and one division (16 floats per instruction), from
// independent chains held in registers: the two correctly rounded operations Adam's step
// takes for each parameter, at the divider's throughput, on operands with full mantissas as
// Adam's are (a chain of x = c / (sqrt(x) + eps) would settle on one constant). Measured once
// per process on 1 thread.
double sqrt_div_seconds_per_float() {
  return bench::cached("sqrt_div", [] {
    constexpr int kChains = 16;
    constexpr std::size_t kIters = 1 << 14;
    simd::Arena arena;
    simd::MatView start = arena.alloc<float>(kChains, simd::kLanes);
    simd::fill_uniform(simd::Rng{5}, {0, 0}, start);
    const double flops =
        bench::register_loop_flops(1, double(kChains * simd::kLanes * kIters), [&] {
          simd::Batch x[kChains], acc[kChains];
          for (int c = 0; c < kChains; ++c) {
            x[c] = simd::load(start.row(c)) + simd::Batch(0.5f);  // in [0.5, 1.5)
            acc[c] = simd::Batch(0.0f);
          }
          const simd::Batch drift(1.0000001f), eps(1e-8f);
          for (std::size_t i = 0; i < kIters; ++i)
            for (int c = 0; c < kChains; ++c) {
              acc[c] += x[c] / (xsimd::sqrt(x[c]) + eps);
              x[c] *= drift;  // new operands each step, mantissas still full
            }
          float s = 0;
          for (int c = 0; c < kChains; ++c)
            s += xsimd::hadd(acc[c]);
          benchmark::DoNotOptimize(s);
        });
    return 1.0 / flops;
  });
}

// One update's stages timed one at a time on one thread, with the limit each is bound by
// (update/<env>/<algo>/<precision>/stages):
//   sample   the minibatch gathered from the replay buffer and its alphas drawn;
//   critic   its gradients: a' ~ pi(.|s'), the target twins, the twins' forward and
//            backward (A + 8Q multiply-adds a sample), against the products' peak;
//   actor    its gradients: a~ ~ pi(.|s), the twins' forward and dX, the actor's backward
//            (3A + 4Q), against the peak;
//   adam     both networks' Adam steps (the learner's own: in bf16 with the repacking of
//            their weights), against a pass with Adam's traffic (4 buffers read, 3 written,
//            from L3) over the same floats (adam_frac), and against the divider's throughput
//            for one square root and one division per parameter (adam_div_frac);
//   polyak   the target's averaging (in bf16 with its weights' rows), against a pass reading
//            2 buffers and writing 1 (from L3).
// <stage>_us is its time per update and <stage>_frac the fraction of its limit; stages_us
// their sum, against update_us, a whole update() timed after each staged one (the difference
// is SACV1's alpha step, update()'s statistics, and noise).
void run_update_stages(benchmark::State& state, std::size_t obs, std::size_t act,
                       std::vector<std::size_t> hidden, AlphaMode mode, nn::Precision precision) {
  if (skip_without_bf16(state, precision)) return;
  UpdateSetup setup(obs, act, std::move(hidden), mode, precision, 256);
  SacLearner& learner = setup.learner;
  const std::size_t batch = setup.config.batch;
  Minibatch minibatch(obs, act, batch);
  enum Stage { kSample, kCritic, kActor, kAdam, kPolyak, kUpdate, kStages };
  double seconds[kStages] = {};
  using Clock = std::chrono::steady_clock;
  auto timed = [&](Stage stage, auto&& f) {
    const auto start = Clock::now();
    f();
    seconds[stage] += std::chrono::duration<double>(Clock::now() - start).count();
  };
  const simd::Rng rng{7};
  uint32_t u = 0;
  bench::in_arena(1, [&] {
    for (auto _ : state) {
      timed(kSample, [&] {
        setup.buffer.sample(rng, u, minibatch);
        learner.begin_minibatch(minibatch, u);
      });
      timed(kCritic, [&] { learner.critic_stage(StageStep::kGradientsOnly); });
      timed(kAdam, [&] { learner.critic_step(); });
      timed(kActor, [&] { learner.actor_stage(StageStep::kGradientsOnly); });
      timed(kAdam, [&] { learner.actor_step(); });
      learner.alpha_stage(StageStep::kApply);
      timed(kPolyak, [&] { learner.target_stage(); });
      timed(kUpdate, [&] { benchmark::DoNotOptimize(learner.update(setup.buffer, u)); });
      ++u;
    }
    return 0;
  });
  const double updates = double(state.iterations());
  const double a_m = setup.actor_macs(), q_m = setup.critic_macs(), peak = setup.peak(1);
  auto product_frac = [&](Stage stage, double macs_per_sample) {
    return 2.0 * macs_per_sample * double(batch) * updates / seconds[stage] / peak;
  };
  // Seconds per update of the streaming passes with the traffic of Adam (both networks) and
  // of Polyak averaging (the critic's twins).
  auto stream_seconds = [](std::size_t floats, int reads, int writes) {
    return double(sizeof(float)) * double(floats) * (reads + writes) /
           streaming_bytes_per_s(floats, reads, writes);
  };
  const std::size_t critic = std::as_const(learner).critic().size(),
                    actor = std::as_const(learner).actor().size();
  const double adam_limit = stream_seconds(critic, 4, 3) + stream_seconds(actor, 4, 3);
  const double polyak_limit = stream_seconds(critic, 2, 1);
  double stages = 0;
  const char* names[] = {"sample", "critic", "actor", "adam", "polyak"};
  for (int s = kSample; s < kUpdate; ++s) {
    state.counters[fmt::format("{}_us", names[s])] = seconds[s] / updates * 1e6;
    stages += seconds[s];
  }
  state.counters["critic_frac"] = product_frac(kCritic, a_m + 8 * q_m);
  state.counters["actor_frac"] = product_frac(kActor, 3 * a_m + 4 * q_m);
  state.counters["adam_frac"] = adam_limit * updates / seconds[kAdam];
  state.counters["adam_div_frac"] =
      double(critic + actor) * sqrt_div_seconds_per_float() * updates / seconds[kAdam];
  state.counters["polyak_frac"] = polyak_limit * updates / seconds[kPolyak];
  state.counters["update_us"] = seconds[kUpdate] / updates * 1e6;
  state.counters["stages_us"] = stages / updates * 1e6;
}

// What one hidden layer costs in a whole update, and what the rest does
// (update/<env>/mas/<precision>/depth, one thread): the same MAS update with the shape's hidden
// width repeated once, twice (the configs' networks) and three times; each iteration takes one
// untimed and then kTimed timed updates of each depth in turn. us_1, us_2, us_3 are their times
// per update; layer_us = (us_3 - us_1) / 2 is an added w x w layer's cost (its products in every
// pass, 16 w^2 multiply-adds a sample as UpdateSetup::update_macs counts them, and its bias,
// activation, packing and Adam share), layer_frac its products' FLOPs over that whole cost,
// against the peak; rest_us = us_1 is the update without any w x w product (the first and output
// layers and the passes that do not grow with depth), rest_share = us_1 / us_2. linearity = (us_1 +
// us_3) / (2 us_2), 1 where each layer costs the same. The timed updates of a depth run in a row
// since one learner's update evicts another's parameters from L2: with one update of each depth in
// turn, 256-wide bf16 updates ran 18 % slower.
void run_update_depth(benchmark::State& state, std::size_t obs, std::size_t act, std::size_t width,
                      nn::Precision precision) {
  if (skip_without_bf16(state, precision)) return;
  constexpr int kDepths = 3, kTimed = 8;
  std::vector<std::unique_ptr<UpdateSetup>> setups;
  for (int d = 1; d <= kDepths; ++d)
    setups.push_back(std::make_unique<UpdateSetup>(
        obs, act, std::vector<std::size_t>(static_cast<std::size_t>(d), width), AlphaMode::kSampled,
        precision, 256));
  double seconds[kDepths] = {};
  using Clock = std::chrono::steady_clock;
  uint32_t u = 0;
  bench::in_arena(1, [&] {
    for (auto _ : state) {
      for (int d = 0; d < kDepths; ++d) {
        SacLearner& learner = setups[d]->learner;
        benchmark::DoNotOptimize(learner.update(setups[d]->buffer, u));
        const auto start = Clock::now();
        for (int t = 1; t <= kTimed; ++t)
          benchmark::DoNotOptimize(learner.update(setups[d]->buffer, u + t));
        seconds[d] += std::chrono::duration<double>(Clock::now() - start).count();
      }
      u += kTimed + 1;
    }
    return 0;
  });
  const double updates = double(state.iterations()) * kTimed;
  double us[kDepths];
  for (int d = 0; d < kDepths; ++d) {
    us[d] = seconds[d] / updates * 1e6;
    state.counters[fmt::format("us_{}", d + 1)] = us[d];
  }
  const double layer_us = (us[2] - us[0]) / 2.0;
  const double layer_flops = 2.0 * (setups[2]->update_macs() - setups[0]->update_macs()) / 2.0 *
                             double(setups[0]->config.batch);
  state.counters["layer_us"] = layer_us;
  state.counters["layer_frac"] = layer_flops / (layer_us * 1e-6) / setups[0]->peak(1);
  state.counters["rest_us"] = us[0];
  state.counters["rest_share"] = us[0] / us[1];
  state.counters["linearity"] = (us[0] + us[2]) / (2.0 * us[1]);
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
const Shape& shape_of(std::string_view env) {
  const auto& all = shapes();
  return *std::find_if(all.begin(), all.end(), [&](const Shape& s) { return s.env == env; });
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

// One minibatch of 256 gathered by ReplayBuffer::sample from a ring of `capacity` random
// transitions of an environment's dimensions (replay/<env>/capacity:N, one thread), against
// the same slots gathered with the same instruction from the same transitions stored
// feature-major, one row of capacity floats per float of a transition (the peer;
// vs_feature_major = its time / ours), without prefetching: prefetching its 14 to 42 lines a
// sample a register of slots ahead, as the buffer prefetches its records, is slower. Counters:
// us_per_minibatch, and lines_per_sample, the 64-byte lines a sampled transition spans in the
// buffer (the peer's: one per float). The rings are larger than L2, so each sample's lines come
// from L3 or memory, as in a long run's.
void run_replay_sample(benchmark::State& state, const Shape& shape) {
  const auto capacity = static_cast<std::size_t>(state.range(0));
  constexpr std::size_t kBatch = 256;
  const std::size_t obs = shape.obs, act = shape.act;
  const std::size_t floats = ReplayBuffer::floats_per_transition(obs, act);
  // The peer's rows: obs | next_obs | action | reward | terminated, as the buffer's fields.
  simd::Arena arena;
  simd::MatView rows = arena.alloc<float>(floats, capacity);
  simd::fill_normal(simd::Rng{1}, {1, 0}, rows);
  ReplayBuffer buffer(obs, act, capacity);
  auto field = [&](std::size_t first, std::size_t count, std::size_t c0, std::size_t n) {
    return simd::ConstMatView{rows.row(first) + c0, count, n, rows.ld};
  };
  for (std::size_t c0 = 0; c0 < capacity; c0 += 4096) {
    const std::size_t n = std::min<std::size_t>(4096, capacity - c0);
    buffer.add(field(0, obs, c0, n), field(2 * obs, act, c0, n), field(2 * obs + act, 1, c0, n),
               field(obs, obs, c0, n), field(2 * obs + act + 1, 1, c0, n), n);
  }
  Minibatch minibatch(obs, act, kBatch);
  simd::MatView peer = arena.alloc<float>(floats, kBatch);
  const simd::Rng rng{5};
  // The buffer's slot rule (ReplayBuffer::sample): sample j takes transition (w_j size) >> 32,
  // w_j the first Philox word of j's block and lane.
  const uint64_t size = buffer.size();
  auto peer_sample = [&](uint32_t update) {
    for (std::size_t j0 = 0; j0 < kBatch; j0 += simd::kLanes) {
      alignas(simd::kAlignBytes) uint32_t words[simd::kLanes];
      alignas(simd::kAlignBytes) int32_t slots[simd::kLanes];
      simd::draw_block(rng, static_cast<uint32_t>(j0), {purpose(Purpose::kReplaySlot), update}, 0)
          .w[0]
          .store_aligned(words);
      for (std::size_t l = 0; l < simd::kLanes; ++l)
        slots[l] = static_cast<int32_t>((uint64_t{words[l]} * size) >> 32);
      const auto index = xsimd::batch<int32_t, simd::Arch>::load_aligned(slots);
      for (std::size_t r = 0; r < floats; ++r)
        simd::gather(rows.row(r), index).store_aligned(peer.row(r) + j0);
    }
  };
  // Both gather the same transitions.
  buffer.sample(rng, 0, minibatch);
  peer_sample(0);
  const std::pair<const simd::MatView*, std::size_t> fields[] = {
      {&minibatch.obs, 0},
      {&minibatch.next_obs, obs},
      {&minibatch.action, 2 * obs},
      {&minibatch.reward, 2 * obs + act},
      {&minibatch.terminated, 2 * obs + act + 1}};
  for (const auto& [view, first] : fields)
    for (std::size_t r = 0; r < view->rows; ++r)
      if (!std::equal(view->row(r), view->row(r) + kBatch, peer.row(first + r))) {
        state.SkipWithError("the buffer and its peer gathered different transitions");
        return;
      }
  uint32_t update = 1;
  bench::Stopwatch watch;
  for (auto _ : state) {
    buffer.sample(rng, update++, minibatch);
    benchmark::ClobberMemory();
  }
  const double seconds = watch.seconds();
  const auto iterations = static_cast<uint32_t>(state.iterations());
  bench::Stopwatch peer_watch;
  for (uint32_t i = 0; i < iterations; ++i) {
    peer_sample(update++);
    benchmark::ClobberMemory();
  }
  const double peer_seconds = peer_watch.seconds();
  state.counters["us_per_minibatch"] = seconds / double(iterations) * 1e6;
  state.counters["lines_per_sample"] = double(ReplayBuffer::record_floats(obs, act)) / 16.0;
  state.counters["vs_feature_major"] = peer_seconds / seconds;
}

// Registers update/<env>/<algo>/<precision>/threads:N and .../stages for every shape (batch
// 256), update/<env>/mas/<precision>/depth and .../hidden_layers:L/threads:1,
// update/car/mas/<precision>/batch:B/threads:N, trainer/<env>/<precision>/threads:N and
// replay/<env>/capacity:N.
void register_benchmarks() {
  const std::pair<const char*, nn::Precision> precisions[] = {{"fp32", nn::Precision::kFp32},
                                                              {"bf16", nn::Precision::kBf16}};
  const std::pair<const char*, AlphaMode> algos[] = {{"mas", AlphaMode::kSampled},
                                                     {"sacv1", AlphaMode::kLearned}};
  for (const Shape& shape : shapes())
    for (const auto& [algo, mode] : algos)
      for (const auto& [pname, precision] : precisions) {
        const std::string name = fmt::format("update/{}/{}/{}", shape.env, algo, pname);
        benchmark::RegisterBenchmark(
            name.c_str(),
            [shape, mode = mode, precision = precision](benchmark::State& s) {
              run_update(s, shape.obs, shape.act, shape.hidden, mode, precision, 256);
            })
            ->Arg(1)
            ->Arg(2)
            ->ArgName("threads")
            ->UseRealTime()
            ->Unit(benchmark::kMillisecond);
        benchmark::RegisterBenchmark(
            (name + "/stages").c_str(),
            [shape, mode = mode, precision = precision](benchmark::State& s) {
              run_update_stages(s, shape.obs, shape.act, shape.hidden, mode, precision);
            })
            ->UseRealTime()
            ->Unit(benchmark::kMillisecond);
      }
  for (const Shape& shape : shapes())
    for (const auto& [pname, precision] : precisions) {
      // One depth alone, to profile (perf record) the part of the update that .../depth
      // counts as the rest.
      for (const std::size_t layers : {1, 3})
        benchmark::RegisterBenchmark(
            fmt::format("update/{}/mas/{}/hidden_layers:{}", shape.env, pname, layers).c_str(),
            [shape, precision = precision, layers](benchmark::State& s) {
              run_update(s, shape.obs, shape.act, std::vector<std::size_t>(layers, shape.hidden[0]),
                         AlphaMode::kSampled, precision, 256);
            })
            ->Arg(1)
            ->ArgName("threads")
            ->UseRealTime()
            ->Unit(benchmark::kMillisecond);
      benchmark::RegisterBenchmark(fmt::format("update/{}/mas/{}/depth", shape.env, pname).c_str(),
                                   [shape, precision = precision](benchmark::State& s) {
                                     run_update_depth(s, shape.obs, shape.act, shape.hidden[0],
                                                      precision);
                                   })
          ->UseRealTime()
          ->Unit(benchmark::kMillisecond);
    }
  const Shape& car = shape_of("car");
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
  // The car's ring after a Table II run (300k) and at its configured capacity, HalfCheetah's.
  for (const auto& [env, capacities] :
       {std::pair<const char*, std::vector<int64_t>>{"car", {300000, 1000000}},
        {"halfcheetah", {1000000}}})
    benchmark::RegisterBenchmark(
        fmt::format("replay/{}", env).c_str(),
        [&shape = shape_of(env)](benchmark::State& s) { run_replay_sample(s, shape); })
        ->ArgsProduct({capacities})
        ->ArgName("capacity")
        ->UseRealTime()
        ->Unit(benchmark::kMicrosecond);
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
