#pragma once
// The acting half of a SACV0 / SACV1 / MAS agent: the actor network, the alpha it acts at
// (its own for SACV0 and SACV1, the caller's per agent for MAS) and the squashed-Gaussian
// head. A SacLearner acts through its Policy and trains its actor and log alpha in place;
// load_policy() gives one from a checkpoint alone, without critics, optimisers, a replay
// buffer or environments (`mas eval`, `mas drive`, masbatch.load_policy).
//
// Acting always runs in fp32, whatever precision the training passes use.

#include "mas/sac_config.hpp"
#include "nn/gaussian.hpp"
#include "nn/mlp.hpp"
#include "nn/serialize.hpp"
#include "simd/layout.hpp"
#include "simd/random.hpp"

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <vector>

namespace mas {

// The actor of an agent: [s; alpha feature] -> (mu, raw log-std), 2 act_dim outputs.
nn::MlpSpec actor_spec(const SacConfig& config);
// Its input width: obs_dim, plus the alpha features where the config conditions on alpha.
std::size_t actor_inputs(const SacConfig& config);

class Policy {
 public:
  // act_batch: the most agents one act() call takes. The actor's parameters start at zero
  // (a learner initialises them; load_policy reads them); log alpha at log(config.alpha.a).
  Policy(const SacConfig& config, std::size_t act_batch);

  const SacConfig& config() const { return config_; }
  std::size_t act_batch() const { return act_ctx_.max_batch(); }
  bool conditioned_on_alpha() const { return config_.mode == AlphaMode::kSampled; }

  const nn::Mlp& actor() const { return actor_; }
  // SACV1's log alpha, which its learner trains in place: a (1 x 1) buffer, element 0 used.
  simd::MatView log_alpha_buffer() { return log_alpha_; }
  float log_alpha() const { return log_alpha_.data[0]; }
  // The alpha SACV0 (its fixed alpha) and SACV1 (exp(log alpha)) act at; for MAS, which acts
  // at the alphas each act() names, the mean of its configured distribution (for Proj the
  // distribution before any projection, as a loaded trainer has it).
  float own_alpha() const;

  // Actions in [-1, 1] for the first n <= act_batch() agents: obs (obs_dim x ld); alpha, one
  // per agent, conditions MAS (SACV0 and SACV1 act at own_alpha() and may pass null); drawn
  // with noise from (agent, Purpose::kExploreNoise, step) of rng, or the mode tanh(mean).
  void act(simd::ConstMatView obs, const float* alpha, std::size_t n, ActionChoice choice,
           const simd::Rng& rng, uint32_t step, simd::MatView actions);
  // The log-probabilities of the last ActionChoice::kSample act(), (1 x ld).
  simd::ConstMatView log_prob() const { return head_.log_prob(); }

  // The records a checkpoint keeps of the policy and load_policy() reads: actor.shape (must
  // match), actor.params and log_alpha. A learner writes the same names, with the actor's
  // optimiser beside them; its own policy loads through the learner's records (this one
  // throws std::logic_error for a learner's policy, whose actor's bf16 copies the learner
  // keeps).
  static constexpr const char* kActorRecords = "actor";  // the prefix of nn::append_records
  static constexpr const char* kLogAlphaRecord = "log_alpha";
  void append_records(std::vector<nn::Record>& records);

 private:
  // Written by its learner alone (which keeps the actor's bf16 copies current: SacLearner).
  friend class SacLearner;
  nn::Mlp& mutable_actor() { return actor_; }
  bool owned_by_learner_ = false;

  SacConfig config_;
  nn::Mlp actor_;
  nn::MlpContext act_ctx_;
  nn::SquashedGaussian head_;
  simd::Arena arena_;
  simd::MatView input_;      // (actor inputs x padded(act_batch)) [s; alpha feature]
  simd::MatView eps_;        // (act_dim x padded(act_batch)) the sample's N(0, 1) noise
  simd::MatView log_alpha_;  // (1 x 1)
  std::vector<uint64_t> shape_;
};

// The policy of a run's checkpoint (a trainer's whole state): reads only the records
// Policy::append_records names, after validating the whole file. Throws std::runtime_error
// naming the file and the problem (another configuration's checkpoint included).
void load_policy(const std::filesystem::path& checkpoint, Policy& policy);

}  // namespace mas
