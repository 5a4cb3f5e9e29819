#include "mas/policy.hpp"

#include "mas/alpha_dist.hpp"
#include "mas/rng_purpose.hpp"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <stdexcept>

namespace mas {

std::size_t actor_inputs(const SacConfig& config) {
  return config.obs_dim + (config.conditioned() ? config.conditioning.features() : 0);
}

nn::MlpSpec actor_spec(const SacConfig& config) {
  return {actor_inputs(config), config.hidden, 2 * config.act_dim};
}

Policy::Policy(const SacConfig& config, std::size_t act_batch)
    : config_(config),
      actor_(actor_spec(config)),
      act_ctx_(actor_, act_batch, nn::Pass::kInference),
      head_(config.act_dim, act_batch, config.log_std) {
  input_ = arena_.alloc<float>(actor_inputs(config_), act_batch);
  eps_ = arena_.alloc<float>(config_.act_dim, act_batch);
  log_alpha_ = arena_.alloc<float>(1, 1);
  log_alpha_.data[0] = std::log(std::max(config_.alpha.a, 1e-30f));
}

float Policy::own_alpha() const {
  switch (config_.mode) {
    case AlphaMode::kFixed:
      return config_.alpha.a;
    case AlphaMode::kLearned:
      return std::exp(log_alpha_.data[0]);
    case AlphaMode::kSampled:
      return AlphaDistribution(config_.alpha).mean();
  }
  return 0.0f;
}

void Policy::act(simd::ConstMatView obs, const float* alpha, std::size_t n, ActionChoice choice,
                 const simd::Rng& rng, uint32_t step, simd::MatView actions) {
  assert(n <= act_batch() && obs.rows == config_.obs_dim && actions.rows == config_.act_dim);
  assert(alpha != nullptr || !conditioned_on_alpha());
  simd::copy_rows(obs, input_, 0, n);
  if (config_.conditioned()) config_.conditioning.write(alpha, input_.row(obs.rows), n);
  nn::forward(actor_, input_, n, act_ctx_);
  if (choice == ActionChoice::kDeterministic) {
    head_.deterministic(act_ctx_.output(), n);
  } else {
    simd::fill_normal(rng, {purpose(Purpose::kExploreNoise), step}, eps_.cols_range(0, n));
    head_.sample(act_ctx_.output(), eps_, n);
  }
  simd::copy_rows(head_.action(), actions, 0, n);
}

void Policy::append_records(std::vector<nn::Record>& records) {
  if (owned_by_learner_)
    throw std::logic_error(
        "Policy::append_records: this policy is a learner's; load it through the learner's "
        "records (SacLearner::append_records), which keep its bf16 copies current");
  nn::append_records(records, kActorRecords, actor_, shape_);
  records.push_back({kLogAlphaRecord, std::span<float>(log_alpha_.data, log_alpha_.ld)});
}

void load_policy(const std::filesystem::path& checkpoint, Policy& policy) {
  std::vector<nn::Record> records;
  policy.append_records(records);
  nn::load_records(checkpoint, records, nn::OtherRecords::kSkip);
}

}  // namespace mas
