#include "batch_env/batch_env.hpp"
#include "batch_env/registry.hpp"

#include "batch_env/halfcheetah.hpp"
#include "batch_env/toyhop.hpp"

#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>
#include <variant>
#include <vector>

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

TEST_CASE("a step output holds one row per declared episode metric, none without any") {
  EnvSpec spec{"x", 3, 2, 10, {-1, -1}, {1, 1}};
  CHECK(StepOutput(spec, 17).metrics.rows == 0);
  spec.episode_metrics = {"distance", "collisions"};
  StepOutput out(spec, 17);
  CHECK(out.metrics.rows == 2);
  CHECK(out.metrics.cols == 17);
  CHECK(out.metrics.ld == mas::simd::padded(17));
}

TEST_CASE("every registry entry's keys have defaults inside their ranges and choices") {
  const std::vector<std::string> names = env_names();
  for (const char* name : {"toyhop", "halfcheetah", "reach"})
    CHECK(std::find(names.begin(), names.end(), name) != names.end());
  REQUIRE(names.size() == env_registry().size());
  for (const EnvEntry& entry : env_registry()) {
    CAPTURE(entry.name);
    CHECK(env_entry(entry.name).name == entry.name);
    for (const ParamSpec& p : entry.params) {
      CAPTURE(p.name);
      CHECK(!p.doc.empty());
      CHECK(p.lo <= p.hi);
      switch (p.type) {
        case ParamType::kInteger: {
          REQUIRE(std::holds_alternative<int64_t>(p.default_value));
          const auto v = static_cast<double>(std::get<int64_t>(p.default_value));
          CHECK((v >= p.lo && v <= p.hi));
          break;
        }
        case ParamType::kFloat: {
          REQUIRE(std::holds_alternative<double>(p.default_value));
          const double v = std::get<double>(p.default_value);
          CHECK((v >= p.lo && v <= p.hi));
          break;
        }
        case ParamType::kString: {
          REQUIRE(std::holds_alternative<std::string>(p.default_value));
          const std::string& v = std::get<std::string>(p.default_value);
          CHECK((p.choices.empty() ||
                 std::find(p.choices.begin(), p.choices.end(), v) != p.choices.end()));
          break;
        }
        case ParamType::kBool:
          CHECK(std::holds_alternative<bool>(p.default_value));
          break;
      }
    }
    // A key never set reads as its default.
    const EnvParams params = default_params(entry.name);
    REQUIRE(params.specs().size() == entry.params.size());
    for (const ParamSpec& p : entry.params)
      CHECK(params.value(p.name) == p.default_value);
  }
}

TEST_CASE("the registry's defaults are the environments' own defaults") {
  const EnvParams toyhop = default_params("toyhop");
  CHECK(toyhop.integer("episode_steps") == 10);
  CHECK(toyhop.real("delta_max") == 0.1);
  auto env = make_env("toyhop", 3);
  CHECK(env->spec().max_episode_steps == ToyHopConfig{}.episode_steps);
  CHECK(env->spec().action_high[1] == ToyHopConfig{}.delta_max);
  CHECK(default_params("halfcheetah").integer("episode_steps") == 1000);
  CHECK(default_params("halfcheetah").real("reset_noise") == HalfCheetahConfig{}.reset_noise);
  CHECK(default_params("reach").integer("episode_steps") == 50);
  CHECK(default_params("reach").text("reward") == "dense");
}

TEST_CASE("make_env builds an environment from the values of its keys") {
  EnvParams params = default_params("toyhop");
  params.set("episode_steps", 4);
  params.set("delta_max", 0.5);
  auto env = make_env("toyhop", 5, params, EnvRole::kEval);
  CHECK(env->spec().max_episode_steps == 4);
  CHECK(env->spec().action_high[1] == 0.5f);

  EnvParams reach = default_params("reach");
  reach.set("episode_steps", 7);
  CHECK(make_env("reach", 2, reach)->spec().max_episode_steps == 7);
}

TEST_CASE("make_env refuses another environment's keys, naming both sets") {
  CHECK_THROWS_WITH_AS(
      make_env("reach", 2, default_params("toyhop")),
      doctest::Contains("reach takes the keys episode_steps, reward, got params with "
                        "the keys episode_steps, delta_max"),
      std::invalid_argument);
}

TEST_CASE(
    "an env key set to a wrong type, out of range or unknown names the key and what it allows") {
  EnvParams params = default_params("toyhop");
  CHECK_THROWS_WITH_AS(params.set("episode_steps", 0),
                       "episode_steps: must be an integer in [1, 16777216], got 0",
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(params.set("episode_steps", 2.5),
                       "episode_steps: expected an integer in [1, 16777216], got 2.5",
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(params.set("delta_max", std::string("far")),
                       "delta_max: expected a float in [1e-06, 1e+06], got \"far\"",
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(params.set("delta_max", 2e6),
                       "delta_max: must be a float in [1e-06, 1e+06], got 2e+06",
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(params.set("delta_mx", 0.2),
                       "delta_mx: unknown key; known keys: episode_steps, delta_max",
                       std::invalid_argument);
  EnvParams reach = default_params("reach");
  CHECK_THROWS_WITH_AS(reach.set("reward", std::string("shaped")),
                       "reward: must be one of dense, sparse, got \"shaped\"",
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(reach.set("reward", true), "reward: expected one of dense, sparse, got true",
                       std::invalid_argument);
  // A refused value leaves the key as it was.
  CHECK(params.integer("episode_steps") == 10);
  CHECK(params.real("delta_max") == 0.1);
  CHECK(reach.text("reward") == "dense");
}

TEST_CASE("a float key takes an integer, and the typed readers refuse another type") {
  EnvParams params = default_params("toyhop");
  params.set("delta_max", int64_t{2});
  CHECK(std::holds_alternative<double>(params.value("delta_max")));
  CHECK(params.real("delta_max") == 2.0);
  CHECK(params.real("episode_steps") == 10.0);
  CHECK_THROWS_WITH_AS(params.integer("delta_max"), doctest::Contains("delta_max"),
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(params.text("episode_steps"), doctest::Contains("episode_steps"),
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(params.flag("nothing"), doctest::Contains("unknown key"),
                       std::invalid_argument);
}

TEST_CASE("params of a bool key and of an unbounded float say what they allow") {
  EnvParams params(
      {{.name = "mirror", .type = ParamType::kBool, .default_value = false, .doc = "d"},
       {.name = "gain", .type = ParamType::kFloat, .default_value = 1.0, .doc = "d"}});
  params.set("mirror", true);
  CHECK(params.flag("mirror"));
  CHECK_THROWS_WITH_AS(params.set("mirror", int64_t{1}), "mirror: expected true or false, got 1",
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(params.set("gain", std::nan("")), "gain: must be a finite float, got nan",
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(
      EnvParams(
          {{.name = "gain", .type = ParamType::kFloat, .default_value = 5.0, .doc = "d", .hi = 1}}),
      "gain: the default must be a float in [-1e+300, 1], got 5.0", std::invalid_argument);
}
