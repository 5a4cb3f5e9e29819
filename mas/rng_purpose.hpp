#pragma once
// The purpose word of every random draw the learners and the trainer make (the second
// Philox counter word, see simd/random.hpp). Environments use purposes below 100.

#include <cstdint>

namespace mas {

enum class Purpose : uint32_t {
  kReplaySlot = 100,      // stream = minibatch slot, index = update
  kAlphaMinibatch,        // stream = minibatch slot (0 for one alpha per minibatch), index = update
  kTargetNoise,           // eps of a' ~ pi(.|s'), stream = slot, index = update
  kActorNoise,            // eps of a ~ pi(.|s) in the actor loss, stream = slot, index = update
  kExploreAlpha,          // stream = agent, index = environment step
  kExploreNoise,          // eps of the acting policy, stream = agent, index = environment step
  kWarmupAction,          // uniform actions before learning starts
  kAlphaValueSlot = 108,  // Proj's V(alpha) fit: stream = slot, index = refresh, sub = step
  kEpisodeAlpha,          // Proj: an agent's alpha for its next episode, index = env step
};

inline uint32_t purpose(Purpose p) {
  return static_cast<uint32_t>(p);
}

}  // namespace mas
