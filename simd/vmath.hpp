#pragma once
// Vector math on whole registers. exp, log, log1p, tanh, sin and cos are xsimd's own
// (xsimd::exp(Batch), ...); this header adds what xsimd lacks and the array driver that the
// tests and benchmarks use to hold every function against libm across SIMD tails.

#include "simd/layout.hpp"

#include <cmath>
#include <cstddef>

namespace mas::simd {

// softplus(x) = log(1 + e^x) = max(x, 0) + log1p(e^-|x|), which never overflows.
template <class A>
xsimd::batch<float, A> softplus(xsimd::batch<float, A> x) {
  using B = xsimd::batch<float, A>;
  return xsimd::max(x, B(0.0f)) + xsimd::log1p(xsimd::exp(-xsimd::abs(x)));
}

namespace ref {
inline float softplus(float x) {
  return std::fmax(x, 0.0f) + std::log1p(std::exp(-std::fabs(x)));
}
}  // namespace ref

// y[i] = op(x[i]) for i in [0, n), x and y unaligned. Whole registers go through op(Batch);
// the n % kLanes tail goes through one zero-padded register, so every element sees the
// same vector code.
template <class Op>
void transform(const float* x, float* y, std::size_t n, Op op) {
  std::size_t i = 0;
  for (; i + kLanes <= n; i += kLanes)
    op(Batch::load_unaligned(x + i)).store_unaligned(y + i);
  if (i < n) {
    alignas(kAlignBytes) float buf[kLanes] = {};
    for (std::size_t j = i; j < n; ++j)
      buf[j - i] = x[j];
    store(buf, op(load(buf)));
    for (std::size_t j = i; j < n; ++j)
      y[j] = buf[j - i];
  }
}

}  // namespace mas::simd
