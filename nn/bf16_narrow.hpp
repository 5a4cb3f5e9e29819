#pragma once
// gemm_bf16's kernel for products whose columns fit one register (internal to nn/; nn/bf16.hpp
// has the public entry), in a translation unit of its own, apart from nn/bf16.cpp's blocks
// (design.md: GCC's register allocation of those moves with what else that file holds).

#include "nn/bf16.hpp"

#include <cstddef>

namespace mas::nn {

// Rows per block of narrow_gemm_bf16: 16 accumulators, so that vdpbf16ps's latency is hidden
// (the 6 x 4 blocks' 6 x 1 remainder has 6, and ran at about half their rate on Zen 5). The
// car's first layers' dW (n = 14 or 12 input features) is such a product.
inline constexpr int kNarrowRows = 16;

// gemm_bf16's product, activation, Y and pairs (its contract, bit for bit; accumulate is its
// Store::kAccumulate, as thin_gemm_bf16 takes it) for n <= 16 on the AVX512_BF16 unit: blocks
// of kNarrowRows rows, one register of columns. Requires bf16_available(), as gemm_bf16 does.
void narrow_gemm_bf16(std::size_t m, std::size_t n, std::size_t k, const bf16* a, std::size_t lda,
                      const bf16* x, std::size_t ldx, const float* bias, Act act, float* y,
                      std::size_t ldy, bool accumulate, PairsOut pairs);

}  // namespace mas::nn
