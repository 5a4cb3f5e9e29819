#pragma once
// A run directory:
//   config.toml     the resolved config, every key (what `mas train --resume` reads)
//   metrics.csv     one row per evaluation and evaluated alpha; after success_rate one
//                   column per episode metric of the environment (EnvSpec::episode_metrics)
//   summary.json    the final evaluation, totals and throughput
//   checkpoint.bin  the whole training state, rewritten atomically after every evaluation
//   *.png           plots, made by `mas plot` (scripts/plot.py)

#include "mas/trainer.hpp"

#include <filesystem>
#include <string>
#include <vector>

namespace mas {

class RunDirectory {
 public:
  // A new run: creates dir (refusing one that already holds a run) and writes config.toml,
  // and metrics.csv's header with the episode metrics of the environment config.env builds.
  static RunDirectory create(const std::filesystem::path& dir, const TrainConfig& config);
  // An existing run, for --resume and eval: reads its config.toml and metrics.csv's header.
  static RunDirectory open(const std::filesystem::path& dir);

  const std::filesystem::path& path() const { return dir_; }
  const TrainConfig& config() const { return config_; }
  std::filesystem::path checkpoint() const { return dir_ / "checkpoint.bin"; }
  bool has_checkpoint() const;

  void append_metrics(const std::vector<EvalRow>& rows);
  void write_summary(const Trainer& trainer, const std::vector<EvalRow>& last) const;

  // Checkpoints the trainer together with the length of metrics.csv it matches.
  void save(Trainer& trainer);
  // Restores the trainer and cuts metrics.csv back to the rows the checkpoint had seen.
  // Throws, changing nothing, if metrics.csv's metric columns are not the environment's.
  void restore(Trainer& trainer);

  // metrics.csv's first line: the fixed columns, then one per episode metric. Throws
  // std::invalid_argument on a metric name that is not [A-Za-z0-9_]+ or repeats a column.
  static std::string csv_header(const std::vector<std::string>& episode_metrics);

 private:
  RunDirectory(std::filesystem::path dir, TrainConfig config);
  std::filesystem::path dir_;
  TrainConfig config_;
  std::vector<std::string> episode_metrics_;  // metrics.csv's columns after success_rate
  uint64_t metrics_bytes_ = 0;
};

}  // namespace mas
