#pragma once
// Alpha conditioning: MAS feeds every network the entropy coefficient alpha of each sample
// as one extra input feature, so one network represents the whole family pi(. | s; alpha).
//
//   kNone    no feature (SACV0 / SACV1: the networks are not conditioned)
//   kLinear  feature = alpha
//   kLog     feature = log(alpha + eps)   (default; eps = 0.01 keeps alpha = 0 finite and
//            spreads the small alphas, where policies change fastest, over a wider range)
//
// The feature is the last input row of the actor ([obs; feature]) and of the critics
// ([obs; action; feature]).

#include "simd/layout.hpp"

#include <cmath>
#include <cstddef>

namespace mas::nn {

enum class AlphaInput { kNone, kLinear, kLog };

struct AlphaConditioning {
  AlphaInput input = AlphaInput::kLog;
  float eps = 0.01f;

  std::size_t features() const { return input == AlphaInput::kNone ? 0 : 1; }

  float feature(float alpha) const {
    return input == AlphaInput::kLog ? std::log(alpha + eps) : alpha;
  }

  // row[i] = feature(alpha[i]) for i in [0, n); both aligned, padded to whole registers.
  void write(const float* alpha, float* row, std::size_t n) const {
    for (std::size_t i = 0; i < n; i += simd::kLanes) {
      const simd::Batch a = simd::load(alpha + i);
      simd::store(row + i, input == AlphaInput::kLog ? xsimd::log(a + simd::Batch(eps)) : a);
    }
  }
};

}  // namespace mas::nn
