#pragma once
// The register blocking the fp32 and bf16 products share (internal to nn/).
//
// Y (m x n) is cut into blocks of kRows output rows x kRegs registers of columns; a
// micro-kernel keeps one block's kRows x kRegs accumulators in registers for the whole k
// loop. 6 x 4 = 24 accumulators + 4 column loads + 1 broadcast fit AVX-512's 32 registers.
// Column panels are the outer loop and row blocks the inner one, so one kRegs-wide panel
// of X stays in cache while every row block of A streams past it.

#include "nn/kernels.hpp"

#include <algorithm>
#include <cstddef>
#include <type_traits>

namespace mas::nn::blocking {

using simd::Batch;
using simd::kLanes;

inline constexpr int kRows = kLanes >= 16 ? 6 : 4;
inline constexpr int kRegs = kLanes >= 16 ? 4 : 3;

template <Act A>
inline Batch activate(Batch z) {
  if constexpr (A == Act::kRelu) return xsimd::max(z, Batch(0.0f));
  if constexpr (A == Act::kTanh) return xsimd::tanh(z);
  return z;
}

// (0, 1, ..., kLanes - 1) as floats.
inline Batch lane_index() {
  alignas(simd::kAlignBytes) float lanes[kLanes];
  for (std::size_t i = 0; i < kLanes; ++i)
    lanes[i] = static_cast<float>(i);
  return xsimd::load_aligned(lanes);
}

// One register of a layer's dZ = dY * act'(Y), with act' taken from the output Y (relu:
// Y > 0, tanh: 1 - Y^2), and 0 in the lanes whose column (first_column + lane) is >= n.
// Every backward pass computes dZ through this one expression, so that the fp32 and the
// packed bf16 paths see the same bits.
template <Act A>
inline Batch activation_delta(Batch y, Batch dy, std::size_t first_column, std::size_t n,
                              Batch iota) {
  Batch d = dy;
  if constexpr (A == Act::kRelu) d = xsimd::select(y > Batch(0.0f), dy, Batch(0.0f));
  if constexpr (A == Act::kTanh) d = dy * (Batch(1.0f) - y * y);
  return xsimd::select(
      iota + Batch(static_cast<float>(first_column)) < Batch(static_cast<float>(n)), d,
      Batch(0.0f));
}

// f(std::integral_constant<Act, A>) for the run-time activation: one instance per Act.
template <class F>
inline void with_act(Act act, F&& f) {
  switch (act) {
    case Act::kIdentity:
      return f(std::integral_constant<Act, Act::kIdentity>{});
    case Act::kRelu:
      return f(std::integral_constant<Act, Act::kRelu>{});
    case Act::kTanh:
      return f(std::integral_constant<Act, Act::kTanh>{});
  }
}

// block(rows, regs, i0, j0) for every block: rows <= kRows output rows from row i0,
// regs <= kRegs registers of columns from column j0.
template <class Block>
inline void for_each_block(std::size_t m, std::size_t n, Block&& block) {
  const std::size_t regs = (n + kLanes - 1) / kLanes;
  for (std::size_t r0 = 0; r0 < regs; r0 += kRegs) {
    const int nregs = static_cast<int>(std::min<std::size_t>(kRegs, regs - r0));
    for (std::size_t i0 = 0; i0 < m; i0 += kRows) {
      const int nrows = static_cast<int>(std::min<std::size_t>(kRows, m - i0));
      block(nrows, nregs, i0, r0 * kLanes);
    }
  }
}

// kernel(R, C) with R = rows and C = regs as std::integral_constant, for 1 <= rows <= MaxR and
// 1 <= regs <= MaxC: the run-time block shape becomes a compile-time one.
template <int MaxR, int MaxC, class Kernel>
inline void dispatch(int rows, int regs, Kernel&& kernel) {
  if constexpr (MaxR > 1) {
    if (rows < MaxR) return dispatch<MaxR - 1, MaxC>(rows, regs, kernel);
  }
  if constexpr (MaxC > 1) {
    if (regs < MaxC) return dispatch<MaxR, MaxC - 1>(rows, regs, kernel);
  }
  kernel(std::integral_constant<int, MaxR>{}, std::integral_constant<int, MaxC>{});
}

}  // namespace mas::nn::blocking
