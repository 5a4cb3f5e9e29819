// Packings that transpose: a layer's X^T for its dW from the pairs of X's rows its forward pass
// packed (pairs_transposed), and rows of W^T from W (pack_rows_of_columns). In a translation
// unit of their own, so that they leave the inlining of bf16.cpp's kernels as it is (GCC's
// choices there move the products by several per cent).
#include "nn/bf16_transpose.hpp"

#include "nn/avx512_blocks.hpp"
#include "nn/bf16.hpp"

#include <algorithm>
#include <cassert>

namespace mas::nn {

namespace ref {
void pairs_transposed(std::size_t m, std::size_t n, const bf16* x_pairs, std::size_t ldx, bf16* out,
                      std::size_t ldo) {
  assert(ldo >= pair_row_elems(m));
  for (std::size_t p = 0; p < packed_k(n) / 2; ++p)
    for (std::size_t i = 0; i < simd::padded(m); ++i)
      for (std::size_t s = 0; s < 2; ++s) {
        const std::size_t j = 2 * p + s;  // the sample
        out[p * ldo + 2 * i + s] = j < n ? x_pairs[i / 2 * ldx + 2 * j + i % 2] : bf16{0};
      }
}
}  // namespace ref

#if defined(__AVX512BF16__)

void pack_rows_of_columns(std::size_t m, std::size_t k, const float* data, std::size_t cs,
                          bf16* out, std::size_t ldo) {
  assert(ldo >= packed_k(k));
  // Per 16 rows i0.. and 32 terms p0..: the terms (p, p + 1) of 16 rows, two registers read
  // along i, become 16 words (a(i, p), a(i, p + 1)); 16 such registers are a 16 x 16 block of
  // words, transposed, each row's 32 bf16 of terms p0 .. p0 + 31 (zeros past k).
  const std::size_t kp = packed_k(k);
  for (std::size_t i0 = 0; i0 < m; i0 += 16) {
    const std::size_t rows = std::min<std::size_t>(16, m - i0);
    const __mmask16 valid = avx512::first_lanes(rows);
    for (std::size_t p0 = 0; p0 < kp; p0 += 32) {
      __m512 words[16];  // words[q] = (a(i0 + c, p0 + 2q), a(i0 + c, p0 + 2q + 1)) for c < 16
#pragma GCC unroll 16
      for (std::size_t q = 0; q < 16; ++q) {
        const std::size_t p = p0 + 2 * q;
        const __m512 lo =
            p < k ? _mm512_maskz_loadu_ps(valid, data + i0 + p * cs) : _mm512_setzero_ps();
        const __m512 hi = p + 1 < k ? _mm512_maskz_loadu_ps(valid, data + i0 + (p + 1) * cs)
                                    : _mm512_setzero_ps();
        words[q] = _mm512_castsi512_ps(avx512::to_pairs(lo, hi));
      }
      avx512::transpose_stage<0>(words);
      avx512::transpose_stage<1>(words);
      avx512::transpose_stage<2>(words);
      avx512::transpose_stage<3>(words);
      for (std::size_t c = 0; c < rows; ++c)
        _mm512_storeu_ps(reinterpret_cast<float*>(out + (i0 + c) * ldo + p0), words[c]);
    }
  }
}

void pairs_transposed(std::size_t m, std::size_t n, const bf16* x_pairs, std::size_t ldx, bf16* out,
                      std::size_t ldo) {
  assert(ldo >= pair_row_elems(m) && ldx >= pair_row_elems(n));
  // Pair row q of X holds, per sample j, the 32-bit word (x(2q, j), x(2q + 1, j)); two samples
  // make a 64-bit word (x(2q, 2p), x(2q + 1, 2p), x(2q, 2p + 1), x(2q + 1, 2p + 1)). X^T's pair
  // row p holds, per feature pair q, (x(2q, 2p), x(2q, 2p + 1), x(2q + 1, 2p), x(2q + 1, 2p + 1)):
  // the same 64-bit word, its middle two halves swapped. So X^T is the transpose of X's pairs
  // as 64-bit words, in 8 x 8 blocks of them (8 feature pairs x 16 samples), each word's middle
  // swapped; samples >= n are 0 (masked loads, 32-bit word = sample).
  const __m512i swap_middle =
      _mm512_set_epi8(15, 14, 11, 10, 13, 12, 9, 8, 7, 6, 3, 2, 5, 4, 1, 0, 15, 14, 11, 10, 13, 12,
                      9, 8, 7, 6, 3, 2, 5, 4, 1, 0, 15, 14, 11, 10, 13, 12, 9, 8, 7, 6, 3, 2, 5, 4,
                      1, 0, 15, 14, 11, 10, 13, 12, 9, 8, 7, 6, 3, 2, 5, 4, 1, 0);
  const std::size_t feature_pairs = simd::padded(m) / 2, samples = packed_k(n);
  for (std::size_t j0 = 0; j0 < samples; j0 += 16) {
    const __mmask16 valid = j0 < n ? avx512::first_lanes(n - j0) : __mmask16(0);
    for (std::size_t q0 = 0; q0 < feature_pairs; q0 += 8) {
      __m512i rows[8];  // rows[r] = samples j0 .. j0 + 15 of pair row q0 + r
#pragma GCC unroll 8
      for (int r = 0; r < 8; ++r)
        rows[r] = _mm512_maskz_loadu_epi32(valid, x_pairs + (q0 + r) * ldx + 2 * j0);
      avx512::transpose_stage<0, 8>(rows);
      avx512::transpose_stage<1, 8>(rows);
      avx512::transpose_stage<2, 8>(rows);
#pragma GCC unroll 8
      for (int w = 0; w < 8; ++w)  // sample pair j0 / 2 + w, feature pairs q0 .. q0 + 7
        _mm512_storeu_si512(out + (j0 / 2 + w) * ldo + 4 * q0,
                            _mm512_shuffle_epi8(rows[w], swap_middle));
    }
  }
}

#else

void pairs_transposed(std::size_t m, std::size_t n, const bf16* x_pairs, std::size_t ldx, bf16* out,
                      std::size_t ldo) {
  ref::pairs_transposed(m, n, x_pairs, ldx, out, ldo);
}

#endif

}  // namespace mas::nn
