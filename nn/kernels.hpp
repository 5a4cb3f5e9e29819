#pragma once
// The fused dense-layer kernels. Activations are feature-major, (features x ld) with the
// batch contiguous: lanes = samples. Every kernel is written once against xsimd (AVX-512
// intrinsics only in the fp32 transpose's and the bf16 copies' register shuffles and converts).
//
// The layer kernels are serial: callers split work into fixed sample chunks (nn::Mlp does),
// so every output has one fixed summation order and results are bitwise the same on any
// number of threads. Adam and Polyak averaging (nn/optimizer_passes.cpp, whose bf16 copies
// convert with AVX512_BF16 where the build has it) split the parameter buffer themselves.

#include "simd/layout.hpp"

#include <cstddef>
#include <cstdint>
#include <span>

namespace mas::nn {

enum class Act { kIdentity, kRelu, kTanh };

// A (m x k) matrix read through strides: element (i, p) = data[i * row_stride + p * col_stride].
// W is {w, ldw, 1}; its transpose W^T is {w, 1, ldw}.
struct StridedMatrix {
  const float* data;
  std::size_t row_stride;
  std::size_t col_stride;
};

// Where a product goes: Y = act(A X + b), or Y += A X.
enum class Store { kAssign, kAccumulate };

// Y = act(A X + b)          (Store::kAssign)
// Y = Y + A X               (Store::kAccumulate; bias must be null and act kIdentity)
//   A (m x k) strided, X (k x n) with leading dimension ldx, b (m) or null, Y (m x n) with ldy.
//   Lanes = columns: columns [n, round_up(n, kLanes)) are computed too, so ldx and ldy must
//   cover them (every Arena view does).
void gemm_bias_act(std::size_t m, std::size_t n, std::size_t k, StridedMatrix a, const float* x,
                   std::size_t ldx, const float* bias, Act act, float* y, std::size_t ldy,
                   Store store = Store::kAssign);

// dZ = dY * act'(Y) where the derivative is taken from the layer's output Y (relu: Y > 0,
// tanh: 1 - Y^2), columns [n, padded(n)) set to 0; db = rowsum(dZ) over columns [0, n) when
// db is not null (db += rowsum(dZ) with Store::kAccumulate). All (m x n) with leading
// dimension ld >= padded(n); dz may alias dy.
void activation_backward(std::size_t m, std::size_t n, Act act, const float* y, const float* dy,
                         float* dz, std::size_t ld, float* db, Store db_store = Store::kAssign);

// XT (n x m) = X^T for X (m x n): XT[j * ldxt + i] = X[i * ldx + j]; columns [m, ldxt) of XT
// are set to 0. Reads X's columns [0, n) only. In 16 x 16 register blocks on AVX-512.
void transpose(std::size_t m, std::size_t n, const float* x, std::size_t ldx, float* xt,
               std::size_t ldxt);

struct AdamConfig {
  float lr = 3e-4f;
  float beta1 = 0.9f;
  float beta2 = 0.999f;
  float eps = 1e-8f;
};

// A matrix inside a flat fp32 buffer that an elementwise pass over the buffer also writes as
// bf16 (nn/bf16.hpp's uint16_t, converted as convert_to_bf16 converts): floats [offset,
// offset + rows * ld), whose row r's first cols go to out + r * ldo as each register of them is
// computed. offset and ld are multiples of simd::kLanes, cols <= min(ld, ldo), the matrix inside
// the pass's buffer; out's columns >= cols are left as they are. A pass takes its copies ordered
// by offset, their matrices disjoint.
struct Bf16RowCopy {
  std::size_t offset, rows, ld, cols;
  uint16_t* out;
  std::size_t ldo;
};

// Whether adam_step and polyak_update split a pass over n floats across threads: from 64K
// floats on (below, waking a second thread costs more than it saves).
bool parallel_pass(std::size_t n);

// One Adam step with bias correction at step t >= 1 (1-based), over n elements:
//   m = b1 m + (1 - b1) g;  v = b2 v + (1 - b2) g^2
//   p -= lr * (m / (1 - b1^t)) / (sqrt(v / (1 - b2^t)) + eps)
// with p's new values also written to `copies` (n a multiple of simd::kLanes).
void adam_step(const AdamConfig& cfg, std::size_t t, std::size_t n, float* p, const float* g,
               float* m, float* v, std::span<const Bf16RowCopy> copies = {});

// Polyak averaging: target = tau * source + (1 - tau) * target, over n elements, with target's
// new values also written to `copies`.
void polyak_update(float tau, std::size_t n, const float* source, float* target,
                   std::span<const Bf16RowCopy> copies = {});

namespace ref {
// The plain loops the kernels are held against.
void gemm_bias_act(std::size_t m, std::size_t n, std::size_t k, StridedMatrix a, const float* x,
                   std::size_t ldx, const float* bias, Act act, float* y, std::size_t ldy,
                   Store store = Store::kAssign);
void adam_step(const AdamConfig& cfg, std::size_t t, std::size_t n, float* p, const float* g,
               float* m, float* v);
void transpose(std::size_t m, std::size_t n, const float* x, std::size_t ldx, float* xt,
               std::size_t ldxt);
}  // namespace ref

}  // namespace mas::nn
