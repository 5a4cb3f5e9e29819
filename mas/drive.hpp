#pragma once
// `mas drive`: one car of a run's evaluation map, started from a common state (a route, a
// distance along it, a speed) and driven by the run's deterministic policy, its trajectory
// written as CSV. Two runs driven from the same state give the paper's Fig. 6.

#include <cstddef>
#include <filesystem>

namespace mas {

struct DriveOptions {
  std::size_t route = 0;   // route id of the evaluation routes
  double start_m = 0;      // metres along the route
  float speed = 6.0f;      // m/s at the start
  float alpha = 0.0f;      // MAS: the policy's alpha; SACV0 / SACV1 use their own
  std::size_t steps = 30;  // 3 s
};

// Writes t,x,y,yaw,speed,reward,terminated,truncated (the body centre, t = 0 the start).
// Throws std::invalid_argument for a run that is not a car run or has no checkpoint.
void drive(const std::filesystem::path& run_dir, const DriveOptions& options,
           const std::filesystem::path& csv);

}  // namespace mas
