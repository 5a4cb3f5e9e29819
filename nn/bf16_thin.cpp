#include "nn/bf16_thin.hpp"

#include "nn/avx512_blocks.hpp"
#include "nn/blocking.hpp"

#include <algorithm>
#include <cassert>

namespace mas::nn {

#if defined(__AVX512BF16__)
namespace {

using avx512::broadcast_pair;
using avx512::to_pairs;
using simd::Batch;
using simd::kLanes;

// Rows [i, i + Rows) of a panel of C registers, Rows = 2 (one row of pairs) or 1 (an odd m's
// last row, paired with zeros): each accumulator starts from the bias (or Y) and takes the
// Steps vdpbf16ps steps in order, as micro_kernel takes them, so the bits are the same. Y goes
// out in fp32 unless F is FloatY::kPairsOnly: with a few steps a register, the stores of both
// forms bounded the kernel (measured on Zen 5, the car's first layers: 8 terms, 128 rows).
template <int Rows, int Steps, int C, Act A, FloatY F>
[[gnu::always_inline]] inline void thin_rows(std::size_t i, const bf16* a, std::size_t lda,
                                             const __m512bh (&xv)[Steps][C], const float* bias,
                                             float* y, std::size_t ldy, bool accumulate,
                                             bf16* pairs, std::size_t ldp) {
  __m512 acc[Rows][C];
  for (int h = 0; h < Rows; ++h)
    for (int c = 0; c < C; ++c)
      acc[h][c] = accumulate ? _mm512_load_ps(y + (i + h) * ldy + c * kLanes)
                             : _mm512_set1_ps(bias ? bias[i + h] : 0.0f);
  for (int q = 0; q < Steps; ++q)
    for (int h = 0; h < Rows; ++h) {
      const __m512bh w = broadcast_pair(a + (i + h) * lda + 2 * q);
      for (int c = 0; c < C; ++c)
        acc[h][c] = _mm512_dpbf16_ps(acc[h][c], w, xv[q][c]);
    }
  for (int h = 0; h < Rows; ++h)
    for (int c = 0; c < C; ++c) {
      acc[h][c] = blocking::activate<A>(Batch(acc[h][c]));
      if constexpr (F == FloatY::kKept) _mm512_store_ps(y + (i + h) * ldy + c * kLanes, acc[h][c]);
    }
  if (pairs)
    for (int c = 0; c < C; ++c)
      _mm512_storeu_si512(pairs + i / 2 * ldp + 2 * c * kLanes,
                          to_pairs(acc[0][c], Rows > 1 ? acc[Rows - 1][c] : _mm512_setzero_ps()));
}

// Columns [j0, j0 + 16 C) of every row, for a k loop of Steps pair steps: X's Steps x C
// registers are loaded once, then rows go two at a time.
template <int Steps, int C, Act A, FloatY F>
void thin_panel(std::size_t m, const bf16* a, std::size_t lda, const bf16* x, std::size_t ldx,
                const float* bias, float* y, std::size_t ldy, bool accumulate, bf16* pairs,
                std::size_t ldp) {
  __m512bh xv[Steps][C];
  for (int q = 0; q < Steps; ++q)
    for (int c = 0; c < C; ++c)
      xv[q][c] = reinterpret_cast<__m512bh>(_mm512_load_si512(x + q * ldx + 2 * c * kLanes));
  std::size_t i = 0;
  for (; i + 1 < m; i += 2)
    thin_rows<2, Steps, C, A, F>(i, a, lda, xv, bias, y, ldy, accumulate, pairs, ldp);
  if (i < m) thin_rows<1, Steps, C, A, F>(i, a, lda, xv, bias, y, ldy, accumulate, pairs, ldp);
}

template <Act A, FloatY F>
void thin_gemm(std::size_t m, std::size_t n, std::size_t k, const bf16* a, std::size_t lda,
               const bf16* x, std::size_t ldx, const float* bias, float* y, std::size_t ldy,
               bool accumulate, PairsOut pairs) {
  constexpr int kRegs = 4;
  const int steps = static_cast<int>((k + 1) / 2);
  const std::size_t regs = (n + kLanes - 1) / kLanes;
  for (std::size_t r0 = 0; r0 < regs; r0 += kRegs) {
    const int panel = static_cast<int>(std::min<std::size_t>(kRegs, regs - r0));
    const std::size_t j0 = r0 * kLanes;
    bf16* p = pairs.data ? pairs.data + 2 * j0 : nullptr;
    blocking::dispatch<kThinForwardPairs, kRegs>(steps, panel, [&](auto s, auto c) {
      thin_panel<decltype(s)::value, decltype(c)::value, A, F>(
          m, a, lda, x + 2 * j0, ldx, bias, y + j0, ldy, accumulate, p, pairs.ld);
    });
  }
}

}  // namespace

void thin_gemm_bf16(std::size_t m, std::size_t n, std::size_t k, const bf16* a, std::size_t lda,
                    const bf16* x, std::size_t ldx, const float* bias, Act act, float* y,
                    std::size_t ldy, bool accumulate, PairsOut pairs) {
  assert(k >= 1 && (k + 1) / 2 <= kThinForwardPairs);
  assert(pairs.float_y == FloatY::kKept || (pairs.data && act == Act::kRelu && !accumulate));
  blocking::with_act(act, [&](auto a_) {
    constexpr Act A = decltype(a_)::value;
    if constexpr (A == Act::kRelu) {
      if (pairs.float_y == FloatY::kPairsOnly)
        return thin_gemm<A, FloatY::kPairsOnly>(m, n, k, a, lda, x, ldx, bias, y, ldy, accumulate,
                                                pairs);
    }
    thin_gemm<A, FloatY::kKept>(m, n, k, a, lda, x, ldx, bias, y, ldy, accumulate, pairs);
  });
}

#else

// Builds without the instructions: bf16_available() is false, and nothing calls it.
void thin_gemm_bf16(std::size_t, std::size_t, std::size_t, const bf16*, std::size_t, const bf16*,
                    std::size_t, const float*, Act, float*, std::size_t, bool, PairsOut) {
  assert(bf16_available());
}

#endif

}  // namespace mas::nn
