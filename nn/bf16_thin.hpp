#pragma once
// gemm_bf16's kernel for products of a few terms (internal to nn/; nn/bf16.hpp has the public
// entry), in a translation unit of its own, apart from nn/bf16.cpp's blocks (design.md: GCC's
// register allocation of those moves with what else that file holds).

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

}  // namespace mas::nn
