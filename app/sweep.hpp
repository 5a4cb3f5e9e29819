#pragma once
// `mas sweep`: variants x seeds, each a run directory under out/<variant>/seed<N>, trained
// `jobs` at a time with the threads split between them (the last run in flight takes them
// all for its updates), by one process or by every rank of an MPI job (app/sweep_team.hpp).
// A sweep's folder has one owner (its .lock, held by rank 0); rerunning the same sweep keeps
// the finished runs as they are, resumes the stopped ones and starts the rest, so it
// continues wherever it was stopped.
//
// Runs are claimed, not handed out: a thread that takes run k's claim, an flock on
// out/.claims/<variant>.seed<N>.lock, trains it and lets go when done; a taken claim is
// skipped. A member that dies (SIGKILL, a lost node) drops its claims with it, so a rerun
// takes them again, and nothing but its runs' progress since their last checkpoint is lost.
// No scheduler, no single process whose death stalls the others, no MPI traffic while runs
// train, and a serial rerun continues an MPI sweep the same way.

#include <cstddef>
#include <filesystem>
#include <string>
#include <vector>

namespace mas {

class SweepTeam;

struct SweepArgs {
  std::filesystem::path config_dir;   // <variant>.toml files
  std::vector<std::string> variants;  // none: every .toml of config_dir
  int seeds = 1;
  std::vector<std::string> sets;
  std::filesystem::path out;
  int jobs = 1;
  std::size_t threads = 0;  // split between the jobs (0: every core)
};

// One run of a sweep: its variant config, seed, folder and overrides (the sweep's --set, then
// run.seed).
struct SweepRun {
  std::string variant;
  int seed = 0;
  std::filesystem::path config;
  std::filesystem::path dir;
  std::vector<std::string> sets;
};
// The runs of a sweep, variant by variant (sorted when args.variants is empty), seeds 1..N.
// Throws std::invalid_argument naming a missing folder or config, or bad counts.
std::vector<SweepRun> plan_sweep(const SweepArgs& args);

// Trains the plan's runs. Refuses, before any run starts, a run folder whose config.toml
// differs from what the configs and sets give now, naming the keys. Returns 0 when every run
// is complete, 128 + the signal when stopped by one (app/stop_signal.hpp): then the runs in
// progress have written their checkpoints. Rank 0 prints a line per run started and per run
// finished (with the sweep's progress and an ETA) and at the end which runs are incomplete;
// with none failed or stopped and some incomplete (a claim held outside the sweep), it
// returns 1.
int sweep(const SweepArgs& args);
// The same as one member of a team: every member calls it with the same args.
int sweep(const SweepArgs& args, SweepTeam& team);

}  // namespace mas
