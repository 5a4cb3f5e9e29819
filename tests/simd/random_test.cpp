#include "simd/random.hpp"

#include <doctest/doctest.h>

#include <cmath>
#include <stdexcept>
#include <vector>

using namespace mas::simd;

namespace {

constexpr Rng kRng{0x5EEDF00Dull};
constexpr DrawSite kSite{7, 42};

struct Moments {
  double mean, var;
};
Moments moments(const MatView& v) {
  double sum = 0, sum2 = 0;
  const double n = static_cast<double>(v.rows * v.cols);
  for (std::size_t r = 0; r < v.rows; ++r)
    for (std::size_t i = 0; i < v.cols; ++i)
      sum += v(r, i);
  const double mean = sum / n;
  for (std::size_t r = 0; r < v.rows; ++r)
    for (std::size_t i = 0; i < v.cols; ++i)
      sum2 += (v(r, i) - mean) * (v(r, i) - mean);
  return {mean, sum2 / (n - 1)};
}

// Sample mean and variance within 5 standard errors of the distribution's, given its
// variance and its excess kurtosis.
void check_moments(const MatView& v, double mean, double var, double excess_kurtosis) {
  const double n = static_cast<double>(v.rows * v.cols);
  const Moments m = moments(v);
  CHECK(std::fabs(m.mean - mean) < 5.0 * std::sqrt(var / n));
  CHECK(std::fabs(m.var - var) < 5.0 * var * std::sqrt((2.0 + excess_kurtosis) / n));
}

}  // namespace

TEST_CASE("vector uniforms are bitwise the scalar reference across SIMD tails") {
  Arena arena;
  for (std::size_t rows : {1u, 3u, 4u, 5u, 9u}) {
    for (std::size_t n : {0u, 1u, 15u, 16u, 17u, 1000u}) {
      CAPTURE(rows);
      CAPTURE(n);
      MatView u = arena.alloc<float>(rows, n);
      fill_uniform(kRng, kSite, u, 100);
      for (std::size_t r = 0; r < rows; ++r)
        for (std::size_t i = 0; i < n; ++i) {
          REQUIRE(u(r, i) == ref::uniform(kRng, kSite, static_cast<uint32_t>(100 + i),
                                          static_cast<uint32_t>(r)));
          REQUIRE(u(r, i) >= 0.0f);
          REQUIRE(u(r, i) < 1.0f);
        }
    }
  }
}

TEST_CASE("vector normals and gammas match the scalar reference to float rounding") {
  Arena arena;
  for (std::size_t n : {1u, 15u, 16u, 17u, 1000u}) {
    CAPTURE(n);
    MatView z = arena.alloc<float>(6, n);
    fill_normal(kRng, kSite, z);
    for (std::size_t r = 0; r < z.rows; ++r)
      for (std::size_t i = 0; i < n; ++i)
        REQUIRE(z(r, i) == doctest::Approx(ref::normal(kRng, kSite, static_cast<uint32_t>(i),
                                                       static_cast<uint32_t>(r)))
                               .epsilon(1e-5)
                               .scale(1.0));
    for (float shape : {0.3f, 1.0f, 2.5f}) {
      CAPTURE(shape);
      MatView g = arena.alloc<float>(2, n);
      fill_gamma(kRng, kSite, shape, 0.5f, g);
      for (std::size_t r = 0; r < g.rows; ++r)
        for (std::size_t i = 0; i < n; ++i)
          REQUIRE(g(r, i) ==
                  doctest::Approx(ref::gamma(kRng, kSite, shape, 0.5f, static_cast<uint32_t>(i),
                                             static_cast<uint32_t>(r)))
                      .epsilon(1e-4));
    }
  }
}

TEST_CASE("one million uniforms and normals have the right mean and variance") {
  Arena arena;
  MatView u = arena.alloc<float>(4, 250000);
  fill_uniform(kRng, kSite, u);
  check_moments(u, 0.5, 1.0 / 12.0, -1.2);
  MatView z = arena.alloc<float>(4, 250000);
  fill_normal(kRng, kSite, z);
  check_moments(z, 0.0, 1.0, 0.0);
}

TEST_CASE("one million gammas have mean k theta and variance k theta^2, for k above and below 1") {
  Arena arena;
  for (auto [k, theta] : {std::pair{1.0f, 0.17f},
                          {1.0f, 0.67f},
                          {2.5f, 2.0f},
                          {0.3f, 1.0f},
                          {0.05f, 3.0f},
                          {9.0f, 0.1f}}) {
    CAPTURE(k);
    CAPTURE(theta);
    MatView g = arena.alloc<float>(2, 500000);
    fill_gamma(kRng, kSite, k, theta, g);
    const double mean = double{k} * theta, var = double{k} * theta * theta;
    check_moments(g, mean, var, 6.0 / k);
    for (std::size_t i = 0; i < g.cols; ++i)
      REQUIRE(g(0, i) >= 0.0f);
  }
}

TEST_CASE("draws depend only on their coordinates, never on how lanes are chunked") {
  Arena arena;
  const std::size_t n = 1000;
  MatView whole = arena.alloc<float>(5, n);
  MatView pieces = arena.alloc<float>(5, n);
  using Filler = void (*)(const Rng&, DrawSite, MatView, uint32_t);
  for (Filler fill : {Filler{&fill_uniform}, Filler{&fill_normal},
                      Filler{[](const Rng&rng, DrawSite site, MatView out, uint32_t first) {
                        fill_gamma(rng, site, 0.7f, 1.3f, out, first);
                      }}}) {
    fill(kRng, kSite, whole, 0);
    for (auto [b, e] : {std::pair<std::size_t, std::size_t>{0, 16}, {16, 48}, {48, 512}, {512, n}})
      fill(kRng, kSite, pieces.cols_range(b, e), static_cast<uint32_t>(b));
    for (std::size_t r = 0; r < whole.rows; ++r)
      for (std::size_t i = 0; i < n; ++i)
        REQUIRE(whole(r, i) == pieces(r, i));
    MatView again = arena.alloc<float>(5, n);
    fill(kRng, kSite, again, 0);
    CHECK(std::equal(whole.data, whole.data + 5 * whole.ld, again.data));
  }
}

TEST_CASE("another seed, purpose or index gives other draws") {
  const float base = ref::uniform(kRng, kSite, 3, 0);
  CHECK(ref::uniform(Rng{kRng.seed + 1}, kSite, 3, 0) != base);
  CHECK(ref::uniform(Rng{kRng.seed + (1ull << 32)}, kSite, 3, 0) != base);
  CHECK(ref::uniform(kRng, {kSite.purpose + 1, kSite.index}, 3, 0) != base);
  CHECK(ref::uniform(kRng, {kSite.purpose, kSite.index + 1}, 3, 0) != base);
  CHECK(ref::uniform(kRng, kSite, 4, 0) != base);
  CHECK(ref::uniform(kRng, kSite, 3, 1) != base);
}

TEST_CASE("gamma rejects a non-positive shape or scale and names it") {
  Arena arena;
  MatView g = arena.alloc<float>(1, 16);
  CHECK_THROWS_WITH_AS(fill_gamma(kRng, kSite, 0.0f, 1.0f, g), doctest::Contains("shape"),
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(fill_gamma(kRng, kSite, 1.0f, -2.0f, g), doctest::Contains("-2.0"),
                       std::invalid_argument);
  CHECK_THROWS_AS(ref::gamma(kRng, kSite, NAN, 1.0f, 0, 0), std::invalid_argument);
}
