#pragma once
// `mas drive`: one car of a run's evaluation map, started from a common state (a route, a
// distance along it, a speed) and driven by the run's deterministic policy, its trajectory
// written as CSV. Two runs driven from the same state give the paper's Fig. 6.
// `mas expert`: the car's scripted expert on a car config's evaluation routes, evaluated as
// a trained policy is.

#include "batch_env/car_expert.hpp"
#include "mas/evaluation.hpp"
#include "mas/trainer.hpp"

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

// The scripted expert (env::CarExpert) on the evaluation routes of a car config:
// eval_episodes cars, one episode each, counted as the trainer counts a policy's
// (run_episodes), the evaluation environment reset with the config's seed; with the spec of
// the car it drove (whose metrics the pass holds). Throws std::invalid_argument for a config
// that is not the car's.
struct ExpertEvaluation {
  env::EnvSpec spec;
  EvalPass pass;
};
ExpertEvaluation evaluate_expert(const TrainConfig& config, const env::CarExpertConfig& expert);

// `mas expert`: evaluate_expert, printed as a table of the pass's metrics and, with a csv
// path, written as one CSV row under a header (the expert's settings, then the metrics).
int expert(const TrainConfig& config, const env::CarExpertConfig& expert,
           const std::filesystem::path& csv);

}  // namespace mas
