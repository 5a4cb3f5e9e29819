#include "app/config.hpp"

#include <doctest/doctest.h>

#include <algorithm>
#include <filesystem>
#include <sstream>
#include <stdexcept>
#include <string>
#include <variant>
#include <vector>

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
)toml",
                                     {"sac.batch=128", "run.seed=9", "sac.alpha_input=linear"});
  CHECK(c.seed == 9);
  CHECK(c.num_agents == 32);
  CHECK(c.eval_alphas == std::vector<float>{0.0f, 0.25f, 1.0f});
  CHECK(c.env_params.at("toyhop").real("delta_max") == 0.2);
  CHECK(c.sac.mode == AlphaMode::kSampled);
  CHECK(c.sac.alpha.kind == AlphaKind::kGamma);
  CHECK(c.sac.alpha.a == 1.0f);
  CHECK(c.sac.alpha.b == 0.17f);
  CHECK(c.sac.hidden == std::vector<std::size_t>{64, 32});
  CHECK(c.sac.batch == 128);
  CHECK(c.sac.conditioning.input == nn::AlphaInput::kLinear);
}

TEST_CASE("the resolved config reads back to the same config") {
  const TrainConfig a =
      parse_config("[sac]\nalgo = \"sacv1\"\nalpha = 0.5\ntarget_entropy_offset = -2\n", {});
  const std::string text = to_toml(a);
  const TrainConfig b = parse_config(text, {});
  CHECK(to_toml(b) == text);
  CHECK(b.sac.mode == AlphaMode::kLearned);
  CHECK(b.sac.alpha.a == 0.5f);
  CHECK(b.sac.target_entropy_offset == -2.0f);
}

TEST_CASE("mix() and the log feature's eps parse, and read back") {
  const TrainConfig a = parse_config(
      "[sac]\nalgo = \"mas\"\nalpha_dist = \"mix(0.1, proj(1))\"\nalpha_log_eps = 0.1\n", {});
  CHECK(a.sac.alpha.kind == AlphaKind::kProjection);
  CHECK(a.sac.alpha.zero_share == 0.1f);
  CHECK(a.sac.alpha.b == 1.0f);
  CHECK(a.sac.conditioning.eps == 0.1f);
  const std::string text = to_toml(a);
  CHECK(text.find("alpha_dist = \"mix(0.1, proj(1))\"") != std::string::npos);
  CHECK(to_toml(parse_config(text, {})) == text);
  CHECK_THROWS_WITH_AS(
      parse_config("", {"sac.alpha_dist=\"mix(1.5, unif(0, 2))\"", "sac.algo=\"mas\""}),
      doctest::Contains("got 1.5"), std::invalid_argument);
  CHECK_THROWS_WITH_AS(
      parse_config("", {"sac.alpha_dist=\"mix(0.1, mix(0.1, unif(0, 2)))\"", "sac.algo=\"mas\""}),
      doctest::Contains("nests mix()"), std::invalid_argument);
}

TEST_CASE("bad configs fail before any work, naming the key and what it allows") {
  CHECK_THROWS_WITH_AS(parse_config("[run]\nsed = 3\n", {}),
                       doctest::Contains("unknown key 'run.sed'"), std::invalid_argument);
  CHECK_THROWS_WITH_AS(parse_config("[run]\nseed = \"three\"\n", {}),
                       doctest::Contains("run.seed: expected an integer"), std::invalid_argument);
  // A whole number written as a float is named as the float it is.
  CHECK_THROWS_WITH_AS(
      parse_config("[run]\nseed = 8.0\n", {}),
      doctest::Contains("run.seed: expected an integer in [0, 9e+15], got the float 8.0"),
      std::invalid_argument);
  CHECK_THROWS_WITH_AS(parse_config("[toyhop]\nepisode_steps = 8.0\n", {}),
                       doctest::Contains("expected an integer in [1, 16777216], got the float 8.0"),
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(parse_config("[sac]\ngamma = 1.5\n", {}),
                       doctest::Contains("sac.gamma: must be a float in [0, 1], got 1.5"),
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(parse_config("[sac]\nalgo = \"ppo\"\n", {}),
                       doctest::Contains("sac.algo: must be one of sacv0, sacv1, mas, got \"ppo\""),
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(parse_config("[sac]\nalgo = \"mas\"\nalpha_dist = \"beta(1, 2)\"\n", {}),
                       doctest::Contains("unif(lo, hi)"), std::invalid_argument);
  CHECK_THROWS_WITH_AS(parse_config("", {"run.seed"}), doctest::Contains("section.key=value"),
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(parse_config("", {"sac.batch=0"}), doctest::Contains("sac.batch"),
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(parse_config("[run]\nenv = \"carla\"\n", {}),
                       doctest::Contains("run.env: must be one of toyhop"), std::invalid_argument);
  CHECK_THROWS_WITH_AS(parse_config("[run\n", {}, "bad.toml"),
                       doctest::Contains("bad.toml: line 1"), std::invalid_argument);
  CHECK_THROWS_WITH_AS(parse_config("seed = 3\n", {}), doctest::Contains("section"),
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(parse_config("[proj]\nrefresh_every = 0\n", {}),
                       doctest::Contains("proj.refresh_every"), std::invalid_argument);
}

TEST_CASE("alpha distributions take finite parameters in range, named when they are not") {
  auto dist = [](const std::string& d) {
    return parse_config("", {"sac.algo=mas", "sac.alpha_dist=" + d});
  };
  CHECK_THROWS_WITH_AS(dist("fixed(3e38)"),
                       doctest::Contains("alpha must be in [0, 1000000], got 3e38"),
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(dist("unif(0, 1e39)"), doctest::Contains("got 1e39"), std::invalid_argument);
  CHECK_THROWS_WITH_AS(dist("unif(0, 1e999)"), doctest::Contains("got 1e999"),
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(dist("gamma(1e4, 1)"), doctest::Contains("the shape k must be in [0, 1000]"),
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(dist("gamma(1000, 1e5)"), doctest::Contains("the mean k theta"),
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(dist("mix(2, unif(0, 1))"), doctest::Contains("mix's share of zeros"),
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(dist("unif(0, 1.2.3)"), doctest::Contains("\"1.2.3\" is not a number"),
                       std::invalid_argument);
  CHECK(dist("unif(0, 1e6)").sac.alpha.b == 1e6f);
}

TEST_CASE("a key the algorithm does not use is refused where it is set, and names who uses it") {
  auto refused = [](std::vector<std::string> sets, const char* says) {
    CAPTURE(says);
    CHECK_THROWS_WITH_AS(parse_config("", sets), doctest::Contains(says), std::invalid_argument);
  };
  refused({"sac.algo=sacv0", "sac.alpha_dist=gamma(1, 0.17)"},
          "sac.alpha_dist is set, but SACV0 does not use it (MAS's distribution of alpha)");
  refused({"sac.algo=sacv0", "sac.alpha_dist=garbage(("}, "cannot read \"garbage((\"");
  refused({"sac.algo=mas", "sac.alpha=5"}, "sac.alpha is set, but MAS does not use it");
  refused({"sac.algo=sacv0", "sac.target_entropy_offset=1"},
          "sac.target_entropy_offset is set, but SACV0 does not use it");
  refused({"sac.algo=sacv1", "sac.alpha_input=linear"},
          "sac.alpha_input is set, but SACV1 does not use it");
  refused({"sac.algo=mas", "proj.fit_steps=5"}, "proj.fit_steps is set, but MAS does not use it");
  // Set to its default, a key changes nothing and is accepted: config.toml records every key.
  CHECK_NOTHROW(
      parse_config("", {"sac.algo=sacv0", "sac.alpha_dist=unif(0, 2)", "sac.alpha_lr=3e-4"}));
  CHECK_NOTHROW(parse_config("", {"sac.algo=mas", "sac.alpha_dist=proj(1)", "proj.fit_steps=5"}));
  // A recorded config (every key, unused ones at their defaults) reads back as it was.
  for (const char* algo : {"sacv0", "sacv1", "mas"}) {
    CAPTURE(algo);
    const TrainConfig c = parse_config("", {std::string("sac.algo=") + algo});
    CHECK(config_differences(parse_config(to_toml(c), {}), c).empty());
  }
}

TEST_CASE("a minibatch larger than the replay buffer, or than the whole run, is refused") {
  CHECK_THROWS_WITH_AS(parse_config("", {"sac.batch=512", "run.replay_capacity=256"}),
                       doctest::Contains("sac.batch (512) must fit in the replay buffer"),
                       std::invalid_argument);
  // 16 agents step 240 transitions in 15 steps: one short of a minibatch of 256.
  CHECK_THROWS_WITH_AS(
      parse_config("", {"run.num_agents=16", "run.total_steps=240", "sac.batch=256"}),
      doctest::Contains("total_steps (240) ends the run before its first update"),
      std::invalid_argument);
  // 241 transitions take 16 steps of 16 agents: 256, one update.
  CHECK(
      parse_config("", {"run.num_agents=16", "run.total_steps=241", "sac.batch=256"}).total_steps ==
      241);
}

TEST_CASE("--set reads one value, and names a number it cannot read") {
  CHECK_THROWS_WITH_AS(parse_config("", {"run.seed=99999999999999999999"}),
                       doctest::Contains("--set run.seed: cannot read 99999999999999999999"),
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(parse_config("", {"run.seed=3\nrun.env=\"car\""}),
                       doctest::Contains("line break"), std::invalid_argument);
  CHECK_THROWS_WITH_AS(parse_config("", {"run.eval_alphas=[0, 1"}),
                       doctest::Contains("cannot read [0, 1"), std::invalid_argument);
  CHECK(parse_config("", {"run.seed=3 # a comment"}).seed == 3);
  CHECK_THROWS_WITH_AS(parse_config("", {"run.env=to\"y"}),
                       doctest::Contains("must be one of toyhop"), std::invalid_argument);
  CHECK_THROWS_WITH_AS(parse_config("", {"run.env=a\x01b"}), doctest::Contains("--set run.env"),
                       std::invalid_argument);
}

TEST_CASE("every shipped ToyHop config parses") {
  for (const char* name :
       {"mas1", "mas2", "mas3", "mas4", "mas5", "mas6", "mas7", "sacv0_low", "sacv0_reg",
        "sacv0_high", "sacv0_grid", "sacv1_reg", "sacv1_high", "sacv1_low", "sacv1_verylow"}) {
    CAPTURE(name);
    CHECK_NOTHROW(
        load_config(std::string(MAS_SOURCE_DIR) + "/configs/toyhop/" + name + ".toml", {}));
  }
}

TEST_CASE("env keys parse from their environment's section and from --set") {
  const TrainConfig c = parse_config(
      R"toml(
[run]
env = "reach"
[toyhop]
episode_steps = 20
delta_max = 1
[reach]
reward = "sparse"
)toml",
      {"toyhop.delta_max=0.2", "halfcheetah.episode_steps=100", "reach.episode_steps=30"});
  CHECK(c.env == "reach");
  CHECK(c.env_params.at("toyhop").integer("episode_steps") == 20);
  CHECK(c.env_params.at("toyhop").real("delta_max") == 0.2);
  CHECK(c.env_params.at("halfcheetah").integer("episode_steps") == 100);
  CHECK(c.env_params.at("halfcheetah").real("reset_noise") == 0.1);
  CHECK(c.env_params.at("reach").text("reward") == "sparse");
  CHECK(c.env_params.at("reach").integer("episode_steps") == 30);
  // Every registered environment has its keys, at their defaults where nothing set them.
  for (const std::string& name : env::env_names())
    CHECK(c.env_params.contains(name));
  CHECK(TrainConfig{}.env_params.at("reach").text("reward") == "dense");
}

TEST_CASE("an env key out of range or of the wrong type names the key and what it allows") {
  CHECK_THROWS_WITH_AS(parse_config("[toyhop]\nepisode_steps = 0\n", {}, "a.toml"),
                       "a.toml: toyhop.episode_steps: must be an integer in [1, 16777216], got 0",
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(parse_config("", {"toyhop.delta_max=far"}),
                       "--set toyhop.delta_max: expected a float in [1e-06, 1e+06], got \"far\"",
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(
      parse_config("[toyhop]\ndelta_max = [0.1]\n", {}),
      doctest::Contains("toyhop.delta_max: expected a float in [1e-06, 1e+06], got [0.1]"),
      std::invalid_argument);
  CHECK_THROWS_WITH_AS(
      parse_config("[reach]\nreward = \"shaped\"\n", {}),
      doctest::Contains("reach.reward: must be one of dense, sparse, got \"shaped\""),
      std::invalid_argument);
}

TEST_CASE("an unknown env key names the environment's known keys") {
  CHECK_THROWS_WITH_AS(
      parse_config("[toyhop]\ndelta_mx = 0.2\n", {}),
      "config: toyhop.delta_mx: unknown key 'toyhop.delta_mx'; the keys of toyhop: "
      "toyhop.episode_steps, toyhop.delta_max",
      std::invalid_argument);
  CHECK_THROWS_WITH_AS(parse_config("", {"reach.rewards=sparse"}),
                       doctest::Contains("the keys of reach: reach.episode_steps, reach.reward"),
                       std::invalid_argument);
}

TEST_CASE("run.env allows every registered environment") {
  for (const std::string& name : env::env_names())
    CHECK(parse_config("", {"run.env=" + name}).env == name);
}

TEST_CASE("the resolved config with env sections reads back to the same config") {
  const TrainConfig a = parse_config("[run]\nenv = \"halfcheetah\"\n",
                                     {"toyhop.delta_max=0.25", "toyhop.episode_steps=3",
                                      "reach.reward=sparse", "halfcheetah.reset_noise=0"});
  const std::string text = to_toml(a);
  CHECK(text.find("[toyhop]\nepisode_steps = 3\ndelta_max = 0.25\n") != std::string::npos);
  CHECK(text.find("[halfcheetah]\nepisode_steps = 1000\nreset_noise = 0.0\n") != std::string::npos);
  CHECK(text.find("[reach]\nepisode_steps = 50\nreward = \"sparse\"\n") != std::string::npos);
  const TrainConfig b = parse_config(text, {});
  CHECK(to_toml(b) == text);
  REQUIRE(b.env_params.size() == a.env_params.size());
  for (const auto& [name, params] : a.env_params)
    for (const env::ParamSpec& p : params.specs()) {
      CAPTURE(name);
      CAPTURE(p.name);
      CHECK(b.env_params.at(name).value(p.name) == params.value(p.name));
    }
}

TEST_CASE("mas keys lists every env key with its type, default and doc from the registry") {
  const std::vector<std::string> docs = config_key_docs();
  auto line_of = [&](const std::string& key) {
    for (const std::string& line : docs)
      if (line.starts_with(key + " ")) return line;
    return std::string();
  };
  for (const env::EnvEntry& e : env::env_registry())
    for (const env::ParamSpec& p : e.params) {
      const std::string line = line_of(e.name + "." + p.name);
      CAPTURE(e.name + "." + p.name);
      REQUIRE(!line.empty());
      CHECK(line.find(" " + env::param_type_name(p.type) + " ") != std::string::npos);
      CHECK(line.ends_with(p.doc));
    }
  CHECK(line_of("toyhop.delta_max").find(" 0.1 ") != std::string::npos);
  CHECK(line_of("reach.reward").find(" \"dense\" ") != std::string::npos);
  CHECK(line_of("run.env").find("toyhop, halfcheetah, reach") != std::string::npos);
}

TEST_CASE("every config in configs/ parses, with the env values it had before the keys moved") {
  namespace fs = std::filesystem;
  std::vector<fs::path> files;
  for (const auto& e : fs::recursive_directory_iterator(std::string(MAS_SOURCE_DIR) + "/configs"))
    if (e.path().extension() == ".toml") files.push_back(e.path());
  std::sort(files.begin(), files.end());
  CHECK(files.size() >= 40);
  for (const fs::path& file : files) {
    CAPTURE(file.string());
    const TrainConfig c = load_config(file, {});
    CHECK(c.env == file.parent_path().filename().string());
    // What the trainer built the environments with when the keys were TrainConfig fields
    // (toyhop_episode_steps, toyhop_delta_max, reach_reward); the shipped configs set the
    // defaults, and the other keys are new, at their environments' defaults.
    CHECK(c.env_params.at("toyhop").integer("episode_steps") == 10);
    CHECK(static_cast<float>(c.env_params.at("toyhop").real("delta_max")) == 0.1f);
    CHECK(c.env_params.at("reach").text("reward") == "dense");
    for (const auto& [name, params] : c.env_params)
      for (const env::ParamSpec& p : params.specs()) {
        CAPTURE(name + "." + p.name);
        CHECK(params.value(p.name) == p.default_value);
      }
    CHECK(to_toml(parse_config(to_toml(c), {})) == to_toml(c));
  }
}

namespace {

// A value above spec's range, of its type, that a float field holds as it is (every upper
// bound of the learner's keys is positive).
env::ParamValue above(const env::ParamSpec& p) {
  if (p.type == env::ParamType::kInteger) return static_cast<int64_t>(p.hi) + 1;
  return 2 * p.hi + 1;
}

// As TOML writes v.
std::string toml_text(const env::ParamValue& v) {
  if (const auto* i = std::get_if<int64_t>(&v)) return std::to_string(*i);
  std::ostringstream s;
  s.precision(17);
  s << std::get<double>(v);
  return s.str();
}

}  // namespace

TEST_CASE(
    "mas keys lists each schema key once; its default is the config's; a struct refuses "
    "what its key refuses") {
  // Every listed key is one schema entry: run.* / proj.* (train_keys), sac.* (sac_keys), or an
  // environment's (its registry entry).
  std::vector<std::string> schema;
  for (const auto& k : train_keys())
    schema.push_back(k.spec.name);
  for (const env::EnvEntry& e : env::env_registry())
    for (const env::ParamSpec& p : e.params)
      schema.push_back(e.name + "." + p.name);
  for (const auto& k : sac_keys())
    schema.push_back("sac." + k.spec.name);
  std::vector<std::string> listed;
  for (const std::string& line : config_key_docs())
    listed.push_back(line.substr(0, line.find(' ')));
  CHECK(listed == schema);
  const TrainConfig defaults = parse_config("", {});
  for (const std::string& line : config_key_docs()) {
    // The default mas keys prints sets nothing new: it is the default.
    const std::string name = line.substr(0, line.find(' '));
    CAPTURE(line);
    // The columns: name (28), type (13), default (14, or wider), doc.
    std::string value = line.substr(28 + 1 + 13 + 1);
    const char close = value.front() == '"' ? '"' : value.front() == '[' ? ']' : ' ';
    value = value.substr(0, value.find(close, 1) + (close == ' ' ? 0 : 1));
    CHECK(config_differences(defaults, parse_config("", {name + "=" + value})).empty());
  }
  // The bounds of a numeric key are its struct's: set beyond them on a default struct,
  // validate() refuses it by the key's name, and so does the config.
  for (const auto& k : train_keys()) {
    if (k.spec.type != env::ParamType::kInteger && k.spec.type != env::ParamType::kFloat) continue;
    CAPTURE(k.spec.name);
    TrainConfig c;
    k.set(c, above(k.spec));
    const std::string named = k.spec.name + ": must be";
    CHECK_THROWS_WITH_AS(c.validate(), doctest::Contains(named.c_str()), std::invalid_argument);
    CHECK_THROWS_WITH_AS(parse_config("", {k.spec.name + "=" + toml_text(above(k.spec))}),
                         doctest::Contains(named.c_str()), std::invalid_argument);
  }
  for (const auto& k : sac_keys()) {
    if (k.spec.type != env::ParamType::kInteger && k.spec.type != env::ParamType::kFloat) continue;
    CAPTURE(k.spec.name);
    SacKeys keys;
    keys.config.obs_dim = keys.config.act_dim = 1;
    k.set(keys, above(k.spec));
    const std::string named = "sac." + k.spec.name + ": must be";
    CHECK_THROWS_WITH_AS(keys.resolved().validate(), doctest::Contains(named.c_str()),
                         std::invalid_argument);
  }
}
