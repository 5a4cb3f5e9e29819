// Adam's and Polyak's passes over a flat parameter buffer, with the bf16 copies they write as
// they go (kernels.hpp). In a translation unit of their own, apart from the products'.
#include "nn/avx512_blocks.hpp"
#include "nn/bf16.hpp"
#include "nn/kernels.hpp"

#include "simd/parallel.hpp"

#include <algorithm>
#include <cassert>
#include <cmath>

namespace mas::nn {

namespace {

using simd::Batch;
using simd::kLanes;
using simd::load;
using simd::store;

// Elementwise passes over a parameter buffer: 8192-float chunks, or one chunk on the calling
// thread below 64k floats, where waking a second thread costs more than the pass (the
// ToyHop-sized learner's update ran 25 % slower on 2 threads than on 1 before this).
std::size_t chunk_for(std::size_t n) {
  return parallel_pass(n) ? 8192
                          : std::max<std::size_t>(kLanes, (n + kLanes - 1) / kLanes * kLanes);
}

// The first `count` (<= kLanes) floats of v as bf16 to out, as convert_to_bf16 converts them.
void store_bf16(bf16* out, Batch v, std::size_t count) {
#if defined(__AVX512BF16__)
  _mm256_mask_storeu_epi16(out, avx512::first_lanes(count), avx512::to_bf16x16(v));
#else
  alignas(simd::kAlignBytes) float lanes[kLanes];
  v.store_aligned(lanes);
  for (std::size_t l = 0; l < count; ++l)
    out[l] = to_bf16(lanes[l]);
#endif
}

// step(i) for each register i0, i0 + kLanes, ... < i1 of a pass (step writes the register's new
// values and returns them), and those of the registers inside a copy's matrix to its bf16 row.
template <class Step>
[[gnu::always_inline]] inline void registers_with_copies(std::size_t i0, std::size_t i1,
                                                         std::span<const Bf16RowCopy> copies,
                                                         Step&& step) {
  std::size_t i = i0;
  for (const Bf16RowCopy& copy : copies) {
    const std::size_t end = copy.offset + copy.rows * copy.ld;
    if (end <= i) continue;
    for (; i < std::min(copy.offset, i1); i += kLanes)
      step(i);
    if (i >= i1) return;
    const std::size_t last = std::min(end, i1);
    std::size_t row = (i - copy.offset) / copy.ld, col = (i - copy.offset) % copy.ld;
    for (; i < last; i += kLanes) {
      const Batch v = step(i);
      if (col < copy.cols)
        store_bf16(copy.out + row * copy.ldo + col, v, std::min(kLanes, copy.cols - col));
      col += kLanes;
      if (col == copy.ld) col = 0, ++row;
    }
    if (i >= i1) return;
  }
  for (; i < i1; i += kLanes)
    step(i);
}

// Whether copies keep kernels.hpp's contract for a buffer of n floats.
[[maybe_unused]] bool copies_fit(std::span<const Bf16RowCopy> copies, std::size_t n) {
  for (std::size_t c = 0; c < copies.size(); ++c) {
    const Bf16RowCopy& copy = copies[c];
    if (copy.offset % kLanes != 0 || copy.ld % kLanes != 0 || copy.cols > copy.ld ||
        copy.cols > copy.ldo || copy.offset + copy.rows * copy.ld > n)
      return false;
    if (c > 0 && copies[c - 1].offset + copies[c - 1].rows * copies[c - 1].ld > copy.offset)
      return false;
  }
  return true;
}

}  // namespace

bool parallel_pass(std::size_t n) {
  return n >= std::size_t{1} << 16;
}

void adam_step(const AdamConfig& cfg, std::size_t t, std::size_t n, float* p, const float* g,
               float* m, float* v, std::span<const Bf16RowCopy> copies) {
  assert(t >= 1 && n % kLanes == 0 && copies_fit(copies, n));
  const float step = cfg.lr / (1.0f - std::pow(cfg.beta1, static_cast<float>(t)));
  const float inv_sqrt_bc2 = 1.0f / std::sqrt(1.0f - std::pow(cfg.beta2, static_cast<float>(t)));
  simd::parallel_chunks(n, chunk_for(n), [&](std::size_t, std::size_t i0, std::size_t i1) {
    // All the loop reads is local to the body: a closure's captures live in memory that SIMD
    // stores may alias (docs/facts.md), so they would be reloaded after every store.
    float* const pc = p;
    const float* const gc = g;
    float* const mc = m;
    float* const vc = v;
    const Batch b1(cfg.beta1), b2(cfg.beta2), one_b1(1.0f - cfg.beta1), one_b2(1.0f - cfg.beta2);
    const Batch vstep(step), vinv(inv_sqrt_bc2), veps(cfg.eps);
    registers_with_copies(i0, i1, copies, [&](std::size_t i) {
      const Batch gv = load(gc + i);
      const Batch mv = b1 * load(mc + i) + one_b1 * gv;
      const Batch vv = b2 * load(vc + i) + one_b2 * (gv * gv);
      const Batch pv = load(pc + i) - vstep * mv / (xsimd::sqrt(vv) * vinv + veps);
      store(mc + i, mv);
      store(vc + i, vv);
      store(pc + i, pv);
      return pv;
    });
  });
}

void polyak_update(float tau, std::size_t n, const float* source, float* target,
                   std::span<const Bf16RowCopy> copies) {
  assert(n % kLanes == 0 && copies_fit(copies, n));
  simd::parallel_chunks(n, chunk_for(n), [&](std::size_t, std::size_t i0, std::size_t i1) {
    const float* const from = source;  // locals, as in adam_step
    float* const to = target;
    const Batch a(tau), b(1.0f - tau);
    registers_with_copies(i0, i1, copies, [&](std::size_t i) {
      const Batch tv = a * load(from + i) + b * load(to + i);
      store(to + i, tv);
      return tv;
    });
  });
}

namespace ref {

void adam_step(const AdamConfig& cfg, std::size_t t, std::size_t n, float* p, const float* g,
               float* m, float* v) {
  const float step = cfg.lr / (1.0f - std::pow(cfg.beta1, static_cast<float>(t)));
  const float inv_sqrt_bc2 = 1.0f / std::sqrt(1.0f - std::pow(cfg.beta2, static_cast<float>(t)));
  for (std::size_t i = 0; i < n; ++i) {
    m[i] = cfg.beta1 * m[i] + (1.0f - cfg.beta1) * g[i];
    v[i] = cfg.beta2 * v[i] + (1.0f - cfg.beta2) * (g[i] * g[i]);
    p[i] = p[i] - step * m[i] / (std::sqrt(v[i]) * inv_sqrt_bc2 + cfg.eps);
  }
}

}  // namespace ref

}  // namespace mas::nn
