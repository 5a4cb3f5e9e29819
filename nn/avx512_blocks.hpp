#pragma once
// Blocks transposed in AVX-512 registers (16 x 16 floats, 8 x 8 64-bit words), and floats to
// packed bf16 pairs (internal to nn/): the bf16 packers and the fp32 transpose share them. Only in
// builds that target AVX-512F; callers keep a plain loop for the others.

#if defined(__AVX512F__)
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
#endif

}  // namespace mas::nn::avx512

#endif
