// env_trace: steps a batched environment straight through the C++ API and writes what it
// saw, for tests/python/test_vector_env.py to compare bitwise with the Python module.
//
//   env_trace ENV NUM_ENVS SEED ACTIONS_FILE OUT_FILE [KEY=VALUE...]
//
// ACTIONS_FILE: T steps of (NUM_ENVS, act_dim) float32, agent-major. OUT_FILE: reset()'s obs,
// then per step obs, final_obs, reward, terminated, truncated, each agent-major float32
// ((NUM_ENVS, dim) or (NUM_ENVS,)).

#include "batch_env/batch_env.hpp"
#include "batch_env/registry.hpp"

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <iterator>
#include <string>
#include <vector>

namespace {

using mas::env::ParamType;
using mas::env::ParamValue;

ParamValue parse_value(const mas::env::EnvParams& params, const std::string& key,
                       const std::string& text) {
  for (const mas::env::ParamSpec& p : params.specs()) {
    if (p.name != key) continue;
    switch (p.type) {
      case ParamType::kInteger:
        return int64_t{std::stoll(text)};
      case ParamType::kFloat:
        return std::stod(text);
      case ParamType::kBool:
        return text == "true";
      case ParamType::kString:
        return text;
      case ParamType::kIntegerList:
      case ParamType::kFloatList:
        break;  // no environment has a list key; EnvParams::set refuses the text
    }
  }
  return text;  // an unknown key: EnvParams::set refuses it with its message
}

void write_rows(std::ofstream& out, const mas::simd::MatView& m, std::size_t n) {
  for (std::size_t i = 0; i < n; ++i)
    for (std::size_t r = 0; r < m.rows; ++r)
      out.write(reinterpret_cast<const char*>(&m(r, i)), sizeof(float));
}

}  // namespace

int main(int argc, char** argv) try {
  if (argc < 6) {
    std::cerr << "usage: env_trace ENV NUM_ENVS SEED ACTIONS_FILE OUT_FILE [KEY=VALUE...]\n";
    return 2;
  }
  const std::string name = argv[1];
  const auto n = static_cast<std::size_t>(std::stoull(argv[2]));
  const uint64_t seed = std::stoull(argv[3]);
  mas::env::EnvParams params = mas::env::default_params(name);
  for (int k = 6; k < argc; ++k) {
    const std::string arg = argv[k];
    const std::size_t eq = arg.find('=');
    const std::string key = arg.substr(0, eq), value = arg.substr(eq + 1);
    params.set(key, parse_value(params, key, value));
  }
  const auto env = mas::env::make_env(name, n, params);
  const std::size_t act_dim = env->spec().act_dim;
  mas::env::StepOutput out(env->spec(), n);
  mas::simd::Arena arena;
  const mas::simd::MatView actions = arena.alloc<float>(act_dim, n);

  std::ifstream in(argv[4], std::ios::binary);
  const std::vector<char> bytes((std::istreambuf_iterator<char>(in)), {});
  const std::size_t per_step = n * act_dim * sizeof(float);
  if (!in.eof() && !in.good()) throw std::runtime_error("cannot read the actions file");
  const std::size_t steps = per_step ? bytes.size() / per_step : 0;
  const auto* all = reinterpret_cast<const float*>(bytes.data());

  std::ofstream trace(argv[5], std::ios::binary);
  env->reset(seed, out);
  write_rows(trace, out.obs, n);
  for (std::size_t t = 0; t < steps; ++t) {
    for (std::size_t i = 0; i < n; ++i)
      for (std::size_t j = 0; j < act_dim; ++j)
        actions(j, i) = all[(t * n + i) * act_dim + j];
    env->step(actions, out);
    write_rows(trace, out.obs, n);
    write_rows(trace, out.final_obs, n);
    write_rows(trace, out.reward, n);
    write_rows(trace, out.terminated, n);
    write_rows(trace, out.truncated, n);
  }
  if (!trace) throw std::runtime_error(std::string("cannot write ") + argv[5]);
  return 0;
} catch (const std::exception& e) {
  std::cerr << "env_trace: " << e.what() << "\n";
  return 1;
}
