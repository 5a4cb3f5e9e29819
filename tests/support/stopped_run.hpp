#pragma once
// A run stopped as a kill right after a checkpoint would leave it, for the resume tests.

#include "app/run_dir.hpp"
#include "mas/trainer.hpp"

#include <filesystem>
#include <vector>

namespace mas::test {

// Creates a run of config at dir and trains it until its `evaluations`-th evaluation has
// written metrics.csv's rows and the checkpoint; nothing after that is written.
inline void stop_after_evaluations(const std::filesystem::path& dir, const TrainConfig& config,
                                   int evaluations) {
  RunDirectory run = RunDirectory::create(dir, config);
  Trainer trainer(run.config());
  int evaluated = 0;
  struct Stop {};
  try {
    trainer.run({[&](const std::vector<EvalRow>& rows) {
                   run.append_metrics(rows);
                   run.save(trainer);
                   if (++evaluated == evaluations) throw Stop{};
                 },
                 {}});
  } catch (const Stop&) {
  }
}

}  // namespace mas::test
