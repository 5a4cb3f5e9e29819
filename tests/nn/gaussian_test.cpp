#include "nn/gaussian.hpp"

#include "nn/reference.hpp"

#include "simd/random.hpp"
#include "tests/support/finite_difference.hpp"
#include "tests/support/thread_counts.hpp"

#include <doctest/doctest.h>

#include <cmath>
#include <stdexcept>
#include <vector>

using namespace mas;
using namespace mas::nn;

namespace {

// The double-precision definition (nn/reference.hpp) for sample i.
struct HeadRef {
  std::vector<double> action;
  double log_prob = 0;
};
HeadRef head_ref(const std::vector<double>& mu, const std::vector<double>& raw,
                 const std::vector<double>& eps, LogStdBounds b) {
  const auto a = static_cast<Eigen::Index>(mu.size());
  ref::Vector<double> head(2 * a), e(a);
  for (Eigen::Index j = 0; j < a; ++j) {
    head(j) = mu[j];
    head(a + j) = raw[j];
    e(j) = eps[j];
  }
  const auto s = ref::squashed_gaussian<double>(head, e, b);
  return {std::vector<double>(s.action.data(), s.action.data() + a), s.log_prob};
}

struct Inputs {
  simd::Arena arena;
  simd::MatView head, eps;
  Inputs(std::size_t act, std::size_t batch, float mu_scale) {
    head = arena.alloc<float>(2 * act, batch);
    eps = arena.alloc<float>(act, batch);
    simd::fill_uniform(simd::Rng{8}, {1, 0}, head);
    simd::fill_normal(simd::Rng{8}, {2, 0}, eps);
    for (std::size_t j = 0; j < 2 * act; ++j)
      for (std::size_t i = 0; i < head.ld; ++i)
        head(j, i) = (j < act ? mu_scale : 3.0f) * (2.0f * head(j, i) - 1.0f);
  }
  std::vector<double> column(const simd::MatView& v, std::size_t r0, std::size_t n,
                             std::size_t i) const {
    std::vector<double> c;
    for (std::size_t r = r0; r < r0 + n; ++r)
      c.push_back(v(r, i));
    return c;
  }
};

}  // namespace

TEST_CASE("the stable log-probability equals its closed form, also far out on the tanh tails") {
  for (std::size_t act : {1u, 3u, 6u}) {
    for (std::size_t batch : {1u, 15u, 16u, 17u, 256u, 1000u}) {
      for (float mu_scale : {1.0f, 12.0f}) {
        CAPTURE(act);
        CAPTURE(batch);
        CAPTURE(mu_scale);
        Inputs in(act, batch, mu_scale);
        SquashedGaussian head(act, batch);
        head.sample(in.head, in.eps, batch);
        for (std::size_t i = 0; i < batch; ++i) {
          const HeadRef r = head_ref(in.column(in.head, 0, act, i), in.column(in.head, act, act, i),
                                     in.column(in.eps, 0, act, i), head.bounds());
          REQUIRE(std::isfinite(head.log_prob()(0, i)));
          REQUIRE(head.log_prob()(0, i) ==
                  doctest::Approx(r.log_prob).epsilon(1e-5).scale(std::fabs(r.log_prob) + 10.0));
          // Float rounding of exp, sigma eps, mu + sigma eps and tanh: a few ulps of
          // |mu| + |u|, times tanh' <= 1.
          for (std::size_t j = 0; j < act; ++j)
            REQUIRE(std::fabs(head.action()(j, i) - r.action[j]) <=
                    6e-7 * (1.0 + std::fabs(in.head(j, i)) + std::fabs(std::atanh(r.action[j]))));
        }
      }
    }
  }
}

TEST_CASE("the deterministic action is tanh of the mean") {
  Inputs in(3, 17, 2.0f);
  SquashedGaussian head(3, 17);
  head.deterministic(in.head, 17);
  for (std::size_t j = 0; j < 3; ++j)
    for (std::size_t i = 0; i < 17; ++i)
      CHECK(head.action()(j, i) == doctest::Approx(std::tanh(in.head(j, i))).epsilon(1e-6));
}

TEST_CASE("the log-std stays inside its bounds for any raw output") {
  simd::Arena arena;
  simd::MatView h = arena.alloc<float>(2, 3), eps = arena.alloc<float>(1, 3);
  h(1, 0) = -1e4f;
  h(1, 1) = 0.0f;
  h(1, 2) = 1e4f;
  for (std::size_t i = 0; i < 3; ++i)
    eps(0, i) = 1.0f;
  SquashedGaussian head(1, 3, {-5.0f, 2.0f});
  head.sample(h, eps, 3);
  // With mu = 0 and eps = 1: u = sigma, so the action reveals sigma = exp(log_std).
  CHECK(std::atanh(double(head.action()(0, 0))) == doctest::Approx(std::exp(-5.0)).epsilon(1e-3));
  CHECK(std::atanh(double(head.action()(0, 1))) == doctest::Approx(std::exp(-1.5)).epsilon(1e-4));
  CHECK(std::atanh(double(head.action()(0, 2))) == doctest::Approx(std::exp(2.0)).epsilon(1e-2));
}

TEST_CASE("head gradients match finite differences of the double-precision definition") {
  const std::size_t act = 3, batch = 17;
  Inputs in(act, batch, 1.5f);
  SquashedGaussian head(act, batch);
  head.sample(in.head, in.eps, batch);
  simd::Arena arena;
  simd::MatView g_a = arena.alloc<float>(act, batch), g_lp = arena.alloc<float>(1, batch),
                d_head = arena.alloc<float>(2 * act, batch);
  simd::fill_normal(simd::Rng{9}, {3, 0}, g_a);
  simd::fill_normal(simd::Rng{9}, {4, 0}, g_lp);
  head.backward(g_a, g_lp, d_head);

  const double h = 1e-6;
  for (std::size_t i = 0; i < batch; ++i) {
    std::vector<double> mu = in.column(in.head, 0, act, i), raw = in.column(in.head, act, act, i);
    const std::vector<double> eps = in.column(in.eps, 0, act, i);
    auto loss = [&] {
      const HeadRef r = head_ref(mu, raw, eps, head.bounds());
      double l = g_lp(0, i) * r.log_prob;
      for (std::size_t j = 0; j < act; ++j)
        l += g_a(j, i) * r.action[j];
      return l;
    };
    for (std::size_t j = 0; j < 2 * act; ++j) {
      const double fd = test::central_difference(j < act ? mu[j] : raw[j - act], h, loss);
      REQUIRE(d_head(j, i) == doctest::Approx(fd).epsilon(1e-4).scale(1.0));
    }
  }
}

TEST_CASE("sampling is bitwise the same on 1 and 2 threads") {
  const std::size_t act = 6, batch = 1000;
  auto run = [&] {
    Inputs in(act, batch, 2.0f);
    SquashedGaussian head(act, batch);
    head.sample(in.head, in.eps, batch);
    std::vector<float> out(head.action().data, head.action().data + act * head.action().ld);
    out.insert(out.end(), head.log_prob().data, head.log_prob().data + batch);
    return out;
  };
  CHECK(test::with_threads(1, run) == test::with_threads(2, run));
}

TEST_CASE("a head without actions or with inverted bounds throws, naming the value") {
  CHECK_THROWS_WITH_AS(SquashedGaussian(0, 4), doctest::Contains("got 0"), std::invalid_argument);
  CHECK_THROWS_WITH_AS(SquashedGaussian(2, 4, {2.0f, -5.0f}), doctest::Contains("lo < hi"),
                       std::invalid_argument);
}
