#pragma once
// What a SACV0 / SACV1 / MAS agent is: its algorithm (how alpha is chosen), its networks'
// shapes and its training constants. The learner (mas/sac.hpp) trains one; the policy
// (mas/policy.hpp) acts as one.

#include "batch_env/params.hpp"
#include "mas/alpha_dist.hpp"
#include "nn/alpha.hpp"
#include "nn/bf16.hpp"
#include "nn/gaussian.hpp"

#include <array>
#include <cstddef>
#include <string>
#include <string_view>
#include <vector>

namespace mas {

enum class AlphaMode { kFixed, kLearned, kSampled };

// How act() picks an action: a draw from the squashed Gaussian, or its mode tanh(mean)
// (MakeDeterministic, the paper's evaluation policy).
enum class ActionChoice { kSample, kDeterministic };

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

// A SacConfig as its config keys (`sac.<name>`) hold it. sac.alpha and sac.alpha_dist are
// kept as written until sac.algo is known: MAS samples from the distribution, SACV0 and
// SACV1 start from Fixed(alpha), and the other algorithm's key stays at its default.
struct SacKeys {
  SacConfig config;
  float alpha = AlphaDistSpec{}.a;        // sac.alpha
  std::string alpha_dist = "unif(0, 2)";  // sac.alpha_dist

  // config with its alpha resolved; throws std::invalid_argument naming sac.alpha_dist
  // where MAS cannot read it.
  SacConfig resolved() const;
  // The keys that give c.
  static SacKeys of(const SacConfig& c);
};

// Every sac.* key (names without the section), in the order configs list them; the bounds
// SacConfig::validate() checks.
const std::vector<env::FieldKey<SacKeys>>& sac_keys();

}  // namespace mas
