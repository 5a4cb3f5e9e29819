#include "nn/alpha.hpp"

#include <doctest/doctest.h>

#include <cmath>

using namespace mas;
using namespace mas::nn;

TEST_CASE("the alpha feature is alpha or log(alpha + eps), one per sample") {
  simd::Arena arena;
  simd::MatView alpha = arena.alloc<float>(1, 17), row = arena.alloc<float>(1, 17);
  for (std::size_t i = 0; i < 17; ++i)
    alpha(0, i) = 0.125f * float(i);
  AlphaConditioning log_cond;
  log_cond.write(alpha.data, row.data, 17);
  for (std::size_t i = 0; i < 17; ++i) {
    CHECK(row(0, i) == doctest::Approx(std::log(0.125 * double(i) + 0.01)).epsilon(1e-6));
    CHECK(row(0, i) == doctest::Approx(log_cond.feature(alpha(0, i))).epsilon(1e-6));
  }
  CHECK(std::isfinite(row(0, 0)));
  const AlphaConditioning linear{AlphaInput::kLinear};
  linear.write(alpha.data, row.data, 17);
  for (std::size_t i = 0; i < 17; ++i)
    CHECK(row(0, i) == alpha(0, i));
  CHECK(linear.features() == 1);
  CHECK(AlphaConditioning{AlphaInput::kNone}.features() == 0);
}
