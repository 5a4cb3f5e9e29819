#include "mas/sac.hpp"

#include "mas/rng_purpose.hpp"

#include <fmt/core.h>

#include <cmath>
#include <cstring>
#include <stdexcept>

namespace mas {

namespace {

uint64_t derive_seed(uint64_t seed, uint64_t tag) {
  uint64_t z = seed + 0x9E3779B97F4A7C15ull * (tag + 1);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

std::size_t actor_inputs(const SacConfig& c) {
  return c.obs_dim + (c.conditioned() ? c.conditioning.features() : 0);
}
std::size_t critic_inputs(const SacConfig& c) {
  return c.obs_dim + c.act_dim + (c.conditioned() ? c.conditioning.features() : 0);
}
nn::MlpSpec actor_spec(const SacConfig& c) { return {actor_inputs(c), c.hidden, 2 * c.act_dim}; }
nn::MlpSpec critic_spec(const SacConfig& c) { return {critic_inputs(c), c.hidden, 1}; }

nn::AdamConfig adam_with_lr(float lr) {
  nn::AdamConfig a;
  a.lr = lr;
  return a;
}

const SacConfig& validated(const SacConfig& c) {
  c.validate();
  return c;
}

void copy_rows(simd::ConstMatView src, simd::MatView dst, std::size_t dst_row, std::size_t n) {
  for (std::size_t r = 0; r < src.rows; ++r)
    std::memcpy(dst.row(dst_row + r), src.row(r), n * sizeof(float));
}

}  // namespace

void SacConfig::validate() const {
  auto bad = [](const std::string& what) { throw std::invalid_argument("sac: " + what); };
  if (obs_dim == 0 || act_dim == 0) bad(fmt::format("obs_dim and act_dim must be >= 1, got {} and {}", obs_dim, act_dim));
  if (batch == 0 || batch > (1u << 20)) bad(fmt::format("batch must be in [1, 2^20], got {}", batch));
  if (!(gamma >= 0.0f && gamma <= 1.0f)) bad(fmt::format("gamma must be in [0, 1], got {}", gamma));
  if (!(tau > 0.0f && tau <= 1.0f)) bad(fmt::format("tau must be in (0, 1], got {}", tau));
  for (float lr : {actor_lr, critic_lr, alpha_lr})
    if (!(lr > 0.0f) || !std::isfinite(lr)) bad(fmt::format("learning rates must be > 0, got {}", lr));
  if (!(reward_scale > 0.0f)) bad(fmt::format("reward_scale must be > 0, got {}", reward_scale));
  if (mode != AlphaMode::kSampled && alpha.kind != AlphaKind::kFixed)
    bad("SACV0 and SACV1 take a Fixed(alpha) distribution (the initial alpha), got " + alpha.describe());
  if (mode == AlphaMode::kLearned && !(alpha.a > 0.0f))
    bad(fmt::format("SACV1's initial alpha must be > 0, got {}", alpha.a));
  alpha.validate();
}

SacLearner::SacLearner(const SacConfig& config, uint64_t seed, std::size_t act_batch)
    : config_(validated(config)),
      rng_{seed},
      alpha_dist_(config.alpha),
      actor_(actor_spec(config)),
      critic_(critic_spec(config), 2),
      target_(critic_spec(config), 2),
      actor_opt_(actor_, adam_with_lr(config.actor_lr)),
      critic_opt_(critic_, adam_with_lr(config.critic_lr)),
      actor_ctx_(actor_, config.batch, nn::Pass::kTraining, config.precision),
      next_actor_ctx_(actor_, config.batch, nn::Pass::kInference, config.precision),
      critic_ctx_(critic_, config.batch, nn::Pass::kTraining, config.precision),
      target_ctx_(target_, config.batch, nn::Pass::kInference, config.precision),
      act_ctx_(actor_, act_batch, nn::Pass::kInference),
      head_(config.act_dim, config.batch, config.log_std),
      next_head_(config.act_dim, config.batch, config.log_std),
      act_head_(config.act_dim, act_batch, config.log_std) {
  const std::size_t b = config_.batch, a = config_.act_dim;
  actor_.init(derive_seed(seed, 1));
  critic_.init(derive_seed(seed, 2));
  std::copy(critic_.params().begin(), critic_.params().end(), target_.params().begin());
  actor_in_ = arena_.alloc<float>(actor_inputs(config_), b);
  next_actor_in_ = arena_.alloc<float>(actor_inputs(config_), b);
  critic_in_ = arena_.alloc<float>(critic_inputs(config_), b);
  next_critic_in_ = arena_.alloc<float>(critic_inputs(config_), b);
  pi_critic_in_ = arena_.alloc<float>(critic_inputs(config_), b);
  act_in_ = arena_.alloc<float>(actor_inputs(config_), act_batch);
  alpha_ = arena_.alloc<float>(1, b);
  eps_ = arena_.alloc<float>(a, b);
  next_eps_ = arena_.alloc<float>(a, b);
  targets_ = arena_.alloc<float>(1, b);
  d_q_ = arena_.alloc<float>(2, b);
  d_head_ = arena_.alloc<float>(2 * a, b);
  d_logp_ = arena_.alloc<float>(1, b);
  act_eps_ = arena_.alloc<float>(a, act_batch);
  act_alpha_ = arena_.alloc<float>(1, act_batch);
  log_alpha_buf_ = arena_.alloc<float>(1, 1);
  log_alpha_grad_ = arena_.alloc<float>(1, 1);
  log_alpha_m_ = arena_.alloc<float>(1, 1);
  log_alpha_v_ = arena_.alloc<float>(1, 1);
  log_alpha_ = log_alpha_buf_.data;
  log_alpha_[0] = std::log(std::max(config_.alpha.a, 1e-30f));
  sampled_ = std::make_unique<Minibatch>(config_.obs_dim, config_.act_dim, b);
}

float SacLearner::current_alpha() const {
  switch (config_.mode) {
    case AlphaMode::kFixed: return config_.alpha.a;
    case AlphaMode::kLearned: return std::exp(log_alpha_[0]);
    case AlphaMode::kSampled: return alpha_dist_.mean();
  }
  return 0.0f;
}

// x = [obs; action; alpha feature] for the first n columns (action and feature as configured).
void SacLearner::write_inputs(simd::MatView x, simd::ConstMatView obs, simd::ConstMatView action,
                              const float* alpha, std::size_t n) const {
  copy_rows(obs, x, 0, n);
  std::size_t row = obs.rows;
  if (action.data) {
    copy_rows(action, x, row, n);
    row += action.rows;
  }
  if (config_.conditioned()) config_.conditioning.write(alpha, x.row(row), n);
}

void SacLearner::begin_minibatch(const Minibatch& mb, uint32_t update_index) {
  minibatch_ = &mb;
  update_index_ = update_index;
  const std::size_t n = mb.batch;
  const simd::DrawSite site{purpose(Purpose::kAlphaMinibatch), update_index};
  float* alpha = alpha_.data;
  switch (config_.mode) {
    case AlphaMode::kFixed:
    case AlphaMode::kLearned:
      std::fill(alpha, alpha + alpha_.ld, current_alpha());
      break;
    case AlphaMode::kSampled:
      if (config_.alpha_per_sample)
        alpha_dist_.sample(rng_, site, alpha, n);
      else
        std::fill(alpha, alpha + alpha_.ld, alpha_dist_.sample_one(rng_, site));
      break;
  }
}

double SacLearner::critic_stage(bool apply) {
  const Minibatch& mb = *minibatch_;
  const std::size_t n = mb.batch;
  const float* alpha = alpha_.data;
  // a' ~ pi(.|s'; alpha)
  write_inputs(next_actor_in_, mb.next_obs, {}, alpha, n);
  nn::forward(actor_, next_actor_in_, n, next_actor_ctx_);
  simd::fill_normal(rng_, {purpose(Purpose::kTargetNoise), update_index_}, next_eps_);
  next_head_.sample(next_actor_ctx_.output(), next_eps_, n);
  // y = r + gamma (1 - d) (min_k Qbar_k(s', a') - alpha log pi(a'|s'))
  write_inputs(next_critic_in_, mb.next_obs, next_head_.action(), alpha, n);
  nn::forward(target_, next_critic_in_, n, target_ctx_);
  const simd::ConstMatView qbar = target_ctx_.output();
  const simd::ConstMatView logp_next = next_head_.log_prob();
  for (std::size_t j = 0; j < n; ++j) {
    const float soft_next = std::min(qbar(0, j), qbar(1, j)) - alpha[j] * logp_next(0, j);
    targets_(0, j) = config_.reward_scale * mb.reward(0, j) +
                     config_.gamma * (1.0f - mb.terminated(0, j)) * soft_next;
  }
  // J_Q = mean_j 1/2 sum_k (Q_k(s, a) - y)^2
  write_inputs(critic_in_, mb.obs, mb.action, alpha, n);
  nn::forward(critic_, critic_in_, n, critic_ctx_);
  const simd::ConstMatView q = critic_ctx_.output();
  double loss = 0;
  const float inv_n = 1.0f / static_cast<float>(n);
  for (std::size_t j = 0; j < n; ++j)
    for (std::size_t k = 0; k < 2; ++k) {
      const float err = q(k, j) - targets_(0, j);
      loss += 0.5 * double(err) * double(err);
      d_q_(k, j) = err * inv_n;
    }
  nn::backward(critic_, critic_ctx_, d_q_, true, false);
  if (apply) critic_opt_.step(critic_);
  return loss / static_cast<double>(n);
}

double SacLearner::actor_stage(bool apply) {
  const Minibatch& mb = *minibatch_;
  const std::size_t n = mb.batch, a = config_.act_dim;
  const float* alpha = alpha_.data;
  // a~ ~ pi(.|s; alpha), reparameterised
  write_inputs(actor_in_, mb.obs, {}, alpha, n);
  nn::forward(actor_, actor_in_, n, actor_ctx_);
  simd::fill_normal(rng_, {purpose(Purpose::kActorNoise), update_index_}, eps_);
  head_.sample(actor_ctx_.output(), eps_, n);
  // J_pi = mean_j (alpha log pi(a~|s) - min_k Q_k(s, a~))
  write_inputs(pi_critic_in_, mb.obs, head_.action(), alpha, n);
  nn::forward(critic_, pi_critic_in_, n, critic_ctx_);
  const simd::ConstMatView q = critic_ctx_.output();
  const simd::ConstMatView logp = head_.log_prob();
  const float inv_n = 1.0f / static_cast<float>(n);
  double loss = 0;
  for (std::size_t j = 0; j < n; ++j) {
    const bool first = q(0, j) <= q(1, j);
    loss += double(alpha[j]) * logp(0, j) - std::min(q(0, j), q(1, j));
    d_q_(0, j) = first ? -inv_n : 0.0f;
    d_q_(1, j) = first ? 0.0f : -inv_n;
    d_logp_(0, j) = alpha[j] * inv_n;
  }
  // dJ/da~ through the critic (its parameters untouched), then through the head and actor.
  nn::backward(critic_, critic_ctx_, d_q_, false, true);
  const simd::ConstMatView dx = critic_ctx_.input_grad();
  const simd::ConstMatView d_action{dx.row(config_.obs_dim), a, dx.cols, dx.ld};
  head_.backward(d_action, d_logp_, d_head_);
  nn::backward(actor_, actor_ctx_, d_head_, true, false);
  if (apply) actor_opt_.step(actor_);
  return loss / static_cast<double>(n);
}

double SacLearner::alpha_stage(bool apply) {
  if (config_.mode != AlphaMode::kLearned) return 0.0;
  // J_alpha = -mean_j log_alpha (log pi(a~|s) + target), with log pi held fixed
  const std::size_t n = minibatch_->batch;
  double mean = 0;
  for (std::size_t j = 0; j < n; ++j) mean += head_.log_prob()(0, j) + config_.target_entropy();
  mean /= static_cast<double>(n);
  log_alpha_grad_.data[0] = static_cast<float>(-mean);
  if (apply)
    nn::adam_step(adam_with_lr(config_.alpha_lr), ++alpha_steps_, log_alpha_buf_.ld,
                  log_alpha_buf_.data, log_alpha_grad_.data, log_alpha_m_.data, log_alpha_v_.data);
  return -static_cast<double>(log_alpha_[0]) * mean;
}

void SacLearner::target_stage() {
  nn::polyak_update(config_.tau, critic_.size(), critic_.params().data(), target_.params().data());
}

UpdateStats SacLearner::update(const ReplayBuffer& buffer, uint32_t update_index) {
  buffer.sample(rng_, update_index, *sampled_);
  begin_minibatch(*sampled_, update_index);
  UpdateStats s;
  s.critic_loss = critic_stage(true);
  double q = 0;
  for (std::size_t j = 0; j < sampled_->batch; ++j) q += critic_ctx_.output()(0, j);
  s.q = q / static_cast<double>(sampled_->batch);
  s.actor_loss = actor_stage(true);
  s.alpha_loss = alpha_stage(true);
  target_stage();
  double alpha = 0, entropy = 0;
  for (std::size_t j = 0; j < sampled_->batch; ++j) {
    alpha += alpha_(0, j);
    entropy -= head_.log_prob()(0, j);
  }
  s.alpha = alpha / static_cast<double>(sampled_->batch);
  s.entropy = entropy / static_cast<double>(sampled_->batch);
  return s;
}

void SacLearner::act(simd::ConstMatView obs, const float* alpha, std::size_t n,
                     bool deterministic, const simd::Rng& rng, uint32_t step,
                     simd::MatView actions) {
  assert(n <= act_ctx_.max_batch() && actions.rows == config_.act_dim);
  const float* a = alpha;
  if (config_.mode != AlphaMode::kSampled) {
    std::fill(act_alpha_.data, act_alpha_.data + act_alpha_.ld, current_alpha());
    a = act_alpha_.data;
  }
  write_inputs(act_in_, obs, {}, a, n);
  nn::forward(actor_, act_in_, n, act_ctx_);
  if (deterministic) {
    act_head_.deterministic(act_ctx_.output(), n);
  } else {
    simd::fill_normal(rng, {purpose(Purpose::kExploreNoise), step}, act_eps_.cols_range(0, n));
    act_head_.sample(act_ctx_.output(), act_eps_, n);
  }
  copy_rows(act_head_.action(), actions, 0, n);
}

void SacLearner::append_records(std::vector<nn::Record>& records) {
  shapes_.assign(3, {});
  nn::append_records(records, "actor", actor_, shapes_[0], &actor_opt_);
  nn::append_records(records, "critic", critic_, shapes_[1], &critic_opt_);
  nn::append_records(records, "target", target_, shapes_[2]);
  records.push_back({"log_alpha", std::span<float>(log_alpha_buf_.data, log_alpha_buf_.ld)});
  records.push_back({"log_alpha.adam.m", std::span<float>(log_alpha_m_.data, log_alpha_m_.ld)});
  records.push_back({"log_alpha.adam.v", std::span<float>(log_alpha_v_.data, log_alpha_v_.ld)});
  records.push_back({"log_alpha.adam.steps", std::span<uint64_t>(&alpha_steps_, 1)});
}

}  // namespace mas
