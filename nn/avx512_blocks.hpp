#pragma once
// Blocks transposed in AVX-512 registers (16 x 16 floats, 8 x 8 64-bit words), floats to packed
// bf16 pairs and back, and a backward step's read of its layer's output (internal to nn/): the
// bf16 kernels and packers and the fp32 transpose share them. Only in builds that target
// AVX-512F; callers keep a plain loop for the others.

#if defined(__AVX512F__)
#include "nn/bf16.hpp"

#include <immintrin.h>

#include <array>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <type_traits>

namespace mas::nn::avx512 {

// Lanes l < count of 16.
inline __mmask16 first_lanes(std::size_t count) {
  return count >= 16 ? __mmask16(0xffff) : static_cast<__mmask16>((1u << count) - 1u);
}

// Stage S of transposing an N x N block in registers, of N = 16 floats (__m512: 32-bit
// elements, stages 0-3) or N = 8 64-bit words (__m512i, stages 0-2, transpose_stage<S, 8>):
// rows[i][j] becomes rows[j][i] after the last stage. At scale d = (N / 2) >> S, rows i and i + d
// (bit d of i clear) swap their off-diagonal d x d blocks:
//   new_i[j]     = bit d of j ? old_{i+d}[j - d] : old_i[j]
//   new_{i+d}[j] = bit d of j ? old_{i+d}[j]     : old_i[j + d]
// as two two-source permutes per row pair (index >= N picks the second source).
template <int S, int N = 16, class Reg>
[[gnu::always_inline]] inline void transpose_stage(Reg* rows) {
  static_assert(N == 16 || N == 8, "16 floats or 8 64-bit words a register");
  constexpr bool kWords64 = N == 8;
  constexpr int n = N;
  constexpr int d = (n / 2) >> S;
  using Index = std::conditional_t<kWords64, long long, int>;
  alignas(64) static constexpr auto indices = [] {
    std::array<std::array<Index, n>, 2> lo_hi{};
    for (int j = 0; j < n; ++j) {
      lo_hi[0][j] = (j & d) ? n + j - d : j;
      lo_hi[1][j] = (j & d) ? n + j : j + d;
    }
    return lo_hi;
  }();
  const __m512i lo = _mm512_load_si512(indices[0].data()),
                hi = _mm512_load_si512(indices[1].data());
#pragma GCC unroll 16
  for (int i = 0; i < n; ++i) {
    if (i & d) continue;
    const Reg a = rows[i], b = rows[i + d];
    if constexpr (kWords64) {
      rows[i] = _mm512_permutex2var_epi64(a, lo, b);
      rows[i + d] = _mm512_permutex2var_epi64(a, hi, b);
    } else {
      rows[i] = _mm512_permutex2var_ps(a, lo, b);
      rows[i + d] = _mm512_permutex2var_ps(a, hi, b);
    }
  }
}

// The 16 x 16 block v(t, l) = src[t * stride + l] for t < rows, l < lanes (zeros elsewhere),
// transposed: block[l] holds v(0..15, l).
[[gnu::always_inline]] inline void load_transposed(const float* src, std::size_t stride,
                                                   std::size_t rows, std::size_t lanes,
                                                   __m512 block[16]) {
  const __mmask16 valid = first_lanes(lanes);
#pragma GCC unroll 16
  for (std::size_t t = 0; t < 16; ++t)
    block[t] = t < rows ? _mm512_maskz_loadu_ps(valid, src + t * stride) : _mm512_setzero_ps();
  transpose_stage<0>(block);
  transpose_stage<1>(block);
  transpose_stage<2>(block);
  transpose_stage<3>(block);
}

#if defined(__AVX512BF16__)
// The pair (a[0], a[1]) in every lane, as the 32-bit word vdpbf16ps multiplies.
[[gnu::always_inline]] inline __m512bh broadcast_pair(const uint16_t* a) {
  uint32_t pair;
  std::memcpy(&pair, a, sizeof pair);
  return reinterpret_cast<__m512bh>(_mm512_set1_epi32(static_cast<int>(pair)));
}

// 16 floats to 16 bf16 (vcvtneps2bf16: round to nearest even, denormals flushed).
[[gnu::always_inline]] inline __m256i to_bf16x16(__m512 v) {
  return reinterpret_cast<__m256i>(_mm512_cvtneps_pbh(v));
}

// Two registers of floats to 16 (lo[j], hi[j]) pairs of bf16 (vcvtne2ps2bf16: round to nearest
// even, denormals flushed), each a 32-bit word.
[[gnu::always_inline]] inline __m512i to_pairs(__m512 lo, __m512 hi) {
  const __m512i both =
      reinterpret_cast<__m512i>(_mm512_cvtne2ps_pbh(hi, lo));  // lo 0..15, hi 0..15
  const __m512i interleave =
      _mm512_set_epi16(31, 15, 30, 14, 29, 13, 28, 12, 27, 11, 26, 10, 25, 9, 24, 8, 23, 7, 22, 6,
                       21, 5, 20, 4, 19, 3, 18, 2, 17, 1, 16, 0);
  return _mm512_permutexvar_epi16(interleave, both);
}

// Half h (0: the low bf16 of each 32-bit word, 1: the high one) of 16 words of bf16 pairs, as
// the floats they are (a bf16 is the top half of its float's bits): the inverse of to_pairs,
// exactly. Shifts only: a mask constant would be one more register live through the k loops of
// the kernels that call this.
[[gnu::always_inline]] inline __m512 from_pairs(__m512i pairs, int h) {
  return _mm512_castsi512_ps(_mm512_slli_epi32(h == 0 ? pairs : _mm512_srli_epi32(pairs, 16), 16));
}

// Where a backward step reads its layer's output Y (DeltaOut): y's fp32 rows, or y_pairs.
enum class YFrom { kFloats, kPairs };

// f(std::integral_constant<YFrom, Y>) for out's source of Y under activation A: kPairs only for
// ReLU (the one activation whose y_pairs DeltaOut allows), so that no other instance exists.
template <Act A, class F>
[[gnu::always_inline]] inline void with_y_source(const DeltaOut& out, F&& f) {
  if constexpr (A == Act::kRelu) {
    if (out.y_pairs) return f(std::integral_constant<YFrom, YFrom::kPairs>{});
  }
  f(std::integral_constant<YFrom, YFrom::kFloats>{});
}

// Row i + h (i even, h = 0 or 1) of Y at the 16 columns from j, as a backward step reads it for
// act'(Y): from out.y's rows, ld apart, or from pair row i / 2 of out.y_pairs (bf16(Y) exactly;
// for an odd m, the row after the last is 0 there). One load a row, as the fp32 rows take, so
// that the kernels' loops over rows stay as they are for both sources.
template <YFrom Y>
[[gnu::always_inline]] inline __m512 output_row(const DeltaOut& out, std::size_t ld, std::size_t i,
                                                int h, std::size_t j) {
  if constexpr (Y == YFrom::kPairs)
    return from_pairs(_mm512_loadu_si512(out.y_pairs + i / 2 * out.ldyp + 2 * j), h);
  else
    return _mm512_load_ps(out.y + (i + h) * ld + j);
}
#endif

}  // namespace mas::nn::avx512

#endif
