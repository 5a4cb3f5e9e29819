#include "batch_env/toyhop.hpp"

#include "simd/random.hpp"
#include "tests/support/thread_counts.hpp"

#include <doctest/doctest.h>

#include <cmath>
#include <stdexcept>
#include <vector>

using namespace mas;
using namespace mas::env;

namespace {

ToyHopConfig config_for(std::size_t n) {
  ToyHopConfig c;
  c.num_agents = n;
  return c;
}

// Actions in [-1.25, 1.25] so that clipping is exercised too.
void random_actions(simd::MatView actions, uint32_t step) {
  simd::fill_uniform(simd::Rng{99}, {1, step}, actions);
  for (std::size_t r = 0; r < actions.rows; ++r)
    for (std::size_t i = 0; i < actions.ld; ++i)
      actions(r, i) = 2.5f * actions(r, i) - 1.25f;
}

std::vector<std::array<float, 2>> as_pairs(const simd::MatView& actions) {
  std::vector<std::array<float, 2>> pairs(actions.cols);
  for (std::size_t i = 0; i < actions.cols; ++i)
    pairs[i] = {actions(0, i), actions(1, i)};
  return pairs;
}

}  // namespace

TEST_CASE("batched ToyHop equals the scalar reference for 1, 15, 16, 17 and 4097 agents") {
  for (std::size_t n : {1u, 15u, 16u, 17u, 4097u}) {
    CAPTURE(n);
    ToyHop env(config_for(n));
    ToyHopReference reference(config_for(n));
    StepOutput out(env.spec(), n);
    simd::Arena arena;
    simd::MatView actions = arena.alloc<float>(2, n);
    env.reset(1, out);
    reference.reset();
    std::vector<ToyHopReference::Step> expect;
    for (uint32_t t = 0; t < 25; ++t) {  // two and a half episodes: auto-reset included
      random_actions(actions, t);
      env.step(actions, out);
      reference.step(as_pairs(actions), expect);
      for (std::size_t i = 0; i < n; ++i) {
        const auto& e = expect[i];
        for (std::size_t k = 0; k < 2; ++k) {
          REQUIRE(out.obs(k, i) == doctest::Approx(e.obs[k]).epsilon(1e-5).scale(1.0));
          REQUIRE(out.final_obs(k, i) == doctest::Approx(e.final_obs[k]).epsilon(1e-5).scale(1.0));
        }
        REQUIRE(out.reward(0, i) == doctest::Approx(e.reward).epsilon(1e-5).scale(1.0));
        REQUIRE(out.episode_return(0, i) ==
                doctest::Approx(e.episode_return).epsilon(1e-5).scale(1.0));
        REQUIRE(out.episode_length(0, i) == static_cast<float>(e.episode_length));
        REQUIRE((out.terminated(0, i) == 1.0f) == e.terminated);
        REQUIRE((out.truncated(0, i) == 1.0f) == e.truncated);
      }
    }
    CHECK(env.fault_count() == 0);
  }
}

TEST_CASE("the optimal policy earns the analytic optimal return") {
  for (auto [steps, delta] : {std::pair{10u, 0.1f}, {10u, 1.0f}, {3u, 0.5f}}) {
    ToyHopConfig c = config_for(33);
    c.episode_steps = steps;
    c.delta_max = delta;
    ToyHop env(c);
    StepOutput out(env.spec(), c.num_agents);
    simd::Arena arena;
    simd::MatView actions = arena.alloc<float>(2, c.num_agents);
    std::fill(actions.row(1), actions.row(1) + actions.ld, 1.0f);  // theta = 0, delta = max
    env.reset(0, out);
    for (std::size_t t = 0; t < steps; ++t)
      env.step(actions, out);
    for (std::size_t i = 0; i < c.num_agents; ++i) {
      REQUIRE(out.truncated(0, i) == 1.0f);
      REQUIRE(out.episode_return(0, i) == doctest::Approx(c.optimal_return()).epsilon(1e-5));
    }
  }
  CHECK(ToyHopConfig{}.optimal_return() == doctest::Approx(3.85).epsilon(1e-6));
}

TEST_CASE("auto-reset keeps the final observation and starts the next episode at the origin") {
  ToyHopConfig c = config_for(20);
  c.episode_steps = 2;
  ToyHop env(c);
  StepOutput out(env.spec(), c.num_agents);
  simd::Arena arena;
  simd::MatView actions = arena.alloc<float>(2, c.num_agents);
  std::fill(actions.row(1), actions.row(1) + actions.ld, 1.0f);
  env.reset(0, out);
  env.step(actions, out);
  CHECK(out.truncated(0, 5) == 0.0f);
  CHECK(out.obs(0, 5) == doctest::Approx(0.1f));
  CHECK(out.final_obs(0, 5) == doctest::Approx(0.1f));
  env.step(actions, out);
  CHECK(out.truncated(0, 5) == 1.0f);
  CHECK(out.terminated(0, 5) == 0.0f);
  CHECK(out.final_obs(0, 5) == doctest::Approx(0.2f));
  CHECK(out.final_obs(1, 5) == doctest::Approx(0.0f).scale(1.0));
  CHECK(out.obs(0, 5) == 0.0f);
  CHECK(out.obs(1, 5) == 0.0f);
  CHECK(out.reward(0, 5) == doctest::Approx(0.04f));
  CHECK(out.episode_return(0, 5) == doctest::Approx(0.05f));
  env.step(actions, out);
  CHECK(out.truncated(0, 5) == 0.0f);
  CHECK(out.episode_length(0, 5) == 1.0f);
  CHECK(out.episode_return(0, 5) == doctest::Approx(0.01f));
}

TEST_CASE("a NaN action ends only that agent's episode and is counted") {
  ToyHop env(config_for(17));
  StepOutput out(env.spec(), 17);
  simd::Arena arena;
  simd::MatView actions = arena.alloc<float>(2, 17);
  std::fill(actions.row(1), actions.row(1) + actions.ld, 1.0f);
  env.reset(0, out);
  env.step(actions, out);
  actions(0, 16) = NAN;
  env.step(actions, out);
  CHECK(env.fault_count() == 1);
  CHECK(out.truncated(0, 16) == 1.0f);
  CHECK(out.faulted(0, 16) == 1.0f);
  CHECK(out.reward(0, 16) == 0.0f);
  CHECK(out.final_obs(0, 16) == doctest::Approx(0.1f));  // the observation it stepped from
  CHECK(out.obs(0, 16) == 0.0f);
  for (std::size_t i = 0; i < 16; ++i) {
    CHECK(out.truncated(0, i) == 0.0f);
    CHECK(out.faulted(0, i) == 0.0f);
    CHECK(out.obs(0, i) == doctest::Approx(0.2f));
  }
  env.reset(0, out);
  CHECK(env.fault_count() == 0);
}

TEST_CASE("ToyHop steps bitwise the same on 1 and 2 threads") {
  const std::size_t n = 3 * ToyHop::kChunk + 5;
  auto run = [&] {
    ToyHop env(config_for(n));
    StepOutput out(env.spec(), n);
    simd::Arena arena;
    simd::MatView actions = arena.alloc<float>(2, n);
    env.reset(3, out);
    std::vector<float> trace;
    for (uint32_t t = 0; t < 12; ++t) {
      random_actions(actions, t);
      env.step(actions, out);
      trace.insert(trace.end(), out.obs.data, out.obs.data + 2 * out.obs.ld);
      trace.insert(trace.end(), out.episode_return.data, out.episode_return.data + n);
    }
    return trace;
  };
  CHECK(test::with_threads(1, run) == test::with_threads(2, run));
}

TEST_CASE("invalid ToyHop settings throw with the value named") {
  ToyHopConfig c;
  c.num_agents = 0;
  CHECK_THROWS_WITH_AS(ToyHop{c}, doctest::Contains("num_agents must be in [1"),
                       std::invalid_argument);
  c = ToyHopConfig{};
  c.delta_max = -0.5f;
  CHECK_THROWS_WITH_AS(
      ToyHop{c}, doctest::Contains("toyhop.delta_max: must be a float in [1e-06, 1e+06], got -0.5"),
      std::invalid_argument);
  c = ToyHopConfig{};
  c.episode_steps = 0;
  CHECK_THROWS_WITH_AS(ToyHop{c}, doctest::Contains("episode_steps"), std::invalid_argument);
  CHECK_THROWS_AS(make_env("toyhop", 0), std::invalid_argument);
}
