#pragma once
// Counter-based random draws for whole registers of streams, and the samplers built on them.
//
// Every random number in the project has coordinates, and is a pure function of them:
//   key     = the run's 64-bit seed                     (Philox key)
//   counter = (stream, purpose, index, sub)            (Philox counter words 0..3)
//     stream  - who draws: an agent, a minibatch slot; one SIMD lane each
//     purpose - what the draw is for (reset noise, action noise, alpha, replay slot, ...)
//     index   - when: the environment step or the update number
//     sub     - which block of a multi-block draw: feature row / 4, or a rejection attempt
// so a run is bitwise the same whatever the thread count, chunking or lane width.
//
// Samplers fill feature-major arrays: element (row r, lane i) is drawn from stream
// first_stream + i. The scalar twins in mas::simd::ref compute one element from the same
// coordinates with libm; uniforms agree bitwise, the rest to float rounding.

#include "simd/layout.hpp"
#include "simd/philox.hpp"

#include <cstdint>

namespace mas::simd {

struct Rng {
  uint64_t seed = 0;
  PhiloxKey key() const { return {static_cast<uint32_t>(seed), static_cast<uint32_t>(seed >> 32)}; }
};

struct DrawSite {
  uint32_t purpose = 0;
  uint32_t index = 0;
};

inline constexpr float kTwoPi = 6.283185307179586f;
inline constexpr float kInv2Pow24 = 1.0f / 16777216.0f;
// Rejection samplers give up after this many attempts and keep their last candidate; at the
// Marsaglia-Tsang acceptance rate (> 0.95) that happens with probability below 1e-80.
inline constexpr uint32_t kMaxRejectionAttempts = 64;

// One Philox block for each of the kLanes streams first_stream, first_stream + 1, ...
PhiloxBlock<Arch> draw_block(const Rng& rng, uint32_t first_stream, DrawSite site, uint32_t sub);

// The top 24 bits of w as a float in [0, 1): exact, multiples of 2^-24.
inline Batch unit_closed_open(BatchU32 w) {
  const auto top = xsimd::bitwise_cast<xsimd::batch<int32_t, Arch>>(w >> 8);
  return xsimd::batch_cast<float>(top) * Batch(kInv2Pow24);
}
// The same 24 bits shifted to (0, 1]: safe under log.
inline Batch unit_open_closed(BatchU32 w) {
  const auto top = xsimd::bitwise_cast<xsimd::batch<int32_t, Arch>>(w >> 8);
  return (xsimd::batch_cast<float>(top) + Batch(1.0f)) * Batch(kInv2Pow24);
}

// Element (r, i) ~ U[0, 1). out must come from an Arena (aligned, ld padded).
void fill_uniform(const Rng& rng, DrawSite site, MatView out, uint32_t first_stream = 0);
// Element (r, i) ~ N(0, 1), Box-Muller: rows 4b..4b+3 come from block sub = b.
void fill_normal(const Rng& rng, DrawSite site, MatView out, uint32_t first_stream = 0);
// Element (r, i) ~ Gamma(shape, scale) (mean shape * scale), Marsaglia-Tsang; shape < 1
// through Gamma(shape + 1) * U^(1/shape). Attempt j of row r uses block sub = r << 16 | j.
// Throws std::invalid_argument unless shape > 0 and scale > 0.
void fill_gamma(const Rng& rng, DrawSite site, float shape, float scale, MatView out,
                uint32_t first_stream = 0);

namespace ref {
PhiloxCounter draw_block(const Rng& rng, uint32_t stream, DrawSite site, uint32_t sub);
float unit_closed_open(uint32_t w);
float unit_open_closed(uint32_t w);
float uniform(const Rng& rng, DrawSite site, uint32_t stream, uint32_t row);
float normal(const Rng& rng, DrawSite site, uint32_t stream, uint32_t row);
float gamma(const Rng& rng, DrawSite site, float shape, float scale, uint32_t stream, uint32_t row);
}  // namespace ref

}  // namespace mas::simd
