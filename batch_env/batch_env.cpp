#include "batch_env/batch_env.hpp"

#include "batch_env/halfcheetah.hpp"
#include "batch_env/reach.hpp"
#include "batch_env/toyhop.hpp"

#include <functional>
#include <stdexcept>
#include <utility>

namespace mas::env {

StepOutput::StepOutput(const EnvSpec& spec, std::size_t n) : num_agents(n) {
  obs = arena_.alloc<float>(spec.obs_dim, n);
  final_obs = arena_.alloc<float>(spec.obs_dim, n);
  reward = arena_.alloc<float>(1, n);
  terminated = arena_.alloc<float>(1, n);
  truncated = arena_.alloc<float>(1, n);
  success = arena_.alloc<float>(1, n);
  episode_return = arena_.alloc<float>(1, n);
  episode_length = arena_.alloc<float>(1, n);
}

namespace {

using Factory = std::function<std::unique_ptr<BatchEnv>(std::size_t num_agents)>;

const std::vector<std::pair<std::string, Factory>>& registry() {
  static const std::vector<std::pair<std::string, Factory>> envs = {
      {"toyhop",
       [](std::size_t n) {
         ToyHopConfig config;
         config.num_agents = n;
         return std::make_unique<ToyHop>(config);
       }},
      {"halfcheetah",
       [](std::size_t n) -> std::unique_ptr<BatchEnv> {
         HalfCheetahConfig config;
         config.num_agents = n;
         return make_halfcheetah(config);
       }},
      {"reach",
       [](std::size_t n) -> std::unique_ptr<BatchEnv> {
         ReachConfig config;
         config.num_agents = n;
         return make_reach(config);
       }},
  };
  return envs;
}

}  // namespace

std::vector<std::string> env_names() {
  std::vector<std::string> names;
  for (const auto& [name, factory] : registry()) names.push_back(name);
  return names;
}

std::unique_ptr<BatchEnv> make_env(std::string_view name, std::size_t num_agents) {
  for (const auto& [known, factory] : registry())
    if (known == name) return factory(num_agents);
  std::string known_list;
  for (const auto& known : env_names()) known_list += (known_list.empty() ? "" : ", ") + known;
  throw std::invalid_argument("unknown environment '" + std::string(name) +
                              "'; known environments: " + known_list);
}

}  // namespace mas::env
