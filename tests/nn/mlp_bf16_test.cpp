// Mlp passes in bf16 (nn/bf16.hpp) against the double-precision Eigen reference, and the
// fallback to fp32 where the build or CPU has no AVX512_BF16.

#include "nn/mlp.hpp"

#include "nn/adam.hpp"

#include "nn/reference.hpp"
#include "simd/random.hpp"
#include "tests/support/finite_difference.hpp"
#include "tests/support/mlp_grads.hpp"
#include "tests/support/numerics.hpp"
#include "tests/support/thread_counts.hpp"

#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <vector>

using namespace mas;
using namespace mas::nn;

namespace {

// The first-order bound on the bf16 forward error of an L-layer network. Layer l's output
// error is at most |W_l| (layer l-1's error) + (2u + u^2 + k_l 2^-24) |W_l| |y_{l-1}| (its
// own products, nn/bf16.hpp), activations being 1-Lipschitz. So every output is off by at
// most sum_l eps_l times the network of absolute values, |W_L| ... |W_1| |X| + the |b|
// terms, with identity activations (each |y_l| is at most that network's layer l); 1.01
// covers the second-order terms.
ref::Matrix<double> forward_error_bound(const Mlp& mlp, const ref::Matrix<double>& x) {
  ref::EigenMlp<double> abs_net(mlp);
  double eps = 0;
  for (std::size_t l = 0; l < abs_net.w.size(); ++l) {
    abs_net.w[l] = abs_net.w[l].cwiseAbs();
    abs_net.b[l] = abs_net.b[l].cwiseAbs();
    abs_net.act[l] = Act::kIdentity;
    eps += 2 * test::kBf16U + test::kBf16U * test::kBf16U +
           double(mlp.layers()[l].in + 2) * test::kFp32U;
  }
  return 1.01 * eps * abs_net.forward(x.cwiseAbs());
}

double scaled_error(const ref::Matrix<double>& a, const ref::Matrix<double>& b) {
  REQUIRE(a.rows() == b.rows());
  REQUIRE(a.cols() == b.cols());
  return (a - b).cwiseAbs().maxCoeff() / std::max(1e-3, b.cwiseAbs().maxCoeff());
}

}  // namespace

TEST_CASE("a bf16 context runs bf16 where the CPU has it, fp32 bitwise otherwise") {
  Mlp mlp({23, {64, 64}, 3, Act::kRelu, Act::kIdentity});
  mlp.init(4);
  const std::size_t batch = 40;
  MlpContext fp32(mlp, batch), bf16(mlp, batch, Pass::kTraining, Precision::kBf16);
  CHECK(fp32.precision() == Precision::kFp32);
  CHECK(bf16.precision() == (bf16_available() ? Precision::kBf16 : Precision::kFp32));
  simd::Arena arena;
  simd::MatView x = arena.alloc<float>(23, batch);
  test::fill_signed(x, 91, 1);
  forward(mlp, x, batch, fp32);
  forward(mlp, x, batch, bf16);
  const ref::Matrix<double> y32 = ref::to_matrix<double>(fp32.output(), batch);
  const ref::Matrix<double> y16 = ref::to_matrix<double>(bf16.output(), batch);
  if (bf16_available())
    CHECK(y32 != y16);  // the bf16 kernel really ran
  else
    CHECK(y32 == y16);
}

TEST_CASE("bf16 forward stays within the bf16 rounding bound of the double reference") {
  if (!bf16_available()) return;
  struct Case {
    MlpSpec spec;
    std::vector<std::size_t> batches;
  };
  const std::vector<Case> cases = {
      {{23, {37, 19}, 3, Act::kRelu, Act::kIdentity}, {1, 15, 16, 17, 256, 1000}},
      {{5, {33}, 12, Act::kTanh, Act::kTanh}, {1, 17, 256}},
      {{23, {256, 256}, 1, Act::kRelu, Act::kIdentity}, {256}},
  };
  for (const Case& c : cases) {
    for (std::size_t batch : c.batches) {
      CAPTURE(c.spec.in);
      CAPTURE(batch);
      Mlp mlp(c.spec);
      mlp.init(3);
      MlpContext ctx(mlp, batch, Pass::kInference, Precision::kBf16);
      MlpContext fp32(mlp, batch, Pass::kInference);
      simd::Arena arena;
      simd::MatView x = arena.alloc<float>(c.spec.in, batch);
      test::fill_signed(x, 91, 2);
      forward(mlp, x, batch, ctx);
      forward(mlp, x, batch, fp32);
      const ref::Matrix<double> xd = ref::to_matrix<double>(x, batch);
      ref::EigenMlp<double> eig(mlp);
      const ref::Matrix<double> y_ref = eig.forward(xd);
      const ref::Matrix<double> err =
          (ref::to_matrix<double>(ctx.output(), batch) - y_ref).cwiseAbs();
      const ref::Matrix<double> bound = forward_error_bound(mlp, xd);
      CHECK((err.array() <= bound.array()).all());
      // bf16 really ran: its error is far above fp32's.
      const double fp32_err =
          (ref::to_matrix<double>(fp32.output(), batch) - y_ref).cwiseAbs().maxCoeff();
      CHECK(err.maxCoeff() > 20 * fp32_err);
    }
  }
}

// The backward pass multiplies by bf16 copies of W, dZ and X (2 products per layer for dW
// and dX, each with relative error <= 2u + u^2 per term), after a forward that is itself off
// by the bound above; a smooth (tanh) network keeps that first order, so gradients are off by
// a few times 2L 2u relative to their scale: 2 x 3 x 2 x 2^-8 = 0.047 for 3 layers.
constexpr double kBackwardScaledBound = 0.047;
// A ReLU network's kinks: a pre-activation within bf16's error of 0 may fall on the other side,
// and its sample's whole gradient through that unit with it. Measured below (2 x 64 x 48,
// batches 300 and 2200): 0.05-0.16; with the masks taken from the wrong layer's pairs, 0.6-1.5.
constexpr double kReluBackwardScaledBound = 0.3;

TEST_CASE("bf16 gradients equal the double reference and its finite differences to bf16 accuracy") {
  if (!bf16_available()) return;
  // 2200 samples: 18 chunks whose gradients sum in kGradientGroups groups.
  for (const std::size_t batch : {300u, 2200u}) {
    CAPTURE(batch);
    Mlp mlp({23, {64, 48}, 3, Act::kTanh, Act::kIdentity});
    mlp.init(8);
    MlpContext ctx(mlp, batch, Pass::kTraining, Precision::kBf16);
    simd::Arena arena;
    simd::MatView x = arena.alloc<float>(23, batch), c = arena.alloc<float>(3, batch);
    test::fill_signed(x, 91, 3);
    test::fill_signed(c, 91, 4);
    // L = sum_ij C_ij Y_ij, so dL/dY = C.
    forward(mlp, x, batch, ctx);
    backward(mlp, ctx, c, nn::Gradients::kParamsAndInput);
    const ref::Matrix<double> xd = ref::to_matrix<double>(x, batch);
    const ref::Matrix<double> cd = ref::to_matrix<double>(c, batch);
    ref::EigenMlp<double> eig(mlp);
    eig.forward(xd);
    const ref::Matrix<double> dx_ref = eig.backward(cd);
    const double dx_err = scaled_error(ref::to_matrix<double>(ctx.input_grad(), batch), dx_ref);
    CHECK(dx_err < kBackwardScaledBound);
    CHECK(dx_err > 1e-4);  // bf16, not fp32 (whose error here is ~1e-6)
    auto loss = [&] { return eig.forward(xd).cwiseProduct(cd).sum(); };
    for (std::size_t l = 0; l < eig.w.size(); ++l) {
      CAPTURE(l);
      const ref::Matrix<double> dw = test::weight_grad(mlp, l);
      CHECK(scaled_error(dw, eig.dw[l]) < kBackwardScaledBound);
      CHECK(scaled_error(test::bias_grad(mlp, l), eig.db[l]) < kBackwardScaledBound);
      // Central differences of the double network on a sample of weights, relative to the
      // layer's largest gradient: they check the reference itself, so the first batch does;
      // the grouped sums of the second are held against the reference above.
      if (batch != 300) continue;
      const double scale = std::max(1e-3, eig.dw[l].cwiseAbs().maxCoeff());
      for (Eigen::Index i = 0; i < eig.w[l].size(); i += 7) {
        const double fd = test::central_difference(eig.w[l](i), 1e-6, loss);
        REQUIRE(std::fabs(dw(i) - fd) / scale < kBackwardScaledBound);
      }
    }
  }
}

namespace {
// A bf16 twin's forward and backward passes over batch samples of 23 inputs (dL/dY = C, every
// gradient) against each member's double reference: each member's dW and db, and dX summed over
// the members, within `bound` (scaled_error).
void check_twin_gradients(Mlp& twin, std::size_t batch, uint64_t seed, double bound) {
  MlpContext ctx(twin, batch, Pass::kTraining, Precision::kBf16);
  simd::Arena arena;
  simd::MatView x = arena.alloc<float>(23, batch), c = arena.alloc<float>(2 * 3, batch);
  test::fill_signed(x, seed, 3);
  test::fill_signed(c, seed, 4);
  forward(twin, x, batch, ctx);
  backward(twin, ctx, c, nn::Gradients::kParamsAndInput);
  const ref::Matrix<double> xd = ref::to_matrix<double>(x, batch);
  const ref::Matrix<double> cd = ref::to_matrix<double>(c, batch);
  ref::Matrix<double> dx_ref = ref::Matrix<double>::Zero(23, static_cast<Eigen::Index>(batch));
  for (std::size_t k = 0; k < 2; ++k) {
    CAPTURE(k);
    ref::EigenMlp<double> eig(twin, k);
    eig.forward(xd);
    dx_ref += eig.backward(cd.middleRows(static_cast<Eigen::Index>(3 * k), 3));
    for (std::size_t l = 0; l < eig.w.size(); ++l) {
      CAPTURE(l);
      CHECK(scaled_error(test::weight_grad(twin, l, k), eig.dw[l]) < bound);
      CHECK(scaled_error(test::bias_grad(twin, l, k), eig.db[l]) < bound);
    }
  }
  CHECK(scaled_error(ref::to_matrix<double>(ctx.input_grad(), batch), dx_ref) < bound);
}
}  // namespace

TEST_CASE("a bf16 twin's gradients equal each member's double reference to bf16 accuracy") {
  // The members' and chunks' packed operands (the forward pass's pairs that dW's X^T is taken
  // from at these batches) must not be crossed. Odd hidden widths leave half-filled pair rows.
  if (!bf16_available()) return;
  for (const std::size_t batch : {17u, 300u}) {
    CAPTURE(batch);
    Mlp twin({23, {33, 41}, 3, Act::kTanh, Act::kIdentity}, 2);
    twin.init(12);
    check_twin_gradients(twin, batch, 93, kBackwardScaledBound);
  }
}

TEST_CASE("a bf16 ReLU twin's gradients follow the double reference") {
  // A ReLU layer's backward step takes relu'(Y) from the pairs of Y its forward product packed
  // where they last until backward() (batch 300: every task one chunk; the learner's own
  // layers), and from fp32 Y where they do not (2200: 18 chunks in 8 groups).
  if (!bf16_available()) return;
  for (const std::size_t batch : {300u, 2200u}) {
    CAPTURE(batch);
    Mlp twin({23, {64, 48}, 3, Act::kRelu, Act::kIdentity}, 2);
    twin.init(10);
    check_twin_gradients(twin, batch, 95, kReluBackwardScaledBound);
  }
}

TEST_CASE("bf16 passes are bitwise the same on 1 and 2 threads") {
  if (!bf16_available()) return;
  for (std::size_t members : {1u, 2u}) {
    CAPTURE(members);
    for (const std::size_t batch : {384u, 2200u}) {
      CAPTURE(batch);
      auto run = [&] {
        Mlp mlp({23, {256, 256}, 1, Act::kRelu, Act::kIdentity}, members);
        mlp.init(5);
        MlpContext ctx(mlp, batch, Pass::kTraining, Precision::kBf16);
        simd::Arena arena;
        simd::MatView x = arena.alloc<float>(23, batch), d = arena.alloc<float>(members, batch);
        test::fill_signed(x, 91, 5);
        test::fill_signed(d, 91, 6);
        forward(mlp, x, batch, ctx);
        backward(mlp, ctx, d, nn::Gradients::kParamsAndInput);
        std::vector<float> out(mlp.grads().begin(), mlp.grads().end());
        out.insert(out.end(), ctx.output().data, ctx.output().data + members * ctx.output().ld);
        out.insert(out.end(), ctx.input_grad().data,
                   ctx.input_grad().data + 23 * ctx.input_grad().ld);
        return out;
      };
      CHECK(test::with_threads(1, run) == test::with_threads(2, run));
    }
  }
}

namespace {

constexpr bool kCallingThread = false;  // PackedWeights::pack's `parallel`

// Every packed copy of `a`, whole rows with their padding, equals `b`'s.
bool same_packs(const Mlp& mlp, const PackedWeights& a, const PackedWeights& b) {
  auto same = [](const PackedWeights::Bf16View& x, const PackedWeights::Bf16View& y) {
    return x.rows == y.rows && x.ld == y.ld && std::equal(x.data, x.data + x.rows * x.ld, y.data);
  };
  for (std::size_t l = 0; l < mlp.layers().size(); ++l)
    if (!same(a.rows(l), b.rows(l)) || !same(a.transposed(l), b.transposed(l))) return false;
  return true;
}

}  // namespace

TEST_CASE("passes that read packed weights give what passes packing their own give, bit for bit") {
  if (!bf16_available()) return;
  for (const std::size_t in : {1u, 17u, 40u}) {
    for (const std::size_t batch : {1u, 17u, 300u}) {
      CAPTURE(in);
      CAPTURE(batch);
      Mlp twin({in, {33, 16}, 3, Act::kRelu, Act::kTanh}, 2);
      twin.init(9);
      PackedWeights packed(twin, TransposedLayers::kAll);
      packed.pack(twin, kCallingThread);
      simd::Arena arena;
      simd::MatView x = arena.alloc<float>(in, batch), d = arena.alloc<float>(6, batch);
      test::fill_signed(x, 19, 1);
      test::fill_signed(d, 19, 2);
      auto run = [&](const PackedWeights* weights) {
        MlpContext ctx(twin, batch, Pass::kTraining, Precision::kBf16, weights);
        forward(twin, x, batch, ctx);
        backward(twin, ctx, d, Gradients::kParamsAndInput);
        std::vector<float> out(twin.grads().begin(), twin.grads().end());
        out.insert(out.end(), ctx.output().data, ctx.output().data + 6 * ctx.output().ld);
        out.insert(out.end(), ctx.input_grad().data,
                   ctx.input_grad().data + in * ctx.input_grad().ld);
        return out;
      };
      CHECK(run(&packed) == run(nullptr));
      // The passes read the copies as they are: a change not repacked shows.
      for (float& p : twin.params())
        p *= 1.5f;
      CHECK(run(&packed) != run(nullptr));
    }
  }
}

TEST_CASE("Adam and Polyak passes leave packed weights as a fresh packing of what they wrote") {
  if (!bf16_available()) return;
  // Below 64K floats a pass is one chunk; above, chunks of 8192 floats end inside rows (ldw
  // 304 and 48), on both threads. Layer widths hit the register and tile tails.
  for (const MlpSpec& spec : {MlpSpec{17, {33, 16}, 3}, MlpSpec{37, {300, 300}, 5}}) {
    CAPTURE(spec.hidden[0]);
    Mlp twin(spec, 2), source(spec, 2);
    twin.init(3);
    source.init(4);
    for (std::size_t i = 0; i < twin.size(); ++i)
      twin.grads()[i] = 0.01f * static_cast<float>(i % 17) - 0.08f;
    PackedWeights packed(twin, TransposedLayers::kAboveFirst),
        fresh(twin, TransposedLayers::kAboveFirst);
    packed.pack(twin, kCallingThread);
    Adam adam(twin);
    test::with_threads(2, [&] { adam.step(twin, &packed); });
    fresh.pack(twin, kCallingThread);
    CHECK(same_packs(twin, packed, fresh));
    test::with_threads(2, [&] { polyak_update(0.3f, source, twin, &packed); });
    fresh.pack(twin, kCallingThread);
    CHECK(same_packs(twin, packed, fresh));
  }
}
