#pragma once
// Reach, a Panda-Reach-like task (panda-gym's PandaReach) on batch_env/models/reach.xml.
//
//   observation (9)  end-effector position (3), its velocity (3), the goal (3); world frame,
//                    origin at the workspace centre on the table top
//   action (3)       in [-1, 1]: an end-effector displacement of 0.05 m * a, whose target
//                    z is clipped at >= 0
//   control          damped least-squares inverse kinematics turns the target into joint
//                    targets q + J^T (J J^T + lambda^2 I)^-1 (target - ee), clipped to the
//                    joint ranges, which the joint position servos track for 20 substeps of
//                    0.002 s (0.04 s per step)
//   goal             uniform in [-0.15, 0.15]^2 x [0, 0.3], drawn at every reset
//   reward           dense: -d, sparse: -(d > 0.05), d = |ee - goal| after the step
//   success          d < 0.05 (reported, never terminal)
//   episodes         50 steps, then truncated
//   reset            the arm at rest in panda-gym's neutral pose, which puts the end
//                    effector at about (0.04, 0, 0.20); no noise, as in panda-gym

#include "batch_env/mujoco_batch.hpp"
#include "batch_env/params.hpp"
#include "batch_env/registry.hpp"

#include <array>
#include <filesystem>
#include <memory>
#include <string>

namespace mas::env {

enum class ReachReward { kDense, kSparse };

struct ReachConfig {
  std::size_t num_agents = 16;
  std::size_t episode_steps = 50;
  ReachReward reward = ReachReward::kDense;
  std::filesystem::path model;  // empty: model_dir() / "reach.xml"

  // Throws std::invalid_argument naming the offending field and value.
  void validate() const;
};

// The keys reach.episode_steps and reach.reward ("dense" or "sparse"), bound to their fields.
const std::vector<FieldKey<ReachConfig>>& reach_keys();

class ReachTask {
 public:
  static constexpr int kSubsteps = 20;
  static constexpr int kNv = 7;
  static constexpr double kStep = 0.05;  // m of displacement per unit action
  static constexpr double kSuccessDistance = 0.05;
  static constexpr double kDamping = 0.05;  // lambda of the least-squares IK
  static constexpr std::array<double, 3> kGoalLow = {-0.15, -0.15, 0.0};
  static constexpr std::array<double, 3> kGoalHigh = {0.15, 0.15, 0.3};
  // panda-gym's neutral joint angles
  static constexpr std::array<double, kNv> kHome = {0.0, 0.41, 0.0, -1.85, 0.0, 2.26, 0.79};

  // Throws std::invalid_argument if the model lacks the 7 hinges, one actuator on each (in
  // joint order) or the "ee" site. The actuators are expected to be position servos: ctrl
  // is the joint target the IK computes.
  ReachTask(const ReachConfig& config, const mjModel* model);

  EnvSpec spec() const;
  void reset(const simd::Rng& rng, std::size_t agent, uint32_t episode, mjData* d);
  bool step(std::size_t agent, mjData* d, const float* action, const MujocoBatch& batch,
            TaskStep& result) const;
  void observe(std::size_t agent, const mjData* d, float* obs, std::size_t ld) const;
  std::vector<StateArray> state() { return {{"goal", std::span<float>(goals_)}}; }

  // The end-effector position of a forward-computed data, and agent i's goal.
  std::array<double, 3> ee_position(const mjData* d) const;
  std::array<float, 3> goal(std::size_t agent) const {
    return {goals_[3 * agent], goals_[3 * agent + 1], goals_[3 * agent + 2]};
  }
  ReachReward reward_kind() const { return reward_; }

 private:
  const mjModel* model_;
  std::size_t episode_steps_;
  ReachReward reward_;
  int ee_site_ = -1;
  std::vector<float> goals_;  // (num_agents x 3)
};

using Reach = MujocoEnv<ReachTask>;

std::unique_ptr<Reach> make_reach(const ReachConfig& config);
// The registry entry: keys reach.episode_steps and reach.reward.
EnvEntry reach_entry();

}  // namespace mas::env
