#include "nn/kernels.hpp"

#include "nn/bf16.hpp"

#include "simd/random.hpp"

#include "tests/support/numerics.hpp"
#include "tests/support/thread_counts.hpp"

#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <vector>

using namespace mas;
using namespace mas::nn;

namespace {

// max |a - b| over the (rows x cols) block, divided by max(1, max |b|).
double scaled_error(const float* a, const float* b, std::size_t rows, std::size_t cols,
                    std::size_t ld) {
  double err = 0, scale = 1;
  for (std::size_t r = 0; r < rows; ++r)
    for (std::size_t c = 0; c < cols; ++c) {
      err = std::max(err, double(std::fabs(a[r * ld + c] - b[r * ld + c])));
      scale = std::max(scale, double(std::fabs(b[r * ld + c])));
    }
  return err / scale;
}

}  // namespace

TEST_CASE("the fused product Y = act(A X + b) equals the plain loops across tails") {
  for (std::size_t m : {1u, 5u, 6u, 7u, 17u, 64u}) {
    for (std::size_t n : {1u, 15u, 16u, 17u, 256u, 1000u}) {
      for (std::size_t k : {1u, 3u, 23u, 256u}) {
        for (Act act : {Act::kIdentity, Act::kRelu, Act::kTanh}) {
          CAPTURE(m);
          CAPTURE(n);
          CAPTURE(k);
          CAPTURE(static_cast<int>(act));
          simd::Arena arena;
          simd::MatView a = arena.alloc<float>(m, k), x = arena.alloc<float>(k, n),
                        b = arena.alloc<float>(1, m), y = arena.alloc<float>(m, n),
                        y_ref = arena.alloc<float>(m, n);
          test::fill_signed(a, 2024, 1);
          test::fill_signed(x, 2024, 2);
          test::fill_signed(b, 2024, 3);
          gemm_bias_act(m, n, k, {a.data, a.ld, 1}, x.data, x.ld, b.data, act, y.data, y.ld);
          ref::gemm_bias_act(m, n, k, {a.data, a.ld, 1}, x.data, x.ld, b.data, act, y_ref.data,
                             y_ref.ld);
          REQUIRE(scaled_error(y.data, y_ref.data, m, n, y.ld) < 1e-5);
        }
      }
    }
  }
}

TEST_CASE("the fused product reads a transposed A and accumulates into Y") {
  for (std::size_t m : {1u, 7u, 23u}) {
    for (std::size_t n : {1u, 17u, 256u}) {
      const std::size_t k = 37;
      simd::Arena arena;
      simd::MatView at = arena.alloc<float>(k, m);  // A = at^T: A(i, p) = at[p * ld + i]
      simd::MatView x = arena.alloc<float>(k, n), y = arena.alloc<float>(m, n),
                    y_ref = arena.alloc<float>(m, n);
      test::fill_signed(at, 2024, 4);
      test::fill_signed(x, 2024, 5);
      test::fill_signed(y, 2024, 6);
      std::copy(y.data, y.data + m * y.ld, y_ref.data);
      gemm_bias_act(m, n, k, {at.data, 1, at.ld}, x.data, x.ld, nullptr, Act::kIdentity, y.data,
                    y.ld, Store::kAccumulate);
      ref::gemm_bias_act(m, n, k, {at.data, 1, at.ld}, x.data, x.ld, nullptr, Act::kIdentity,
                         y_ref.data, y_ref.ld, Store::kAccumulate);
      CHECK(scaled_error(y.data, y_ref.data, m, n, y.ld) < 1e-5);
    }
  }
}

TEST_CASE("activation backward multiplies by the derivative, zeroes padding and sums rows") {
  for (std::size_t n : {1u, 15u, 16u, 17u, 1000u}) {
    for (Act act : {Act::kIdentity, Act::kRelu, Act::kTanh}) {
      CAPTURE(n);
      const std::size_t m = 9;
      simd::Arena arena;
      simd::MatView y = arena.alloc<float>(m, n), dy = arena.alloc<float>(m, n),
                    dz = arena.alloc<float>(m, n), db = arena.alloc<float>(1, m);
      test::fill_signed(y, 2024, 7);
      test::fill_signed(dy, 2024, 8);
      activation_backward(m, n, act, y.data, dy.data, dz.data, dz.ld, db.data);
      for (std::size_t r = 0; r < m; ++r) {
        double sum = 0;
        for (std::size_t c = 0; c < n; ++c) {
          const float d = act == Act::kRelu   ? (y(r, c) > 0 ? 1.0f : 0.0f)
                          : act == Act::kTanh ? 1.0f - y(r, c) * y(r, c)
                                              : 1.0f;
          REQUIRE(dz(r, c) == doctest::Approx(dy(r, c) * d).epsilon(1e-6));
          sum += dz(r, c);
        }
        for (std::size_t c = n; c < dz.ld; ++c)
          REQUIRE(dz(r, c) == 0.0f);
        CHECK(db(0, r) == doctest::Approx(sum).epsilon(1e-5).scale(1.0));
      }
      // Store::kAccumulate adds the row sums to what db holds, dZ written as before.
      simd::MatView db2 = arena.alloc<float>(1, m);
      test::fill_signed(db2, 2024, 9);
      std::vector<float> before(db2.data, db2.data + m);
      activation_backward(m, n, act, y.data, dy.data, dz.data, dz.ld, db2.data, Store::kAccumulate);
      for (std::size_t r = 0; r < m; ++r)
        CHECK(db2(0, r) == before[r] + db(0, r));
      // In place: dz may alias dy.
      activation_backward(m, n, act, y.data, dy.data, dy.data, dy.ld, nullptr);
      CHECK(std::equal(dz.data, dz.data + m * dz.ld, dy.data));
    }
  }
}

TEST_CASE("transpose writes X^T and zeroes the padding columns, as the plain loop does") {
  // Sizes at and around the 16 x 16 register blocks; ld_extra widens XT past padded(m), so
  // that the masked stores of the last block are tried.
  for (std::size_t m : {0u, 1u, 3u, 15u, 16u, 17u, 40u}) {
    for (std::size_t n : {0u, 1u, 15u, 16u, 17u, 33u, 300u}) {
      for (std::size_t ld_extra : {0u, 5u, 37u}) {
        CAPTURE(m);
        CAPTURE(n);
        CAPTURE(ld_extra);
        const std::size_t ldxt = std::max<std::size_t>(1, m + ld_extra);
        const std::size_t ldx = simd::padded(std::max<std::size_t>(n, 1));
        std::vector<float> x(std::max<std::size_t>(m, 1) * ldx, 3.0f);
        for (std::size_t i = 0; i < m; ++i)
          for (std::size_t j = 0; j < n; ++j)
            x[i * ldx + j] = static_cast<float>(i * 1000 + j) - 0.5f;
        std::vector<float> xt(n * ldxt + 1, 7.0f), xt_ref(n * ldxt + 1, 7.0f);
        transpose(m, n, x.data(), ldx, xt.data(), ldxt);
        ref::transpose(m, n, x.data(), ldx, xt_ref.data(), ldxt);
        REQUIRE(xt == xt_ref);  // the element past the last row stays 7: nothing written there
        for (std::size_t j = 0; j < n; ++j) {
          for (std::size_t i = 0; i < m; ++i)
            REQUIRE(xt[j * ldxt + i] == x[i * ldx + j]);
          for (std::size_t i = m; i < ldxt; ++i)
            REQUIRE(xt[j * ldxt + i] == 0.0f);
        }
        CHECK(xt.back() == 7.0f);
      }
    }
  }
}

TEST_CASE("fused Adam equals the scalar reference bitwise over many steps") {
  for (std::size_t n : {16u, 32u, 4096u, 20000u}) {
    CAPTURE(n);
    simd::Arena arena;
    simd::MatView p = arena.alloc<float>(1, n), g = arena.alloc<float>(1, n),
                  m = arena.alloc<float>(1, n), v = arena.alloc<float>(1, n);
    test::fill_signed(p, 2024, 10);
    std::vector<float> p_ref(p.data, p.data + n), m_ref(n, 0.0f), v_ref(n, 0.0f);
    AdamConfig cfg;
    cfg.lr = 1e-3f;
    for (std::size_t t = 1; t <= 20; ++t) {
      simd::fill_uniform(simd::Rng{5}, {11, static_cast<uint32_t>(t)}, g);
      adam_step(cfg, t, n, p.data, g.data, m.data, v.data);
      ref::adam_step(cfg, t, n, p_ref.data(), g.data, m_ref.data(), v_ref.data());
    }
    for (std::size_t i = 0; i < n; ++i) {
      REQUIRE(p.data[i] == p_ref[i]);
      REQUIRE(m.data[i] == m_ref[i]);
      REQUIRE(v.data[i] == v_ref[i]);
    }
  }
}

TEST_CASE("Adam and Polyak passes write their copies' rows as convert_to_bf16 does, nothing else") {
  // A small buffer (one chunk) and one past 64K floats (8192-float chunks on both threads, the
  // second copy's rows crossing a chunk's end in a row's whole registers, the third's crossing
  // two: at 16384 in a row's padding registers, at 24576 in its masked one), copies with gaps
  // between them (biases), rows with padding columns (cols < ld; whole registers of them in the
  // third of the first) and a copy that ends the buffer.
  struct Case {
    std::size_t n;
    std::vector<Bf16RowCopy> copies;  // out and ldo set below
  };
  const std::vector<Case> cases = {
      {640,
       {{32, 3, 48, 37, nullptr, 0},
        {192, 5, 16, 16, nullptr, 0},
        {288, 2, 64, 20, nullptr, 0},
        {512, 8, 16, 1, nullptr, 0}}},
      {80000,
       {{0, 2, 32, 20, nullptr, 0},
        {7984, 20, 304, 300, nullptr, 0},
        {15872, 200, 48, 20, nullptr, 0},
        {80000 - 16 * 7, 7, 16, 15, nullptr, 0}}},
  };
  constexpr bf16 kUntouched = 0xabcd;
  for (const Case& c : cases)
    for (const int threads : {1, 2}) {
      CAPTURE(c.n);
      CAPTURE(threads);
      simd::Arena arena;
      simd::MatView p = arena.alloc<float>(1, c.n), g = arena.alloc<float>(1, c.n),
                    m = arena.alloc<float>(1, c.n), v = arena.alloc<float>(1, c.n),
                    source = arena.alloc<float>(1, c.n);
      test::fill_signed(p, 31, 1);
      test::fill_signed(g, 31, 2);
      test::fill_signed(source, 31, 3);
      std::vector<Bf16RowCopy> copies = c.copies;
      std::vector<std::vector<bf16>> outs;
      for (Bf16RowCopy& copy : copies) {
        copy.ldo = copy.ld + 32;
        outs.emplace_back(copy.rows * copy.ldo, kUntouched);
        copy.out = outs.back().data();
      }
      auto check_copies = [&] {
        for (std::size_t k = 0; k < copies.size(); ++k) {
          CAPTURE(k);
          const Bf16RowCopy& copy = copies[k];
          std::vector<bf16> expected(copy.rows * copy.ldo, kUntouched);
          for (std::size_t r = 0; r < copy.rows; ++r)
            convert_to_bf16(copy.cols, p.data + copy.offset + r * copy.ld,
                            expected.data() + r * copy.ldo);
          CHECK(outs[k] == expected);
        }
      };
      // The same passes without copies, on copies of the buffers (the arena zeroes m and v).
      simd::MatView p_plain = arena.alloc<float>(1, c.n), m_plain = arena.alloc<float>(1, c.n),
                    v_plain = arena.alloc<float>(1, c.n);
      std::copy(p.data, p.data + c.n, p_plain.data);
      AdamConfig cfg;
      test::with_threads(threads, [&] {
        adam_step(cfg, 1, c.n, p.data, g.data, m.data, v.data, copies);
        adam_step(cfg, 1, c.n, p_plain.data, g.data, m_plain.data, v_plain.data);
      });
      CHECK(std::equal(p.data, p.data + c.n, p_plain.data));
      check_copies();
      test::with_threads(threads, [&] {
        polyak_update(0.3f, c.n, source.data, p.data, copies);
        polyak_update(0.3f, c.n, source.data, p_plain.data);
      });
      CHECK(std::equal(p.data, p.data + c.n, p_plain.data));
      check_copies();
    }
}

TEST_CASE("the first Adam step moves every parameter by lr against its gradient's sign") {
  simd::Arena arena;
  simd::MatView p = arena.alloc<float>(1, 16), g = arena.alloc<float>(1, 16),
                m = arena.alloc<float>(1, 16), v = arena.alloc<float>(1, 16);
  for (std::size_t i = 0; i < 16; ++i)
    g.data[i] = (i % 2 ? 1.0f : -1.0f) * float(i + 1);
  AdamConfig cfg;
  adam_step(cfg, 1, 16, p.data, g.data, m.data, v.data);
  for (std::size_t i = 0; i < 16; ++i)
    CHECK(p.data[i] == doctest::Approx(i % 2 ? -cfg.lr : cfg.lr).epsilon(1e-4));
}

TEST_CASE("Polyak averaging moves the target a fraction tau toward the source") {
  simd::Arena arena;
  simd::MatView s = arena.alloc<float>(1, 48), t = arena.alloc<float>(1, 48);
  for (std::size_t i = 0; i < 48; ++i) {
    s.data[i] = float(i);
    t.data[i] = 1.0f;
  }
  polyak_update(0.005f, 48, s.data, t.data);
  for (std::size_t i = 0; i < 48; ++i)
    CHECK(t.data[i] == doctest::Approx(0.005 * double(i) + 0.995).epsilon(1e-6));
  polyak_update(1.0f, 48, s.data, t.data);
  CHECK(std::equal(s.data, s.data + 48, t.data));
}
