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

Mlp::Mlp(MlpSpec spec) : spec_(std::move(spec)) {
  spec_.validate();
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
  size_ = offset;
  params_ = arena_.alloc<float>(1, size_).data;
  grads_ = arena_.alloc<float>(1, size_).data;
}

void Mlp::init(uint64_t seed) {
  simd::Arena scratch;
  for (std::size_t l = 0; l < layers_.size(); ++l) {
    const DenseLayer& layer = layers_[l];
    const float bound = 1.0f / std::sqrt(static_cast<float>(layer.in));
    // One stream per parameter row; row r of W draws purpose 2l, the bias purpose 2l + 1.
    simd::MatView u = scratch.alloc<float>(layer.out, layer.in);
    simd::fill_uniform(simd::Rng{seed}, {static_cast<uint32_t>(2 * l), 0}, u.cols_range(0, layer.in));
    for (std::size_t r = 0; r < layer.out; ++r)
      for (std::size_t c = 0; c < layer.in; ++c)
        weights(l)[r * layer.ldw + c] = bound * (2.0f * u(r, c) - 1.0f);
    simd::MatView ub = scratch.alloc<float>(1, layer.out);
    simd::fill_uniform(simd::Rng{seed}, {static_cast<uint32_t>(2 * l + 1), 0}, ub);
    for (std::size_t r = 0; r < layer.out; ++r) bias(l)[r] = bound * (2.0f * ub(0, r) - 1.0f);
  }
}

MlpContext::MlpContext(const Mlp& mlp, std::size_t max_batch, bool training)
    : max_batch_(max_batch), training_(training) {
  if (max_batch == 0) throw std::invalid_argument("MlpContext: max_batch must be >= 1, got 0");
  for (const DenseLayer& layer : mlp.layers()) {
    outputs_.push_back(arena_.alloc<float>(layer.out, max_batch));
    if (training) {
      deltas_.push_back(arena_.alloc<float>(layer.out, max_batch));
      inputs_t_.push_back(arena_.alloc<float>(max_batch, layer.in));
    }
  }
  if (training) {
    input_grad_ = arena_.alloc<float>(mlp.in_dim(), max_batch);
    chunk_grads_ = arena_.alloc<float>(simd::chunk_count(max_batch, kBatchChunk) - 1, mlp.size());
  }
}

void forward(const Mlp& mlp, simd::ConstMatView x, std::size_t batch, MlpContext& ctx) {
  assert(x.rows == mlp.in_dim() && batch <= ctx.max_batch_ && x.ld >= simd::padded(batch));
  ctx.batch_ = batch;
  ctx.input_ = x;
  simd::parallel_chunks(batch, kBatchChunk, [&](std::size_t, std::size_t b, std::size_t e) {
    const float* in = x.data + b;
    std::size_t ld_in = x.ld;
    for (std::size_t l = 0; l < mlp.layers().size(); ++l) {
      const DenseLayer& layer = mlp.layers()[l];
      simd::MatView y = ctx.outputs_[l];
      // Y = act(W X + b); lanes = samples
      gemm_bias_act(layer.out, e - b, layer.in, {mlp.weights(l), layer.ldw, 1}, in, ld_in,
                    mlp.bias(l), layer.act, y.data + b, y.ld);
      in = y.data + b;
      ld_in = y.ld;
    }
  });
}

void backward(Mlp& mlp, MlpContext& ctx, simd::ConstMatView d_out, bool param_grads,
              bool input_grad) {
  assert(ctx.training_ && d_out.rows == mlp.out_dim() && d_out.ld == ctx.deltas_.back().ld);
  const std::size_t batch = ctx.batch_;
  const std::size_t layers = mlp.layers().size();
  simd::parallel_chunks(batch, kBatchChunk, [&](std::size_t chunk, std::size_t b, std::size_t e) {
    const std::size_t n = e - b;
    float* grads = chunk == 0 ? mlp.grads().data() : ctx.chunk_grads_.row(chunk - 1);
    const float* dy = d_out.data + b;
    for (std::size_t l = layers; l-- > 0;) {
      const DenseLayer& layer = mlp.layers()[l];
      float* dz = ctx.deltas_[l].data + b;
      const std::size_t ld = ctx.deltas_[l].ld;
      // dZ = dY * act'(Y); db = rowsum(dZ)
      activation_backward(layer.out, n, layer.act, ctx.outputs_[l].data + b, dy, dz, ld,
                          param_grads ? grads + layer.b_offset : nullptr);
      if (param_grads) {
        const float* x = l == 0 ? ctx.input_.data + b : ctx.outputs_[l - 1].data + b;
        const std::size_t ldx = l == 0 ? ctx.input_.ld : ctx.outputs_[l - 1].ld;
        // dW = dZ X^T, as dZ (out x n) times X^T (n x in); lanes = input features
        simd::MatView xt = ctx.inputs_t_[l];
        float* xt_chunk = xt.data + b * xt.ld;
        transpose(layer.in, n, x, ldx, xt_chunk, xt.ld);
        gemm_bias_act(layer.out, layer.in, n, {dz, ld, 1}, xt_chunk, xt.ld, nullptr,
                      Act::kIdentity, grads + layer.w_offset, layer.ldw);
      }
      if (l > 0 || input_grad) {
        // dX = W^T dZ; lanes = samples
        simd::MatView dx = l == 0 ? ctx.input_grad_ : ctx.deltas_[l - 1];
        gemm_bias_act(layer.in, n, layer.out, {mlp.weights(l), 1, layer.ldw}, dz, ld, nullptr,
                      Act::kIdentity, dx.data + b, dx.ld);
        dy = dx.data + b;
      }
    }
  });
  const std::size_t chunks = simd::chunk_count(batch, kBatchChunk);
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
