#include "nn/bf16.hpp"

#include "simd/random.hpp"

#include <doctest/doctest.h>

#include <cmath>
#include <limits>
#include <vector>

using namespace mas;
using namespace mas::nn;

namespace {

void fill_signed(simd::MatView v, uint32_t purpose) {
  simd::fill_uniform(simd::Rng{77}, {purpose, 0}, {v.data, v.rows, v.ld, v.ld});
  for (std::size_t i = 0; i < v.rows * v.ld; ++i) v.data[i] = 2.0f * v.data[i] - 1.0f;
}

// Unit roundoff of a bf16 conversion (8 significant bits) and of an fp32 add.
constexpr double kBf16U = 1.0 / 256;
constexpr double kFp32U = 1.0 / (1 << 24);

}  // namespace

TEST_CASE("bf16 conversion rounds to the nearest of 8 significant bits, ties to even") {
  CHECK(to_bf16(1.0f) == 0x3f80);
  CHECK(from_bf16(to_bf16(-2.5f)) == -2.5f);
  // 1 + 2^-8 is halfway between 1 and 1 + 2^-7: ties go to the even mantissa, 1.
  CHECK(from_bf16(to_bf16(1.0f + 1.0f / 256)) == 1.0f);
  // 1 + 3 2^-8 is halfway between 1 + 2^-7 and 1 + 2^-6: ties go to 1 + 2^-6.
  CHECK(from_bf16(to_bf16(1.0f + 3.0f / 256)) == 1.0f + 1.0f / 64);
  CHECK(from_bf16(to_bf16(1.0f + 1.0f / 256 + 1.0f / 4096)) == 1.0f + 1.0f / 128);
  CHECK(std::isnan(from_bf16(to_bf16(std::numeric_limits<float>::quiet_NaN()))));
  CHECK(std::isinf(from_bf16(to_bf16(std::numeric_limits<float>::infinity()))));
  CHECK(std::isinf(from_bf16(to_bf16(std::numeric_limits<float>::max()))));  // rounds up
  simd::Arena arena;
  simd::MatView v = arena.alloc<float>(1, 4096);
  fill_signed(v, 9);
  for (std::size_t i = 0; i < v.cols; ++i) {
    const float x = v(0, i) * 1e3f;
    REQUIRE(std::fabs(from_bf16(to_bf16(x)) - x) <= kBf16U * std::fabs(x));
  }
}

TEST_CASE("packing puts the two terms of each pair side by side and pads with zeros") {
  simd::Arena arena;
  const std::size_t k = 5, n = 3;
  simd::MatView x = arena.alloc<float>(k, n);
  for (std::size_t p = 0; p < k; ++p)
    for (std::size_t j = 0; j < x.ld; ++j) x(p, j) = static_cast<float>(10 * p + j);
  std::vector<bf16> pairs(3 * pair_row_elems(n), 0xffff);
  pack_pairs(k, n, {x.data, x.ld, 1}, n, pairs.data(), pair_row_elems(n));
  const std::size_t ldo = pair_row_elems(n);
  CHECK(from_bf16(pairs[0 * ldo + 2 * 2 + 0]) == 2.0f);   // x(0, 2)
  CHECK(from_bf16(pairs[0 * ldo + 2 * 2 + 1]) == 12.0f);  // x(1, 2)
  CHECK(from_bf16(pairs[1 * ldo + 2 * 1 + 1]) == 31.0f);  // x(3, 1)
  CHECK(pairs[2 * ldo + 2 * 0 + 1] == 0);                 // row k = 5 of an odd k
  CHECK(pairs[0 * ldo + 2 * 3] == 0);                     // column 3 >= cols_valid
  std::vector<bf16> rows(2 * even(k), 0xffff);
  pack_rows(2, k, {x.data, 1, x.ld}, rows.data(), even(k));  // A = x^T
  CHECK(from_bf16(rows[1 * even(k) + 4]) == 41.0f);          // x(4, 1)
  CHECK(rows[0 * even(k) + 5] == 0);
}

TEST_CASE("the bf16 product equals the plain loops on the same operands across tails") {
  if (!bf16_available()) {
    MESSAGE("this build or CPU has no AVX512_BF16: the bf16 kernel is not exercised");
    CHECK(effective_precision(Precision::kBf16) == Precision::kFp32);
    return;
  }
  CHECK(effective_precision(Precision::kBf16) == Precision::kBf16);
  for (std::size_t m : {1u, 5u, 6u, 7u, 17u, 64u}) {
    for (std::size_t n : {0u, 1u, 15u, 16u, 17u, 256u, 1000u}) {
      for (std::size_t k : {1u, 2u, 3u, 23u, 256u}) {
        for (Act act : {Act::kIdentity, Act::kRelu, Act::kTanh}) {
          CAPTURE(m);
          CAPTURE(n);
          CAPTURE(k);
          CAPTURE(static_cast<int>(act));
          simd::Arena arena;
          simd::MatView a = arena.alloc<float>(m, k), x = arena.alloc<float>(k, n),
                        b = arena.alloc<float>(1, m), y = arena.alloc<float>(m, n),
                        y_ref = arena.alloc<float>(m, n), y_exact = arena.alloc<float>(m, n);
          fill_signed(a, 1);
          fill_signed(x, 2);
          fill_signed(b, 3);
          std::vector<bf16> ap(m * even(k)), xp(even(k) / 2 * pair_row_elems(n) + 1);
          pack_rows(m, k, {a.data, a.ld, 1}, ap.data(), even(k));
          simd::Arena packed;
          auto xv = packed.alloc<bf16>(even(k) / 2, pair_row_elems(n));
          pack_pairs(k, n, {x.data, x.ld, 1}, n, xv.data, xv.ld);
          gemm_bf16(m, n, k, {ap.data(), even(k), 2}, xv.data, xv.ld, b.data, act, y.data, y.ld);
          ref::gemm_bf16(m, n, k, {ap.data(), even(k), 2}, xv.data, xv.ld, b.data, act, y_ref.data,
                         y_ref.ld);
          ref::gemm_bias_act(m, n, k, {a.data, a.ld, 1}, x.data, x.ld, b.data, act,
                             y_exact.data, y_exact.ld);
          for (std::size_t i = 0; i < m; ++i)
            for (std::size_t j = 0; j < n; ++j) {
              double abs_sum = std::fabs(b(0, i));
              for (std::size_t p = 0; p < k; ++p) abs_sum += std::fabs(a(i, p) * x(p, j));
              // Same operands: only the fp32 summation differs (k + 1 adds, the bias
              // included). Activations are 1-Lipschitz, so the bounds hold after them.
              REQUIRE(std::fabs(y(i, j) - y_ref(i, j)) <=
                      (k + 2) * kFp32U * abs_sum + 1e-30);
              // Against the exact fp32-operand product: the bound of nn/bf16.hpp.
              const double bound = (2 * kBf16U + kBf16U * kBf16U + (k + 2) * kFp32U) * abs_sum;
              REQUIRE(std::fabs(y(i, j) - y_exact(i, j)) <= bound + 1e-30);
            }
        }
      }
    }
  }
}

TEST_CASE("the bf16 product reads A as pairs of A^T's rows and accumulates into Y") {
  if (!bf16_available()) return;
  const std::size_t m = 7, n = 33, k = 37;
  simd::Arena arena;
  simd::MatView a = arena.alloc<float>(m, k), x = arena.alloc<float>(k, n),
                y = arena.alloc<float>(m, n), y_ref = arena.alloc<float>(m, n);
  fill_signed(a, 4);
  fill_signed(x, 5);
  fill_signed(y, 6);
  std::copy(y.data, y.data + m * y.ld, y_ref.data);
  // A^T (k x m) packed as pairs of its rows: the layout of W^T in the backward pass.
  auto ap = arena.alloc<bf16>(even(k) / 2, pair_row_elems(m));
  pack_pairs(k, m, {a.data, 1, a.ld}, m, ap.data, ap.ld);
  auto xv = arena.alloc<bf16>(even(k) / 2, pair_row_elems(n));
  pack_pairs(k, n, {x.data, x.ld, 1}, n, xv.data, xv.ld);
  gemm_bf16(m, n, k, {ap.data, 2, ap.ld}, xv.data, xv.ld, nullptr, Act::kIdentity, y.data, y.ld,
            true);
  ref::gemm_bf16(m, n, k, {ap.data, 2, ap.ld}, xv.data, xv.ld, nullptr, Act::kIdentity,
                 y_ref.data, y_ref.ld, true);
  for (std::size_t i = 0; i < m; ++i)
    for (std::size_t j = 0; j < n; ++j) {
      double abs_sum = std::fabs(y_ref(i, j));
      for (std::size_t p = 0; p < k; ++p) abs_sum += std::fabs(a(i, p) * x(p, j));
      CHECK(std::fabs(y(i, j) - y_ref(i, j)) <= (k + 2) * kFp32U * abs_sum);
    }
}
