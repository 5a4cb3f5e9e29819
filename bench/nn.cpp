// bench_nn: the fused dense-layer kernels, in fp32 and bf16, against the peak of the unit
// they run on (counter peak_frac: a register-only loop of FMAs, vdpbf16ps or tdpbf16ps
// measured in the same run), against oneDNN's matmul on the same shapes and threads
// (vs_onednn = oneDNN's time / ours) and against a plain Eigen implementation of a training
// step (vs_eigen).

#include "bench/support/bf16_peaks.hpp"
#include "bench/support/measure.hpp"
#include "bench/support/onednn_peer.hpp"
#include "nn/adam.hpp"
#include "nn/bf16.hpp"
#include "nn/kernels.hpp"
#include "nn/mlp.hpp"
#include "nn/reference.hpp"
#include "simd/random.hpp"

#include <tbb/parallel_for.h>

#include <benchmark/benchmark.h>

#include <algorithm>
#include <string>
#include <tuple>
#include <vector>

using namespace mas;

namespace {

// The peak of the unit a pass at this precision runs on.
double matching_peak(nn::Precision precision, int threads) {
  if (nn::effective_precision(precision) == nn::Precision::kFp32)
    return bench::fma_peak_flops(threads);
  return bench::bf16_peak_flops(threads, nn::best_bf16_unit());
}

bench::PeerType peer_type(nn::Precision precision) {
  return precision == nn::Precision::kBf16 ? bench::PeerType::kBf16 : bench::PeerType::kF32;
}

bool skip_unavailable(benchmark::State& state, nn::Precision precision) {
  if (nn::effective_precision(precision) == precision) return false;
  state.SkipWithError("bf16 is not available on this build or CPU");
  return true;
}

// One out x in ReLU layer's forward pass through nn::forward (chunked over samples), and
// oneDNN's matmul with ReLU on the same layout.
void BM_dense_forward(benchmark::State& state, nn::Precision precision) {
  if (skip_unavailable(state, precision)) return;
  const auto out = static_cast<std::size_t>(state.range(0));
  const auto in = static_cast<std::size_t>(state.range(1));
  const auto batch = static_cast<std::size_t>(state.range(2));
  const int threads = static_cast<int>(state.range(3));
  nn::Mlp mlp({in, {}, out, nn::Act::kRelu, nn::Act::kRelu});
  mlp.init(1);
  nn::MlpContext ctx(mlp, batch, nn::Pass::kInference, precision);
  simd::Arena arena;
  simd::MatView x = arena.alloc<float>(in, batch);
  simd::fill_uniform(simd::Rng{1}, {1, 0}, x);
  const double seconds = bench::in_arena(threads, [&] {
    bench::Stopwatch watch;
    for (auto _ : state) {
      nn::forward(mlp, x, batch, ctx);
      benchmark::ClobberMemory();
    }
    return watch.seconds();
  });
  const double iters = static_cast<double>(state.iterations());
  const double flops = 2.0 * out * in * batch * iters;
  const auto [o, i, b] = std::tuple{int64_t(out), int64_t(in), int64_t(batch)};
  const double peer =
      bench::onednn_seconds({{o, i, b, false, false, true}}, peer_type(precision), threads);
  state.counters["GFLOPs"] = flops / seconds / 1e9;
  state.counters["peak_frac"] = flops / seconds / matching_peak(precision, threads);
  state.counters["vs_onednn"] = peer * iters / seconds;
}

// One layer's backward: dZ = dY * relu'(Y) with db, dW = dZ X^T, dX = W^T dZ; the peer does
// the two products (dW, dX) alone.
void BM_dense_backward(benchmark::State& state, nn::Precision precision) {
  if (skip_unavailable(state, precision)) return;
  const auto out = static_cast<std::size_t>(state.range(0));
  const auto in = static_cast<std::size_t>(state.range(1));
  const auto batch = static_cast<std::size_t>(state.range(2));
  const int threads = static_cast<int>(state.range(3));
  nn::Mlp mlp({in, {}, out, nn::Act::kRelu, nn::Act::kRelu});
  mlp.init(1);
  nn::MlpContext ctx(mlp, batch, nn::Pass::kTraining, precision);
  simd::Arena arena;
  simd::MatView x = arena.alloc<float>(in, batch), dy = arena.alloc<float>(out, batch);
  simd::fill_uniform(simd::Rng{1}, {1, 0}, x);
  simd::fill_uniform(simd::Rng{1}, {2, 0}, dy);
  nn::forward(mlp, x, batch, ctx);
  const double seconds = bench::in_arena(threads, [&] {
    bench::Stopwatch watch;
    for (auto _ : state) {
      nn::backward(mlp, ctx, dy, nn::Gradients::kParamsAndInput);
      benchmark::ClobberMemory();
    }
    return watch.seconds();
  });
  const double iters = static_cast<double>(state.iterations());
  const double flops = 4.0 * out * in * batch * iters;
  const auto [o, i, b] = std::tuple{int64_t(out), int64_t(in), int64_t(batch)};
  const double peer = bench::onednn_seconds({{o, b, i, false, true, false},   // dW = dZ X^T
                                             {i, o, b, true, false, false}},  // dX = W^T dZ
                                            peer_type(precision), threads);
  state.counters["GFLOPs"] = flops / seconds / 1e9;
  state.counters["peak_frac"] = flops / seconds / matching_peak(precision, threads);
  state.counters["vs_onednn"] = peer * iters / seconds;
}

#define MAS_DENSE_BENCH(name)                            \
  BENCHMARK_CAPTURE(name, fp32, nn::Precision::kFp32)    \
      ->ArgsProduct({{256}, {256}, {256, 1024}, {1, 2}}) \
      ->ArgNames({"out", "in", "batch", "threads"})      \
      ->UseRealTime();                                   \
  BENCHMARK_CAPTURE(name, bf16, nn::Precision::kBf16)    \
      ->ArgsProduct({{256}, {256}, {256, 1024}, {1, 2}}) \
      ->ArgNames({"out", "in", "batch", "threads"})      \
      ->UseRealTime()
MAS_DENSE_BENCH(BM_dense_forward);
MAS_DENSE_BENCH(BM_dense_backward);
// The hidden layers of ToyHop (64 wide) and the car (128 wide), one thread: short k loops
// (bf16's forward 32 and 64 pair steps) against the blocks' prologues and epilogues.
#define MAS_HIDDEN_BENCH(name)                        \
  BENCHMARK_CAPTURE(name, fp32, nn::Precision::kFp32) \
      ->Args({64, 64, 256, 1})                        \
      ->Args({128, 128, 256, 1})                      \
      ->ArgNames({"out", "in", "batch", "threads"})   \
      ->UseRealTime();                                \
  BENCHMARK_CAPTURE(name, bf16, nn::Precision::kBf16) \
      ->Args({64, 64, 256, 1})                        \
      ->Args({128, 128, 256, 1})                      \
      ->ArgNames({"out", "in", "batch", "threads"})   \
      ->UseRealTime()
MAS_HIDDEN_BENCH(BM_dense_forward);
MAS_HIDDEN_BENCH(BM_dense_backward);
// The car's first layer (8 inputs, 128 units): a k loop of 4 steps against the epilogue, and a
// dW one register wide.
BENCHMARK_CAPTURE(BM_dense_forward, bf16_thin, nn::Precision::kBf16)
    ->Args({128, 8, 256, 1})
    ->ArgNames({"out", "in", "batch", "threads"})
    ->UseRealTime();
BENCHMARK_CAPTURE(BM_dense_backward, bf16_thin, nn::Precision::kBf16)
    ->Args({128, 8, 256, 1})
    ->ArgNames({"out", "in", "batch", "threads"})
    ->UseRealTime();

// The operands of one bf16 product of m rows, n columns and k terms, packed as the kernels take
// them (A's rows, X's pairs), with a ReLU layer's output Y (about half of it 0), scratch dY, a
// bias and db of m, and the backward step's outputs: dZ's rows and pairs, into out.
struct BlockOperands {
  simd::Arena arena;
  simd::View2D<nn::bf16> ap, xp;
  simd::MatView y, dy, bias, db;
  simd::View2D<nn::bf16> rows, pairs;
  nn::DeltaOut out;

  BlockOperands(std::size_t m, std::size_t n, std::size_t k)
      : ap(arena.alloc<nn::bf16>(m, nn::packed_k(k))),
        xp(arena.alloc<nn::bf16>(nn::packed_k(k) / 2, nn::pair_row_elems(n))),
        y(arena.alloc<float>(m, n)),
        dy(arena.alloc<float>(m, n)),
        bias(arena.alloc<float>(1, m)),
        db(arena.alloc<float>(1, m)),
        rows(arena.alloc<nn::bf16>(m, nn::packed_k(n))),
        pairs(arena.alloc<nn::bf16>(nn::packed_k(m) / 2, nn::pair_row_elems(n))),
        out{y.data,    nn::Act::kRelu, db.data,    nn::Store::kAssign,
            rows.data, rows.ld,        pairs.data, pairs.ld} {
    simd::MatView a = arena.alloc<float>(m, k), x = arena.alloc<float>(k, n);
    simd::fill_uniform(simd::Rng{1}, {1, 0}, a);
    simd::fill_uniform(simd::Rng{1}, {2, 0}, x);
    simd::fill_normal(simd::Rng{1}, {3, 0}, y);
    for (std::size_t i = 0; i < m * y.ld; ++i)
      y.data[i] = std::max(y.data[i], 0.0f);
    nn::pack_rows(m, k, {a.data, a.ld, 1}, ap.data, ap.ld);
    nn::pack_pairs(k, n, {x.data, x.ld, 1}, n, xp.data, xp.ld);
  }
};

// The bf16 backward step fused into the product that yields its dY (gemm_bf16_delta: dY = A X
// for m rows of a chunk of n samples over k terms, then dZ = dY * relu'(Y) as the next
// products' rows and pairs, and db), against the same step done in two (gemm_bf16 writing dY,
// then activation_backward_packed reading it), on one thread. k <= 8 (an output layer's units:
// 1 for a critic, 4-12 for an actor) takes the row-pair sweep, larger k the 6 x 4 blocks:
// vs_two_steps = the two steps' time / the fused step's.
void BM_bf16_delta_step(benchmark::State& state) {
  if (skip_unavailable(state, nn::Precision::kBf16)) return;
  const auto m = static_cast<std::size_t>(state.range(0));
  const auto k = static_cast<std::size_t>(state.range(1));
  constexpr std::size_t n = nn::kBatchChunk;
  BlockOperands ops(m, n, k);
  bench::Stopwatch watch;
  for (auto _ : state) {
    nn::gemm_bf16_delta(m, n, k, ops.ap.data, ops.ap.ld, ops.xp.data, ops.xp.ld, ops.dy.data,
                        ops.dy.ld, ops.out);
    benchmark::ClobberMemory();
  }
  const double seconds = watch.seconds();
  const double two_steps = bench::seconds_per_call(
      [&] {
        nn::gemm_bf16(m, n, k, ops.ap.data, ops.ap.ld, ops.xp.data, ops.xp.ld, nullptr,
                      nn::Act::kIdentity, ops.dy.data, ops.dy.ld);
        nn::activation_backward_packed(m, n, ops.dy.data, ops.dy.ld, ops.out);
        benchmark::ClobberMemory();
      },
      0.05, 3);
  const double iters = static_cast<double>(state.iterations());
  state.counters["ns_per_step"] = seconds / iters * 1e9;
  state.counters["vs_two_steps"] = two_steps * iters / seconds;
}
BENCHMARK(BM_bf16_delta_step)
    ->ArgsProduct({{128, 256}, {1, 4, 6, 8, 12, 128}})
    ->ArgNames({"m", "k"})
    ->UseRealTime();

// A hidden ReLU layer's Y kept only as the pairs the layer above reads (nn::FloatY::kPairsOnly,
// nn::DeltaOut::y_pairs) against fp32 Y kept as well, on the AVX512_BF16 unit and one thread,
// for one chunk of kBatchChunk samples: the layer's forward product (m units over k inputs; k <=
// 8 takes the thin kernel, which then skips its fp32 stores) and its backward step fused into
// the product of the layer above (m units under k; k <= 8 takes the row-pair sweep under an
// output layer). vs_kept = the kept version's time (its best of three rounds, so the ratio leans
// against the pairs) / this one's, both timed in this run.
enum class PairsStep { kForward, kDelta };

void BM_bf16_y_as_pairs(benchmark::State& state, PairsStep step) {
  if (skip_unavailable(state, nn::Precision::kBf16)) return;
  const auto m = static_cast<std::size_t>(state.range(0));
  const auto k = static_cast<std::size_t>(state.range(1));
  constexpr std::size_t n = nn::kBatchChunk;
  BlockOperands ops(m, n, k);
  simd::View2D<nn::bf16> y_pairs =
      ops.arena.alloc<nn::bf16>(nn::packed_k(m) / 2, nn::pair_row_elems(n));
  nn::pack_pairs(m, n, {ops.y.data, ops.y.ld, 1}, n, y_pairs.data, y_pairs.ld);
  nn::DeltaOut from_pairs = ops.out;
  from_pairs.y = nullptr;
  from_pairs.y_pairs = y_pairs.data;
  from_pairs.ldyp = y_pairs.ld;
  auto run = [&](nn::FloatY float_y) {
    if (step == PairsStep::kForward)
      nn::gemm_bf16(m, n, k, ops.ap.data, ops.ap.ld, ops.xp.data, ops.xp.ld, ops.bias.data,
                    nn::Act::kRelu, ops.dy.data, ops.dy.ld, nn::Store::kAssign,
                    nn::Bf16Unit::kAvx512, {y_pairs.data, y_pairs.ld, float_y});
    else
      nn::gemm_bf16_delta(m, n, k, ops.ap.data, ops.ap.ld, ops.xp.data, ops.xp.ld, ops.dy.data,
                          ops.dy.ld, float_y == nn::FloatY::kPairsOnly ? from_pairs : ops.out,
                          nn::Bf16Unit::kAvx512);
    benchmark::ClobberMemory();
  };
  bench::Stopwatch watch;
  for (auto _ : state)
    run(nn::FloatY::kPairsOnly);
  const double seconds = watch.seconds();
  const double kept = bench::seconds_per_call([&] { run(nn::FloatY::kKept); }, 0.05, 3);
  const double iters = static_cast<double>(state.iterations());
  state.counters["ns_per_call"] = seconds / iters * 1e9;
  state.counters["vs_kept"] = kept * iters / seconds;
}
// The first layers of ToyHop's critic (5 inputs, 64 units) and the car's (8, 128), and hidden
// layers of 128 and 256; the steps under them: a critic's output (k = 1), hidden layers.
BENCHMARK_CAPTURE(BM_bf16_y_as_pairs, forward, PairsStep::kForward)
    ->Args({64, 5})
    ->Args({128, 8})
    ->Args({128, 128})
    ->Args({256, 256})
    ->ArgNames({"m", "k"})
    ->UseRealTime();
BENCHMARK_CAPTURE(BM_bf16_y_as_pairs, delta, PairsStep::kDelta)
    ->Args({128, 1})
    ->Args({64, 64})
    ->Args({128, 128})
    ->Args({256, 256})
    ->ArgNames({"m", "k"})
    ->UseRealTime();

// The three bf16 products of a hidden layer of `width` units over one chunk of kBatchChunk
// samples, as the learner's passes call them on one thread: the forward block (ReLU, writing the
// next layer's pairs too), dW's accumulating block (dW += dZ X^T over the chunk: the chunk's
// samples are its k) and the fused backward step (dX = W^T dZ, then the layer below's dZ as
// rows and pairs, and db). peak_frac: against the matching unit's peak in this run.
enum class BlockProduct { kForward, kWeightGrad, kDelta };

void BM_bf16_block_product(benchmark::State& state, BlockProduct which) {
  if (skip_unavailable(state, nn::Precision::kBf16)) return;
  const auto width = static_cast<std::size_t>(state.range(0));
  constexpr std::size_t chunk = nn::kBatchChunk;
  const std::size_t m = width, n = which == BlockProduct::kWeightGrad ? width : chunk;
  const std::size_t k = which == BlockProduct::kWeightGrad ? chunk : width;
  BlockOperands ops(m, n, k);
  bench::Stopwatch watch;
  for (auto _ : state) {
    switch (which) {
      case BlockProduct::kForward:
        nn::gemm_bf16(m, n, k, ops.ap.data, ops.ap.ld, ops.xp.data, ops.xp.ld, ops.bias.data,
                      nn::Act::kRelu, ops.dy.data, ops.dy.ld, nn::Store::kAssign,
                      nn::best_bf16_unit(), {ops.pairs.data, ops.pairs.ld});
        break;
      case BlockProduct::kWeightGrad:
        nn::gemm_bf16(m, n, k, ops.ap.data, ops.ap.ld, ops.xp.data, ops.xp.ld, nullptr,
                      nn::Act::kIdentity, ops.dy.data, ops.dy.ld, nn::Store::kAccumulate);
        break;
      case BlockProduct::kDelta:
        nn::gemm_bf16_delta(m, n, k, ops.ap.data, ops.ap.ld, ops.xp.data, ops.xp.ld, ops.dy.data,
                            ops.dy.ld, ops.out);
        break;
    }
    benchmark::ClobberMemory();
  }
  const double seconds = watch.seconds();
  const double flops = 2.0 * m * n * k * static_cast<double>(state.iterations());
  state.counters["peak_frac"] = flops / seconds / matching_peak(nn::Precision::kBf16, 1);
}
BENCHMARK_CAPTURE(BM_bf16_block_product, forward, BlockProduct::kForward)
    ->Arg(64)
    ->Arg(128)
    ->Arg(256)
    ->ArgName("width")
    ->UseRealTime();
BENCHMARK_CAPTURE(BM_bf16_block_product, weight_grad, BlockProduct::kWeightGrad)
    ->Arg(64)
    ->Arg(128)
    ->Arg(256)
    ->ArgName("width")
    ->UseRealTime();
BENCHMARK_CAPTURE(BM_bf16_block_product, delta, BlockProduct::kDelta)
    ->Arg(64)
    ->Arg(128)
    ->Arg(256)
    ->ArgName("width")
    ->UseRealTime();

// A bf16 dW's X^T (pairs of samples) for m features of a chunk of samples: from the pairs of
// X's rows the forward pass packed (pairs_transposed), against packing it from fp32 X as
// before (pack_pairs of the transpose), on one thread: vs_fp32_pack = the latter's time /
// the former's.
void BM_bf16_x_transposed(benchmark::State& state) {
  if (skip_unavailable(state, nn::Precision::kBf16)) return;
  const auto m = static_cast<std::size_t>(state.range(0));
  constexpr std::size_t n = nn::kBatchChunk;
  simd::Arena arena;
  simd::MatView x = arena.alloc<float>(m, n);
  simd::fill_uniform(simd::Rng{1}, {1, 0}, x);
  simd::View2D<nn::bf16> x_pairs =
                             arena.alloc<nn::bf16>(nn::packed_k(m) / 2, nn::pair_row_elems(n)),
                         xt = arena.alloc<nn::bf16>(n / 2, nn::pair_row_elems(m));
  nn::pack_pairs(m, n, {x.data, x.ld, 1}, n, x_pairs.data, x_pairs.ld);
  bench::Stopwatch watch;
  for (auto _ : state) {
    nn::pairs_transposed(m, n, x_pairs.data, x_pairs.ld, xt.data, xt.ld);
    benchmark::ClobberMemory();
  }
  const double seconds = watch.seconds();
  const double from_fp32 = bench::seconds_per_call(
      [&] {
        nn::pack_pairs(n, m, {x.data, 1, x.ld}, m, xt.data, xt.ld);
        benchmark::ClobberMemory();
      },
      0.05, 3);
  const double iters = static_cast<double>(state.iterations());
  state.counters["ns_per_pack"] = seconds / iters * 1e9;
  state.counters["vs_fp32_pack"] = from_fp32 * iters / seconds;
}
BENCHMARK(BM_bf16_x_transposed)->Arg(24)->Arg(128)->Arg(256)->ArgName("m")->UseRealTime();

// The register-only peaks themselves, for the record.
void BM_peak(benchmark::State& state, int unit) {
  const int threads = static_cast<int>(state.range(0));
  double flops = 0;
  for (auto _ : state) {
    flops = unit < 0 ? bench::fma_peak_flops(threads)
                     : bench::bf16_peak_flops(threads, static_cast<nn::Bf16Unit>(unit));
  }
  state.counters["GFLOPs"] = flops / 1e9;
  state.counters["vs_fma"] = flops / bench::fma_peak_flops(threads);
}
BENCHMARK_CAPTURE(BM_peak, fma_fp32, -1)->Arg(1)->Arg(2)->ArgName("threads")->Iterations(1);
BENCHMARK_CAPTURE(BM_peak, avx512_bf16, int(nn::Bf16Unit::kAvx512))
    ->Arg(1)
    ->Arg(2)
    ->ArgName("threads")
    ->Iterations(1);
BENCHMARK_CAPTURE(BM_peak, amx_bf16, int(nn::Bf16Unit::kAmx))
    ->Arg(1)
    ->Arg(2)
    ->ArgName("threads")
    ->Iterations(1);

// Eigen's own float GEMM at the same shape, single-threaded (Eigen without OpenMP), for
// the record: its speed is what vs_eigen's peer is made of.
void BM_eigen_gemm(benchmark::State& state) {
  const auto n = static_cast<Eigen::Index>(state.range(0));
  using Mat = nn::ref::Matrix<float>;
  const Mat a = Mat::Random(n, n), b = Mat::Random(n, n);
  Mat c(n, n);
  bench::Stopwatch watch;
  for (auto _ : state) {
    c.noalias() = a * b;
    benchmark::DoNotOptimize(c.data());
  }
  const double flops = 2.0 * double(n) * double(n) * double(n) * double(state.iterations());
  state.counters["GFLOPs"] = flops / watch.seconds() / 1e9;
  state.counters["peak_frac"] = flops / watch.seconds() / bench::fma_peak_flops(1);
}
BENCHMARK(BM_eigen_gemm)->Arg(256)->UseRealTime();

// Adam over one 256 x 256 layer's parameters, 4 streams in, 3 out, one square root and one
// division per parameter.
void BM_adam(benchmark::State& state) {
  const auto n = static_cast<std::size_t>(state.range(0));
  const int threads = static_cast<int>(state.range(1));
  simd::Arena arena;
  simd::MatView p = arena.alloc<float>(1, n), g = arena.alloc<float>(1, n),
                m = arena.alloc<float>(1, n), v = arena.alloc<float>(1, n);
  simd::fill_uniform(simd::Rng{1}, {1, 0}, g);
  std::size_t t = 0;
  const double seconds = bench::in_arena(threads, [&] {
    bench::Stopwatch watch;
    for (auto _ : state) {
      nn::adam_step({}, ++t, p.ld, p.data, g.data, m.data, v.data);
      benchmark::ClobberMemory();
    }
    return watch.seconds();
  });
  using Vec = nn::ref::Vector<float>;
  // The same gradient as above.
  Vec ep = Vec::Zero(static_cast<Eigen::Index>(n)), em = ep, ev = ep;
  const Vec eg = Eigen::Map<const Vec>(g.data, static_cast<Eigen::Index>(n));
  std::size_t te = 0;
  const double eigen_s = bench::seconds_per_call(
      [&] {
        nn::ref::adam_step<float>({}, ++te, ep, eg, em, ev);
        benchmark::DoNotOptimize(ep.data());
      },
      0.05, 3);
  const double iters = static_cast<double>(state.iterations());
  state.counters["GBps"] = 7.0 * sizeof(float) * n * iters / seconds / 1e9;
  state.counters["vs_eigen"] = eigen_s * iters / seconds;
}
BENCHMARK(BM_adam)->ArgsProduct({{256 * 256}, {1, 2}})->ArgNames({"n", "threads"})->UseRealTime();

double eigen_step_instance_seconds(const nn::MlpSpec& spec, std::size_t batch);

// FLOPs of one training step: forward, dW of every layer, dX of every layer but the first.
double step_flops(const nn::Mlp& mlp, std::size_t batch) {
  double macs = 0;
  for (std::size_t l = 0; l < mlp.layers().size(); ++l) {
    const double layer = double(mlp.layers()[l].in) * double(mlp.layers()[l].out) * double(batch);
    macs += (l == 0 ? 2.0 : 3.0) * layer;
  }
  return 2.0 * macs;
}

// The Eigen peer: the same step (forward, backward, Adam over every tensor) in float, at
// its best of three instances. Eigen's GEMM at 256 x 256 runs 3-4x slower when its operands
// happen to sit at addresses that alias in the cache (seen here: 34 against 116 GFLOP/s in
// BM_eigen_gemm between runs), so each instance is allocated after a differently sized
// spacer and the fastest counts.
double eigen_step_seconds(const nn::MlpSpec& spec, std::size_t batch) {
  const std::string key = "eigen_step" + std::to_string(spec.in) + "_" + std::to_string(spec.out) +
                          "_" + std::to_string(spec.hidden.front()) + "_" + std::to_string(batch);
  return bench::cached(key, [&] {
    double best = 1e300;
    std::vector<std::vector<float>> spacers;
    for (int instance = 0; instance < 3; ++instance) {
      spacers.emplace_back(std::size_t(1000 + 4099 * instance));
      best = std::min(best, eigen_step_instance_seconds(spec, batch));
    }
    return best;
  });
}

double eigen_step_instance_seconds(const nn::MlpSpec& spec, std::size_t batch) {
  nn::Mlp mlp(spec);
  mlp.init(1);
  nn::ref::EigenMlp<float> eig(mlp);
  using Mat = nn::ref::Matrix<float>;
  using Vec = nn::ref::Vector<float>;
  using Map = Eigen::Map<Vec>;
  const Mat x = Mat::Random(static_cast<Eigen::Index>(spec.in), static_cast<Eigen::Index>(batch));
  const Mat d = Mat::Random(static_cast<Eigen::Index>(spec.out), static_cast<Eigen::Index>(batch));
  std::vector<Vec> mw, vw, mb, vb;
  for (std::size_t l = 0; l < eig.w.size(); ++l) {
    mw.push_back(Vec::Zero(eig.w[l].size()));
    vw.push_back(Vec::Zero(eig.w[l].size()));
    mb.push_back(Vec::Zero(eig.b[l].size()));
    vb.push_back(Vec::Zero(eig.b[l].size()));
  }
  std::size_t t = 0;
  return bench::seconds_per_call(
      [&] {
        eig.forward(x);
        eig.backward(d);
        ++t;
        for (std::size_t l = 0; l < eig.w.size(); ++l) {
          nn::ref::adam_step<float>({}, t, Map(eig.w[l].data(), eig.w[l].size()),
                                    Map(eig.dw[l].data(), eig.dw[l].size()), mw[l], vw[l]);
          nn::ref::adam_step<float>({}, t, eig.b[l], eig.db[l], mb[l], vb[l]);
        }
        benchmark::DoNotOptimize(eig.w.back().data());
      },
      0.2, 3);
}

// One training step of a network: forward, backward with parameter gradients, Adam. With
// two members (a twin critic) both are trained in the same pass; the Eigen peer (fp32)
// trains each member in turn.
void run_train_step(benchmark::State& state, nn::Precision precision, const nn::MlpSpec& spec,
                    std::size_t members = 1) {
  if (skip_unavailable(state, precision)) return;
  const auto batch = static_cast<std::size_t>(state.range(0));
  const int threads = static_cast<int>(state.range(1));
  nn::Mlp mlp(spec, members);
  mlp.init(1);
  nn::Adam adam(mlp);
  nn::MlpContext ctx(mlp, batch, nn::Pass::kTraining, precision);
  simd::Arena arena;
  simd::MatView x = arena.alloc<float>(spec.in, batch);
  simd::MatView d = arena.alloc<float>(members * spec.out, batch);
  simd::fill_uniform(simd::Rng{1}, {1, 0}, x);
  simd::fill_uniform(simd::Rng{1}, {2, 0}, d);
  const double seconds = bench::in_arena(threads, [&] {
    bench::Stopwatch watch;
    for (auto _ : state) {
      nn::forward(mlp, x, batch, ctx);
      nn::backward(mlp, ctx, d, nn::Gradients::kParams);
      adam.step(mlp);
    }
    return watch.seconds();
  });
  const double iters = static_cast<double>(state.iterations());
  const double flops = double(members) * step_flops(mlp, batch) * iters;
  state.counters["us_per_step"] = seconds / iters * 1e6;
  state.counters["GFLOPs"] = flops / seconds / 1e9;
  state.counters["peak_frac"] = flops / seconds / matching_peak(precision, threads);
  state.counters["vs_eigen"] = double(members) * eigen_step_seconds(spec, batch) * iters / seconds;
}

void BM_critic_step_halfcheetah(benchmark::State& state, nn::Precision p) {
  run_train_step(state, p, {17 + 6, {256, 256}, 1});
}
void BM_twin_critic_step_halfcheetah(benchmark::State& state, nn::Precision p) {
  run_train_step(state, p, {17 + 6, {256, 256}, 1}, 2);
}
void BM_actor_step_halfcheetah(benchmark::State& state, nn::Precision p) {
  run_train_step(state, p, {17, {256, 256}, 12});
}
void BM_critic_step_toyhop(benchmark::State& state, nn::Precision p) {
  run_train_step(state, p, {2 + 2 + 1, {64, 64}, 1});
}
void BM_actor_step_toyhop(benchmark::State& state, nn::Precision p) {
  run_train_step(state, p, {2 + 1, {64, 64}, 4});
}
#define MAS_STEP_BENCH(name)                          \
  BENCHMARK_CAPTURE(name, fp32, nn::Precision::kFp32) \
      ->ArgsProduct({{256}, {1, 2}})                  \
      ->ArgNames({"batch", "threads"})                \
      ->UseRealTime();                                \
  BENCHMARK_CAPTURE(name, bf16, nn::Precision::kBf16) \
      ->ArgsProduct({{256}, {1, 2}})                  \
      ->ArgNames({"batch", "threads"})                \
      ->UseRealTime()
MAS_STEP_BENCH(BM_critic_step_halfcheetah);
MAS_STEP_BENCH(BM_twin_critic_step_halfcheetah);
MAS_STEP_BENCH(BM_actor_step_halfcheetah);
MAS_STEP_BENCH(BM_critic_step_toyhop);
MAS_STEP_BENCH(BM_actor_step_toyhop);

}  // namespace

BENCHMARK_MAIN();
