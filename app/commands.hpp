#pragma once
// The work behind the `mas` command line (app/main.cpp parses the options and calls these):
//   train   a new run (--config, --set, --out) or a stopped one continued (--resume)
//   eval    a run's checkpoint at chosen alphas, read-only
//   (sweep  variants x seeds: app/sweep.hpp; demo: app/demo.hpp)
//   plot    scripts/plot.py on a run or sweep folder
//
// Bad input throws std::invalid_argument, failed I/O std::runtime_error, each naming the
// value or file at fault, and neither leaves a run half-changed. While a StopSignals object
// lives (app/stop_signal.hpp), Ctrl-C or SIGTERM makes train and sweep checkpoint what runs
// and return 128 + the signal.

#include "app/run_dir.hpp"

#include <cstddef>
#include <filesystem>
#include <string>
#include <vector>

namespace mas {

class CoreLoan;  // mas/core_loan.hpp

enum class Verbosity { kNormal, kQuiet };  // kQuiet: no progress and no evaluation lines

struct TrainArgs {
  std::filesystem::path config_file;  // a new run: its config, with the overrides
  std::vector<std::string> sets;
  std::filesystem::path out;
  std::filesystem::path resume;                  // or the run to continue
  DataChange data_change = DataChange::kRefuse;  // resume: a changed map or model file
  CoreLoan* core_loan = nullptr;  // cores the updates may take when it opens (sweeps)
};
// 0 when the run is complete (also when it already was: then nothing is written), 128 + the
// signal when stopped by one.
int train(const TrainArgs& args, Verbosity verbosity = Verbosity::kNormal);
// The same, telling how it ended (app/sweep.cpp schedules runs with it).
enum class TrainEnd { kTrained, kAlreadyComplete, kStopped };
TrainEnd train_run(const TrainArgs& args, Verbosity verbosity);

struct EvalArgs {
  std::filesystem::path run;
  std::vector<float> alphas;           // none: the run's own
  std::filesystem::path csv;           // optional: the table as CSV
  std::filesystem::path trajectories;  // optional: every observation of every episode
  // "section.key=value" for keys that only the evaluation reads (run.eval_episodes,
  // run.eval_alphas, car.eval_map, car.eval_traffic, ...); any other key is refused, naming it.
  std::vector<std::string> sets;
};
int eval(const EvalArgs& args);

// scripts/plot.py on a run or sweep folder, with find_python() (app/programs.hpp).
int plot(const std::filesystem::path& dir);
int draw_map(const std::string& map, const std::filesystem::path& out);

// "0,0.1,1" -> {0, 0.1, 1}. Throws std::invalid_argument naming an empty item, a word that
// is not a number, or one that is negative or not finite.
std::vector<float> parse_alpha_list(const std::string& text);

}  // namespace mas
