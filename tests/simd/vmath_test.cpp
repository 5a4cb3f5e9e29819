#include "simd/vmath.hpp"

#include <doctest/doctest.h>

#include <cmath>
#include <functional>
#include <string>
#include <vector>

using namespace mas::simd;

namespace {

// Largest error of f_simd against f_exact (double precision libm) over [lo, hi], measured
// as |error| / max(|exact|, floor): relative where values are large, absolute near zero.
template <class F>
double max_error(F f_simd, double (*f_exact)(double), double lo, double hi, double floor,
                 std::size_t n = 200001) {
  std::vector<float> x(n), y(n);
  for (std::size_t i = 0; i < n; ++i)
    x[i] = static_cast<float>(lo + (hi - lo) * static_cast<double>(i) / static_cast<double>(n - 1));
  transform(x.data(), y.data(), n, f_simd);
  double worst = 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    const double exact = f_exact(static_cast<double>(x[i]));
    worst = std::max(worst, std::fabs(y[i] - exact) / std::max(std::fabs(exact), floor));
  }
  return worst;
}

double softplus_exact(double x) {
  return x > 0 ? x + std::log1p(std::exp(-x)) : std::log1p(std::exp(x));
}

}  // namespace

TEST_CASE("vector exp, log, log1p, tanh, sin, cos and softplus stay within 1e-6 of libm") {
  const double kTol = 1e-6;  // a few float ulps; xsimd's own error is about 1e-7
  CHECK(max_error([](Batch x) { return xsimd::exp(x); }, std::exp, -80.0, 80.0, 1e-30) < kTol);
  CHECK(max_error([](Batch x) { return xsimd::log(x); }, std::log, 1e-30, 1e30, 1e-6) < kTol);
  CHECK(max_error([](Batch x) { return xsimd::log(x); }, std::log, 0.5, 2.0, 1e-6) < kTol);
  CHECK(max_error([](Batch x) { return xsimd::log1p(x); }, std::log1p, -0.999, 100.0, 1e-6) < kTol);
  CHECK(max_error([](Batch x) { return xsimd::tanh(x); }, std::tanh, -20.0, 20.0, 1e-6) < kTol);
  CHECK(max_error([](Batch x) { return xsimd::sin(x); }, std::sin, -3.2, 3.2, 1e-6) < kTol);
  CHECK(max_error([](Batch x) { return xsimd::cos(x); }, std::cos, -3.2, 3.2, 1e-6) < kTol);
  CHECK(max_error([](Batch x) { return softplus(x); }, softplus_exact, -80.0, 80.0, 1e-30) < kTol);
}

TEST_CASE("softplus neither overflows nor loses its tail at large |x|") {
  float x[4] = {-100.0f, 0.0f, 50.0f, 1000.0f};
  float y[4];
  transform(x, y, 4, [](Batch v) { return softplus(v); });
  CHECK(y[0] == doctest::Approx(std::exp(-100.0)).epsilon(1e-5));
  CHECK(y[1] == doctest::Approx(std::log(2.0)).epsilon(1e-6));
  CHECK(y[2] == 50.0f);
  CHECK(y[3] == 1000.0f);
  CHECK(ref::softplus(1000.0f) == 1000.0f);
}

TEST_CASE("transform covers every element across SIMD tails and touches nothing beyond") {
  for (std::size_t n : {0u, 1u, 15u, 16u, 17u, 33u, 1000u}) {
    CAPTURE(n);
    std::vector<float> x(n + 1), y(n + 1, -1.0f);
    for (std::size_t i = 0; i < n; ++i)
      x[i] = static_cast<float>(i);
    transform(x.data(), y.data(), n, [](Batch v) { return v * Batch(2.0f) + Batch(1.0f); });
    for (std::size_t i = 0; i < n; ++i)
      CHECK(y[i] == 2.0f * static_cast<float>(i) + 1.0f);
    CHECK(y[n] == -1.0f);
  }
}
