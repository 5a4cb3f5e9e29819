#pragma once
// Multi-layer perceptrons in the feature-major layout: activations are (features x ld),
// lanes = samples, so a batch from an environment or the replay buffer feeds a network
// without a transpose.
//
// An Mlp holds `members` networks of one spec that share their input: a twin critic is an
// Mlp with two members, evaluated in one pass. Output rows are stacked by member: member k's
// output is rows [k out, (k + 1) out).
//
// Parameters live in one flat, aligned buffer (and gradients in one of the same shape),
// member after member, each in layer order: W_l (out_l x ldw_l, row-major,
// ldw_l = padded(in_l), padding columns 0), then b_l (padded(out_l)). Every block starts on
// a 64-byte boundary, so Adam and Polyak averaging are single passes over the whole buffer.
//
// forward() keeps each layer's output in an MlpContext; backward() consumes it. The input
// of forward() is not copied: it must stay unchanged until backward() has run.
//
// A context's precision says how its passes multiply: kFp32, or kBf16 (nn/bf16.hpp): the
// dense products take bf16 operands, packed as each pass runs (the weights too, unless the
// context reads a PackedWeights kept by the network's owner), and accumulate in fp32;
// biases, activations, gradients and the parameters stay fp32. kBf16 runs as kFp32 where
// bf16_available() is false.
//
// A pass splits the batch into fixed chunks of kBatchChunk samples, each running every layer
// for its own columns without waiting for the others, and the chunks into gradient_groups()
// groups of consecutive chunks: a parallel task is one member's group, its chunks one after
// another (at most members x kGradientGroups tasks). backward() sums the parameter gradients
// per group, each group adding its chunks in order into a buffer of its own, then the groups
// in order: a batch of up to kGradientGroups chunks gives each chunk its own group, and a
// larger one keeps kGradientGroups buffers, not one per chunk (which would outgrow the cache
// at batch 4096 and beyond). Chunks and groups depend on the batch size alone, so results
// are bitwise the same on any number of threads.

#include "nn/bf16.hpp"
#include "nn/kernels.hpp"
#include "simd/layout.hpp"

#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>
#include <vector>

namespace mas::nn {

// Samples per parallel task: 8 AVX-512 registers, two column panels of the micro-kernel.
inline constexpr std::size_t kBatchChunk = 128;
// The most parameter-gradient buffers one backward() pass sums (see above).
inline constexpr std::size_t kGradientGroups = 8;
// Gradient groups of a pass over `chunks` chunks: min(chunks, kGradientGroups); group g holds
// chunks [g chunks / groups, (g + 1) chunks / groups).
inline std::size_t gradient_groups(std::size_t chunks) {
  return chunks < kGradientGroups ? chunks : kGradientGroups;
}

struct MlpSpec {
  std::size_t in = 0;               // input features (alpha conditioning included)
  std::vector<std::size_t> hidden;  // hidden widths, e.g. {256, 256}
  std::size_t out = 0;
  Act hidden_act = Act::kRelu;
  Act out_act = Act::kIdentity;

  // Throws std::invalid_argument naming the offending width.
  void validate() const;
};

struct DenseLayer {
  std::size_t in, out, ldw;
  std::size_t w_offset, b_offset;  // into member 0's parameters
  Act act;
};

class Mlp {
 public:
  explicit Mlp(MlpSpec spec, std::size_t members = 1);
  // The floats of size() for spec and members, without building the network.
  static std::size_t size_of(const MlpSpec& spec, std::size_t members = 1);

  const MlpSpec& spec() const { return spec_; }
  const std::vector<DenseLayer>& layers() const { return layers_; }
  std::size_t members() const { return members_; }
  std::size_t in_dim() const { return spec_.in; }
  std::size_t out_dim() const { return spec_.out; }         // per member
  std::size_t member_size() const { return member_size_; }  // floats per member

  // The flat buffers of all members: size() floats each, a multiple of simd::kLanes.
  std::span<float> params() { return {params_, size_}; }
  std::span<const float> params() const { return {params_, size_}; }
  std::span<float> grads() { return {grads_, size_}; }
  std::span<const float> grads() const { return {grads_, size_}; }
  std::size_t size() const { return size_; }

  float* weights(std::size_t l, std::size_t k = 0) { return params_ + w_offset(l, k); }
  const float* weights(std::size_t l, std::size_t k = 0) const { return params_ + w_offset(l, k); }
  float* bias(std::size_t l, std::size_t k = 0) { return params_ + b_offset(l, k); }
  const float* bias(std::size_t l, std::size_t k = 0) const { return params_ + b_offset(l, k); }
  float* weight_grads(std::size_t l, std::size_t k = 0) { return grads_ + w_offset(l, k); }
  float* bias_grads(std::size_t l, std::size_t k = 0) { return grads_ + b_offset(l, k); }
  std::size_t w_offset(std::size_t l, std::size_t k) const {
    return k * member_size_ + layers_[l].w_offset;
  }
  std::size_t b_offset(std::size_t l, std::size_t k) const {
    return k * member_size_ + layers_[l].b_offset;
  }

  // PyTorch's nn.Linear default: W and b ~ U(-1/sqrt(in), 1/sqrt(in)), from simd::Rng(seed);
  // members draw independently.
  void init(uint64_t seed);

 private:
  MlpSpec spec_;
  std::size_t members_;
  std::vector<DenseLayer> layers_;
  std::size_t member_size_ = 0;
  simd::Arena arena_;
  float* params_ = nullptr;
  float* grads_ = nullptr;
  std::size_t size_ = 0;
};

// Which layers' W^T a PackedWeights keeps: none (a network that only runs forward), all but
// the first (backward() with Gradients::kParams, which wants no dX of layer 0), or all
// (backward() with input gradients).
enum class TransposedLayers { kNone, kAboveFirst, kAll };

// The bf16 copies of an Mlp's weights that kBf16 passes multiply, every member's, per layer l
// with in_l -> out_l (K = members, P = packed_k):
//   rows of W    (K out_l x P(in_l)):  forward's A, every layer;
//   rows of W^T  (K in_l x P(out_l)):  dX's A, the layers `transposed` names.
// A context without one packs its own at every pass. Given one (MlpContext's `packed`), its
// passes read it as it is: whoever writes the network's parameters repacks it before the next
// pass (pack(); Adam::step and polyak_update take it and write its rows from their own pass
// over the parameters).
class PackedWeights {
 public:
  using Bf16View = simd::View2D<bf16>;
  PackedWeights(const Mlp& mlp, TransposedLayers transposed);

  // The first layer with rows of W^T (the number of layers for kNone).
  std::size_t first_transposed() const { return first_transposed_; }
  const Bf16View& rows(std::size_t l) const { return rows_[l]; }
  const Bf16View& transposed(std::size_t l) const { return transposed_[l]; }
  // Whether the copies have mlp's shape.
  bool fits(const Mlp& mlp) const;

  // Every copy from mlp's parameters as they are now (parallel: on the arena's threads).
  void pack(const Mlp& mlp, bool parallel);
  void pack_rows(const Mlp& mlp, bool parallel);
  // The rows of W^T of layers [first_layer, layers), first_layer >= first_transposed().
  void pack_transposed(const Mlp& mlp, std::size_t first_layer, bool parallel);
  // The rows of W as copies of mlp.params() (for every Mlp that fits), in the order of the
  // parameters: what Adam's and Polyak's passes write as they go.
  std::span<const Bf16RowCopy> row_copies() const { return row_copies_; }

 private:
  enum class Layout { kRows, kTransposedRows };
  void pack_layout(const Mlp& mlp, Layout layout, std::size_t first_layer, bool parallel);

  std::size_t first_transposed_;
  simd::Arena arena_;
  std::vector<Bf16View> rows_;           // per layer; column padding 0 from allocation
  std::vector<Bf16View> transposed_;     // per layer; empty below first_transposed_
  std::vector<Bf16RowCopy> row_copies_;  // per member, per layer: W's rows into rows_
};

enum class Pass { kInference, kTraining };

// What backward() writes: dL/dparams into mlp.grads() (overwriting them), dL/dX into
// ctx.input_grad(), or both.
enum class Gradients { kParams, kInput, kParamsAndInput };

// The rows of dL/dX that a backward() with input gradients must write: input features [first,
// first + count), every one by default. A caller that wants only some features' gradient
// (SAC's actor stage: the critic's action rows) skips the first layer's products for the
// others; each row wanted is bitwise what an all-rows pass writes, the rows outside hold
// unspecified values (kBf16 on the AMX unit computes them all, its tiles' rows summing in
// another order than the AVX512_BF16 unit's).
struct InputRows {
  std::size_t first = 0;
  std::size_t count = SIZE_MAX;  // SIZE_MAX: to the last input feature
};

// What forward() keeps for backward(), and backward()'s scratch, for batches of up to
// max_batch samples.
class MlpContext {
 public:
  // Pass::kInference leaves out backward()'s buffers (for acting and evaluation). A kBf16
  // context packs the weights at every pass, or, given `packed` (of mlp's shape; throws
  // std::invalid_argument otherwise), reads them from it, kept current by its owner: a
  // backward() with input gradients needs its TransposedLayers::kAll, one without
  // kAboveFirst.
  MlpContext(const Mlp& mlp, std::size_t max_batch, Pass pass = Pass::kTraining,
             Precision precision = Precision::kFp32, const PackedWeights* packed = nullptr);

  std::size_t max_batch() const { return max_batch_; }
  // The precision the passes run at: the requested one, or kFp32 where bf16 is unavailable.
  Precision precision() const { return precision_; }
  std::size_t batch() const { return batch_; }
  // (members out x ld) the network's output after forward().
  simd::ConstMatView output() const { return outputs_.back(); }
  // (in x ld) d loss / d input after backward() with Gradients::kInput or kParamsAndInput,
  // summed over members: the rows the pass's InputRows name.
  simd::ConstMatView input_grad() const { return input_grad_; }

 private:
  friend void forward(const Mlp&, simd::ConstMatView, std::size_t, MlpContext&);
  friend void backward(Mlp&, MlpContext&, simd::ConstMatView, Gradients, InputRows);
  friend struct LayerPasses;
  using Bf16View = simd::View2D<bf16>;

  std::size_t max_batch_;
  std::size_t batch_ = 0;
  simd::ConstMatView input_;  // (in x ld) as given to forward()
  simd::Arena arena_;
  // Per layer: (members out_l x ld) for the last layer; for a hidden layer, chunk tiles of
  // (members out_l x kBatchChunk), chunk after chunk ((C members out_l) x kBatchChunk). In bf16
  // a hidden layer's tiles may hold unspecified values after forward() (FloatY::kPairsOnly in
  // mlp.cpp: the pairs of x_pairs_[l + 1] stand for them).
  std::vector<simd::MatView> outputs_;
  std::vector<simd::MatView> deltas_;  // as outputs_: dL/dY, then dZ (fp32)
  // Per layer, a task's scratch (S = the slots, members x gradient groups): (S kBatchChunk x
  // padded(in_l)) X^T of the chunk at hand (fp32).
  std::vector<simd::MatView> inputs_t_;
  simd::MatView input_grad_;          // (in x ld)
  simd::MatView member_input_grads_;  // (members in x ld) when members > 1
  simd::MatView group_grads_;  // (gradient groups - 1) x mlp.size(): groups 1.. accumulate here
  bool training_;
  Precision precision_;
  // kBf16 only: the weights' copies, the owner's (shared_weights_) or the context's own,
  // packed at every pass (own_weights_).
  const PackedWeights* shared_weights_ = nullptr;
  std::unique_ptr<PackedWeights> own_weights_;
  const PackedWeights& weights() const {
    return shared_weights_ ? *shared_weights_ : *own_weights_;
  }
  // kBf16 only, per layer l with in_l -> out_l, P = packed_k: a task's scratch for the chunk at
  // hand (S = the slots, as inputs_t_; pair rows one cache line longer than their columns,
  // kPairRowSkew in mlp.cpp):
  std::vector<Bf16View> x_pairs_;   // (S P(in_l)/2 x 2 kBatchChunk) pairs of input rows:
                                    // forward's X (layer 0's packed from the input, a
                                    // hidden layer's written by the product below it), pair
                                    // rows past in_l 0; where each task ran one chunk, kept
                                    // for backward() (dW's X^T, and relu'(X) for the layer
                                    // below's step), which writes none of them
  std::vector<Bf16View> dz_pairs_;  // (S P(out_l)/2 x 2 kBatchChunk) pairs of dZ's rows: dX's X
  std::vector<Bf16View> dz_rows_;   // (S out_l x kBatchChunk) rows of dZ: dW's A
  std::vector<Bf16View>
      xt_pairs_;  // (S kBatchChunk/2 x 2 padded(in_l)) pairs of samples: dW's X = X^T
};

// Whether a pass of mlp over batch samples is worth a second thread: below about 8M
// multiply-adds its chunks run on the calling thread, since waking another costs more.
bool worth_parallel(const Mlp& mlp, std::size_t batch);

// Y = f(X) for the first `batch` columns of x (in x ld, ld >= padded(batch)), every member.
void forward(const Mlp& mlp, simd::ConstMatView x, std::size_t batch, MlpContext& ctx);

// Back-propagates d_out = dL/dY (members out x ld) through the last forward(), writing the
// gradients `which` names (of dL/dX, the rows `rows` names; throws std::invalid_argument,
// naming them, where they are empty or pass the network's inputs). Columns >= batch of d_out
// are ignored.
void backward(Mlp& mlp, MlpContext& ctx, simd::ConstMatView d_out,
              Gradients which = Gradients::kParams, InputRows rows = {});

}  // namespace mas::nn
