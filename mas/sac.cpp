#include "mas/sac.hpp"

#include <fmt/core.h>
#include <fmt/ranges.h>
#include <tbb/global_control.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <stdexcept>

namespace mas {

namespace {

std::size_t critic_inputs(const SacConfig& c) {
  return c.obs_dim + c.act_dim + (c.conditioned() ? c.conditioning.features() : 0);
}
nn::MlpSpec critic_spec(const SacConfig& c) {
  return {critic_inputs(c), c.hidden, 1};
}

nn::AdamConfig adam_with_lr(float lr) {
  nn::AdamConfig a;
  a.lr = lr;
  return a;
}

const SacConfig& validated(const SacConfig& c) {
  c.validate();
  return c;
}

}  // namespace

SacLearner::PolicyPass::PolicyPass(const SacConfig& c, const nn::Mlp& actor, nn::Pass actor_pass,
                                   const nn::PackedWeights* actor_packed, const nn::Mlp& critic,
                                   nn::Pass critic_pass, const nn::PackedWeights* critic_packed,
                                   simd::Arena& arena)
    : actor_in(arena.alloc<float>(actor_inputs(c), c.batch)),
      actor_ctx(actor, c.batch, actor_pass, c.precision, actor_packed),
      eps(arena.alloc<float>(c.act_dim, c.batch)),
      head(c.act_dim, c.batch, c.log_std),
      critic_in(arena.alloc<float>(critic_inputs(c), c.batch)),
      critic_ctx(critic, c.batch, critic_pass, c.precision, critic_packed) {}

SacLearner::Packs::Packs(const SacConfig& config, const nn::Mlp& actor_net,
                         const nn::Mlp& critic_net, const nn::Mlp& target_net) {
  if (nn::effective_precision(config.precision) != nn::Precision::kBf16) return;
  actor = std::make_unique<nn::PackedWeights>(actor_net, nn::TransposedLayers::kAboveFirst);
  critic = std::make_unique<nn::PackedWeights>(critic_net, nn::TransposedLayers::kAll);
  target = std::make_unique<nn::PackedWeights>(target_net, nn::TransposedLayers::kNone);
}

double SacLearner::network_bytes(const SacConfig& config) {
  // Every Mlp holds parameters and gradients; the actor and the critics also Adam's m and v.
  const double actor = double(nn::Mlp::size_of(actor_spec(config)));
  const double critic = double(nn::Mlp::size_of(critic_spec(config), 2));
  return sizeof(float) * (4 * actor + 4 * critic + 2 * critic);
}

SacLearner::SacLearner(const SacConfig& config, uint64_t seed, std::size_t act_batch)
    : config_(validated(config)),
      rng_{RunSeeds{seed}.training()},
      alpha_dist_(config.alpha),
      policy_(config_, act_batch),
      critic_(critic_spec(config), 2),
      target_(critic_spec(config), 2),
      actor_opt_(policy_.actor(), adam_with_lr(config.actor_lr)),
      critic_opt_(critic_, adam_with_lr(config.critic_lr)),
      packs_(config_, policy_.actor(), critic_, target_),
      // The target pass only reads; the actor stage back-propagates through both networks
      // (the critic for dQ/da~ only).
      next_(config, policy_.actor(), nn::Pass::kInference, packs_.actor.get(), target_,
            nn::Pass::kInference, packs_.target.get(), arena_),
      pi_(config, policy_.actor(), nn::Pass::kTraining, packs_.actor.get(), critic_,
          nn::Pass::kTraining, packs_.critic.get(), arena_),
      critic_ctx_(critic_, config.batch, nn::Pass::kTraining, config.precision,
                  packs_.critic.get()) {
  const std::size_t b = config_.batch, a = config_.act_dim;
  policy_.owned_by_learner_ = true;
  policy_.mutable_actor().init(RunSeeds{seed}.actor_init());
  critic_.init(RunSeeds{seed}.critic_init());
  std::copy(critic_.params().begin(), critic_.params().end(), target_.params().begin());
  critic_in_ = arena_.alloc<float>(critic_inputs(config_), b);
  alpha_ = arena_.alloc<float>(1, b);
  targets_ = arena_.alloc<float>(1, b);
  d_q_ = arena_.alloc<float>(2, b);
  d_head_ = arena_.alloc<float>(2 * a, b);
  d_logp_ = arena_.alloc<float>(1, b);
  log_alpha_grad_ = arena_.alloc<float>(1, 1);
  log_alpha_m_ = arena_.alloc<float>(1, 1);
  log_alpha_v_ = arena_.alloc<float>(1, 1);
  log_alpha_ = policy_.log_alpha_buffer().data;
  sampled_ = std::make_unique<Minibatch>(config_.obs_dim, config_.act_dim, b);
  serial_ = std::make_unique<tbb::task_arena>(1);
  if (nn::worth_parallel(policy_.actor(), b) || nn::worth_parallel(critic_, b))
    thread_choice_ = std::make_unique<ThreadChoice>();
}

float SacLearner::current_alpha() const {
  switch (config_.mode) {
    case AlphaMode::kFixed:
    case AlphaMode::kLearned:
      return policy_.own_alpha();
    case AlphaMode::kSampled:
      return alpha_dist_.mean();
  }
  return 0.0f;
}

// x = [obs; action; alpha feature] for the first n columns (action and feature as configured).
void SacLearner::write_inputs(simd::MatView x, simd::ConstMatView obs, simd::ConstMatView action,
                              const float* alpha, std::size_t n) const {
  simd::copy_rows(obs, x, 0, n);
  std::size_t row = obs.rows;
  if (action.data) {
    simd::copy_rows(action, x, row, n);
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

void SacLearner::sample_policy_and_critics(simd::ConstMatView obs, Purpose noise, const nn::Mlp& q,
                                           PolicyPass& pass) {
  const std::size_t n = minibatch_->batch;
  write_inputs(pass.actor_in, obs, {}, alpha_.data, n);
  nn::forward(policy_.actor(), pass.actor_in, n, pass.actor_ctx);
  simd::fill_normal(rng_, {purpose(noise), update_index_}, pass.eps);
  pass.head.sample(pass.actor_ctx.output(), pass.eps, n);
  write_inputs(pass.critic_in, obs, pass.head.action(), alpha_.data, n);
  nn::forward(q, pass.critic_in, n, pass.critic_ctx);
}

void SacLearner::repack_stale() {
  if (!packs_.actor) return;  // fp32
  const std::size_t b = config_.batch;
  auto repack = [b](const nn::Mlp& mlp, nn::PackedWeights& packed, bool& stale) {
    if (stale) packed.pack(mlp, nn::worth_parallel(mlp, b));
    stale = false;
  };
  repack(policy_.actor(), *packs_.actor, packs_.actor_stale);
  repack(critic_, *packs_.critic, packs_.critic_stale);
  repack(target_, *packs_.target, packs_.target_stale);
}

double SacLearner::critic_stage(StageStep step) {
  repack_stale();
  const Minibatch& mb = *minibatch_;
  const std::size_t n = mb.batch;
  const float* alpha = alpha_.data;
  const float inv_n = 1.0f / static_cast<float>(n);

  // a' ~ pi(.|s'; alpha) and Qbar_k(s', a'; alpha)
  sample_policy_and_critics(mb.next_obs, Purpose::kTargetNoise, target_, next_);
  const simd::ConstMatView qbar = next_.critic_ctx.output();
  const simd::ConstMatView logp_next = next_.head.log_prob();
  // y = r + gamma (1 - d) (min_k Qbar_k(s', a') - alpha log pi(a'|s'))        (eq. 6's target)
  for (std::size_t j = 0; j < n; ++j) {
    const float soft_next = std::min(qbar(0, j), qbar(1, j)) - alpha[j] * logp_next(0, j);
    targets_(0, j) = config_.reward_scale * mb.reward(0, j) +
                     config_.gamma * (1.0f - mb.terminated(0, j)) * soft_next;
  }

  // J_Q = mean_j sum_k 1/2 (Q_k(s, a; alpha) - y)^2                           (eq. 2, 6)
  write_inputs(critic_in_, mb.obs, mb.action, alpha, n);
  nn::forward(critic_, critic_in_, n, critic_ctx_);
  const simd::ConstMatView q = critic_ctx_.output();
  double loss = 0;
  for (std::size_t j = 0; j < n; ++j)
    for (std::size_t k = 0; k < 2; ++k) {
      const float err = q(k, j) - targets_(0, j);
      loss += 0.5 * double(err) * double(err);
    }

  // dJ_Q/dQ_k = (Q_k - y) / n, y held fixed
  for (std::size_t j = 0; j < n; ++j)
    for (std::size_t k = 0; k < 2; ++k)
      d_q_(k, j) = (q(k, j) - targets_(0, j)) * inv_n;
  nn::backward(critic_, critic_ctx_, d_q_, nn::Gradients::kParams);
  if (step == StageStep::kApply) critic_step();
  return loss / static_cast<double>(n);
}

// Adam rewrites every parameter, so it leaves the network's bf16 copies current.
void SacLearner::critic_step() {
  critic_opt_.step(critic_, packs_.critic.get());
  packs_.critic_stale = false;
}

void SacLearner::actor_step() {
  actor_opt_.step(policy_.mutable_actor(), packs_.actor.get());
  packs_.actor_stale = false;
}

double SacLearner::actor_stage(StageStep step) {
  repack_stale();
  const Minibatch& mb = *minibatch_;
  const std::size_t n = mb.batch, a = config_.act_dim;
  const float* alpha = alpha_.data;
  const float inv_n = 1.0f / static_cast<float>(n);

  // a~ ~ pi(.|s; alpha), reparameterised, and Q_k(s, a~; alpha)
  sample_policy_and_critics(mb.obs, Purpose::kActorNoise, critic_, pi_);
  const simd::ConstMatView q = pi_.critic_ctx.output();
  const simd::ConstMatView logp = pi_.head.log_prob();
  // J_pi = mean_j (alpha log pi(a~|s; alpha) - min_k Q_k(s, a~; alpha))       (eq. 3, 7)
  double loss = 0;
  for (std::size_t j = 0; j < n; ++j)
    loss += double(alpha[j]) * logp(0, j) - std::min(q(0, j), q(1, j));

  // dJ_pi/dlog pi = alpha / n. dJ_pi/dQ_k = -1/n for the smaller of the twins and 0 for the
  // other: the gradient of min(Q_1, Q_2), with a tie going to Q_1.
  for (std::size_t j = 0; j < n; ++j) {
    const bool first_is_min = q(0, j) <= q(1, j);
    d_q_(0, j) = first_is_min ? -inv_n : 0.0f;
    d_q_(1, j) = first_is_min ? 0.0f : -inv_n;
    d_logp_(0, j) = alpha[j] * inv_n;
  }
  // dJ_pi/da~ through the critic (its parameter gradients left alone, and of its inputs only
  // the action's rows), then through the squashed Gaussian (a~ and log pi both depend on the
  // actor's output) and the actor.
  nn::backward(critic_, pi_.critic_ctx, d_q_, nn::Gradients::kInput,
               nn::InputRows{.first = config_.obs_dim, .count = a});
  const simd::ConstMatView dx = pi_.critic_ctx.input_grad();
  const simd::ConstMatView d_action{dx.row(config_.obs_dim), a, dx.cols, dx.ld};
  pi_.head.backward(d_action, d_logp_, d_head_);
  nn::backward(policy_.mutable_actor(), pi_.actor_ctx, d_head_, nn::Gradients::kParams);
  if (step == StageStep::kApply) actor_step();
  return loss / static_cast<double>(n);
}

double SacLearner::alpha_stage(StageStep step) {
  if (config_.mode != AlphaMode::kLearned) return 0.0;
  // J_alpha = -mean_j log_alpha (log pi(a~|s) + target entropy), log pi held fixed
  // (SACV1's temperature loss, in SB3's log-alpha form)
  const std::size_t n = minibatch_->batch;
  double mean = 0;
  for (std::size_t j = 0; j < n; ++j)
    mean += pi_.head.log_prob()(0, j) + config_.target_entropy();
  mean /= static_cast<double>(n);

  // dJ_alpha/dlog_alpha = -mean_j (log pi + target entropy)
  log_alpha_grad_.data[0] = static_cast<float>(-mean);
  if (step == StageStep::kApply)
    nn::adam_step(adam_with_lr(config_.alpha_lr), ++alpha_steps_, policy_.log_alpha_buffer().ld,
                  log_alpha_, log_alpha_grad_.data, log_alpha_m_.data, log_alpha_v_.data);
  return -static_cast<double>(log_alpha_[0]) * mean;
}

void SacLearner::target_stage() {
  // Polyak's pass writes every parameter of the target, so it repacks all of the target's
  // copies (and leaves them current).
  nn::polyak_update(config_.tau, critic_, target_, packs_.target.get());
  packs_.target_stale = false;
}

UpdateStats SacLearner::update(const ReplayBuffer& buffer, uint32_t update_index) {
  using Way = ThreadChoice::Way;
  ++updates_;
  // this_task_arena's concurrency does not see a global_control limit (mas --threads 1).
  const auto threads = std::min<std::size_t>(
      static_cast<std::size_t>(tbb::this_task_arena::max_concurrency()),
      tbb::global_control::active_value(tbb::global_control::max_allowed_parallelism));
  if (threads == 1) {
    ++one_thread_updates_;
    return update_on_this_thread(buffer, update_index);
  }
  if (thread_choice_ && threads != choice_threads_) {
    // The last probe timed another number of threads (a CoreLoan opened): probe again now.
    *thread_choice_ = ThreadChoice{};
    choice_threads_ = threads;
  }
  const Way way = thread_choice_ ? thread_choice_->next() : Way::kOneThread;
  const auto start = std::chrono::steady_clock::now();
  UpdateStats s;
  if (way == Way::kOneThread) {
    ++one_thread_updates_;
    serial_->execute([&] { s = update_on_this_thread(buffer, update_index); });
  } else {
    s = update_on_this_thread(buffer, update_index);
  }
  if (thread_choice_)
    thread_choice_->record(
        way, std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
  return s;
}

UpdateStats SacLearner::update_on_this_thread(const ReplayBuffer& buffer, uint32_t update_index) {
  const auto start = std::chrono::steady_clock::now();
  buffer.sample(rng_, update_index, *sampled_);
  sample_seconds_ +=
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  begin_minibatch(*sampled_, update_index);
  UpdateStats s;
  s.critic_loss = critic_stage(StageStep::kApply);
  double q = 0;
  for (std::size_t j = 0; j < sampled_->batch; ++j)
    q += critic_ctx_.output()(0, j);
  s.q = q / static_cast<double>(sampled_->batch);
  s.actor_loss = actor_stage(StageStep::kApply);
  s.alpha_loss = alpha_stage(StageStep::kApply);
  target_stage();
  double alpha = 0, entropy = 0;
  for (std::size_t j = 0; j < sampled_->batch; ++j) {
    alpha += alpha_(0, j);
    entropy -= pi_.head.log_prob()(0, j);
  }
  s.alpha = alpha / static_cast<double>(sampled_->batch);
  s.entropy = entropy / static_cast<double>(sampled_->batch);
  return s;
}

void SacLearner::append_records(std::vector<nn::Record>& records) {
  // A checkpoint's load writes the parameters through these spans.
  packs_.actor_stale = packs_.critic_stale = packs_.target_stale = true;
  shapes_.assign(3, {});
  nn::append_records(records, Policy::kActorRecords, policy_.mutable_actor(), shapes_[0],
                     &actor_opt_);
  nn::append_records(records, "critic", critic_, shapes_[1], &critic_opt_);
  nn::append_records(records, "target", target_, shapes_[2]);
  records.push_back(
      {Policy::kLogAlphaRecord, std::span<float>(log_alpha_, policy_.log_alpha_buffer().ld)});
  records.push_back({"log_alpha.adam.m", std::span<float>(log_alpha_m_.data, log_alpha_m_.ld)});
  records.push_back({"log_alpha.adam.v", std::span<float>(log_alpha_v_.data, log_alpha_v_.ld)});
  records.push_back({"log_alpha.adam.steps", std::span<uint64_t>(&alpha_steps_, 1)});
}

}  // namespace mas
