#pragma once
// Dense products with bf16 operands and fp32 accumulation (AVX512_BF16's vdpbf16ps).
//
// bf16 keeps fp32's sign and 8-bit exponent and the top 7 bits of its mantissa: converting
// an fp32 value rounds it to 8 significant bits (relative error <= u = 2^-8, round to
// nearest even), and the product of two bf16 values is exact in fp32. vdpbf16ps adds such
// products one at a time into 16 fp32 accumulators (round to nearest even, denormals
// flushed), so a product over k terms carries the operands' rounding (<= 2u + u^2 relative
// per product) plus fp32 summation error (<= k 2^-24 relative, to first order):
//   |Y - Y_exact| <= (2^-7 + 2^-16 + k 2^-24) sum_p |a_ip| |x_pj|   per element.
//
// Operands are packed so that the two terms vdpbf16ps pairs are adjacent in memory:
//   X (k x n) as k/2 rows of (x(2q, j), x(2q + 1, j)) pairs:  x[q * ldx + 2 j + (p & 1)]
//   A (m x k) as a PairedMatrix: the pair (a(i, 2q), a(i, 2q + 1)) at
//     data + i * row_stride + q * pair_stride; pack_rows makes {out, ldo, 2} (rows of A
//     with k rounded up to even), and a pack_pairs of A^T is {out, 2, ldo}.
// Lanes are columns, as in gemm_bias_act: columns [n, round_up(n, kLanes)) are computed
// too and must be packed (pack_pairs packs them).

#include "nn/kernels.hpp"

#include <cstddef>
#include <cstdint>
#include <cstring>

namespace mas::nn {

enum class Precision { kFp32, kBf16 };

// The name used in configs and reports: "fp32" or "bf16".
const char* precision_name(Precision p);

// Whether this build and this CPU run the bf16 kernels: the build targets AVX512_BF16
// (the release preset's -march=native on such a CPU) and the CPU reports it.
bool bf16_available();

// The precision a pass runs at: bf16 where requested and available, else fp32. The first
// fallback prints one line to stderr saying why.
Precision effective_precision(Precision requested);

using bf16 = uint16_t;

struct PairedMatrix {
  const bf16* data;
  std::size_t row_stride;
  std::size_t pair_stride;
};

// fp32 -> bf16, round to nearest even; NaN stays NaN.
inline bf16 to_bf16(float f) {
  uint32_t u;
  std::memcpy(&u, &f, sizeof u);
  if ((u & 0x7fffffffu) > 0x7f800000u) return static_cast<bf16>((u >> 16) | 0x40u);
  u += 0x7fffu + ((u >> 16) & 1u);
  return static_cast<bf16>(u >> 16);
}

inline float from_bf16(bf16 h) {
  const uint32_t u = uint32_t{h} << 16;
  float f;
  std::memcpy(&f, &u, sizeof f);
  return f;
}

// Elements per packed row: k rounded up to even (pack_rows), 2 x padded columns (pack_pairs).
inline std::size_t even(std::size_t k) { return (k + 1) / 2 * 2; }
inline std::size_t pair_row_elems(std::size_t n) { return 2 * simd::padded(n); }

// out[i * ldo + p] = bf16(a(i, p)) for i < m, p < k; column k of an odd k is 0. ldo >= even(k).
void pack_rows(std::size_t m, std::size_t k, StridedMatrix a, bf16* out, std::size_t ldo);

// out[q * ldo + 2 j + s] = bf16(x(2q + s, j)) for q < even(k) / 2, j < padded(n); row k of
// an odd k is 0, and so is every column j >= cols_valid (cols_valid <= padded(n); pass n
// where x's padding columns may hold garbage, padded(n) where they are computed lanes).
// x(p, j) = x.data[p * x.row_stride + j * x.col_stride]. ldo >= pair_row_elems(n).
void pack_pairs(std::size_t k, std::size_t n, StridedMatrix x, std::size_t cols_valid, bf16* out,
                std::size_t ldo);

// Y = act(A X + b), or Y += A X, as gemm_bias_act but from packed bf16 operands: A (m x k)
// paired, X from pack_pairs with ldx. Only where bf16_available().
void gemm_bf16(std::size_t m, std::size_t n, std::size_t k, PairedMatrix a, const bf16* x, std::size_t ldx, const float* bias, Act act, float* y,
               std::size_t ldy, bool accumulate = false);

namespace ref {
// The plain loops over the same packed operands, accumulated in double.
void gemm_bf16(std::size_t m, std::size_t n, std::size_t k, PairedMatrix a, const bf16* x, std::size_t ldx, const float* bias, Act act, float* y,
               std::size_t ldy, bool accumulate = false);
}  // namespace ref

}  // namespace mas::nn
