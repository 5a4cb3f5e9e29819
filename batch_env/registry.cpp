#include "batch_env/registry.hpp"

#include "batch_env/car.hpp"
#include "batch_env/halfcheetah.hpp"
#include "batch_env/reach.hpp"
#include "batch_env/toyhop.hpp"

#include <stdexcept>

namespace mas::env {

const std::vector<EnvEntry>& env_registry() {
  static const std::vector<EnvEntry> entries = {toyhop_entry(), halfcheetah_entry(), reach_entry(),
                                                car_entry()};
  return entries;
}

const EnvEntry& env_entry(std::string_view name) {
  for (const EnvEntry& e : env_registry())
    if (e.name == name) return e;
  throw std::invalid_argument("unknown environment '" + std::string(name) +
                              "'; known environments: " + join_names(env_names()));
}

std::vector<std::string> env_names() {
  std::vector<std::string> names;
  for (const EnvEntry& e : env_registry())
    names.push_back(e.name);
  return names;
}

EnvParams default_params(std::string_view env_name) {
  return EnvParams(env_entry(env_name).params);
}

std::unique_ptr<BatchEnv> make_env(std::string_view name, std::size_t num_agents,
                                   const EnvParams& params, EnvRole role) {
  const EnvEntry& entry = env_entry(name);
  if (params.specs().empty()) return entry.make(num_agents, EnvParams(entry.params), role);
  if (key_names(params.specs()) != key_names(entry.params))
    throw std::invalid_argument(
        "make_env: " + entry.name + " takes the keys " + join_names(key_names(entry.params)) +
        ", got params with the keys " + join_names(key_names(params.specs())));
  return entry.make(num_agents, params, role);
}

}  // namespace mas::env
