#pragma once
// The purpose word of the environments' random draws (see simd/random.hpp). The learner's
// purposes (mas/rng_purpose.hpp) start at 100, so the two never share a counter.

#include <cstdint>

namespace mas::env {

enum : uint32_t {
  kPurposeResetQpos = 1,  // row = qpos coordinate, index = episode
  kPurposeResetQvel = 2,  // row = qvel coordinate, index = episode
  kPurposeGoal = 3,       // row = goal coordinate, index = episode
  kPurposeCarRoute = 4,   // the car's next route, index = steps taken when it starts
};

}  // namespace mas::env
