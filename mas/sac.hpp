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
#include "mas/replay.hpp"
#include "mas/rng_purpose.hpp"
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
#include <vector>

namespace mas {

enum class AlphaMode { kFixed, kLearned, kSampled };

// How act() picks an action: a draw from the squashed Gaussian, or its mode tanh(mean)
// (MakeDeterministic, the paper's evaluation policy).
enum class ActionChoice { kSample, kDeterministic };

// Whether a stage of update() takes its optimiser step after computing its gradients.
enum class StageStep { kApply, kGradientsOnly };

// Every algorithm's name: in configs (sac.algo) and summaries, and for people.
struct AlgoName {
  AlphaMode mode;
  const char* key;      // "sacv0", "sacv1", "mas"
  const char* display;  // "SACV0", "SACV1", "MAS"
};
inline constexpr std::array<AlgoName, 3> kAlgoNames = {{
    {AlphaMode::kFixed, "sacv0", "SACV0"},
    {AlphaMode::kLearned, "sacv1", "SACV1"},
    {AlphaMode::kSampled, "mas", "MAS"},
}};
const AlgoName& algo_name(AlphaMode mode);
// Throws std::invalid_argument naming the key and the known ones.
AlphaMode algo_from_key(std::string_view key);

struct SacConfig {
  std::size_t obs_dim = 0;
  std::size_t act_dim = 0;
  std::vector<std::size_t> hidden = {256, 256};
  std::size_t batch = 256;
  float gamma = 0.99f;
  float tau = 0.005f;
  float actor_lr = 3e-4f;
  float critic_lr = 3e-4f;
  float alpha_lr = 3e-4f;
  float reward_scale = 1.0f;
  AlphaMode mode = AlphaMode::kFixed;
  AlphaDistSpec alpha;                 // kFixed: Fixed(a); kLearned: initial Fixed(a); kSampled: P
  float target_entropy_offset = 0.0f;  // kLearned: target entropy = -act_dim + offset
  bool alpha_per_sample = false;       // kSampled: one alpha per sample, not per minibatch
  nn::AlphaConditioning conditioning;  // used only with kSampled
  nn::LogStdBounds log_std;
  nn::Precision precision = nn::Precision::kFp32;  // of the training passes (acting is fp32)

  // Throws std::invalid_argument naming the field and its value.
  void validate() const;
  bool conditioned() const { return mode == AlphaMode::kSampled && conditioning.features() > 0; }
  float target_entropy() const { return -static_cast<float>(act_dim) + target_entropy_offset; }
};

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

  const SacConfig& config() const { return config_; }
  // The most agents one act() call takes.
  std::size_t act_batch() const { return act_ctx_.max_batch(); }

  // One gradient step of every network on a minibatch sampled from the buffer.
  UpdateStats update(const ReplayBuffer& buffer, uint32_t update_index);

  // The stages of update() on a given minibatch, for tests: each computes its gradients
  // and, with StageStep::kApply, takes its optimiser step. alpha(): this minibatch's alphas.
  void begin_minibatch(const Minibatch& mb, uint32_t update_index);
  double critic_stage(StageStep step);
  double actor_stage(StageStep step);
  double alpha_stage(StageStep step);
  void target_stage();
  std::span<const float> alpha() const { return {alpha_.data, minibatch_->batch}; }
  simd::ConstMatView critic_targets() const { return targets_; }  // (1 x ld) y of the minibatch

  // Actions in [-1, 1] for the first n agents: obs (obs_dim x ld), alpha per agent (used by
  // MAS; SACV0 / SACV1 act with their own alpha), sampled with noise from
  // (agent, Purpose::kExploreNoise, step) or deterministic tanh(mean).
  void act(simd::ConstMatView obs, const float* alpha, std::size_t n, ActionChoice choice,
           const simd::Rng& rng, uint32_t step, simd::MatView actions);
  // The log-probabilities of the last stochastic act(), (1 x ld).
  simd::ConstMatView act_log_prob() const { return act_head_.log_prob(); }

  // The current alpha of SACV0 / SACV1 (for MAS: the distribution's mean).
  float current_alpha() const;
  const AlphaDistribution& alpha_distribution() const { return alpha_dist_; }
  AlphaDistribution& alpha_distribution() { return alpha_dist_; }

  nn::Mlp& actor() { return actor_; }
  nn::Mlp& critic() { return critic_; }
  nn::Mlp& target() { return target_; }
  float log_alpha() const { return log_alpha_[0]; }

  void append_records(std::vector<nn::Record>& records);

 private:
  // The buffers of one "a ~ pi(.|s; alpha), then Q_k(s, a; alpha)" pass, with a context per
  // network so that each pass keeps what its backward() consumes.
  struct PolicyPass {
    PolicyPass(const SacConfig& c, const nn::Mlp& actor, nn::Pass actor_pass, const nn::Mlp& critic,
               nn::Pass critic_pass, simd::Arena& arena);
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

  SacConfig config_;
  simd::Rng rng_;
  AlphaDistribution alpha_dist_;
  nn::Mlp actor_;   // [s; alpha feature] -> (mu, raw log-std)
  nn::Mlp critic_;  // twin: [s; a; alpha feature] -> (Q_1, Q_2)
  nn::Mlp target_;  // twin, Polyak-averaged critic
  nn::Adam actor_opt_, critic_opt_;
  simd::Arena arena_;
  PolicyPass next_;            // critic stage: a' ~ pi(.|s'; alpha), Qbar_k(s', a')
  PolicyPass pi_;              // actor stage:  a~ ~ pi(.|s; alpha),  Q_k(s, a~)
  simd::MatView critic_in_;    // (critic in x ld) [s; a; alpha feature] of the replayed a
  nn::MlpContext critic_ctx_;  // Q_k(s, a) of the critic stage
  nn::MlpContext act_ctx_;
  nn::SquashedGaussian act_head_;
  simd::MatView act_in_;     // (actor in x padded(act_batch))
  simd::MatView alpha_;      // (1 x ld) the minibatch's alphas
  simd::MatView targets_;    // (1 x ld) y
  simd::MatView d_q_;        // (2 x ld) dJ/dQ_k
  simd::MatView d_head_;     // (2 act x ld) dJ_pi/d(actor output)
  simd::MatView d_logp_;     // (1 x ld) dJ_pi/dlog pi
  simd::MatView act_eps_;    // (act x padded(act_batch))
  simd::MatView act_alpha_;  // (1 x padded(act_batch))
  std::vector<std::vector<uint64_t>> shapes_;
  // SACV1's log alpha and its Adam state, as 16-float buffers (element 0 is used).
  simd::MatView log_alpha_buf_, log_alpha_grad_, log_alpha_m_, log_alpha_v_;
  float* log_alpha_;
  uint64_t alpha_steps_ = 0;
  const Minibatch* minibatch_ = nullptr;
  std::unique_ptr<Minibatch> sampled_;
  uint32_t update_index_ = 0;
  // Networks too small for a second thread (nn::worth_parallel): update() runs in this
  // one-thread arena, so that its remaining parallel loops (the head, the gradient sums,
  // Adam) do not wake one either. Null otherwise.
  std::unique_ptr<tbb::task_arena> serial_;
};

}  // namespace mas
