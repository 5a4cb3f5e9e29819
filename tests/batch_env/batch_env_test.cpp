#include "batch_env/batch_env.hpp"

#include <doctest/doctest.h>

#include <stdexcept>

using namespace mas::env;

TEST_CASE("make_env builds every registered environment with its spec") {
  for (const auto& name : env_names()) {
    CAPTURE(name);
    auto env = make_env(name, 17);
    CHECK(env->spec().name == name);
    CHECK(env->num_agents() == 17);
    CHECK(env->spec().action_low.size() == env->spec().act_dim);
    CHECK(env->spec().action_high.size() == env->spec().act_dim);
  }
}

TEST_CASE("an unknown environment name throws, naming it and the known ones") {
  CHECK_THROWS_WITH_AS(make_env("toyhoop", 4), doctest::Contains("'toyhoop'"),
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(make_env("toyhoop", 4), doctest::Contains("toyhop"), std::invalid_argument);
}

TEST_CASE("a step output holds one padded column per agent for every field") {
  EnvSpec spec{"x", 3, 2, 10, {-1, -1}, {1, 1}};
  StepOutput out(spec, 17);
  CHECK(out.obs.rows == 3);
  CHECK(out.final_obs.rows == 3);
  for (auto* v : {&out.obs, &out.final_obs, &out.reward, &out.terminated, &out.truncated,
                  &out.episode_return, &out.episode_length}) {
    CHECK(v->cols == 17);
    CHECK(v->ld == mas::simd::padded(17));
  }
}
