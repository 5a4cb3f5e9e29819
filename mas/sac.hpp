#pragma once
// SACV0, SACV1 and Multi-Alpha SAC as one learner (paper, eqs. 2, 3, 6, 7 and Algorithm 1).
//
// Every minibatch sample j carries an entropy coefficient alpha_j:
//   SACV0  (AlphaMode::kFixed)    alpha_j = a, the networks see no alpha
//   SACV1  (AlphaMode::kLearned)  alpha_j = exp(log_alpha), log_alpha trained toward the
//                                 target entropy -dim(A) + offset; no alpha input
//   MAS    (AlphaMode::kSampled)  alpha_j ~ P, one per minibatch (Algorithm 1) or one per
//                                 sample; every network takes alpha as an input feature
// and the same code computes, with s, a, r, s', d from the replay buffer:
// clang-format off
//   a' ~ pi(.|s'; alpha)
//   y  = r + gamma (1 - d) (min_k Qbar_k(s', a'; alpha) - alpha log pi(a'|s'; alpha))
//   J_Q     = mean_j 1/2 sum_k (Q_k(s, a; alpha) - y)^2                              (eq. 6)
//   a~ ~ pi(.|s; alpha)
//   J_pi    = mean_j (alpha log pi(a~|s; alpha) - min_k Q_k(s, a~; alpha))          (eq. 7)
//   J_alpha = -mean_j log_alpha (log pi(a~|s) + target_entropy)     (SACV1 only; SB3's form)
//   Qbar   <- tau Q + (1 - tau) Qbar
// clang-format on
// in that order (the actor sees the critic after its step, as CleanRL and SB3 do).

#include "mas/alpha_dist.hpp"
#include "mas/policy.hpp"
#include "mas/replay.hpp"
#include "mas/rng_purpose.hpp"
#include "mas/sac_config.hpp"
#include "mas/thread_choice.hpp"
#include "nn/adam.hpp"
#include "nn/alpha.hpp"
#include "nn/gaussian.hpp"
#include "nn/mlp.hpp"
#include "nn/serialize.hpp"

#include <tbb/task_arena.h>

#include <array>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>
#include <string_view>
#include <utility>
#include <vector>

namespace mas {

// Whether a stage of update() takes its optimiser step after computing its gradients.
enum class StageStep { kApply, kGradientsOnly };

struct UpdateStats {
  double critic_loss = 0;
  double actor_loss = 0;
  double alpha_loss = 0;
  double alpha = 0;    // mean alpha of the minibatch
  double entropy = 0;  // mean -log pi(a~|s) of the minibatch
  double q = 0;        // mean Q_1(s, a)
};

class SacLearner {
 public:
  // act_batch: the most agents act() is called for at once.
  SacLearner(const SacConfig& config, uint64_t seed, std::size_t act_batch);
  // The bytes of config's networks with their gradients and optimiser state (the bulk of a
  // learner's memory), without building them.
  static double network_bytes(const SacConfig& config);

  const SacConfig& config() const { return config_; }
  // The most agents one act() call takes.
  std::size_t act_batch() const { return policy_.act_batch(); }

  // One gradient step of every network on a minibatch sampled from the buffer: on one thread
  // where the networks are too small for a second (nn::worth_parallel), else on the calling
  // arena's threads or on one, whichever ThreadChoice has timed faster.
  UpdateStats update(const ReplayBuffer& buffer, uint32_t update_index);
  // How many updates ran on one thread, and how many in all (a timing record, not state).
  std::pair<uint64_t, uint64_t> one_thread_updates() const {
    return {one_thread_updates_, updates_};
  }
  // Seconds update() spent sampling minibatches since the last call (a timing, not state).
  double take_sample_seconds() { return std::exchange(sample_seconds_, 0.0); }

  // The stages of update() on a given minibatch, for tests and benchmarks: each computes its
  // gradients and, with StageStep::kApply, takes its optimiser step. alpha(): this minibatch's
  // alphas.
  void begin_minibatch(const Minibatch& mb, uint32_t update_index);
  double critic_stage(StageStep step);
  double actor_stage(StageStep step);
  double alpha_stage(StageStep step);
  void target_stage();
  // The optimiser steps critic_stage and actor_stage take with StageStep::kApply, on the
  // gradients the networks hold (for benchmarks that time the stages apart): Adam, which in
  // bf16 also repacks the network's weights.
  void critic_step();
  void actor_step();
  std::span<const float> alpha() const { return {alpha_.data, minibatch_->batch}; }
  simd::ConstMatView critic_targets() const { return targets_; }  // (1 x ld) y of the minibatch

  // The policy being trained: its actor and log alpha are the learner's (Policy::act).
  Policy& policy() { return policy_; }
  const Policy& policy() const { return policy_; }

  // The current alpha of SACV0 / SACV1 (for MAS: the distribution's mean).
  float current_alpha() const;
  const AlphaDistribution& alpha_distribution() const { return alpha_dist_; }
  AlphaDistribution& alpha_distribution() { return alpha_dist_; }

  // The networks. Taking a non-const one marks it written, and the next stage (in bf16)
  // repacks its weights (PackedWeights) before reading them: write through it before the next
  // stage, and do not keep it past one. append_records marks all three, for a load through its
  // spans that ends before the next stage.
  nn::Mlp& actor() {
    packs_.actor_stale = true;
    return policy_.mutable_actor();
  }
  nn::Mlp& critic() {
    packs_.critic_stale = true;
    return critic_;
  }
  nn::Mlp& target() {
    packs_.target_stale = true;
    return target_;
  }
  const nn::Mlp& actor() const { return policy_.actor(); }
  const nn::Mlp& critic() const { return critic_; }
  const nn::Mlp& target() const { return target_; }
  float log_alpha() const { return log_alpha_[0]; }

  void append_records(std::vector<nn::Record>& records);

 private:
  // The buffers of one "a ~ pi(.|s; alpha), then Q_k(s, a; alpha)" pass, with a context per
  // network so that each pass keeps what its backward() consumes.
  struct PolicyPass {
    PolicyPass(const SacConfig& c, const nn::Mlp& actor, nn::Pass actor_pass,
               const nn::PackedWeights* actor_packed, const nn::Mlp& critic, nn::Pass critic_pass,
               const nn::PackedWeights* critic_packed, simd::Arena& arena);
    simd::MatView actor_in;     // (actor in x ld) [s; alpha feature]
    nn::MlpContext actor_ctx;   // actor(s; alpha) = (mu, raw log-std)
    simd::MatView eps;          // (act x ld) the reparameterisation's N(0, 1) noise
    nn::SquashedGaussian head;  // a and log pi(a|s; alpha)
    simd::MatView critic_in;    // (critic in x ld) [s; a; alpha feature]
    nn::MlpContext critic_ctx;  // (Q_1, Q_2)(s, a; alpha)
  };

  // update()'s work, on whatever threads the calling arena has.
  UpdateStats update_on_this_thread(const ReplayBuffer& buffer, uint32_t update_index);
  void write_inputs(simd::MatView x, simd::ConstMatView obs, simd::ConstMatView action,
                    const float* alpha, std::size_t n) const;
  // Samples a ~ pi(.|s; alpha) at the minibatch's obs (s or s') with noise drawn at
  // (noise, update index) and evaluates the twin critic q at (s, a), into pass.
  void sample_policy_and_critics(simd::ConstMatView obs, Purpose noise, const nn::Mlp& q,
                                 PolicyPass& pass);
  // bf16: packs the weights of the networks written since the learner last packed them.
  void repack_stale();

  // The bf16 copies of the networks' weights that every pass of an update reads (null in
  // fp32): rows of W^T from layer 1 for the actor (its backward pass wants no input gradient),
  // from layer 0 for the critic (the actor stage's does), none for the target. The learner's
  // own writes repack them as they write (Adam, Polyak; after init the flags below start
  // set); a stale flag marks a network that something else may have written since (the
  // non-const accessors, append_records).
  struct Packs {
    Packs(const SacConfig& config, const nn::Mlp& actor, const nn::Mlp& critic,
          const nn::Mlp& target);
    std::unique_ptr<nn::PackedWeights> actor, critic, target;
    bool actor_stale = true, critic_stale = true, target_stale = true;
  };

  SacConfig config_;
  simd::Rng rng_;
  AlphaDistribution alpha_dist_;
  Policy policy_;   // the actor [s; alpha feature] -> (mu, raw log-std), log alpha
  nn::Mlp critic_;  // twin: [s; a; alpha feature] -> (Q_1, Q_2)
  nn::Mlp target_;  // twin, Polyak-averaged critic
  nn::Adam actor_opt_, critic_opt_;
  Packs packs_;
  simd::Arena arena_;
  PolicyPass next_;            // critic stage: a' ~ pi(.|s'; alpha), Qbar_k(s', a')
  PolicyPass pi_;              // actor stage:  a~ ~ pi(.|s; alpha),  Q_k(s, a~)
  simd::MatView critic_in_;    // (critic in x ld) [s; a; alpha feature] of the replayed a
  nn::MlpContext critic_ctx_;  // Q_k(s, a) of the critic stage
  simd::MatView alpha_;        // (1 x ld) the minibatch's alphas
  simd::MatView targets_;      // (1 x ld) y
  simd::MatView d_q_;          // (2 x ld) dJ/dQ_k
  simd::MatView d_head_;       // (2 act x ld) dJ_pi/d(actor output)
  simd::MatView d_logp_;       // (1 x ld) dJ_pi/dlog pi
  std::vector<std::vector<uint64_t>> shapes_;
  // SACV1's log alpha (the policy's buffer) and its gradient and Adam state, 16-float
  // buffers of which element 0 is used.
  float* log_alpha_;
  simd::MatView log_alpha_grad_, log_alpha_m_, log_alpha_v_;
  uint64_t alpha_steps_ = 0;
  const Minibatch* minibatch_ = nullptr;
  std::unique_ptr<Minibatch> sampled_;
  uint32_t update_index_ = 0;
  double sample_seconds_ = 0;  // buffer.sample()'s, for take_sample_seconds()
  // A one-thread arena: an update run in it wakes no second thread, not even for its
  // remaining parallel loops (the head, the gradient sums, Adam). Unused where the calling
  // arena has one thread anyway.
  std::unique_ptr<tbb::task_arena> serial_;
  // Null where every update runs in serial_ (networks below nn::worth_parallel).
  std::unique_ptr<ThreadChoice> thread_choice_;
  std::size_t choice_threads_ = 0;  // the threads thread_choice_'s probe timed
  uint64_t one_thread_updates_ = 0, updates_ = 0;
};

}  // namespace mas
