#include "mas/config.hpp"

#include <doctest/doctest.h>

#include <stdexcept>

using namespace mas;

TEST_CASE("a config file and --set overrides fill every field") {
  const TrainConfig c = parse_config(R"toml(
[run]
seed = 7
num_agents = 32
eval_alphas = [0.0, 0.25, 1]
[toyhop]
delta_max = 0.2
[sac]
algo = "mas"
alpha_dist = "gamma(1, 0.17)"
hidden = [64, 32]
)toml", {"sac.batch=128", "run.seed=9", "sac.alpha_input=linear"});
  CHECK(c.seed == 9);
  CHECK(c.num_agents == 32);
  CHECK(c.eval_alphas == std::vector<float>{0.0f, 0.25f, 1.0f});
  CHECK(c.toyhop_delta_max == 0.2f);
  CHECK(c.sac.mode == AlphaMode::kSampled);
  CHECK(c.sac.alpha.kind == AlphaKind::kGamma);
  CHECK(c.sac.alpha.a == 1.0f);
  CHECK(c.sac.alpha.b == 0.17f);
  CHECK(c.sac.hidden == std::vector<std::size_t>{64, 32});
  CHECK(c.sac.batch == 128);
  CHECK(c.sac.conditioning.input == nn::AlphaInput::kLinear);
}

TEST_CASE("the resolved config reads back to the same config") {
  const TrainConfig a = parse_config("[sac]\nalgo = \"sacv1\"\nalpha = 0.5\ntarget_entropy_offset = -2\n", {});
  const std::string text = to_toml(a);
  const TrainConfig b = parse_config(text, {});
  CHECK(to_toml(b) == text);
  CHECK(b.sac.mode == AlphaMode::kLearned);
  CHECK(b.sac.alpha.a == 0.5f);
  CHECK(b.sac.target_entropy_offset == -2.0f);
}

TEST_CASE("bad configs fail before any work, naming the key and what it allows") {
  CHECK_THROWS_WITH_AS(parse_config("[run]\nsed = 3\n", {}), doctest::Contains("unknown key 'run.sed'"),
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(parse_config("[run]\nseed = \"three\"\n", {}),
                       doctest::Contains("run.seed: expected an integer"), std::invalid_argument);
  CHECK_THROWS_WITH_AS(parse_config("[sac]\ngamma = 1.5\n", {}),
                       doctest::Contains("sac.gamma: must be in [0, 1], got 1.5"), std::invalid_argument);
  CHECK_THROWS_WITH_AS(parse_config("[sac]\nalgo = \"ppo\"\n", {}),
                       doctest::Contains("allowed: sacv0, sacv1, mas"), std::invalid_argument);
  CHECK_THROWS_WITH_AS(parse_config("[sac]\nalgo = \"mas\"\nalpha_dist = \"beta(1, 2)\"\n", {}),
                       doctest::Contains("unif(lo, hi)"), std::invalid_argument);
  CHECK_THROWS_WITH_AS(parse_config("", {"run.seed"}), doctest::Contains("section.key=value"),
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(parse_config("", {"sac.batch=0"}), doctest::Contains("sac.batch"),
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(parse_config("[run]\nenv = \"carla\"\n", {}), doctest::Contains("allowed: toyhop"),
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(parse_config("[run\n", {}, "bad.toml"), doctest::Contains("bad.toml: line 1"),
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(parse_config("seed = 3\n", {}), doctest::Contains("section"),
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(parse_config("[proj]\nrefresh_every = 0\n", {}),
                       doctest::Contains("proj.refresh_every"), std::invalid_argument);
}

TEST_CASE("every shipped ToyHop config parses") {
  for (const char* name : {"mas1", "mas2", "mas3", "mas4", "mas5", "mas6", "mas7", "sacv0_low",
                           "sacv0_reg", "sacv0_high", "sacv0_grid", "sacv1_reg", "sacv1_high",
                           "sacv1_low", "sacv1_verylow"}) {
    CAPTURE(name);
    CHECK_NOTHROW(load_config(std::string(MAS_SOURCE_DIR) + "/configs/toyhop/" + name + ".toml", {}));
  }
}
