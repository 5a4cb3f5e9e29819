#pragma once
// HalfCheetah-v2 as Gym defines it, on batch_env/models/halfcheetah.xml.
//
//   observation (17)  qpos[1:] (8: rootz, rooty, six joint angles) and qvel (9)
//   action (6)        in [-1, 1], the motors' ctrl; gears 120, 90, 60, 120, 60, 30
//   step              frame skip 5 at timestep 0.01: dt = 0.05 s
//   reward            (x_after - x_before) / dt - 0.1 * |a|^2, x = qpos[0]
//   episodes          1000 steps, then truncated; never terminated
//   reset             qpos = qpos0 + U(-0.1, 0.1), qvel = 0.1 * N(0, 1), per coordinate

#include "batch_env/mujoco_batch.hpp"
#include "batch_env/params.hpp"
#include "batch_env/registry.hpp"

#include <filesystem>
#include <memory>

namespace mas::env {

struct HalfCheetahConfig {
  std::size_t num_agents = 16;
  std::size_t episode_steps = 1000;
  double reset_noise = 0.1;
  std::filesystem::path model;  // empty: model_dir() / "halfcheetah.xml"

  // Throws std::invalid_argument naming the offending field and value.
  void validate() const;
};

// The keys halfcheetah.episode_steps and halfcheetah.reset_noise, bound to their fields.
const std::vector<FieldKey<HalfCheetahConfig>>& halfcheetah_keys();

class HalfCheetahTask {
 public:
  static constexpr int kFrameSkip = 5;
  static constexpr double kCtrlCost = 0.1;
  static constexpr int kNq = 9, kNv = 9, kNu = 6;

  // Throws std::invalid_argument if the model does not have the cheetah's dimensions.
  HalfCheetahTask(const HalfCheetahConfig& config, const mjModel* model);

  EnvSpec spec() const;
  double dt() const { return dt_; }
  void reset(const simd::Rng& rng, std::size_t agent, uint32_t episode, mjData* d) const;
  bool step(std::size_t agent, mjData* d, const float* action, const MujocoBatch& batch,
            TaskStep& result) const;
  void observe(std::size_t agent, const mjData* d, float* obs, std::size_t ld) const;
  std::vector<StateArray> state() { return {}; }

 private:
  const mjModel* model_;
  std::size_t episode_steps_;
  double reset_noise_;
  double dt_;
};

using HalfCheetah = MujocoEnv<HalfCheetahTask>;

std::unique_ptr<HalfCheetah> make_halfcheetah(const HalfCheetahConfig& config);
// The registry entry: keys halfcheetah.episode_steps and halfcheetah.reset_noise.
EnvEntry halfcheetah_entry();

}  // namespace mas::env
