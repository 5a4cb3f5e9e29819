#include "nn/mlp.hpp"

#include "nn/reference.hpp"
#include "simd/random.hpp"
#include "tests/support/finite_difference.hpp"
#include "tests/support/mlp_grads.hpp"
#include "tests/support/numerics.hpp"
#include "tests/support/thread_counts.hpp"

#include <doctest/doctest.h>

#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

using namespace mas;
using namespace mas::nn;

namespace {

// max |a - b| / max(1e-3, max |b|): error relative to the matrix's scale.
template <class A, class B>
double scaled_error(const A& a, const B& b) {
  REQUIRE(a.rows() == b.rows());
  REQUIRE(a.cols() == b.cols());
  const double scale = std::max(1e-3, b.cwiseAbs().maxCoeff());
  return (a - b).cwiseAbs().maxCoeff() / scale;
}

}  // namespace

TEST_CASE("fused forward and backward equal the Eigen reference across batch sizes and widths") {
  struct Case {
    MlpSpec spec;
    std::vector<std::size_t> batches;
  };
  std::vector<Case> cases(3);
  cases[0].spec = {23, {37, 19}, 3, Act::kRelu, Act::kIdentity};
  // 2200 samples: 18 chunks in kGradientGroups groups of 2 or 3, summed in order.
  cases[0].batches = {1, 15, 16, 17, 256, 1000, 2200};
  cases[1].spec = {5, {33}, 12, Act::kTanh, Act::kTanh};
  cases[1].batches = {1, 17, 256};
  cases[2].spec = {23, {256, 256}, 1, Act::kRelu, Act::kIdentity};
  cases[2].batches = {256};
  for (const Case& c : cases) {
    for (std::size_t batch : c.batches) {
      CAPTURE(c.spec.in);
      CAPTURE(batch);
      Mlp mlp(c.spec);
      mlp.init(3);
      MlpContext ctx(mlp, batch);
      simd::Arena arena;
      simd::MatView x = arena.alloc<float>(c.spec.in, batch);
      simd::MatView d_out = arena.alloc<float>(c.spec.out, batch);
      test::fill_signed(x, 77, 1);
      test::fill_signed(d_out, 77, 2);

      forward(mlp, x, batch, ctx);
      backward(mlp, ctx, d_out, nn::Gradients::kParamsAndInput);

      ref::EigenMlp<double> eig(mlp);
      const auto y_ref = eig.forward(ref::to_matrix<double>(x, batch));
      const auto dx_ref = eig.backward(ref::to_matrix<double>(d_out, batch));
      CHECK(scaled_error(ref::to_matrix<double>(ctx.output(), batch), y_ref) < 1e-5);
      CHECK(scaled_error(ref::to_matrix<double>(ctx.input_grad(), batch), dx_ref) < 1e-5);
      for (std::size_t l = 0; l < mlp.layers().size(); ++l) {
        CAPTURE(l);
        CHECK(scaled_error(test::weight_grad(mlp, l), eig.dw[l]) < 1e-5);
        CHECK(scaled_error(test::bias_grad(mlp, l), eig.db[l]) < 1e-5);
      }
    }
  }
}

TEST_CASE("gradients match central finite differences of a double-precision reference") {
  for (Act act : {Act::kTanh, Act::kRelu}) {
    CAPTURE(static_cast<int>(act));
    const std::size_t batch = 17;
    Mlp mlp({5, {7, 6}, 2, act, Act::kIdentity});
    mlp.init(11);
    MlpContext ctx(mlp, batch);
    simd::Arena arena;
    simd::MatView x = arena.alloc<float>(5, batch), c = arena.alloc<float>(2, batch);
    test::fill_signed(x, 77, 3);
    test::fill_signed(c, 77, 4);
    // L = sum_ij C_ij Y_ij, so dL/dY = C.
    forward(mlp, x, batch, ctx);
    backward(mlp, ctx, c, nn::Gradients::kParams);

    const ref::Matrix<double> xd = ref::to_matrix<double>(x, batch);
    const ref::Matrix<double> cd = ref::to_matrix<double>(c, batch);
    ref::EigenMlp<double> eig(mlp);
    auto loss = [&] { return eig.forward(xd).cwiseProduct(cd).sum(); };
    eig.forward(xd);
    eig.backward(cd);
    const double h = 1e-6;
    double worst_fused = 0, worst_ref = 0;
    for (std::size_t l = 0; l < eig.w.size(); ++l) {
      const ref::Matrix<double> dw_fused = test::weight_grad(mlp, l);
      for (Eigen::Index i = 0; i < eig.w[l].size(); ++i) {
        const double fd = test::central_difference(eig.w[l](i), h, loss);
        worst_fused =
            std::max(worst_fused, std::fabs(dw_fused(i) - fd) / std::max(1.0, std::fabs(fd)));
        worst_ref =
            std::max(worst_ref, std::fabs(eig.dw[l](i) - fd) / std::max(1.0, std::fabs(fd)));
      }
      const ref::Vector<double> db_fused = test::bias_grad(mlp, l);
      for (Eigen::Index i = 0; i < eig.b[l].size(); ++i) {
        const double fd = test::central_difference(eig.b[l](i), h, loss);
        worst_fused =
            std::max(worst_fused, std::fabs(db_fused(i) - fd) / std::max(1.0, std::fabs(fd)));
      }
    }
    CHECK(worst_ref < 1e-7);
    CHECK(worst_fused < 1e-5);
  }
}

TEST_CASE("forward and backward are bitwise the same on 1 and 2 threads") {
  const std::size_t batch = 256;
  auto run = [&] {
    Mlp mlp({23, {256, 256}, 1, Act::kRelu, Act::kIdentity});
    mlp.init(5);
    MlpContext ctx(mlp, batch);
    simd::Arena arena;
    simd::MatView x = arena.alloc<float>(23, batch), d = arena.alloc<float>(1, batch);
    test::fill_signed(x, 77, 5);
    test::fill_signed(d, 77, 6);
    forward(mlp, x, batch, ctx);
    backward(mlp, ctx, d, nn::Gradients::kParamsAndInput);
    std::vector<float> out(mlp.grads().begin(), mlp.grads().end());
    out.insert(out.end(), ctx.output().data, ctx.output().data + ctx.output().ld);
    out.insert(out.end(), ctx.input_grad().data, ctx.input_grad().data + 23 * ctx.input_grad().ld);
    return out;
  };
  CHECK(test::with_threads(1, run) == test::with_threads(2, run));
}

TEST_CASE("init draws weights and biases within 1/sqrt(fan_in), reproducibly") {
  Mlp a({10, {20}, 3}), b({10, {20}, 3}), c({10, {20}, 3});
  a.init(9);
  b.init(9);
  c.init(10);
  CHECK(std::equal(a.params().begin(), a.params().end(), b.params().begin()));
  CHECK(!std::equal(a.params().begin(), a.params().end(), c.params().begin()));
  const float bound = 1.0f / std::sqrt(10.0f);
  float largest = 0;
  for (std::size_t r = 0; r < 20; ++r)
    for (std::size_t col = 0; col < 10; ++col) {
      const float w = a.weights(0)[r * a.layers()[0].ldw + col];
      CHECK(std::fabs(w) <= bound);
      largest = std::max(largest, std::fabs(w));
    }
  CHECK(largest > 0.8f * bound);
  for (std::size_t col = 10; col < a.layers()[0].ldw; ++col)
    CHECK(a.weights(0)[col] == 0.0f);
}

TEST_CASE("the parameter buffer is one aligned block per tensor, padded to whole registers") {
  Mlp mlp({23, {256, 256}, 1});
  CHECK(mlp.layers().size() == 3);
  CHECK(mlp.layers()[0].ldw == 32);
  CHECK(mlp.size() == 256 * 32 + 256 + 256 * 256 + 256 + 1 * 256 + 16);
  for (const DenseLayer& layer : mlp.layers()) {
    CHECK(layer.w_offset % simd::kPadElems<float> == 0);
    CHECK(layer.b_offset % simd::kPadElems<float> == 0);
  }
}

TEST_CASE("an MLP with a zero width or a context for no samples throws, naming the value") {
  CHECK_THROWS_WITH_AS(Mlp(MlpSpec{0, {256}, 1}), doctest::Contains("input width"),
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(Mlp(MlpSpec{3, {256, 0}, 1}), doctest::Contains("got 0"),
                       std::invalid_argument);
  Mlp mlp({3, {4}, 1});
  CHECK_THROWS_AS(MlpContext(mlp, 0), std::invalid_argument);
}

TEST_CASE("a twin network evaluates both members in one pass, each equal to its reference") {
  for (std::size_t batch : {1u, 17u, 256u, 300u, 2200u}) {
    CAPTURE(batch);
    Mlp twin({23, {37, 19}, 1, Act::kRelu, Act::kIdentity}, 2);
    twin.init(21);
    CHECK(twin.size() == 2 * twin.member_size());
    CHECK(twin.weights(0, 0)[0] != twin.weights(0, 1)[0]);
    MlpContext ctx(twin, batch);
    simd::Arena arena;
    simd::MatView x = arena.alloc<float>(23, batch), d_out = arena.alloc<float>(2, batch);
    test::fill_signed(x, 77, 7);
    test::fill_signed(d_out, 77, 8);
    forward(twin, x, batch, ctx);
    backward(twin, ctx, d_out, nn::Gradients::kParamsAndInput);

    ref::Matrix<double> dx_sum = ref::Matrix<double>::Zero(23, batch);
    const ref::Matrix<double> xd = ref::to_matrix<double>(x, batch);
    const ref::Matrix<double> dd = ref::to_matrix<double>(d_out, batch);
    const ref::Matrix<double> q = ref::to_matrix<double>(ctx.output(), batch);
    for (std::size_t k = 0; k < 2; ++k) {
      CAPTURE(k);
      ref::EigenMlp<double> eig(twin, k);
      const ref::Matrix<double> y = eig.forward(xd);
      CHECK(scaled_error(q.row(k), y) < 1e-5);
      dx_sum += eig.backward(dd.row(k));
      for (std::size_t l = 0; l < twin.layers().size(); ++l)
        CHECK(scaled_error(test::weight_grad(twin, l, k), eig.dw[l]) < 1e-5);
    }
    CHECK(scaled_error(ref::to_matrix<double>(ctx.input_grad(), batch), dx_sum) < 1e-5);
  }
}

TEST_CASE("backward with input rows writes those rows of dX as an all-rows pass does") {
  std::vector<Precision> precisions{Precision::kFp32};
  if (bf16_available()) precisions.push_back(Precision::kBf16);
  const std::size_t in = 23;
  // The rows of v in [r0, r1), columns < batch, one after another.
  auto rows_of = [](simd::ConstMatView v, std::size_t r0, std::size_t r1, std::size_t batch) {
    std::vector<float> out;
    for (std::size_t r = r0; r < r1; ++r)
      out.insert(out.end(), v.row(r), v.row(r) + batch);
    return out;
  };
  for (const Precision precision : precisions)
    for (const std::size_t members : {1u, 2u})
      for (const std::size_t batch : {1u, 15u, 16u, 17u, 300u})
        for (const InputRows rows : {InputRows{0, 1}, InputRows{5, 3}, InputRows{14, 4},
                                     InputRows{11, 12}, InputRows{22, 1}, InputRows{7}}) {
          CAPTURE(precision_name(precision));
          CAPTURE(members);
          CAPTURE(batch);
          CAPTURE(rows.first);
          CAPTURE(rows.count);
          Mlp mlp({in, {37, 19}, 1, Act::kRelu, Act::kIdentity}, members);
          mlp.init(5);
          simd::Arena arena;
          simd::MatView x = arena.alloc<float>(in, batch);
          simd::MatView d_out = arena.alloc<float>(members, batch);
          simd::MatView d_other = arena.alloc<float>(members, batch);
          test::fill_signed(x, 77, 11);
          test::fill_signed(d_out, 77, 12);
          test::fill_signed(d_other, 77, 13);
          MlpContext all(mlp, batch, Pass::kTraining, precision);
          forward(mlp, x, batch, all);
          backward(mlp, all, d_out, Gradients::kParamsAndInput);
          const std::vector<float> grads(mlp.grads().begin(), mlp.grads().end());

          // Every row first from another dL/dY, then `rows` from d_out (the rows outside are
          // unspecified).
          MlpContext part(mlp, batch, Pass::kTraining, precision);
          forward(mlp, x, batch, part);
          backward(mlp, part, d_other, Gradients::kInput);
          backward(mlp, part, d_out, Gradients::kParamsAndInput, rows);
          const std::size_t last = rows.count == SIZE_MAX ? in : rows.first + rows.count;
          CHECK(rows_of(part.input_grad(), rows.first, last, batch) ==
                rows_of(all.input_grad(), rows.first, last, batch));
          CHECK(std::vector<float>(mlp.grads().begin(), mlp.grads().end()) == grads);
        }
}

TEST_CASE("backward refuses input rows that are empty or pass the network's inputs") {
  Mlp mlp({23, {37}, 1});
  MlpContext ctx(mlp, 16);
  simd::Arena arena;
  simd::MatView x = arena.alloc<float>(23, 16), d_out = arena.alloc<float>(1, 16);
  test::fill_signed(x, 77, 1);
  test::fill_signed(d_out, 77, 2);
  forward(mlp, x, 16, ctx);
  for (const InputRows rows :
       {InputRows{0, 0}, InputRows{23, 1}, InputRows{20, 4}, InputRows{23}, InputRows{30}})
    CHECK_THROWS_WITH_AS(backward(mlp, ctx, d_out, Gradients::kInput, rows),
                         doctest::Contains(("input rows [" + std::to_string(rows.first)).c_str()),
                         std::invalid_argument);
  // A pass without input gradients writes no rows, so it takes any.
  CHECK_NOTHROW(backward(mlp, ctx, d_out, Gradients::kParams, InputRows{30, 0}));
}

TEST_CASE("a twin network's gradients are bitwise the same on 1 and 2 threads") {
  for (const std::size_t batch : {384u, 2200u}) {
    CAPTURE(batch);
    auto run = [&] {
      Mlp twin({23, {64, 64}, 1, Act::kRelu, Act::kIdentity}, 2);
      twin.init(5);
      MlpContext ctx(twin, batch);
      simd::Arena arena;
      simd::MatView x = arena.alloc<float>(23, batch), d = arena.alloc<float>(2, batch);
      test::fill_signed(x, 77, 9);
      test::fill_signed(d, 77, 10);
      forward(twin, x, batch, ctx);
      backward(twin, ctx, d, nn::Gradients::kParamsAndInput);
      std::vector<float> out(twin.grads().begin(), twin.grads().end());
      out.insert(out.end(), ctx.input_grad().data,
                 ctx.input_grad().data + 23 * ctx.input_grad().ld);
      return out;
    };
    CHECK(test::with_threads(1, run) == test::with_threads(2, run));
  }
}

TEST_CASE("a context for more samples than the pass, and input-only gradients, give the same") {
  // A context's scratch is sized for max_batch's tasks; a smaller pass (fewer gradient groups)
  // and a pass that wants only dL/dX (no gradient groups written) must give bitwise what a
  // context of the pass's own size gives with both gradients. 2200 samples: 18 chunks in 8
  // groups; 300: 3 chunks in 3; the larger context holds 4096 (32 chunks in 8 groups).
  for (const Precision precision : {Precision::kFp32, Precision::kBf16}) {
    for (const std::size_t batch : {300u, 2200u}) {
      CAPTURE(static_cast<int>(precision));
      CAPTURE(batch);
      Mlp twin({23, {64, 48}, 1, Act::kRelu, Act::kIdentity}, 2);
      twin.init(5);
      simd::Arena arena;
      simd::MatView x = arena.alloc<float>(23, batch), d = arena.alloc<float>(2, batch);
      test::fill_signed(x, 77, 11);
      test::fill_signed(d, 77, 12);
      // Output, dL/dX and (unless input-only) the parameter gradients, first `batch` columns.
      auto pass = [&](std::size_t max_batch, Gradients which) {
        MlpContext ctx(twin, max_batch, Pass::kTraining, precision);
        simd::Arena scratch;
        simd::MatView d_out = scratch.alloc<float>(2, max_batch);  // the context's ld
        for (std::size_t r = 0; r < 2; ++r)
          std::copy(d.row(r), d.row(r) + batch, d_out.row(r));
        forward(twin, x, batch, ctx);
        backward(twin, ctx, d_out, which);
        std::vector<float> out;
        for (std::size_t r = 0; r < 2; ++r)
          out.insert(out.end(), ctx.output().row(r), ctx.output().row(r) + batch);
        for (std::size_t r = 0; r < 23; ++r)
          out.insert(out.end(), ctx.input_grad().row(r), ctx.input_grad().row(r) + batch);
        if (which != Gradients::kInput)
          out.insert(out.end(), twin.grads().begin(), twin.grads().end());
        return out;
      };
      const std::vector<float> own = pass(batch, Gradients::kParamsAndInput);
      CHECK(pass(4096, Gradients::kParamsAndInput) == own);
      for (const std::size_t max_batch : {batch, std::size_t{4096}}) {
        const std::vector<float> input_only = pass(max_batch, Gradients::kInput);
        REQUIRE(input_only.size() == 25 * batch);
        CHECK(std::equal(input_only.begin(), input_only.end(), own.begin()));
      }
    }
  }
}
