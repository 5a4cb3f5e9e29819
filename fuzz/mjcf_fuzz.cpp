// The MJCF-to-environment path. MuJoCo compiles the text (its parser is MuJoCo's, fuzzed here
// only as far as the project calls it); then the project's checks decide whether the model
// is a HalfCheetah or a Reach arm. Compiling must succeed or throw MujocoError, the checks
// must accept or throw std::invalid_argument, and an accepted model must reset and step two
// agents (faults allowed, crashes not).

#include "batch_env/halfcheetah.hpp"
#include "batch_env/mujoco_batch.hpp"
#include "batch_env/reach.hpp"

#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string_view>

namespace {

template <class Task, class Config>
bool try_env(mas::env::MujocoBatch& batch) {
  using namespace mas::env;
  Config config;
  config.num_agents = batch.num_agents();
  config.episode_steps = 3;
  std::unique_ptr<MujocoEnv<Task>> env;
  try {
    Task task(config, batch.model());
    env = std::make_unique<MujocoEnv<Task>>(std::move(task), std::move(batch));
  } catch (const std::invalid_argument&) {
    return false;
  }
  StepOutput out(env->spec(), env->num_agents());
  mas::simd::Arena arena;
  mas::simd::MatView actions = arena.alloc<float>(env->spec().act_dim, env->num_agents());
  env->reset(1, out);
  for (int t = 0; t < 4; ++t) {
    for (std::size_t i = 0; i < actions.rows * actions.ld; ++i)
      actions.data[i] = (t % 2 == 0) ? 0.5f : -1.0f;
    env->step(actions, out);
  }
  return true;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, std::size_t size) {
  using namespace mas::env;
  const std::string_view xml(reinterpret_cast<const char*>(data), size);
  std::unique_ptr<MujocoBatch> batch;
  try {
    batch = std::make_unique<MujocoBatch>(MujocoModel::from_string(xml), 2);
  } catch (const MujocoError&) {
    return 0;
  }
  if (!try_env<HalfCheetahTask, HalfCheetahConfig>(*batch)) try_env<ReachTask, ReachConfig>(*batch);
  return 0;
}
