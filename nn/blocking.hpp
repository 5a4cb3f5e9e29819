#pragma once
// The register blocking the fp32 and bf16 products share (internal to nn/).
//
// Y (m x n) is cut into blocks of Rows output rows x Regs registers of columns; a
// micro-kernel keeps one block's Rows x Regs accumulators in registers for the whole k
// loop. Column panels are the outer loop and row blocks the inner one, so one Regs-wide
// panel of X stays in cache while every row block of A streams past it. Each output element
// sums its k terms in order whatever the block shape, so the shape changes speed, not bits.
//
// With 16-float registers each kernel has the shape measured fastest for it on Zen 5 over
// the learner's networks (bench_mas_core, docs/perf.md): the fp32 FMA kernel 8 x 3 (24
// accumulators + 3 column loads + 1 broadcast of AVX-512's 32 registers; hidden widths of 64,
// 128 and 256 are whole row blocks), the bf16 vdpbf16ps kernel 6 x 4. Both have even row
// blocks, so a block's rows pair up for bf16's packed outputs.

#include "nn/kernels.hpp"

#include <algorithm>
#include <cstddef>
#include <type_traits>

// Before a loop over a block's rows or registers: unroll it whole. GCC 12 keeps a block's
// accumulator array in registers only if every loop that indexes it is unrolled early; one it
// leaves rolled puts the array on the stack around the k loop. Empty under AddressSanitizer,
// whose builds check results, not speed: there, unrolled and instrumented, nn's kernels took
// five times as long to compile (bf16.cpp 205 s against 43).
#if defined(__SANITIZE_ADDRESS__)
#define MAS_NN_UNROLL_BLOCK
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define MAS_NN_UNROLL_BLOCK
#endif
#endif
#if !defined(MAS_NN_UNROLL_BLOCK)
#define MAS_NN_UNROLL_BLOCK _Pragma("GCC unroll 16")
#endif

namespace mas::nn::blocking {

using simd::Batch;
using simd::kLanes;

inline constexpr int kFp32Rows = kLanes >= 16 ? 8 : 4;
inline constexpr int kFp32Regs = 3;
inline constexpr int kBf16Rows = 6;
inline constexpr int kBf16Regs = 4;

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

// Whether a block's (or a register's) columns reach n (Columns::kTail: the lanes of its last
// register from n on are padding, their dZ set to 0) or all lie below it.
enum class Columns { kBelowN, kTail };

// One register of a layer's dZ = dY * act'(Y), with act' taken from the output Y (relu:
// Y > 0, tanh: 1 - Y^2), and 0 in the lanes whose column (first_column + lane) is >= n; the
// two-argument form is for registers whose columns are all < n. Every backward pass computes
// dZ through this one expression, so that the fp32 and the packed bf16 paths see the same bits.
template <Act A>
inline Batch activation_delta(Batch y, Batch dy) {
  if constexpr (A == Act::kRelu) return xsimd::select(y > Batch(0.0f), dy, Batch(0.0f));
  if constexpr (A == Act::kTanh) return dy * (Batch(1.0f) - y * y);
  return dy;
}
template <Act A>
inline Batch activation_delta(Batch y, Batch dy, std::size_t first_column, std::size_t n,
                              Batch iota) {
  return xsimd::select(
      iota + Batch(static_cast<float>(first_column)) < Batch(static_cast<float>(n)),
      activation_delta<A>(y, dy), Batch(0.0f));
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

// block(rows, regs, i0, j0) for every block: rows <= Rows output rows from row i0,
// regs <= Regs registers of columns from column j0.
template <int Rows, int Regs, class Block>
inline void for_each_block(std::size_t m, std::size_t n, Block&& block) {
  const std::size_t regs = (n + kLanes - 1) / kLanes;
  for (std::size_t r0 = 0; r0 < regs; r0 += Regs) {
    const int nregs = static_cast<int>(std::min<std::size_t>(Regs, regs - r0));
    for (std::size_t i0 = 0; i0 < m; i0 += Rows) {
      const int nrows = static_cast<int>(std::min<std::size_t>(Rows, m - i0));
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
