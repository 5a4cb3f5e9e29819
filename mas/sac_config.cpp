#include "mas/sac_config.hpp"

#include <fmt/core.h>
#include <fmt/ranges.h>

#include <cmath>
#include <stdexcept>
#include <string>

namespace mas {

const AlgoName& algo_name(AlphaMode mode) {
  for (const AlgoName& a : kAlgoNames)
    if (a.mode == mode) return a;
  throw std::logic_error("algo_name: an AlphaMode without a name");
}

AlphaMode algo_from_key(std::string_view key) {
  for (const AlgoName& a : kAlgoNames)
    if (key == a.key) return a.mode;
  std::vector<std::string_view> known;
  for (const AlgoName& a : kAlgoNames)
    known.push_back(a.key);
  throw std::invalid_argument(
      fmt::format("unknown algorithm '{}' (known: {})", key, fmt::join(known, ", ")));
}

void SacConfig::validate() const {
  auto bad = [](const std::string& what) { throw std::invalid_argument("sac: " + what); };
  if (obs_dim == 0 || act_dim == 0)
    bad(fmt::format("obs_dim and act_dim must be >= 1, got {} and {}", obs_dim, act_dim));
  if (batch == 0 || batch > (1u << 20))
    bad(fmt::format("batch must be in [1, 2^20], got {}", batch));
  if (!(gamma >= 0.0f && gamma <= 1.0f)) bad(fmt::format("gamma must be in [0, 1], got {}", gamma));
  if (!(tau > 0.0f && tau <= 1.0f)) bad(fmt::format("tau must be in (0, 1], got {}", tau));
  for (float lr : {actor_lr, critic_lr, alpha_lr})
    if (!(lr > 0.0f) || !std::isfinite(lr))
      bad(fmt::format("learning rates must be > 0, got {}", lr));
  if (!(reward_scale > 0.0f)) bad(fmt::format("reward_scale must be > 0, got {}", reward_scale));
  if (mode != AlphaMode::kSampled && alpha.kind != AlphaKind::kFixed)
    bad("SACV0 and SACV1 take a Fixed(alpha) distribution (the initial alpha), got " +
        alpha.describe());
  if (mode == AlphaMode::kLearned && !(alpha.a > 0.0f))
    bad(fmt::format("SACV1's initial alpha must be > 0, got {}", alpha.a));
  alpha.validate();
}

}  // namespace mas
