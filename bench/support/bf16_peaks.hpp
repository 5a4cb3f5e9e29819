#pragma once
// The bf16 units' compute peaks, from register-only loops (one FLOP = one multiply or one
// add, so a bf16 product-pair into an fp32 lane counts 4):
//   kAvx512  16 independent vdpbf16ps chains: 16 lanes x 2 products each;
//   kAmx     4 independent tdpbf16ps tiles: 16 x 16 x 32 products each.
// 0 where this build lacks the instructions.

#include "bench/support/measure.hpp"
#include "nn/bf16.hpp"

#include <string>

namespace mas::bench {

inline double bf16_peak_flops(int threads, nn::Bf16Unit unit) {
  if (!nn::bf16_available() || (unit == nn::Bf16Unit::kAmx && !nn::amx_available())) return 0.0;
  return cached(std::string("bf16_peak_") + nn::unit_name(unit) + std::to_string(threads), [&] {
#if defined(__AVX512BF16__)
    if (unit == nn::Bf16Unit::kAvx512) {
      constexpr int kChains = 16;
      constexpr std::size_t kIters = 1 << 19;
      return register_loop_flops(threads, 4.0 * 16 * kChains * kIters, [] {
        __m512 acc[kChains];
        for (int c = 0; c < kChains; ++c)
          acc[c] = _mm512_set1_ps(static_cast<float>(c));
        const __m512bh a = reinterpret_cast<__m512bh>(_mm512_set1_epi16(0x3f80));  // 1.0
        const __m512bh b = reinterpret_cast<__m512bh>(_mm512_set1_epi16(0x3380));  // 6e-8
        for (std::size_t i = 0; i < kIters; ++i)
          for (int c = 0; c < kChains; ++c)
            acc[c] = _mm512_dpbf16_ps(acc[c], a, b);
        float s = 0;
        for (int c = 0; c < kChains; ++c)
          s += _mm512_reduce_add_ps(acc[c]);
        benchmark::DoNotOptimize(s);
      });
    }
#endif
#if defined(__AMX_BF16__) && defined(__AMX_TILE__)
    constexpr std::size_t kIters = 1 << 16;
    return register_loop_flops(threads, 4.0 * 4 * 16 * 16 * 16 * kIters, [] {
      struct alignas(64) {
        uint8_t palette = 1, start_row = 0, reserved[14] = {};
        uint16_t colsb[16] = {64, 64, 64, 64, 64, 64, 64, 64};
        uint8_t rows[16] = {16, 16, 16, 16, 16, 16, 16, 16};
      } config;
      _tile_loadconfig(&config);
      alignas(64) static const uint16_t ones[16 * 32] = {};
      _tile_zero(0);
      _tile_zero(1);
      _tile_zero(2);
      _tile_zero(3);
      _tile_loadd(4, ones, 64);
      _tile_loadd(5, ones, 64);
      _tile_loadd(6, ones, 64);
      _tile_loadd(7, ones, 64);
      for (std::size_t i = 0; i < kIters; ++i) {
        _tile_dpbf16ps(0, 4, 6);
        _tile_dpbf16ps(1, 4, 7);
        _tile_dpbf16ps(2, 5, 6);
        _tile_dpbf16ps(3, 5, 7);
      }
      alignas(64) float out[16 * 16];
      _tile_stored(0, out, 64);
      benchmark::DoNotOptimize(out[0]);
    });
#else
    return 0.0;
#endif
  });
}

}  // namespace mas::bench
