#include "simd/random.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

namespace mas::simd {

namespace {

BatchU32 lane_iota() {
  alignas(kAlignBytes) uint32_t lanes[BatchU32::size];
  for (uint32_t i = 0; i < BatchU32::size; ++i)
    lanes[i] = i;
  return BatchU32::load_aligned(lanes);
}

void check_fill_target(const MatView& out) {
  assert(out.ld % kLanes == 0);
  assert(reinterpret_cast<std::uintptr_t>(out.data) % kAlignBytes == 0 || out.empty());
  (void)out;
}

struct GammaConstants {
  float d, c, inv_shape;
  bool boost;
};

GammaConstants gamma_constants(float shape, float scale) {
  if (!(shape > 0.0f) || !std::isfinite(shape))
    throw std::invalid_argument("Gamma shape must be positive and finite, got " +
                                std::to_string(shape));
  if (!(scale > 0.0f) || !std::isfinite(scale))
    throw std::invalid_argument("Gamma scale must be positive and finite, got " +
                                std::to_string(scale));
  const bool boost = shape < 1.0f;
  const float a = boost ? shape + 1.0f : shape;
  const float d = a - 1.0f / 3.0f;
  return {d, 1.0f / std::sqrt(9.0f * d), 1.0f / shape, boost};
}

}  // namespace

PhiloxBlock<Arch> draw_block(const Rng& rng, uint32_t first_stream, DrawSite site, uint32_t sub) {
  PhiloxBlock<Arch> c;
  c.w[0] = BatchU32(first_stream) + lane_iota();
  c.w[1] = BatchU32(site.purpose);
  c.w[2] = BatchU32(site.index);
  c.w[3] = BatchU32(sub);
  return philox4x32_10(c, rng.key());
}

void fill_uniform(const Rng& rng, DrawSite site, MatView out, uint32_t first_stream) {
  check_fill_target(out);
  for (std::size_t b = 0; b * 4 < out.rows; ++b) {
    for (std::size_t i = 0; i < out.cols; i += kLanes) {
      const auto blk =
          draw_block(rng, first_stream + static_cast<uint32_t>(i), site, static_cast<uint32_t>(b));
      for (std::size_t w = 0; w < 4 && 4 * b + w < out.rows; ++w)
        store(out.row(4 * b + w) + i, unit_closed_open(blk.w[w]));
    }
  }
}

void fill_normal(const Rng& rng, DrawSite site, MatView out, uint32_t first_stream) {
  check_fill_target(out);
  for (std::size_t b = 0; b * 4 < out.rows; ++b) {
    for (std::size_t i = 0; i < out.cols; i += kLanes) {
      const auto blk =
          draw_block(rng, first_stream + static_cast<uint32_t>(i), site, static_cast<uint32_t>(b));
      for (std::size_t pair = 0; pair < 2; ++pair) {
        const Batch radius =
            xsimd::sqrt(Batch(-2.0f) * xsimd::log(unit_open_closed(blk.w[2 * pair])));
        const Batch angle = Batch(kTwoPi) * unit_closed_open(blk.w[2 * pair + 1]);
        const std::size_t r0 = 4 * b + 2 * pair;
        if (r0 < out.rows) store(out.row(r0) + i, radius * xsimd::cos(angle));
        if (r0 + 1 < out.rows) store(out.row(r0 + 1) + i, radius * xsimd::sin(angle));
      }
    }
  }
}

void fill_gamma(const Rng& rng, DrawSite site, float shape, float scale, MatView out,
                uint32_t first_stream) {
  const GammaConstants g = gamma_constants(shape, scale);
  check_fill_target(out);
  for (std::size_t r = 0; r < out.rows; ++r) {
    for (std::size_t i = 0; i < out.cols; i += kLanes) {
      Batch result(g.d);
      Mask done(false);
      for (uint32_t attempt = 0; attempt < kMaxRejectionAttempts; ++attempt) {
        const auto blk = draw_block(rng, first_stream + static_cast<uint32_t>(i), site,
                                    static_cast<uint32_t>(r << 16) | attempt);
        const Batch x = xsimd::sqrt(Batch(-2.0f) * xsimd::log(unit_open_closed(blk.w[0]))) *
                        xsimd::cos(Batch(kTwoPi) * unit_closed_open(blk.w[1]));
        const Batch v = Batch(1.0f) + Batch(g.c) * x;
        const Batch v3 = v * v * v;
        const Batch log_u = xsimd::log(unit_open_closed(blk.w[2]));
        const Mask accept =
            (v > Batch(0.0f)) & (log_u < Batch(0.5f) * x * x + Batch(g.d) - Batch(g.d) * v3 +
                                             Batch(g.d) * xsimd::log(v3));
        Batch candidate = Batch(g.d) * v3;
        if (g.boost)
          candidate *= xsimd::exp(xsimd::log(unit_open_closed(blk.w[3])) * Batch(g.inv_shape));
        result = xsimd::select(accept & !done, candidate, result);
        done = done | accept;
        if (xsimd::all(done)) break;
      }
      store(out.row(r) + i, result * Batch(scale));
    }
  }
}

namespace ref {

PhiloxCounter draw_block(const Rng& rng, uint32_t stream, DrawSite site, uint32_t sub) {
  return philox4x32_10({stream, site.purpose, site.index, sub}, rng.key());
}

float unit_closed_open(uint32_t w) {
  return static_cast<float>(w >> 8) * kInv2Pow24;
}
float unit_open_closed(uint32_t w) {
  return (static_cast<float>(w >> 8) + 1.0f) * kInv2Pow24;
}

float uniform(const Rng& rng, DrawSite site, uint32_t stream, uint32_t row) {
  return unit_closed_open(ref::draw_block(rng, stream, site, row / 4)[row % 4]);
}

float normal(const Rng& rng, DrawSite site, uint32_t stream, uint32_t row) {
  const PhiloxCounter blk = ref::draw_block(rng, stream, site, row / 4);
  const uint32_t pair = (row % 4) / 2;
  const float radius = std::sqrt(-2.0f * std::log(unit_open_closed(blk[2 * pair])));
  const float angle = kTwoPi * unit_closed_open(blk[2 * pair + 1]);
  return row % 2 == 0 ? radius * std::cos(angle) : radius * std::sin(angle);
}

float gamma(const Rng& rng, DrawSite site, float shape, float scale, uint32_t stream,
            uint32_t row) {
  const GammaConstants g = gamma_constants(shape, scale);
  for (uint32_t attempt = 0; attempt < kMaxRejectionAttempts; ++attempt) {
    const PhiloxCounter blk = ref::draw_block(rng, stream, site, (row << 16) | attempt);
    const float x = std::sqrt(-2.0f * std::log(unit_open_closed(blk[0]))) *
                    std::cos(kTwoPi * unit_closed_open(blk[1]));
    const float v = 1.0f + g.c * x;
    if (!(v > 0.0f)) continue;
    const float v3 = v * v * v;
    if (std::log(unit_open_closed(blk[2])) < 0.5f * x * x + g.d - g.d * v3 + g.d * std::log(v3)) {
      float sample = g.d * v3;
      if (g.boost) sample *= std::exp(std::log(unit_open_closed(blk[3])) * g.inv_shape);
      return sample * scale;
    }
  }
  return g.d * scale;
}

}  // namespace ref

}  // namespace mas::simd
