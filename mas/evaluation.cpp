#include "mas/evaluation.hpp"

#include "mas/rng_purpose.hpp"

#include <fmt/core.h>
#include <fmt/ranges.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace mas {

std::vector<std::size_t> success_metric_rows(const std::vector<std::string>& episode_metrics,
                                             const std::vector<std::string>& success_metrics) {
  std::vector<std::size_t> rows;
  for (const std::string& name : success_metrics) {
    const auto at = std::find(episode_metrics.begin(), episode_metrics.end(), name);
    if (at == episode_metrics.end())
      throw std::invalid_argument(
          fmt::format("success metric '{}' is none of the episode metrics ({})", name,
                      fmt::join(episode_metrics, ", ")));
    rows.push_back(static_cast<std::size_t>(at - episode_metrics.begin()));
  }
  return rows;
}

std::vector<std::string> pass_metric_names(const std::vector<std::string>& episode_metrics,
                                           const std::vector<std::string>& success_metrics) {
  success_metric_rows(episode_metrics, success_metrics);
  std::vector<std::string> names = episode_metrics;
  for (const std::string& name : success_metrics)
    names.push_back(name + "_successful");
  return names;
}

std::vector<double> pass_metric_values(const EvalPass& pass) {
  std::vector<double> values = pass.env_metrics;
  values.insert(values.end(), pass.success_metrics.begin(), pass.success_metrics.end());
  return values;
}

EvalPass run_episodes(env::BatchEnv& env, env::StepOutput& out, uint64_t seed,
                      simd::MatView actions, const EvalPolicy& policy) {
  const env::EnvSpec& spec = env.spec();
  const std::size_t n = env.num_agents();
  const std::vector<std::size_t> success_index =
      success_metric_rows(spec.episode_metrics, spec.success_metrics);
  env.reset(seed, out);
  EvalPass pass;
  pass.env_metrics.assign(spec.episode_metrics.size(), 0.0);
  pass.success_metrics.assign(success_index.size(), 0.0);
  std::vector<char> finished(n, 0);
  double returns = 0;
  for (std::size_t t = 0; t < spec.max_episode_steps && pass.finished_episodes < n; ++t) {
    policy(t, finished, out, actions);
    env.step(actions, out);
    for (std::size_t i = 0; i < n; ++i) {
      if (finished[i]) continue;
      if (out.terminated(0, i) == 0.0f && out.truncated(0, i) == 0.0f) continue;
      finished[i] = 1;
      ++pass.finished_episodes;
      returns += out.episode_return(0, i);
      for (std::size_t m = 0; m < pass.env_metrics.size(); ++m)
        pass.env_metrics[m] += out.metrics(m, i);
      if (out.success(0, i) != 0.0f) {
        ++pass.successful_episodes;
        for (std::size_t k = 0; k < success_index.size(); ++k)
          pass.success_metrics[k] += out.metrics(success_index[k], i);
      }
    }
  }
  auto mean_over = [](double sum, std::size_t count) {
    return count > 0 ? sum / double(count) : std::nan("");
  };
  pass.mean_return = returns / double(n);
  pass.success_rate =
      spec.has_success ? double(pass.successful_episodes) / double(n) : std::nan("");
  for (double& m : pass.env_metrics)
    m = mean_over(m, pass.finished_episodes);
  for (double& m : pass.success_metrics)
    m = mean_over(m, pass.successful_episodes);
  return pass;
}

std::vector<float> eval_alphas_for(bool conditioned, const std::vector<float>& requested,
                                   const std::vector<float>& configured, float own) {
  if (!conditioned) return {own};
  if (!requested.empty()) return requested;
  if (!configured.empty()) return configured;
  return {0.0f, own};
}

Evaluator::Evaluator(std::unique_ptr<env::BatchEnv> env, uint64_t run_seed, float gamma)
    : env_(std::move(env)),
      out_(env_->spec(), env_->num_agents()),
      run_seed_(run_seed),
      gamma_(gamma) {
  actions_ = arena_.alloc<float>(env_->spec().act_dim, env_->num_agents());
  alpha_ = arena_.alloc<float>(1, env_->num_agents());
}

EvalPass Evaluator::pass(Policy& policy, float alpha, ActionChoice choice, uint64_t evaluation,
                         const EvalObserver& observe, std::vector<double>* entropic) {
  const simd::Rng rng{RunSeeds{run_seed_}.evaluation_noise(evaluation)};
  const std::size_t n = episodes();
  double discount = 1;
  auto act = [&](std::size_t t, const std::vector<char>& finished, const env::StepOutput& out,
                 simd::MatView actions) {
    if (observe) observe(alpha, choice, t, out.obs);
    policy.act(out.obs, alpha_.data, n, choice, rng, static_cast<uint32_t>(t), actions);
    if (entropic)
      for (std::size_t i = 0; i < n; ++i)
        if (!finished[i]) (*entropic)[i] -= discount * policy.log_prob()(0, i);
    discount *= gamma_;
  };
  return run_episodes(*env_, out_, RunSeeds{run_seed_}.evaluation_reset(evaluation), actions_, act);
}

std::vector<AlphaEvaluation> Evaluator::evaluate(Policy& policy, const std::vector<float>& alphas,
                                                 uint64_t evaluation, const EvalObserver& observe) {
  if (policy.config().obs_dim != env_->spec().obs_dim)
    throw std::invalid_argument(
        fmt::format("evaluate: the policy observes {} features, the evaluation's {} gives {}",
                    policy.config().obs_dim, env_->spec().name, env_->spec().obs_dim));
  if (policy.act_batch() < episodes())
    throw std::invalid_argument(
        fmt::format("evaluate: a policy acting on {} agents at once for {} "
                    "episodes",
                    policy.act_batch(), episodes()));
  std::vector<AlphaEvaluation> results;
  for (float alpha : alphas) {
    AlphaEvaluation e;
    e.alpha = alpha;
    std::fill(alpha_.data, alpha_.data + alpha_.ld, alpha);
    e.deterministic =
        pass(policy, alpha, ActionChoice::kDeterministic, evaluation, observe, nullptr);
    std::vector<double> entropic(episodes(), 0.0);
    e.stochastic = pass(policy, alpha, ActionChoice::kSample, evaluation, observe, &entropic);
    double sum = 0;
    for (double x : entropic)
      sum += x;
    e.entropic_value = sum / double(entropic.size());
    results.push_back(e);
  }
  return results;
}

}  // namespace mas
