#pragma once
// gemm_bf16's and gemm_bf16_delta's kernels for products of a few terms (internal to nn/;
// nn/bf16.hpp has the public entries), each in a translation unit of its own, apart from
// nn/bf16.cpp's blocks (design.md: GCC's register allocation of those moves with what else that
// file holds).

#include "nn/bf16.hpp"

#include <cstddef>

namespace mas::nn {

// The most pair steps (k / 2, rounded up) that thin_gemm_bf16 takes: a first layer's inputs (the
// car's critic 8, its actor 6, ToyHop's 6). Measured on Zen 5 (bench_nn
// BM_dense_forward/bf16_thin): X's pairs held in registers for every row of A, against the 6 x 4
// blocks whose k loop is 4 steps long and whose epilogue is most of their cost.
inline constexpr int kThinForwardPairs = 4;

// gemm_bf16's product, activation, Y and pairs (its contract, bit for bit; accumulate is its
// Store::kAccumulate, a bool as the blocks' internal entry takes it: passing the Store instead
// moved GCC's register allocation of gemm_bf16, and with it the blocks inlined there), for
// 1 <= k <= 2 kThinForwardPairs on the AVX512_BF16 unit: column panels of 4 registers, rows two
// at a time. Requires bf16_available(), as gemm_bf16 does.
void thin_gemm_bf16(std::size_t m, std::size_t n, std::size_t k, const bf16* a, std::size_t lda,
                    const bf16* x, std::size_t ldx, const float* bias, Act act, float* y,
                    std::size_t ldy, bool accumulate, PairsOut pairs);

// The most pair steps that thin_delta_bf16 takes: k, the width of the layer above, at most 8 (an
// output layer's units: a critic's Q, an actor's mean and log-std). With a k loop of a few
// steps, the 6 x 4 delta blocks' epilogues are most of their cost; this kernel's sweep over
// rows two at a time is cheaper. Measured on Zen 5 (64-256 rows x 128 columns): faster up to
// k = 6, as fast at 8, slower at 12.
inline constexpr int kThinDeltaPairs = 4;

// gemm_bf16_delta's work (its contract, bit for bit) for k <= 2 kThinDeltaPairs on the
// AVX512_BF16 unit, without dy as scratch: dY = A X computed register by register in the
// sweep that writes dZ's rows, pairs and db (in nn/bf16_thin_delta.cpp, a translation unit of
// its own). Requires bf16_available().
void thin_delta_bf16(std::size_t m, std::size_t n, std::size_t k, const bf16* a, std::size_t lda,
                     const bf16* x, std::size_t ldx, std::size_t ld, const DeltaOut& out);

}  // namespace mas::nn
