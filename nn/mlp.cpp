#include "nn/mlp.hpp"

#include "simd/parallel.hpp"
#include "simd/random.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

namespace mas::nn {

namespace {
constexpr std::size_t kMaxWidth = std::size_t{1} << 16;

void check_width(const char* what, std::size_t width) {
  if (width == 0 || width > kMaxWidth)
    throw std::invalid_argument(std::string("MLP ") + what + " width must be in [1, " +
                                std::to_string(kMaxWidth) + "], got " + std::to_string(width));
}
}  // namespace

void MlpSpec::validate() const {
  check_width("input", in);
  for (std::size_t h : hidden)
    check_width("hidden", h);
  check_width("output", out);
}

std::size_t Mlp::size_of(const MlpSpec& spec, std::size_t members) {
  std::size_t in = spec.in, floats = 0;
  for (std::size_t l = 0; l <= spec.hidden.size(); ++l) {
    const std::size_t out = l == spec.hidden.size() ? spec.out : spec.hidden[l];
    floats += out * simd::padded(in) + simd::padded(out);
    in = out;
  }
  return members * floats;
}

Mlp::Mlp(MlpSpec spec, std::size_t members) : spec_(std::move(spec)), members_(members) {
  spec_.validate();
  if (members == 0 || members > 64)
    throw std::invalid_argument("MLP members must be in [1, 64], got " + std::to_string(members));
  std::size_t in = spec_.in, offset = 0;
  for (std::size_t l = 0; l <= spec_.hidden.size(); ++l) {
    const bool last = l == spec_.hidden.size();
    const std::size_t out = last ? spec_.out : spec_.hidden[l];
    DenseLayer layer{in, out, simd::padded(in), 0, 0, last ? spec_.out_act : spec_.hidden_act};
    layer.w_offset = offset;
    offset += out * layer.ldw;
    layer.b_offset = offset;
    offset += simd::padded(out);
    layers_.push_back(layer);
    in = out;
  }
  member_size_ = offset;
  size_ = members_ * member_size_;
  assert(size_ == size_of(spec_, members_));
  params_ = arena_.alloc<float>(1, size_).data;
  grads_ = arena_.alloc<float>(1, size_).data;
}

void Mlp::init(uint64_t seed) {
  simd::Arena scratch;
  for (std::size_t k = 0; k < members_; ++k) {
    for (std::size_t l = 0; l < layers_.size(); ++l) {
      const DenseLayer& layer = layers_[l];
      const float bound = 1.0f / std::sqrt(static_cast<float>(layer.in));
      // Lane = input feature; W of layer l draws purpose 2l, its bias 2l + 1, at index k.
      const auto purpose = static_cast<uint32_t>(2 * l);
      const auto index = static_cast<uint32_t>(k);
      simd::MatView u = scratch.alloc<float>(layer.out, layer.in);
      simd::fill_uniform(simd::Rng{seed}, {purpose, index}, u);
      for (std::size_t r = 0; r < layer.out; ++r)
        for (std::size_t c = 0; c < layer.in; ++c)
          weights(l, k)[r * layer.ldw + c] = bound * (2.0f * u(r, c) - 1.0f);
      simd::MatView ub = scratch.alloc<float>(1, layer.out);
      simd::fill_uniform(simd::Rng{seed}, {purpose + 1, index}, ub);
      for (std::size_t r = 0; r < layer.out; ++r)
        bias(l, k)[r] = bound * (2.0f * ub(0, r) - 1.0f);
    }
  }
}

namespace {
// bf16 per packed pair row beyond what its columns take: one cache line, so that a product's
// X panel (its pair rows at one stride) spreads over every L1 set. At a chunk's 2 x 128 bf16
// (512 bytes, 8 lines) the rows would fall into half of them (measured: HalfCheetah's bf16
// update 1 % faster with the skew).
constexpr std::size_t kPairRowSkew = 32;
}  // namespace

namespace {
std::size_t first_transposed_layer(TransposedLayers transposed, std::size_t layers) {
  switch (transposed) {
    case TransposedLayers::kNone:
      return layers;
    case TransposedLayers::kAboveFirst:
      return 1;
    case TransposedLayers::kAll:
      return 0;
  }
  return layers;
}
}  // namespace

PackedWeights::PackedWeights(const Mlp& mlp, TransposedLayers transposed)
    : first_transposed_(first_transposed_layer(transposed, mlp.layers().size())) {
  const std::size_t k = mlp.members();
  for (std::size_t l = 0; l < mlp.layers().size(); ++l) {
    const DenseLayer& layer = mlp.layers()[l];
    rows_.push_back(arena_.alloc<bf16>(k * layer.out, packed_k(layer.in)));
    transposed_.push_back(
        l < first_transposed_ ? Bf16View{} : arena_.alloc<bf16>(k * layer.in, packed_k(layer.out)));
  }
  for (std::size_t member = 0; member < k; ++member)
    for (std::size_t l = 0; l < mlp.layers().size(); ++l) {
      const DenseLayer& layer = mlp.layers()[l];
      row_copies_.push_back({mlp.w_offset(l, member), layer.out, layer.ldw, layer.in,
                             rows_[l].row(member * layer.out), rows_[l].ld});
    }
}

bool PackedWeights::fits(const Mlp& mlp) const {
  if (rows_.size() != mlp.layers().size()) return false;
  for (std::size_t l = 0; l < rows_.size(); ++l) {
    const DenseLayer& layer = mlp.layers()[l];
    if (rows_[l].rows != mlp.members() * layer.out || rows_[l].cols != packed_k(layer.in))
      return false;
    if (l >= first_transposed_ && (transposed_[l].rows != mlp.members() * layer.in ||
                                   transposed_[l].cols != packed_k(layer.out)))
      return false;
  }
  // The row copies hold the parameters' layout (offsets, row strides, widths) too.
  for (std::size_t k = 0; k < mlp.members(); ++k)
    for (std::size_t l = 0; l < rows_.size(); ++l) {
      const Bf16RowCopy& copy = row_copies_[k * rows_.size() + l];
      const DenseLayer& layer = mlp.layers()[l];
      if (copy.offset != mlp.w_offset(l, k) || copy.ld != layer.ldw || copy.cols != layer.in)
        return false;
    }
  return true;
}

void PackedWeights::pack(const Mlp& mlp, bool parallel) {
  pack_rows(mlp, parallel);
  pack_transposed(mlp, first_transposed_, parallel);
}

void PackedWeights::pack_rows(const Mlp& mlp, bool parallel) {
  pack_layout(mlp, Layout::kRows, 0, parallel);
}

void PackedWeights::pack_transposed(const Mlp& mlp, std::size_t first_layer, bool parallel) {
  assert(first_layer >= first_transposed_);
  pack_layout(mlp, Layout::kTransposedRows, first_layer, parallel);
}

// Tasks are blocks of kPackRows packed rows of one member's layer, so that one wide layer still
// splits across threads.
void PackedWeights::pack_layout(const Mlp& mlp, Layout layout, std::size_t first_layer,
                                bool parallel) {
  constexpr std::size_t kPackRows = 64;
  const auto& layers = mlp.layers();
  auto packed_rows = [&](const DenseLayer& layer) {
    return layout == Layout::kRows ? layer.out : layer.in;
  };
  std::size_t blocks_per_member = 0;
  for (std::size_t l = first_layer; l < layers.size(); ++l)
    blocks_per_member += simd::chunk_count(packed_rows(layers[l]), kPackRows);
  simd::parallel_tasks(
      mlp.members() * blocks_per_member,
      [&](std::size_t task) {
        const std::size_t k = task / blocks_per_member;
        std::size_t block = task % blocks_per_member, l = first_layer;
        while (block >= simd::chunk_count(packed_rows(layers[l]), kPackRows))
          block -= simd::chunk_count(packed_rows(layers[l++]), kPackRows);
        const DenseLayer& layer = layers[l];
        const std::size_t r0 = block * kPackRows;
        const std::size_t rows = std::min(kPackRows, packed_rows(layer) - r0);
        const float* w = mlp.weights(l, k);
        if (layout == Layout::kTransposedRows) {
          const Bf16View& wt = transposed_[l];
          nn::pack_rows(rows, layer.out, {w + r0, 1, layer.ldw}, wt.row(k * layer.in + r0), wt.ld);
        } else {
          const Bf16View& wr = rows_[l];
          nn::pack_rows(rows, layer.in, {w + r0 * layer.ldw, layer.ldw, 1},
                        wr.row(k * layer.out + r0), wr.ld);
        }
      },
      parallel);
}

MlpContext::MlpContext(const Mlp& mlp, std::size_t max_batch, Pass pass, Precision precision,
                       const PackedWeights* packed)
    : max_batch_(max_batch),
      training_(pass == Pass::kTraining),
      precision_(effective_precision(precision)) {
  if (max_batch == 0) throw std::invalid_argument("MlpContext: max_batch must be >= 1, got 0");
  if (precision_ == Precision::kBf16) {
    if (packed && !packed->fits(mlp))
      throw std::invalid_argument("MlpContext: the packed weights given are of another network");
    if (packed)
      shared_weights_ = packed;
    else
      own_weights_ = std::make_unique<PackedWeights>(
          mlp, training_ ? TransposedLayers::kAll : TransposedLayers::kNone);
  }
  const std::size_t k = mlp.members();
  const std::size_t chunks = simd::chunk_count(max_batch, kBatchChunk);
  const bool packs = precision_ == Precision::kBf16;
  const std::size_t last = mlp.layers().size() - 1;
  // A pass's tasks (member k, gradient group g of the pass's batch) run their chunks one
  // after another, so that what a chunk's products take only for the moment (packed
  // operands, X^T) is one task's scratch, reused chunk after chunk, not a copy per chunk:
  // slots for the most tasks a pass of up to max_batch samples has.
  const std::size_t slots = k * gradient_groups(chunks);
  for (std::size_t l = 0; l <= last; ++l) {
    const DenseLayer& layer = mlp.layers()[l];
    // The last layer's output and dL/dY are the caller's (members out x ld) views; a hidden
    // layer's are tiles of kBatchChunk columns, chunk after chunk.
    auto activations = [&] {
      return l == last ? arena_.alloc<float>(k * layer.out, max_batch)
                       : arena_.alloc<float>(chunks * k * layer.out, kBatchChunk);
    };
    outputs_.push_back(activations());
    if (packs) {
      x_pairs_.push_back(arena_.alloc<bf16>(slots * packed_k(layer.in) / 2,
                                            pair_row_elems(kBatchChunk) + kPairRowSkew));
    }
    if (training_) {
      deltas_.push_back(activations());
      if (packs) {
        dz_pairs_.push_back(arena_.alloc<bf16>(slots * packed_k(layer.out) / 2,
                                               pair_row_elems(kBatchChunk) + kPairRowSkew));
        dz_rows_.push_back(arena_.alloc<bf16>(slots * layer.out, kBatchChunk));
        xt_pairs_.push_back(
            arena_.alloc<bf16>(slots * kBatchChunk / 2, pair_row_elems(layer.in) + kPairRowSkew));
      } else {
        inputs_t_.push_back(arena_.alloc<float>(slots * kBatchChunk, layer.in));
      }
    }
  }
  if (training_) {
    input_grad_ = arena_.alloc<float>(mlp.in_dim(), max_batch);
    if (k > 1) member_input_grads_ = arena_.alloc<float>(k * mlp.in_dim(), max_batch);
    group_grads_ = arena_.alloc<float>(gradient_groups(chunks) - 1, mlp.size());
  }
}

namespace {
// Below this many multiply-adds per pass (about 50 us of one core) the chunks of a forward
// or backward pass run on the calling thread: waking a second thread costs more than it
// brings (measured with bench_mas_core's ToyHop-sized learner, whose twin critic at batch
// 256 is 2.7M multiply-adds a pass, and bench_nn).
constexpr double kParallelMacs = 8e6;
}  // namespace

bool worth_parallel(const Mlp& mlp, std::size_t batch) {
  return double(mlp.size()) * double(batch) >= kParallelMacs;
}

namespace {

// Rows [k rows, (k + 1) rows) of v: member k's block.
template <class T>
T* member_rows(const simd::View2D<T>& v, std::size_t k, std::size_t rows) {
  return v.data + k * rows * v.ld;
}

// Member k's rows of layer l's output or delta buffer v for the chunk at column b, and their
// ld: the last layer's (members out x ld) view at column b, or a hidden layer's tile of the
// chunk ((chunks x members out) x kBatchChunk, chunk after chunk), one contiguous block
// however large the batch.
struct Block {
  float* data;
  std::size_t ld;
};
Block layer_block(const Mlp& mlp, const simd::MatView& v, std::size_t l, std::size_t k,
                  std::size_t b) {
  const std::size_t rows = mlp.layers()[l].out;
  if (l + 1 == mlp.layers().size()) return {member_rows(v, k, rows) + b, v.ld};
  return {v.row((b / kBatchChunk * mlp.members() + k) * rows), v.ld};
}

// The chunks [first, last) of gradient group g of `groups` over `chunks` chunks.
struct ChunkRange {
  std::size_t first, last;
};
ChunkRange group_chunks(std::size_t g, std::size_t groups, std::size_t chunks) {
  return {g * chunks / groups, (g + 1) * chunks / groups};
}
}  // namespace

// Whether a slot's pairs of each layer's input rows, which forward() packs chunk after chunk,
// still hold the chunk a backward step is at: where every task of the pass ran one chunk.
enum class ForwardPairs { kKept, kOverwritten };
namespace {
ForwardPairs forward_pairs_of(std::size_t batch) {
  const std::size_t chunks = simd::chunk_count(batch, kBatchChunk);
  return gradient_groups(chunks) == chunks ? ForwardPairs::kKept : ForwardPairs::kOverwritten;
}
}  // namespace

// The three products of a layer for one member k and one chunk of n samples, in either
// precision, with the scratch of the task's slot. Y, dZ and dX are (rows x ld) fp32 blocks at
// the chunk's first column.
struct LayerPasses {
  // Y = act(W X + b); lanes = samples
  static void forward(const Mlp& mlp, MlpContext& ctx, std::size_t l, std::size_t k,
                      std::size_t slot, std::size_t n, const float* x, std::size_t ldx, float* y,
                      std::size_t ldy) {
    const DenseLayer& layer = mlp.layers()[l];
    if (ctx.precision_ == Precision::kFp32) {
      gemm_bias_act(layer.out, n, layer.in, {mlp.weights(l, k), layer.ldw, 1}, x, ldx,
                    mlp.bias(l, k), layer.act, y, ldy);
      return;
    }
    // The network's input is packed here; a hidden layer's output goes out packed as the next
    // layer's X from its product (pair rows past the layer's width stay 0 from allocation).
    const auto& w = ctx.weights().rows(l);
    const auto& xp = ctx.x_pairs_[l];
    bf16* x_chunk = xp.row(slot * packed_k(layer.in) / 2);
    if (l == 0) pack_pairs(layer.in, n, {x, ldx, 1}, simd::padded(n), x_chunk, xp.ld);
    PairsOut next;
    if (l + 1 < mlp.layers().size()) {
      const auto& np = ctx.x_pairs_[l + 1];
      next = {np.row(slot * packed_k(layer.out) / 2), np.ld, float_output(mlp, ctx, l)};
    }
    gemm_bf16(layer.out, n, layer.in, w.row(k * layer.out), w.ld, x_chunk, xp.ld, mlp.bias(l, k),
              layer.act, y, ldy, Store::kAssign, best_bf16_unit(), next);
  }

  // Whether hidden layer l's bf16 forward product leaves its fp32 Y (FloatY::kKept) or only the
  // pairs the layer above reads (kPairsOnly): the latter for a ReLU layer on the AVX512_BF16
  // unit whose pairs stay in the slot until backward() takes relu'(Y) from them
  // (ForwardPairs::kKept), or that no backward() follows (an inference context). Both give the
  // same bits (DeltaOut::y_pairs). The AMX unit keeps Y: its tiles' bias and ReLU are a pass of
  // fp32 adds after the product, whose sums are not flushed as the dot products' are.
  static FloatY float_output(const Mlp& mlp, const MlpContext& ctx, std::size_t l) {
    const bool pairs_read = !ctx.training_ || forward_pairs_of(ctx.batch_) == ForwardPairs::kKept;
    return ctx.precision_ == Precision::kBf16 && l + 1 < mlp.layers().size() &&
                   mlp.layers()[l].act == Act::kRelu && best_bf16_unit() == Bf16Unit::kAvx512 &&
                   pairs_read
               ? FloatY::kPairsOnly
               : FloatY::kKept;
  }

  // dZ = dY * act'(Y) and db = rowsum(dZ). fp32 stores dZ at dz; bf16 stores it only as the
  // packed operands of the products that follow (dW's rows of dZ when param_grads, dX's pairs
  // when input_grad), in the slot's scratch that weight_grad and input_grad read.
  static void delta(const Mlp& mlp, MlpContext& ctx, std::size_t l, std::size_t slot, std::size_t n,
                    const float* y, const float* dy, float* dz, std::size_t ld, float* db,
                    Store store, bool param_grads, bool input_grad) {
    const DenseLayer& layer = mlp.layers()[l];
    if (ctx.precision_ == Precision::kFp32) {
      activation_backward(layer.out, n, layer.act, y, dy, dz, ld, db, store);
      return;
    }
    const auto& dzr = ctx.dz_rows_[l];
    const auto& dzp = ctx.dz_pairs_[l];
    DeltaOut out{y, layer.act, db, store};
    if (param_grads) out.rows = dz_rows(mlp, ctx, l, slot), out.ldr = dzr.ld;
    if (input_grad) out.pairs = dzp.row(slot * packed_k(layer.out) / 2), out.ldp = dzp.ld;
    activation_backward_packed(layer.out, n, dy, ld, out);
  }

  // The slot's block of bf16 rows of dZ: dW's A.
  static bf16* dz_rows(const Mlp& mlp, const MlpContext& ctx, std::size_t l, std::size_t slot) {
    return ctx.dz_rows_[l].row(slot * mlp.layers()[l].out);
  }

  // dW = dZ X^T (or dW += with Store::kAccumulate), as dZ (out x n) times X^T (n x in);
  // lanes = input features
  // In bf16, X^T comes from the pairs of X's rows that forward() packed in the slot when they
  // are still there (forward_pairs: each task ran one chunk), else from X.
  static void weight_grad(Mlp& mlp, MlpContext& ctx, std::size_t l, std::size_t slot, std::size_t n,
                          const float* dz, std::size_t ldz, const float* x, std::size_t ldx,
                          float* dw, Store store, ForwardPairs forward_pairs) {
    const DenseLayer& layer = mlp.layers()[l];
    if (ctx.precision_ == Precision::kFp32) {
      simd::MatView xt = ctx.inputs_t_[l];
      float* xt_chunk = xt.row(slot * kBatchChunk);
      transpose(layer.in, n, x, ldx, xt_chunk, xt.ld);
      gemm_bias_act(layer.out, layer.in, n, {dz, ldz, 1}, xt_chunk, xt.ld, nullptr, Act::kIdentity,
                    dw, layer.ldw, store);
      return;
    }
    const auto& xtp = ctx.xt_pairs_[l];
    bf16* dz_chunk = dz_rows(mlp, ctx, l, slot);  // from delta()
    bf16* xt_chunk = xtp.row(slot * kBatchChunk / 2);
    if (forward_pairs == ForwardPairs::kKept) {
      const auto& xp = ctx.x_pairs_[l];
      pairs_transposed(layer.in, n, xp.row(slot * packed_k(layer.in) / 2), xp.ld, xt_chunk, xtp.ld);
    } else {
      pack_pairs(n, layer.in, {x, 1, ldx}, layer.in, xt_chunk, xtp.ld);
    }
    gemm_bf16(layer.out, layer.in, n, dz_chunk, ctx.dz_rows_[l].ld, xt_chunk, xtp.ld, nullptr,
              Act::kIdentity, dw, layer.ldw, store);
  }

  // Whether layer l's delta() comes out of the product above it (input_grad of layer l + 1):
  // in bf16, for every hidden layer.
  static bool delta_fused_above(const Mlp& mlp, const MlpContext& ctx, std::size_t l) {
    return ctx.precision_ == Precision::kBf16 && l + 1 < mlp.layers().size();
  }

  // What of the backward step of layer l - 1 (l > 0) the pass wants, where input_grad of layer
  // l yields it: that layer's output y (in fp32; where float_output is FloatY::kPairsOnly,
  // input_grad reads its pairs instead), its db (null: not wanted) with its store, and whether
  // its dW (param_grads) and its dX (input_grad) follow.
  struct StepBelow {
    const float* y;
    float* db;
    Store store;
    bool param_grads, input_grad;
  };

  // dX = W^T dZ; lanes = samples. Of dX's rows, layer 0 writes [rows.first, rows.first +
  // rows.count) (dx still points at row 0), or all of them where AMX tiles take whole 16-row
  // blocks (so that each row stays on the unit an all-rows pass puts it on); a hidden layer,
  // all. Where delta_fused_above(l - 1), dX is layer l - 1's dY and the product writes that
  // layer's delta() instead (gemm_bf16_delta, bitwise the same; dx, with the ld of y, is then
  // its scratch).
  static void input_grad(Mlp& mlp, MlpContext& ctx, std::size_t l, std::size_t k, std::size_t slot,
                         std::size_t n, const float* dz, std::size_t ldz, float* dx,
                         std::size_t ldx, const StepBelow& below, InputRows rows) {
    const DenseLayer& layer = mlp.layers()[l];
    if (l > 0 || (ctx.precision_ == Precision::kBf16 && best_bf16_unit() == Bf16Unit::kAmx))
      rows = {0, layer.in};
    float* dx_rows = dx + rows.first * ldx;
    if (ctx.precision_ == Precision::kFp32) {
      gemm_bias_act(rows.count, n, layer.out, {mlp.weights(l, k) + rows.first, 1, layer.ldw}, dz,
                    ldz, nullptr, Act::kIdentity, dx_rows, ldx);
      return;
    }
    const auto& wt = ctx.weights().transposed(l);
    const auto& dzp = ctx.dz_pairs_[l];
    bf16* dz_chunk = dzp.row(slot * packed_k(layer.out) / 2);  // from delta()
    if (l == 0 || !delta_fused_above(mlp, ctx, l - 1)) {
      gemm_bf16(rows.count, n, layer.out, wt.row(k * layer.in + rows.first), wt.ld, dz_chunk,
                dzp.ld, nullptr, Act::kIdentity, dx_rows, ldx);
      return;
    }
    const std::size_t lb = l - 1;
    const auto& below_pairs = ctx.dz_pairs_[lb];
    DeltaOut out{below.y, mlp.layers()[lb].act, below.db, below.store};
    if (float_output(mlp, ctx, lb) == FloatY::kPairsOnly) {
      const auto& yp = ctx.x_pairs_[l];  // layer lb's Y as layer l's X
      out.y = nullptr;
      out.y_pairs = yp.row(slot * packed_k(layer.in) / 2), out.ldyp = yp.ld;
    }
    if (below.param_grads) out.rows = dz_rows(mlp, ctx, lb, slot), out.ldr = ctx.dz_rows_[lb].ld;
    if (below.input_grad)
      out.pairs = below_pairs.row(slot * packed_k(layer.in) / 2), out.ldp = below_pairs.ld;
    gemm_bf16_delta(layer.in, n, layer.out, wt.row(k * layer.in), wt.ld, dz_chunk, dzp.ld, dx, ldx,
                    out);
  }
};

void forward(const Mlp& mlp, simd::ConstMatView x, std::size_t batch, MlpContext& ctx) {
  assert(x.rows == mlp.in_dim() && batch <= ctx.max_batch_ && x.ld >= simd::padded(batch));
  ctx.batch_ = batch;
  ctx.input_ = x;
  const std::size_t chunks = simd::chunk_count(batch, kBatchChunk);
  const bool parallel = worth_parallel(mlp, batch);
  if (ctx.own_weights_) ctx.own_weights_->pack_rows(mlp, parallel);
  // Tasks as backward()'s: member k's gradient group g, its chunks one after another.
  const std::size_t groups = gradient_groups(chunks);
  simd::parallel_tasks(
      mlp.members() * groups,
      [&](std::size_t task) {
        const ChunkRange range = group_chunks(task % groups, groups, chunks);
        const std::size_t k = task / groups;
        for (std::size_t chunk = range.first; chunk < range.last; ++chunk) {
          const std::size_t b = chunk * kBatchChunk;
          const std::size_t n = std::min(batch, b + kBatchChunk) - b;
          const float* in = x.data + b;
          std::size_t ld_in = x.ld;
          for (std::size_t l = 0; l < mlp.layers().size(); ++l) {
            const Block y = layer_block(mlp, ctx.outputs_[l], l, k, b);
            LayerPasses::forward(mlp, ctx, l, k, task, n, in, ld_in, y.data, y.ld);
            in = y.data;
            ld_in = y.ld;
          }
        }
      },
      parallel);
}

void backward(Mlp& mlp, MlpContext& ctx, simd::ConstMatView d_out, Gradients which,
              InputRows rows) {
  const bool param_grads = which != Gradients::kInput;
  const bool input_grad = which != Gradients::kParams;
  assert(ctx.training_ && d_out.rows == mlp.members() * mlp.out_dim() &&
         d_out.ld == ctx.deltas_.back().ld);
  const std::size_t in = mlp.in_dim();
  if (input_grad && (rows.first >= in || rows.count == 0 ||
                     (rows.count != SIZE_MAX && rows.count > in - rows.first))) {
    const std::string end = rows.count == SIZE_MAX ? std::string("end")
                            : rows.count > SIZE_MAX - rows.first
                                ? std::string("past 2^64")
                                : std::to_string(rows.first + rows.count);
    throw std::invalid_argument("backward: input rows [" + std::to_string(rows.first) + ", " + end +
                                ") are empty or pass the network's " + std::to_string(in) +
                                " inputs");
  }
  if (rows.count == SIZE_MAX) rows.count = in - std::min(rows.first, in);
  const std::size_t batch = ctx.batch_;
  const std::size_t layers = mlp.layers().size();
  const std::size_t members = mlp.members();
  const std::size_t chunks = simd::chunk_count(batch, kBatchChunk);
  const bool parallel = worth_parallel(mlp, batch);
  const TransposedLayers needed =
      input_grad ? TransposedLayers::kAll : TransposedLayers::kAboveFirst;
  const std::size_t first_needed = first_transposed_layer(needed, layers);
  if (ctx.own_weights_) ctx.own_weights_->pack_transposed(mlp, first_needed, parallel);
  if (ctx.precision_ == Precision::kBf16 && ctx.weights().first_transposed() > first_needed)
    throw std::invalid_argument(
        "backward: the packed weights have no W^T of the layers this pass's dX needs");
  const ForwardPairs forward_pairs = forward_pairs_of(batch);
  // Member k's pass over one chunk, its parameter gradients into grads (assigned, or added
  // to what the group's earlier chunks left there).
  auto chunk_pass = [&](std::size_t k, std::size_t slot, std::size_t chunk, float* grads,
                        Store store) {
    const std::size_t b = chunk * kBatchChunk;
    const std::size_t n = std::min(batch, b + kBatchChunk) - b;
    const float* dy = member_rows(d_out, k, mlp.out_dim()) + b;
    for (std::size_t l = layers; l-- > 0;) {
      const DenseLayer& layer = mlp.layers()[l];
      const Block dz = layer_block(mlp, ctx.deltas_[l], l, k, b);
      const Block y = layer_block(mlp, ctx.outputs_[l], l, k, b);
      const bool dx_wanted = l > 0 || input_grad;
      // The layer's input X: the network's, or the output of the layer below.
      const float* x = ctx.input_.data + b;
      std::size_t ld_in = ctx.input_.ld;
      if (l > 0) {
        const Block below = layer_block(mlp, ctx.outputs_[l - 1], l - 1, k, b);
        x = below.data;
        ld_in = below.ld;
      }
      if (!LayerPasses::delta_fused_above(mlp, ctx, l))
        LayerPasses::delta(mlp, ctx, l, slot, n, y.data, dy, dz.data, dz.ld,
                           param_grads ? grads + mlp.b_offset(l, k) : nullptr, store, param_grads,
                           dx_wanted);
      if (param_grads)
        LayerPasses::weight_grad(mlp, ctx, l, slot, n, dz.data, dz.ld, x, ld_in,
                                 grads + mlp.w_offset(l, k), store, forward_pairs);
      if (dx_wanted) {
        float* dx;
        std::size_t ldx;
        LayerPasses::StepBelow below{};
        if (l > 0) {
          below = {x, param_grads ? grads + mlp.b_offset(l - 1, k) : nullptr, store, param_grads,
                   l > 1 || input_grad};
          const Block d = layer_block(mlp, ctx.deltas_[l - 1], l - 1, k, b);
          assert(d.ld == ld_in);  // the fused step reads Y with dY's ld
          dx = d.data;
          ldx = d.ld;
        } else if (members > 1) {
          dx = member_rows(ctx.member_input_grads_, k, layer.in) + b;
          ldx = ctx.member_input_grads_.ld;
        } else {
          dx = ctx.input_grad_.data + b;
          ldx = ctx.input_grad_.ld;
        }
        LayerPasses::input_grad(mlp, ctx, l, k, slot, n, dz.data, dz.ld, dx, ldx, below, rows);
        dy = dx;
      }
    }
  };
  const std::size_t groups = gradient_groups(chunks);
  simd::parallel_tasks(
      members * groups,
      [&](std::size_t task) {
        const std::size_t k = task / groups, g = task % groups;
        float* grads = g == 0 ? mlp.grads().data() : ctx.group_grads_.row(g - 1);
        const ChunkRange range = group_chunks(g, groups, chunks);
        for (std::size_t chunk = range.first; chunk < range.last; ++chunk)
          chunk_pass(k, task, chunk, grads,
                     chunk == range.first ? Store::kAssign : Store::kAccumulate);
      },
      parallel);
  if (input_grad && members > 1) {
    // dL/dX = sum over members, in member order.
    simd::parallel_chunks(batch, kBatchChunk, [&](std::size_t, std::size_t b, std::size_t e) {
      for (std::size_t r = rows.first; r < rows.first + rows.count; ++r) {
        float* out = ctx.input_grad_.row(r);
        for (std::size_t i = b; i < e; i += simd::kLanes) {
          simd::Batch sum = simd::load(ctx.member_input_grads_.row(r) + i);
          for (std::size_t k = 1; k < members; ++k)
            sum += simd::load(ctx.member_input_grads_.row(k * in + r) + i);
          simd::store(out + i, sum);
        }
      }
    });
  }
  if (!param_grads || groups <= 1) return;
  // grads = group 0 + group 1 + ... in group order, element by element.
  float* grads = mlp.grads().data();
  simd::parallel_chunks(mlp.size(), 4096, [&](std::size_t, std::size_t i0, std::size_t i1) {
    // Local copies, so that the stores do not make the compiler reload the captures.
    float* const sum = grads;
    const simd::MatView parts = ctx.group_grads_;
    for (std::size_t c = 1; c < groups; ++c) {
      const float* const part = parts.row(c - 1);
      for (std::size_t i = i0; i < i1; i += simd::kLanes)
        simd::store(sum + i, simd::load(sum + i) + simd::load(part + i));
    }
  });
}

}  // namespace mas::nn
