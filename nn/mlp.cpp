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
  for (std::size_t h : hidden) check_width("hidden", h);
  check_width("output", out);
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
      for (std::size_t r = 0; r < layer.out; ++r) bias(l, k)[r] = bound * (2.0f * ub(0, r) - 1.0f);
    }
  }
}

MlpContext::MlpContext(const Mlp& mlp, std::size_t max_batch, bool training)
    : max_batch_(max_batch), training_(training) {
  if (max_batch == 0) throw std::invalid_argument("MlpContext: max_batch must be >= 1, got 0");
  const std::size_t k = mlp.members();
  for (const DenseLayer& layer : mlp.layers()) {
    outputs_.push_back(arena_.alloc<float>(k * layer.out, max_batch));
    if (training) {
      deltas_.push_back(arena_.alloc<float>(k * layer.out, max_batch));
      inputs_t_.push_back(arena_.alloc<float>(k * max_batch, layer.in));
    }
  }
  if (training) {
    input_grad_ = arena_.alloc<float>(mlp.in_dim(), max_batch);
    if (k > 1) member_input_grads_ = arena_.alloc<float>(k * mlp.in_dim(), max_batch);
    chunk_grads_ = arena_.alloc<float>(simd::chunk_count(max_batch, kBatchChunk) - 1, mlp.size());
  }
}

namespace {
// Below this many multiply-adds per pass (about 50 us of one core) the chunks of a forward
// or backward pass run on the calling thread: waking a second thread costs more than it
// brings (measured with bench_mas_core's ToyHop-sized learner, whose twin critic at batch
// 256 is 2.7M multiply-adds a pass, and bench_nn).
constexpr double kParallelMacs = 8e6;

bool worth_parallel(const Mlp& mlp, std::size_t batch) {
  return double(mlp.size()) * double(batch) >= kParallelMacs;
}

// Rows [k rows, (k + 1) rows) of v: member k's block.
template <class T>
T* member_rows(const simd::View2D<T>& v, std::size_t k, std::size_t rows) {
  return v.data + k * rows * v.ld;
}
}  // namespace

void forward(const Mlp& mlp, simd::ConstMatView x, std::size_t batch, MlpContext& ctx) {
  assert(x.rows == mlp.in_dim() && batch <= ctx.max_batch_ && x.ld >= simd::padded(batch));
  ctx.batch_ = batch;
  ctx.input_ = x;
  const std::size_t chunks = simd::chunk_count(batch, kBatchChunk);
  simd::parallel_tasks(mlp.members() * chunks, [&](std::size_t task) {
    const std::size_t k = task / chunks, b = (task % chunks) * kBatchChunk;
    const std::size_t n = std::min(batch, b + kBatchChunk) - b;
    const float* in = x.data + b;
    std::size_t ld_in = x.ld;
    for (std::size_t l = 0; l < mlp.layers().size(); ++l) {
      const DenseLayer& layer = mlp.layers()[l];
      simd::MatView y = ctx.outputs_[l];
      float* y_chunk = member_rows(y, k, layer.out) + b;
      // Y = act(W X + b); lanes = samples
      gemm_bias_act(layer.out, n, layer.in, {mlp.weights(l, k), layer.ldw, 1}, in, ld_in,
                    mlp.bias(l, k), layer.act, y_chunk, y.ld);
      in = y_chunk;
      ld_in = y.ld;
    }
  }, worth_parallel(mlp, batch));
}

void backward(Mlp& mlp, MlpContext& ctx, simd::ConstMatView d_out, bool param_grads,
              bool input_grad) {
  assert(ctx.training_ && d_out.rows == mlp.members() * mlp.out_dim() &&
         d_out.ld == ctx.deltas_.back().ld);
  const std::size_t batch = ctx.batch_;
  const std::size_t layers = mlp.layers().size();
  const std::size_t members = mlp.members();
  const std::size_t chunks = simd::chunk_count(batch, kBatchChunk);
  simd::parallel_tasks(members * chunks, [&](std::size_t task) {
    const std::size_t k = task / chunks, chunk = task % chunks, b = chunk * kBatchChunk;
    const std::size_t n = std::min(batch, b + kBatchChunk) - b;
    float* grads = chunk == 0 ? mlp.grads().data() : ctx.chunk_grads_.row(chunk - 1);
    const float* dy = member_rows(d_out, k, mlp.out_dim()) + b;
    for (std::size_t l = layers; l-- > 0;) {
      const DenseLayer& layer = mlp.layers()[l];
      const std::size_t ld = ctx.deltas_[l].ld;
      float* dz = member_rows(ctx.deltas_[l], k, layer.out) + b;
      const float* y = member_rows(ctx.outputs_[l], k, layer.out) + b;
      // dZ = dY * act'(Y); db = rowsum(dZ)
      activation_backward(layer.out, n, layer.act, y, dy, dz, ld,
                          param_grads ? grads + mlp.b_offset(l, k) : nullptr);
      if (param_grads) {
        const float* x = l == 0 ? ctx.input_.data + b
                                : member_rows(ctx.outputs_[l - 1], k, layer.in) + b;
        const std::size_t ldx = l == 0 ? ctx.input_.ld : ctx.outputs_[l - 1].ld;
        // dW = dZ X^T, as dZ (out x n) times X^T (n x in); lanes = input features
        simd::MatView xt = ctx.inputs_t_[l];
        float* xt_chunk = xt.data + (k * ctx.max_batch_ + b) * xt.ld;
        transpose(layer.in, n, x, ldx, xt_chunk, xt.ld);
        gemm_bias_act(layer.out, layer.in, n, {dz, ld, 1}, xt_chunk, xt.ld, nullptr,
                      Act::kIdentity, grads + mlp.w_offset(l, k), layer.ldw);
      }
      if (l > 0 || input_grad) {
        // dX = W^T dZ; lanes = samples
        float* dx;
        std::size_t ldx;
        if (l > 0) {
          dx = member_rows(ctx.deltas_[l - 1], k, layer.in) + b;
          ldx = ctx.deltas_[l - 1].ld;
        } else if (members > 1) {
          dx = member_rows(ctx.member_input_grads_, k, layer.in) + b;
          ldx = ctx.member_input_grads_.ld;
        } else {
          dx = ctx.input_grad_.data + b;
          ldx = ctx.input_grad_.ld;
        }
        gemm_bias_act(layer.in, n, layer.out, {mlp.weights(l, k), 1, layer.ldw}, dz, ld, nullptr,
                      Act::kIdentity, dx, ldx);
        dy = dx;
      }
    }
  }, worth_parallel(mlp, batch));
  if (input_grad && members > 1) {
    // dL/dX = sum over members, in member order.
    const std::size_t in = mlp.in_dim();
    simd::parallel_chunks(batch, kBatchChunk, [&](std::size_t, std::size_t b, std::size_t e) {
      for (std::size_t r = 0; r < in; ++r) {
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
  if (!param_grads || chunks <= 1) return;
  // grads = chunk 0 + chunk 1 + ... in chunk order, element by element.
  float* grads = mlp.grads().data();
  simd::parallel_chunks(mlp.size(), 4096, [&](std::size_t, std::size_t i0, std::size_t i1) {
    for (std::size_t c = 1; c < chunks; ++c) {
      const float* part = ctx.chunk_grads_.row(c - 1);
      for (std::size_t i = i0; i < i1; i += simd::kLanes)
        simd::store(grads + i, simd::load(grads + i) + simd::load(part + i));
    }
  });
}

}  // namespace mas::nn
