#pragma once
// Evaluation episodes: every agent of an evaluation environment runs one episode under a
// policy, and EvalPass records what they achieved. The trainer evaluates its deterministic
// and its stochastic policy this way; `mas expert` a scripted driver.

#include "batch_env/batch_env.hpp"
#include "simd/layout.hpp"

#include <cstddef>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

namespace mas {

// What one evaluation pass measured: every agent of the environment, one episode each,
// under one policy.
struct EvalPass {
  double mean_return = 0;   // regular return, mean over the episodes
  double success_rate = 0;  // episodes that ended at the goal (NaN without one)
  // (spec.episode_metrics.size()) mean over the episodes that ended (NaN over none)
  std::vector<double> env_metrics;
  // (spec.success_metrics.size()) those metrics, mean over the successful episodes only
  // (NaN over none)
  std::vector<double> success_metrics;
  std::size_t finished_episodes = 0;  // episodes that ended within the horizon
  std::size_t successful_episodes = 0;
};

// Where each success metric sits among the episode metrics (EnvSpec's two lists). Throws
// std::invalid_argument naming a success metric that is none of the episode metrics.
std::vector<std::size_t> success_metric_rows(const std::vector<std::string>& episode_metrics,
                                             const std::vector<std::string>& success_metrics);

// The names of a pass's metrics, as metrics.csv, summary.json, `mas eval` and `mas expert`
// give them: the episode metrics, then the success metrics as <name>_successful (checked as
// success_metric_rows() checks them). pass_metric_values() gives a pass's values in this order.
std::vector<std::string> pass_metric_names(const std::vector<std::string>& episode_metrics,
                                           const std::vector<std::string>& success_metrics);
std::vector<double> pass_metric_values(const EvalPass& pass);

// Writes the actions (act_dim x ld) for step t from out.obs; finished[i] != 0 where agent i's
// episode is over (its action no longer counts).
using EvalPolicy = std::function<void(std::size_t t, const std::vector<char>& finished,
                                      const env::StepOutput& out, simd::MatView actions)>;

// Resets env with seed, then steps it under policy until every agent's first episode ended
// or the horizon (spec.max_episode_steps) passed. An episode that did not end within the
// horizon counts 0 in mean_return and in no metric. Throws
// std::invalid_argument if the spec's success metrics are not episode metrics.
EvalPass run_episodes(env::BatchEnv& env, env::StepOutput& out, uint64_t seed,
                      simd::MatView actions, const EvalPolicy& policy);

}  // namespace mas
