#pragma once
// Evaluation episodes: every agent of an evaluation environment runs one episode under a
// policy, and EvalPass records what they achieved. An Evaluator runs a Policy's
// deterministic and stochastic passes at each alpha (the trainer's evaluations and `mas
// eval`); run_episodes() any policy (`mas expert` a scripted driver).

#include "batch_env/batch_env.hpp"
#include "mas/policy.hpp"
#include "simd/layout.hpp"

#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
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

// Sees every evaluation step: the observations the policy acts on, (obs_dim x ld).
using EvalObserver =
    std::function<void(float alpha, ActionChoice choice, std::size_t t, simd::ConstMatView obs)>;

// One alpha's evaluation: both policies, one episode per agent each.
struct AlphaEvaluation {
  float alpha = 0;
  EvalPass deterministic;     // tanh(mean)
  EvalPass stochastic;        // a ~ pi(.|s; alpha)
  double entropic_value = 0;  // stochastic policy: sum_t gamma^t (-log pi), mean over episodes
};

// The alphas an evaluation uses: SACV0 / SACV1 (not conditioned) their own alpha whatever is
// requested; MAS the requested ones, else the configured ones, else 0 and the distribution's
// mean (own).
std::vector<float> eval_alphas_for(bool conditioned, const std::vector<float>& requested,
                                   const std::vector<float>& configured, float own);

class Evaluator {
 public:
  // env's agents are the episodes of each pass; run_seed and gamma are the run's.
  Evaluator(std::unique_ptr<env::BatchEnv> env, uint64_t run_seed, float gamma);

  const env::EnvSpec& spec() const { return env_->spec(); }
  std::size_t episodes() const { return env_->num_agents(); }
  std::vector<std::filesystem::path> data_files() const { return env_->data_files(); }

  // The run's evaluation number `evaluation` (0, 1, ...: it seeds the episodes' starts and
  // the stochastic policy's noise) of policy at each alpha, deterministic pass first.
  // policy.act_batch() must cover episodes().
  std::vector<AlphaEvaluation> evaluate(Policy& policy, const std::vector<float>& alphas,
                                        uint64_t evaluation, const EvalObserver& observe = {});

 private:
  // entropic: where the stochastic pass adds each episode's sum_t gamma^t (-log pi).
  EvalPass pass(Policy& policy, float alpha, ActionChoice choice, uint64_t evaluation,
                const EvalObserver& observe, std::vector<double>* entropic);

  std::unique_ptr<env::BatchEnv> env_;
  env::StepOutput out_;
  uint64_t run_seed_;
  float gamma_;
  simd::Arena arena_;
  simd::MatView actions_;  // (act_dim x padded(episodes))
  simd::MatView alpha_;    // (1 x padded(episodes)) the alpha every episode acts at
};

}  // namespace mas
