#include "nn/bf16.hpp"
#include "nn/bf16_narrow.hpp"
#include "nn/bf16_thin.hpp"

#include "simd/random.hpp"

#include "tests/support/numerics.hpp"

#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <initializer_list>
#include <limits>
#include <vector>

using namespace mas;
using namespace mas::nn;

namespace {

// The units this CPU has: AVX512_BF16, and AMX where present.
std::vector<Bf16Unit> units() {
  std::vector<Bf16Unit> u = {Bf16Unit::kAvx512};
  if (amx_available()) u.push_back(Bf16Unit::kAmx);
  return u;
}

// A (m x k), X (k x n) and a bias (1 x m) of signed values from `seed`, with A and X packed
// as gemm_bf16 takes them.
struct PackedOperands {
  PackedOperands(simd::Arena& arena, std::size_t m, std::size_t n, std::size_t k, uint64_t seed)
      : a(arena.alloc<float>(m, k)),
        x(arena.alloc<float>(k, n)),
        b(arena.alloc<float>(1, m)),
        ap(arena.alloc<bf16>(m, packed_k(k))),
        xv(arena.alloc<bf16>(packed_k(k) / 2, pair_row_elems(n))) {
    test::fill_signed(a, seed, 1);
    test::fill_signed(x, seed, 2);
    test::fill_signed(b, seed, 3);
    pack_rows(m, k, {a.data, a.ld, 1}, ap.data, ap.ld);
    pack_pairs(k, n, {x.data, x.ld, 1}, n, xv.data, xv.ld);
  }
  simd::MatView a, x, b;
  simd::View2D<bf16> ap, xv;
};

// f(m, n, act) for every m of ms, n of ns and activation, each named in a failure's message.
template <class F>
void for_each_shape(std::initializer_list<std::size_t> ms, std::initializer_list<std::size_t> ns,
                    F&& f) {
  for (std::size_t m : ms)
    for (std::size_t n : ns)
      for (Act act : {Act::kIdentity, Act::kRelu, Act::kTanh}) {
        CAPTURE(m);
        CAPTURE(n);
        CAPTURE(static_cast<int>(act));
        f(m, n, act);
      }
}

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
  test::fill_signed(v, 77, 9);
  for (std::size_t i = 0; i < v.cols; ++i) {
    const float x = v(0, i) * 1e3f;
    REQUIRE(std::fabs(from_bf16(to_bf16(x)) - x) <= test::kBf16U * std::fabs(x));
  }
}

TEST_CASE("packing puts the two terms of each pair side by side and pads with zeros") {
  simd::Arena arena;
  const std::size_t k = 5, n = 3;
  simd::MatView x = arena.alloc<float>(k, n);
  for (std::size_t p = 0; p < k; ++p)
    for (std::size_t j = 0; j < x.ld; ++j)
      x(p, j) = static_cast<float>(10 * p + j);
  const std::size_t ldo = pair_row_elems(n);
  std::vector<bf16> pairs(packed_k(k) / 2 * ldo, 0xffff);
  ref::pack_pairs(k, n, {x.data, x.ld, 1}, n, pairs.data(), ldo);
  CHECK(from_bf16(pairs[0 * ldo + 2 * 2 + 0]) == 2.0f);   // x(0, 2)
  CHECK(from_bf16(pairs[0 * ldo + 2 * 2 + 1]) == 12.0f);  // x(1, 2)
  CHECK(from_bf16(pairs[1 * ldo + 2 * 1 + 1]) == 31.0f);  // x(3, 1)
  CHECK(pairs[2 * ldo + 2 * 0 + 1] == 0);                 // row k = 5 of an odd k
  CHECK(pairs[0 * ldo + 2 * 3] == 0);                     // column 3 >= cols_valid
  CHECK(pairs[15 * ldo + 2 * 0] == 0);                    // rows up to packed_k(k) = 32
  std::vector<bf16> rows(2 * packed_k(k), 0xffff);
  ref::pack_rows(2, k, {x.data, 1, x.ld}, rows.data(), packed_k(k));  // A = x^T
  CHECK(from_bf16(rows[1 * packed_k(k) + 4]) == 41.0f);               // x(4, 1)
  CHECK(rows[0 * packed_k(k) + 5] == 0);
  CHECK(rows[1 * packed_k(k) + 31] == 0);
}

TEST_CASE("the vector packings equal the element-by-element ones, strided and across tails") {
  for (std::size_t rows : {1u, 2u, 15u, 16u, 17u, 31u, 33u, 64u, 100u}) {
    for (std::size_t cols : {1u, 15u, 16u, 17u, 130u}) {
      CAPTURE(rows);
      CAPTURE(cols);
      simd::Arena arena;
      simd::MatView x = arena.alloc<float>(rows, cols), xt = arena.alloc<float>(cols, rows);
      test::fill_signed(x, 77, 11);
      for (std::size_t r = 0; r < rows; ++r)
        for (std::size_t c = 0; c < cols; ++c)
          xt(c, r) = x(r, c);
      for (const StridedMatrix src :
           {StridedMatrix{x.data, x.ld, 1}, StridedMatrix{xt.data, 1, xt.ld}}) {
        const std::size_t ldr = packed_k(cols) + 32;
        std::vector<bf16> fast(rows * ldr, 1), slow(rows * ldr, 1);
        pack_rows(rows, cols, src, fast.data(), ldr);
        ref::pack_rows(rows, cols, src, slow.data(), ldr);
        CHECK(fast == slow);
        // Pairs of rows of x (k = rows, n = cols), valid columns cut short by one.
        const std::size_t ldp = pair_row_elems(cols);
        std::vector<bf16> fast_p(packed_k(rows) / 2 * ldp, 1), slow_p(fast_p.size(), 1);
        pack_pairs(rows, cols, src, cols - 1, fast_p.data(), ldp);
        ref::pack_pairs(rows, cols, src, cols - 1, slow_p.data(), ldp);
        CHECK(fast_p == slow_p);
      }
    }
  }
}

TEST_CASE("converting a range writes its n values as to_bf16 does, and nothing after them") {
  for (std::size_t n : {0u, 1u, 15u, 16u, 17u, 31u, 32u, 33u, 64u, 1000u}) {
    CAPTURE(n);
    simd::Arena arena;
    simd::MatView x = arena.alloc<float>(1, n + 1);
    test::fill_signed(x, 13, 1);
    std::vector<bf16> fast(n + 40, 7), slow(n + 40, 7);
    convert_to_bf16(n, x.data, fast.data());
    ref::convert_to_bf16(n, x.data, slow.data());
    CHECK(fast == slow);
    CHECK(std::all_of(fast.begin() + static_cast<std::ptrdiff_t>(n), fast.end(),
                      [](bf16 v) { return v == 7; }));
  }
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
      for (std::size_t k : {1u, 2u, 3u, 23u, 33u, 256u}) {
        for (Act act : {Act::kIdentity, Act::kRelu, Act::kTanh}) {
          CAPTURE(m);
          CAPTURE(n);
          CAPTURE(k);
          CAPTURE(static_cast<int>(act));
          simd::Arena arena;
          const PackedOperands ops(arena, m, n, k, 77);
          const auto &a = ops.a, &x = ops.x, &b = ops.b;
          const auto &ap = ops.ap, &xv = ops.xv;
          simd::MatView y = arena.alloc<float>(m, n), y_ref = arena.alloc<float>(m, n),
                        y_exact = arena.alloc<float>(m, n);
          ref::gemm_bf16(m, n, k, ap.data, ap.ld, xv.data, xv.ld, b.data, act, y_ref.data,
                         y_ref.ld);
          ref::gemm_bias_act(m, n, k, {a.data, a.ld, 1}, x.data, x.ld, b.data, act, y_exact.data,
                             y_exact.ld);
          for (Bf16Unit unit : units()) {
            CAPTURE(unit_name(unit));
            gemm_bf16(m, n, k, ap.data, ap.ld, xv.data, xv.ld, b.data, act, y.data, y.ld,
                      Store::kAssign, unit);
            for (std::size_t i = 0; i < m; ++i)
              for (std::size_t j = 0; j < n; ++j) {
                double abs_sum = std::fabs(b(0, i));
                for (std::size_t p = 0; p < k; ++p)
                  abs_sum += std::fabs(a(i, p) * x(p, j));
                // Same operands: only the fp32 summation differs (k + 1 adds, the bias
                // included). Activations are 1-Lipschitz, so the bounds hold after them.
                REQUIRE(std::fabs(y(i, j) - y_ref(i, j)) <=
                        (k + 2) * test::kFp32U * abs_sum + 1e-30);
                // Against the exact fp32-operand product: the bound of nn/bf16.hpp.
                const double bound =
                    (2 * test::kBf16U + test::kBf16U * test::kBf16U + (k + 2) * test::kFp32U) *
                    abs_sum;
                REQUIRE(std::fabs(y(i, j) - y_exact(i, j)) <= bound + 1e-30);
              }
          }
        }
      }
    }
  }
}

TEST_CASE(
    "a product of up to 8 terms equals the blocks' product with a ninth term 0, bit for bit") {
  // k <= 8 takes thin_gemm_bf16 (nn/bf16_thin.hpp), which holds X's pairs in registers, k = 9
  // the 6 x 4 blocks; a ninth term of 0 x 0 adds +0 to each sum, so every Y and pair must be
  // the same, padding lanes included. The thin kernel is checked called directly and through
  // gemm_bf16, with and without bias and pairs, assigning and accumulating.
  if (!bf16_available()) return;
  static_assert(kThinForwardPairs == 4, "k = 9 must be past the thin kernel's reach");
  constexpr std::size_t kBlocksK = 9;
  enum class Entry { kGemm, kThin };
  for_each_shape(
      {1u, 2u, 5u, 6u, 7u, 17u, 128u}, {1u, 15u, 16u, 17u, 64u, 65u, 300u},
      [&](std::size_t m, std::size_t n, Act act) {
        for (std::size_t k = 1; k < kBlocksK; ++k) {
          CAPTURE(k);
          simd::Arena arena;
          const PackedOperands ops(arena, m, n, k, 80 + k);
          simd::MatView a9 = arena.alloc<float>(m, kBlocksK), x9 = arena.alloc<float>(kBlocksK, n);
          for (std::size_t i = 0; i < m; ++i)
            std::copy(ops.a.row(i), ops.a.row(i) + k, a9.row(i));
          for (std::size_t p = 0; p < k; ++p)
            std::copy(ops.x.row(p), ops.x.row(p) + n, x9.row(p));
          auto ap9 = arena.alloc<bf16>(m, packed_k(kBlocksK));
          auto xv9 = arena.alloc<bf16>(packed_k(kBlocksK) / 2, pair_row_elems(n));
          pack_rows(m, kBlocksK, {a9.data, a9.ld, 1}, ap9.data, ap9.ld);
          pack_pairs(kBlocksK, n, {x9.data, x9.ld, 1}, n, xv9.data, xv9.ld);
          const std::size_t pair_rows = (m + 1) / 2;
          simd::MatView y = arena.alloc<float>(m, n), y9 = arena.alloc<float>(m, n);
          auto pairs = arena.alloc<bf16>(pair_rows, pair_row_elems(n));
          auto pairs9 = arena.alloc<bf16>(pair_rows, pair_row_elems(n));
          // Y's padded(n) columns and the pairs' whole rows, bit for bit.
          auto differ = [&] {
            std::size_t d = 0;
            for (std::size_t i = 0; i < m; ++i)
              for (std::size_t j = 0; j < simd::padded(n); ++j)
                d += y.data[i * y.ld + j] != y9.data[i * y9.ld + j];
            for (std::size_t q = 0; q < pair_rows; ++q)
              for (std::size_t e = 0; e < pair_row_elems(n); ++e)
                d += pairs(q, e) != pairs9(q, e);
            return d;
          };
          const float* const biases[] = {ops.b.data, nullptr};
          for (Bf16Unit unit : units())
            for (Entry entry : {Entry::kGemm, Entry::kThin})
              for (const float* bias : biases) {
                // The thin kernel runs on the AVX512_BF16 unit; AMX tiles sum otherwise.
                if (entry == Entry::kThin && unit == Bf16Unit::kAmx) continue;
                CAPTURE(unit_name(unit));
                CAPTURE(entry == Entry::kThin);
                CAPTURE(bias != nullptr);
                // Without a bias, also without pairs: both stay as they are.
                const PairsOut out{bias ? pairs.data : nullptr, pairs.ld};
                const PairsOut out9{bias ? pairs9.data : nullptr, pairs9.ld};
                auto product = [&](Store store, const float* b) {
                  const bool assign = store == Store::kAssign, accumulate = !assign;
                  if (entry == Entry::kThin)
                    thin_gemm_bf16(m, n, k, ops.ap.data, ops.ap.ld, ops.xv.data, ops.xv.ld, b, act,
                                   y.data, y.ld, accumulate, assign ? out : PairsOut{});
                  else
                    gemm_bf16(m, n, k, ops.ap.data, ops.ap.ld, ops.xv.data, ops.xv.ld, b, act,
                              y.data, y.ld, store, unit, assign ? out : PairsOut{});
                  gemm_bf16(m, n, kBlocksK, ap9.data, ap9.ld, xv9.data, xv9.ld, b, act, y9.data,
                            y9.ld, store, unit, assign ? out9 : PairsOut{});
                };
                product(Store::kAssign, bias);
                CHECK(differ() == 0);
                // Y += A X from the same Y.
                if (act != Act::kIdentity || bias) continue;
                product(Store::kAccumulate, nullptr);
                CHECK(differ() == 0);
              }
        }
      });
}

TEST_CASE("a product of one register of columns equals the blocks' product, bit for bit") {
  // n <= 16 takes narrow_gemm_bf16 (nn/bf16_narrow.hpp), 16 rows a block; the same product with
  // a 17th column (n = 17) takes the 6 x 4 blocks. Each Y element and pair sums the same steps
  // in the same order, so the first 16 columns (padding lanes included, zeros in X) and their
  // pairs must be the same. The narrow kernel is checked called directly and through
  // gemm_bf16, with and without bias and pairs, assigning and accumulating.
  if (!bf16_available()) return;
  constexpr std::size_t kWide = simd::kLanes + 1;
  enum class Entry { kGemm, kNarrow };
  for_each_shape(
      {1u, 2u, 5u, 15u, 16u, 17u, 33u, 128u}, {1u, 12u, 14u, 15u, 16u},
      [&](std::size_t m, std::size_t n, Act act) {
        for (std::size_t k : {9u, 14u, 37u, 256u}) {
          CAPTURE(k);
          simd::Arena arena;
          const PackedOperands ops(arena, m, n, k, 90 + k);
          simd::MatView x_wide = arena.alloc<float>(k, kWide);
          test::fill_signed(x_wide, 91 + k, 1);
          for (std::size_t p = 0; p < k; ++p) {
            std::copy(ops.x.row(p), ops.x.row(p) + n, x_wide.row(p));
            std::fill(x_wide.row(p) + n, x_wide.row(p) + simd::kLanes, 0.0f);
          }
          auto xv_wide = arena.alloc<bf16>(packed_k(k) / 2, pair_row_elems(kWide));
          pack_pairs(k, kWide, {x_wide.data, x_wide.ld, 1}, kWide, xv_wide.data, xv_wide.ld);
          const std::size_t pair_rows = (m + 1) / 2;
          simd::MatView y = arena.alloc<float>(m, n), y_wide = arena.alloc<float>(m, kWide);
          auto pairs = arena.alloc<bf16>(pair_rows, pair_row_elems(n));
          auto pairs_wide = arena.alloc<bf16>(pair_rows, pair_row_elems(kWide));
          // Y's 16 columns and the pairs' first 32 bf16 a row, bit for bit.
          auto differ = [&] {
            std::size_t d = 0;
            for (std::size_t i = 0; i < m; ++i)
              for (std::size_t j = 0; j < simd::kLanes; ++j)
                d += y(i, j) != y_wide(i, j);
            for (std::size_t q = 0; q < pair_rows; ++q)
              for (std::size_t e = 0; e < pair_row_elems(n); ++e)
                d += pairs(q, e) != pairs_wide(q, e);
            return d;
          };
          const float* const biases[] = {ops.b.data, nullptr};
          for (Bf16Unit unit : units())
            for (Entry entry : {Entry::kGemm, Entry::kNarrow})
              for (const float* bias : biases) {
                // The narrow kernel runs on the AVX512_BF16 unit; AMX tiles sum otherwise.
                if (entry == Entry::kNarrow && unit == Bf16Unit::kAmx) continue;
                CAPTURE(unit_name(unit));
                CAPTURE(entry == Entry::kNarrow);
                CAPTURE(bias != nullptr);
                // Without a bias, also without pairs: both stay as they are.
                const PairsOut out{bias ? pairs.data : nullptr, pairs.ld};
                const PairsOut out_wide{bias ? pairs_wide.data : nullptr, pairs_wide.ld};
                auto product = [&](Store store, const float* b) {
                  const bool assign = store == Store::kAssign, accumulate = !assign;
                  if (entry == Entry::kNarrow)
                    narrow_gemm_bf16(m, n, k, ops.ap.data, ops.ap.ld, ops.xv.data, ops.xv.ld, b,
                                     act, y.data, y.ld, accumulate, assign ? out : PairsOut{});
                  else
                    gemm_bf16(m, n, k, ops.ap.data, ops.ap.ld, ops.xv.data, ops.xv.ld, b, act,
                              y.data, y.ld, store, unit, assign ? out : PairsOut{});
                  gemm_bf16(m, kWide, k, ops.ap.data, ops.ap.ld, xv_wide.data, xv_wide.ld, b, act,
                            y_wide.data, y_wide.ld, store, unit, assign ? out_wide : PairsOut{});
                };
                product(Store::kAssign, bias);
                CHECK(differ() == 0);
                // Y += A X from the same Y.
                if (act != Act::kIdentity || bias) continue;
                product(Store::kAccumulate, nullptr);
                CHECK(differ() == 0);
              }
        }
      });
}

TEST_CASE("the bf16 product reads A packed from A^T and accumulates into Y") {
  if (!bf16_available()) return;
  for (std::size_t m : {7u, 37u, 48u}) {
    CAPTURE(m);
    const std::size_t n = 33, k = 37;
    simd::Arena arena;
    simd::MatView at = arena.alloc<float>(k, m);  // A = at^T: A(i, p) = at[p * ld + i]
    simd::MatView x = arena.alloc<float>(k, n), y0 = arena.alloc<float>(m, n),
                  y = arena.alloc<float>(m, n), y_ref = arena.alloc<float>(m, n);
    test::fill_signed(at, 77, 4);
    test::fill_signed(x, 77, 5);
    test::fill_signed(y0, 77, 6);
    // A from the strided view of its transpose's storage, as W^T in the backward pass.
    auto ap = arena.alloc<bf16>(m, packed_k(k));
    pack_rows(m, k, {at.data, 1, at.ld}, ap.data, ap.ld);
    auto xv = arena.alloc<bf16>(packed_k(k) / 2, pair_row_elems(n));
    pack_pairs(k, n, {x.data, x.ld, 1}, n, xv.data, xv.ld);
    std::copy(y0.data, y0.data + m * y0.ld, y_ref.data);
    ref::gemm_bf16(m, n, k, ap.data, ap.ld, xv.data, xv.ld, nullptr, Act::kIdentity, y_ref.data,
                   y_ref.ld, Store::kAccumulate);
    for (Bf16Unit unit : units()) {
      CAPTURE(unit_name(unit));
      std::copy(y0.data, y0.data + m * y0.ld, y.data);
      gemm_bf16(m, n, k, ap.data, ap.ld, xv.data, xv.ld, nullptr, Act::kIdentity, y.data, y.ld,
                Store::kAccumulate, unit);
      for (std::size_t i = 0; i < m; ++i)
        for (std::size_t j = 0; j < n; ++j) {
          double abs_sum = std::fabs(y0(i, j));
          for (std::size_t p = 0; p < k; ++p)
            abs_sum += std::fabs(at(p, i) * x(p, j));
          CHECK(std::fabs(y(i, j) - y_ref(i, j)) <= (k + 2) * test::kFp32U * abs_sum);
        }
    }
  }
}

TEST_CASE("the bf16 product's packed output equals pack_pairs of its Y, bit for bit") {
  if (!bf16_available()) return;
  // m across whole and partial row blocks (6 rows, 16-row AMX tiles), odd m included.
  for_each_shape({1u, 2u, 5u, 6u, 7u, 16u, 17u, 33u, 48u, 64u}, {0u, 1u, 15u, 16u, 17u, 128u, 300u},
                 [&](std::size_t m, std::size_t n, Act act) {
                   const std::size_t k = 19;
                   simd::Arena arena;
                   const PackedOperands ops(arena, m, n, k, 78);
                   const auto &ap = ops.ap, &xv = ops.xv;
                   const float* b = ops.b.data;
                   simd::MatView y = arena.alloc<float>(m, n), y_plain = arena.alloc<float>(m, n);
                   for (Bf16Unit unit : units()) {
                     CAPTURE(unit_name(unit));
                     const std::size_t pair_rows = packed_k(m) / 2;
                     auto fused = arena.alloc<bf16>(pair_rows, pair_row_elems(n));
                     auto expected = arena.alloc<bf16>(pair_rows, pair_row_elems(n));
                     // The pair rows after the written ones are the caller's: marked, they must
                     // come back untouched, or 0 from the AMX unit's whole tiles.
                     const std::size_t written = (m + 1) / 2;
                     std::fill(fused.data + written * fused.ld, fused.data + pair_rows * fused.ld,
                               bf16{7});
                     gemm_bf16(m, n, k, ap.data, ap.ld, xv.data, xv.ld, b, act, y.data, y.ld,
                               Store::kAssign, unit, {fused.data, fused.ld});
                     gemm_bf16(m, n, k, ap.data, ap.ld, xv.data, xv.ld, b, act, y_plain.data,
                               y_plain.ld, Store::kAssign, unit);
                     pack_pairs(m, n, {y_plain.data, y_plain.ld, 1}, simd::padded(n), expected.data,
                                expected.ld);
                     std::size_t y_differs = 0, pairs_differ = 0, marks_lost = 0;
                     for (std::size_t i = 0; i < m; ++i)
                       for (std::size_t j = 0; j < n; ++j)
                         y_differs += y(i, j) != y_plain(i, j);
                     for (std::size_t q = 0; q < pair_rows; ++q)
                       for (std::size_t e = 0; e < pair_row_elems(n); ++e) {
                         const bf16 got = fused(q, e);
                         if (q < written)
                           pairs_differ += got != expected(q, e);
                         else
                           marks_lost += got != bf16{7} && !(unit == Bf16Unit::kAmx && got == 0);
                       }
                     CHECK(y_differs == 0);
                     CHECK(pairs_differ == 0);
                     CHECK(marks_lost == 0);
                   }
                 });
}

TEST_CASE("the fused backward step writes the packings of activation_backward's dZ, and its db") {
  // Against the unfused steps (activation_backward, then pack_rows and pack_pairs of the dZ it
  // stored): bitwise, since bf16 training must not change when the steps are fused. Against
  // the element-by-element reference: the same packings, db to fp32 summation accuracy (in
  // every build: the unfused steps are plain loops where the vector ones are not compiled).
  const bool fused = bf16_available();
  if (!fused) MESSAGE("this build or CPU has no AVX512_BF16: only the reference is held here");
  for_each_shape(
      {1u, 2u, 15u, 16u, 17u, 64u}, {0u, 1u, 15u, 16u, 17u, 128u},
      [&](std::size_t m, std::size_t n, Act act) {
        simd::Arena arena;
        simd::MatView y = arena.alloc<float>(m, std::max<std::size_t>(n, 1)),
                      dy = arena.alloc<float>(m, std::max<std::size_t>(n, 1)),
                      dz = arena.alloc<float>(m, std::max<std::size_t>(n, 1)),
                      db = arena.alloc<float>(5, m);
        test::fill_signed(y, 91, 1);
        test::fill_signed(dy, 91, 2);
        if (act == Act::kRelu)  // outputs of a relu are >= 0, with exact zeros
          for (std::size_t i = 0; i < m * y.ld; ++i)
            y.data[i] = std::max(y.data[i], 0.0f);
        const std::size_t ldr = packed_k(n) + 32, ldp = pair_row_elems(n) + 16;
        const std::size_t row_elems = m * ldr, pair_elems = packed_k(m) / 2 * ldp;
        std::vector<bf16> rows(row_elems, 1), pairs(pair_elems, 1);
        std::vector<bf16> rows_unfused(row_elems, 1), pairs_unfused(pair_elems, 1);
        std::vector<bf16> rows_ref(row_elems, 1), pairs_ref(pair_elems, 1);
        activation_backward(m, n, act, y.data, dy.data, dz.data, dz.ld, db.row(1));
        pack_rows(m, n, {dz.data, dz.ld, 1}, rows_unfused.data(), ldr);
        pack_pairs(m, n, {dz.data, dz.ld, 1}, simd::padded(n), pairs_unfused.data(), ldp);
        ref::activation_backward_packed(
            m, n, dy.data, y.ld,
            {y.data, act, db.row(2), Store::kAssign, rows_ref.data(), ldr, pairs_ref.data(), ldp});
        // tanh's 1 - y^2 may be contracted differently by the scalar loop: one bf16 step.
        const float step = act == Act::kTanh ? 0x1p-7f : 0.0f;
        for (std::size_t i = 0; i < row_elems; ++i)
          REQUIRE(std::abs(from_bf16(rows_ref[i]) - from_bf16(rows_unfused[i])) <=
                  step * std::abs(from_bf16(rows_unfused[i])));
        for (std::size_t i = 0; i < pair_elems; ++i)
          REQUIRE(std::abs(from_bf16(pairs_ref[i]) - from_bf16(pairs_unfused[i])) <=
                  step * std::abs(from_bf16(pairs_unfused[i])));
        for (std::size_t i = 0; i < m; ++i)
          CHECK(db(2, i) == doctest::Approx(db(1, i)).epsilon(1e-5).scale(1.0));
        // Store::kAccumulate adds db to what row 3 (reference) and row 4 held: 1.5.
        std::fill(db.row(3), db.row(3) + m, 1.5f);
        std::fill(db.row(4), db.row(4) + m, 1.5f);
        ref::activation_backward_packed(m, n, dy.data, y.ld,
                                        {y.data, act, db.row(3), Store::kAccumulate});
        for (std::size_t i = 0; i < m; ++i)
          CHECK(db(3, i) == 1.5f + db(2, i));
        if (!fused) return;
        activation_backward_packed(m, n, dy.data, y.ld,
                                   {y.data, act, db.row(4), Store::kAccumulate});
        for (std::size_t i = 0; i < m; ++i)
          CHECK(db(4, i) == 1.5f + db(1, i));
        activation_backward_packed(
            m, n, dy.data, y.ld,
            {y.data, act, db.row(0), Store::kAssign, rows.data(), ldr, pairs.data(), ldp});
        CHECK(rows == rows_unfused);
        CHECK(pairs == pairs_unfused);
        CHECK(std::equal(db.row(0), db.row(0) + m, db.row(1)));
        // Nothing wanted: nothing written, nothing read past y and dy.
        activation_backward_packed(m, n, dy.data, y.ld, {y.data, act});
      });
}

TEST_CASE("the product fused with the backward step writes what the two steps write, bit for bit") {
  // gemm_bf16_delta against gemm_bf16's dY followed by activation_backward_packed: the same
  // rows, pairs and db (both stores), for every subset of the three outputs, across row
  // blocks, column panels and tails, and k on both sides of the thin path (k <= 8: zero to four
  // vdpbf16ps steps, an output layer's few units) and in the blocks' k loop.
  if (!bf16_available()) return;
  for (std::size_t k : {0u, 1u, 2u, 3u, 5u, 6u, 8u, 9u, 37u})
    for_each_shape(
        {1u, 2u, 5u, 6u, 7u, 16u, 17u, 33u, 64u}, {0u, 1u, 15u, 16u, 17u, 64u, 65u, 128u, 300u},
        [&](std::size_t m, std::size_t n, Act act) {
          CAPTURE(k);
          simd::Arena arena;
          const PackedOperands ops(arena, m, n, k, 79);
          const std::size_t cols = std::max<std::size_t>(n, 1);
          simd::MatView y = arena.alloc<float>(m, cols), dy = arena.alloc<float>(m, cols),
                        scratch = arena.alloc<float>(m, cols), db = arena.alloc<float>(2, m);
          test::fill_signed(y, 79, 4);
          if (act == Act::kRelu)  // outputs of a relu are >= 0, with exact zeros
            for (std::size_t i = 0; i < m * y.ld; ++i)
              y.data[i] = std::max(y.data[i], 0.0f);
          const std::size_t ldr = packed_k(n) + 32, ldp = pair_row_elems(n) + 16;
          const std::size_t pair_rows = packed_k(m) / 2, written = (m + 1) / 2;
          for (Bf16Unit unit : units()) {
            for (int outputs = 0; outputs < 8; ++outputs) {
              for (Store store : {Store::kAssign, Store::kAccumulate}) {
                CAPTURE(unit_name(unit));
                CAPTURE(outputs);
                CAPTURE(static_cast<int>(store));
                const bool want_db = outputs & 1, want_rows = outputs & 2, want_pairs = outputs & 4;
                std::vector<bf16> rows(m * ldr, 7), pairs(pair_rows * ldp, 7);
                std::vector<bf16> rows_two(m * ldr, 7), pairs_two(pair_rows * ldp, 7);
                std::fill(db.row(0), db.row(0) + m, 1.5f);
                std::fill(db.row(1), db.row(1) + m, 1.5f);
                gemm_bf16(m, n, k, ops.ap.data, ops.ap.ld, ops.xv.data, ops.xv.ld, nullptr,
                          Act::kIdentity, dy.data, dy.ld, Store::kAssign, unit);
                activation_backward_packed(m, n, dy.data, y.ld,
                                           {y.data, act, want_db ? db.row(1) : nullptr, store,
                                            want_rows ? rows_two.data() : nullptr, ldr,
                                            want_pairs ? pairs_two.data() : nullptr, ldp});
                const DeltaOut out{y.data,
                                   act,
                                   want_db ? db.row(0) : nullptr,
                                   store,
                                   want_rows ? rows.data() : nullptr,
                                   ldr,
                                   want_pairs ? pairs.data() : nullptr,
                                   ldp};
                gemm_bf16_delta(m, n, k, ops.ap.data, ops.ap.ld, ops.xv.data, ops.xv.ld,
                                scratch.data, scratch.ld, out, unit);
                CHECK(std::equal(db.row(0), db.row(0) + m, db.row(1)));
                CHECK(rows == rows_two);
                // Pair rows after the written ones: untouched, or 0 from the AMX unit's tiles.
                std::size_t pairs_differ = 0, marks_lost = 0;
                for (std::size_t q = 0; q < pair_rows; ++q)
                  for (std::size_t e = 0; e < ldp; ++e) {
                    const bf16 got = pairs[q * ldp + e];
                    if (q < written || !want_pairs)
                      pairs_differ += got != pairs_two[q * ldp + e];
                    else
                      marks_lost += got != bf16{7} && !(unit == Bf16Unit::kAmx && got == 0);
                  }
                CHECK(pairs_differ == 0);
                CHECK(marks_lost == 0);
              }
            }
          }
        });
}

TEST_CASE("X^T's pairs from the pairs of X's rows equal pack_pairs of X^T, bit for bit") {
  // pairs_transposed (what a bf16 dW takes from the forward pass's packed input) against
  // pack_pairs of the fp32 transpose and against ref::, across tails of both dimensions: samples
  // past n hold garbage in X's pairs (computed lanes) and must come out 0; nothing past a pair
  // row's 2 padded(m) columns is written.
  for (std::size_t m : {1u, 6u, 15u, 16u, 17u, 24u, 128u, 256u})
    for (std::size_t n : {1u, 15u, 16u, 17u, 33u, 128u}) {
      CAPTURE(m);
      CAPTURE(n);
      simd::Arena arena;
      const std::size_t cols = simd::padded(n);
      simd::MatView x = arena.alloc<float>(m, cols);
      test::fill_signed(x, 97, 1);  // every column, the padding ones too
      const std::size_t ldo = pair_row_elems(m) + 32;
      simd::View2D<bf16> x_pairs = arena.alloc<bf16>(packed_k(m) / 2, pair_row_elems(cols) + 32);
      std::fill(x_pairs.data, x_pairs.data + x_pairs.rows * x_pairs.ld, bf16{7});
      pack_pairs(m, n, {x.data, x.ld, 1}, cols, x_pairs.data, x_pairs.ld);
      const std::size_t rows = packed_k(n) / 2;
      std::vector<bf16> got(rows * ldo, 7), want(rows * ldo, 7), direct(rows * ldo, 7);
      pairs_transposed(m, n, x_pairs.data, x_pairs.ld, got.data(), ldo);
      ref::pairs_transposed(m, n, x_pairs.data, x_pairs.ld, want.data(), ldo);
      pack_pairs(n, m, {x.data, 1, x.ld}, m, direct.data(), ldo);
      CHECK(got == want);
      CHECK(got == direct);
      std::size_t past = 0;
      for (std::size_t p = 0; p < rows; ++p)
        for (std::size_t e = pair_row_elems(m); e < ldo; ++e)
          past += got[p * ldo + e] != bf16{7};
      CHECK(past == 0);
    }
}

TEST_CASE("a product whose Y is read only as pairs writes the same pairs, bit for bit") {
  // FloatY::kPairsOnly against kKept on every kernel a ReLU layer's forward takes: the thin
  // one (k <= 8), the narrow one (n <= 16) and the 6 x 4 blocks, and the AMX tiles where
  // present. The thin kernel, whose stores bound it, leaves Y as it was.
  if (!bf16_available()) return;
  for (std::size_t k : {1u, 3u, 8u, 9u, 37u, 128u})
    for (std::size_t m : {1u, 2u, 5u, 16u, 17u, 33u, 128u})
      for (std::size_t n : {1u, 15u, 16u, 17u, 128u}) {
        CAPTURE(k);
        CAPTURE(m);
        CAPTURE(n);
        simd::Arena arena;
        const PackedOperands ops(arena, m, n, k, 60 + k);
        const std::size_t pair_rows = (m + 1) / 2;
        simd::MatView y = arena.alloc<float>(m, n), y_kept = arena.alloc<float>(m, n);
        auto pairs = arena.alloc<bf16>(pair_rows, pair_row_elems(n));
        auto pairs_kept = arena.alloc<bf16>(pair_rows, pair_row_elems(n));
        for (Bf16Unit unit : units()) {
          CAPTURE(unit_name(unit));
          constexpr float kUnwritten = -3.0f;  // no ReLU writes it
          std::fill(y.data, y.data + m * y.ld, kUnwritten);
          gemm_bf16(m, n, k, ops.ap.data, ops.ap.ld, ops.xv.data, ops.xv.ld, ops.b.data, Act::kRelu,
                    y.data, y.ld, Store::kAssign, unit, {pairs.data, pairs.ld, FloatY::kPairsOnly});
          gemm_bf16(m, n, k, ops.ap.data, ops.ap.ld, ops.xv.data, ops.xv.ld, ops.b.data, Act::kRelu,
                    y_kept.data, y_kept.ld, Store::kAssign, unit, {pairs_kept.data, pairs_kept.ld});
          std::size_t differ = 0;
          for (std::size_t q = 0; q < pair_rows; ++q)
            for (std::size_t e = 0; e < pair_row_elems(n); ++e)
              differ += pairs(q, e) != pairs_kept(q, e);
          CHECK(differ == 0);
          if (unit == Bf16Unit::kAvx512 && k <= 2 * kThinForwardPairs) {
            std::size_t written = 0;
            for (std::size_t i = 0; i < m * y.ld; ++i)
              written += y.data[i] != kUnwritten;
            CHECK(written == 0);
          }
        }
      }
}

TEST_CASE("a backward step reads relu'(Y) from Y's pairs as from Y, bit for bit") {
  // DeltaOut::y_pairs against DeltaOut::y for a ReLU layer's Y (>= 0 with exact zeros, no
  // denormal numbers: what the products write), packed as its forward product packs it into a
  // buffer of exactly ceil(m / 2) pair rows: the same rows, pairs and db, for every subset of
  // the three and both stores of db, from gemm_bf16_delta (the thin sweep for k <= 8, the 6 x 4
  // blocks beyond, the AMX tiles where present), from activation_backward_packed and from its
  // reference (in every build), across row pairs, odd m, column tails and n = 0.
  enum class YSource { kFloats, kPairs };
  for (std::size_t k : {1u, 3u, 8u, 9u, 37u})
    for (std::size_t m : {1u, 2u, 5u, 6u, 7u, 16u, 17u, 33u, 64u})
      for (std::size_t n : {0u, 1u, 15u, 16u, 17u, 64u, 128u, 300u}) {
        CAPTURE(k);
        CAPTURE(m);
        CAPTURE(n);
        simd::Arena arena;
        const PackedOperands ops(arena, m, n, k, 70 + k);
        const std::size_t cols = std::max<std::size_t>(n, 1);
        simd::MatView y = arena.alloc<float>(m, cols), dy = arena.alloc<float>(m, cols),
                      scratch = arena.alloc<float>(m, cols), db = arena.alloc<float>(2, m);
        test::fill_signed(y, 71 + k, 4);
        test::fill_signed(dy, 71 + k, 5);
        for (std::size_t i = 0; i < m * y.ld; ++i)
          y.data[i] = std::max(y.data[i], 0.0f);
        const std::size_t ldyp = pair_row_elems(cols);
        std::vector<bf16> packed(packed_k(m) / 2 * ldyp);
        ref::pack_pairs(m, n, {y.data, y.ld, 1}, simd::padded(n), packed.data(), ldyp);
        const std::vector<bf16> y_pairs(packed.begin(),
                                        packed.begin() + static_cast<long>((m + 1) / 2 * ldyp));
        const std::size_t ldr = packed_k(n) + 32, ldp = pair_row_elems(n) + 16;
        const std::size_t row_elems = m * ldr, pair_elems = packed_k(m) / 2 * ldp;
        struct Written {
          std::vector<bf16> rows, pairs;
        };
        for (int outputs = 0; outputs < 8; ++outputs)
          for (Store store : {Store::kAssign, Store::kAccumulate}) {
            CAPTURE(outputs);
            CAPTURE(static_cast<int>(store));
            const bool want_db = outputs & 1, want_rows = outputs & 2, want_pairs = outputs & 4;
            Written from_y{std::vector<bf16>(row_elems, 7), std::vector<bf16>(pair_elems, 7)};
            Written from_pairs = from_y;
            auto out_for = [&](Written& w, float* db_row, YSource source) {
              DeltaOut out{source == YSource::kFloats ? y.data : nullptr,
                           Act::kRelu,
                           want_db ? db_row : nullptr,
                           store,
                           want_rows ? w.rows.data() : nullptr,
                           ldr,
                           want_pairs ? w.pairs.data() : nullptr,
                           ldp};
              if (source == YSource::kPairs) out.y_pairs = y_pairs.data(), out.ldyp = ldyp;
              return out;
            };
            auto same = [&] {
              CHECK(from_pairs.rows == from_y.rows);
              CHECK(from_pairs.pairs == from_y.pairs);
              CHECK(std::equal(db.row(0), db.row(0) + m, db.row(1)));
            };
            std::fill(db.data, db.data + 2 * db.ld, 1.5f);
            ref::activation_backward_packed(m, n, dy.data, dy.ld,
                                            out_for(from_y, db.row(0), YSource::kFloats));
            ref::activation_backward_packed(m, n, dy.data, dy.ld,
                                            out_for(from_pairs, db.row(1), YSource::kPairs));
            same();
            if (!bf16_available()) continue;
            activation_backward_packed(m, n, dy.data, dy.ld,
                                       out_for(from_y, db.row(0), YSource::kFloats));
            activation_backward_packed(m, n, dy.data, dy.ld,
                                       out_for(from_pairs, db.row(1), YSource::kPairs));
            same();
            for (Bf16Unit unit : units()) {
              CAPTURE(unit_name(unit));
              gemm_bf16_delta(m, n, k, ops.ap.data, ops.ap.ld, ops.xv.data, ops.xv.ld, scratch.data,
                              scratch.ld, out_for(from_y, db.row(0), YSource::kFloats), unit);
              gemm_bf16_delta(m, n, k, ops.ap.data, ops.ap.ld, ops.xv.data, ops.xv.ld, scratch.data,
                              scratch.ld, out_for(from_pairs, db.row(1), YSource::kPairs), unit);
              same();
            }
          }
      }
}

TEST_CASE("the AVX512_BF16 unit's products write no denormal Y: a positive Y has a positive bf16") {
  // What lets a backward step take relu'(Y) from Y's pairs (DeltaOut::y_pairs): vdpbf16ps flushes
  // denormal results to 0, so no Y in (0, 2^-126), which bf16 packing would flush to 0, exists.
  // Y = 2e-38 + 1 (-1.5e-38) is about 5e-39 exactly, its last term the one that is not 0: 0
  // from the thin kernel (k = 1), the narrow one (n = 1, k = 9) and the 6 x 4 blocks (n = 17,
  // k = 9). The AMX unit's bias is an fp32 add after its tiles, which the learner does not take
  // pairs from.
  if (!bf16_available()) return;
  for (std::size_t k : {1u, 9u})
    for (std::size_t n : {1u, 17u}) {
      CAPTURE(k);
      CAPTURE(n);
      simd::Arena arena;
      constexpr std::size_t m = 2;
      simd::MatView a = arena.alloc<float>(m, k), x = arena.alloc<float>(k, n),
                    b = arena.alloc<float>(1, m), y = arena.alloc<float>(m, n);
      auto ap = arena.alloc<bf16>(m, packed_k(k));
      auto xv = arena.alloc<bf16>(packed_k(k) / 2, pair_row_elems(n));
      for (std::size_t i = 0; i < m; ++i) {
        a(i, k - 1) = 1.0f;
        b(0, i) = 2e-38f;
      }
      for (std::size_t j = 0; j < n; ++j)
        x(k - 1, j) = -1.5e-38f;
      const double exact = double{2e-38f} + double{from_bf16(to_bf16(-1.5e-38f))};
      REQUIRE(exact > 0.0);
      REQUIRE(exact < double{std::numeric_limits<float>::min()});
      pack_rows(m, k, {a.data, a.ld, 1}, ap.data, ap.ld);
      pack_pairs(k, n, {x.data, x.ld, 1}, n, xv.data, xv.ld);
      for (Act act : {Act::kIdentity, Act::kRelu}) {
        CAPTURE(static_cast<int>(act));
        gemm_bf16(m, n, k, ap.data, ap.ld, xv.data, xv.ld, b.data, act, y.data, y.ld,
                  Store::kAssign, Bf16Unit::kAvx512);
        for (std::size_t i = 0; i < m; ++i)
          for (std::size_t j = 0; j < n; ++j)
            CHECK(y(i, j) == 0.0f);
      }
    }
}
