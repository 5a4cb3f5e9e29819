#include "mas/run_dir.hpp"

#include "mas/config.hpp"

#include <fmt/core.h>
#include <nlohmann/json.hpp>

#include <cmath>
#include <fstream>
#include <stdexcept>

namespace mas {

namespace fs = std::filesystem;

namespace {

void write_text_atomic(const fs::path& path, const std::string& text) {
  const fs::path tmp = path.string() + ".tmp";
  {
    std::ofstream out(tmp, std::ios::trunc);
    out << text;
    if (!out) throw std::runtime_error("cannot write " + tmp.string());
  }
  fs::rename(tmp, path);
}

}  // namespace

RunDirectory::RunDirectory(fs::path dir, TrainConfig config)
    : dir_(std::move(dir)), config_(std::move(config)) {}

std::string RunDirectory::csv_header() {
  return "env_steps,wall_s,alpha_eval,regular_return,stochastic_return,entropic_value,"
         "critic_loss,actor_loss,alpha_loss,train_alpha,minibatch_alpha,entropy,q,updates,"
         "env_steps_per_s,updates_per_s,faults,success_rate\n";
}

RunDirectory RunDirectory::create(const fs::path& dir, const TrainConfig& config) {
  if (fs::exists(dir / "config.toml"))
    throw std::invalid_argument(fmt::format(
        "{} already holds a run; continue it with --resume {} or choose another --out", dir.string(),
        dir.string()));
  fs::create_directories(dir);
  RunDirectory run(dir, config);
  write_text_atomic(dir / "config.toml", to_toml(config));
  write_text_atomic(dir / "metrics.csv", csv_header());
  run.metrics_bytes_ = csv_header().size();
  return run;
}

RunDirectory RunDirectory::open(const fs::path& dir) {
  if (!fs::exists(dir / "config.toml"))
    throw std::invalid_argument(fmt::format("{} holds no run (no config.toml)", dir.string()));
  RunDirectory run(dir, load_config(dir / "config.toml", {}));
  run.metrics_bytes_ = fs::exists(dir / "metrics.csv") ? fs::file_size(dir / "metrics.csv") : 0;
  return run;
}

bool RunDirectory::has_checkpoint() const { return fs::exists(checkpoint()); }

void RunDirectory::append_metrics(const std::vector<EvalRow>& rows) {
  std::ofstream out(dir_ / "metrics.csv", std::ios::app);
  for (const EvalRow& r : rows)
    out << fmt::format("{},{:.3f},{},{:.9g},{:.9g},{:.9g},{:.9g},{:.9g},{:.9g},{:.9g},{:.9g},{:.9g},{:.9g},{},{:.1f},{:.1f},{},{}\n",
                       r.env_steps, r.wall_s, r.alpha_eval, r.regular_return, r.stochastic_return,
                       r.entropic_value, r.train.critic_loss, r.train.actor_loss, r.train.alpha_loss,
                       r.train_alpha, r.train.alpha, r.train.entropy, r.train.q, r.updates,
                       r.env_steps_per_s, r.updates_per_s, r.faults,
                       std::isnan(r.success_rate) ? std::string() : fmt::format("{:.6g}", r.success_rate));
  out.flush();
  if (!out) throw std::runtime_error("cannot append to " + (dir_ / "metrics.csv").string());
  metrics_bytes_ = fs::file_size(dir_ / "metrics.csv");
}

void RunDirectory::write_summary(const Trainer& trainer, const std::vector<EvalRow>& last) const {
  nlohmann::json j;
  j["algo"] = config_.sac.mode == AlphaMode::kSampled ? "mas" : config_.sac.mode == AlphaMode::kLearned ? "sacv1" : "sacv0";
  j["alpha_dist"] = format_alpha_dist(config_.sac.alpha);
  j["env"] = config_.env;
  j["seed"] = config_.seed;
  j["env_steps"] = trainer.env_steps();
  j["updates"] = trainer.updates();
  nlohmann::json evals = nlohmann::json::array();
  for (const EvalRow& r : last)
    evals.push_back({{"alpha", r.alpha_eval}, {"regular_return", r.regular_return},
                     {"stochastic_return", r.stochastic_return}, {"entropic_value", r.entropic_value},
                     {"success_rate", std::isnan(r.success_rate) ? nlohmann::json() : nlohmann::json(r.success_rate)}});
  j["final_eval"] = evals;
  if (!last.empty()) {
    j["wall_s"] = last.front().wall_s;
    j["train_alpha"] = last.front().train_alpha;
  }
  write_text_atomic(dir_ / "summary.json", j.dump(2) + "\n");
}

void RunDirectory::save(Trainer& trainer) {
  std::vector<nn::Record> records = trainer.checkpoint_records();
  records.push_back({"run.metrics_bytes", std::span<uint64_t>(&metrics_bytes_, 1)});
  nn::save_records(checkpoint(), records);
}

void RunDirectory::restore(Trainer& trainer) {
  std::vector<nn::Record> records = trainer.checkpoint_records();
  uint64_t bytes = 0;
  records.push_back({"run.metrics_bytes", std::span<uint64_t>(&bytes, 1)});
  nn::load_records(checkpoint(), records);
  trainer.checkpoint_loaded();
  const fs::path metrics = dir_ / "metrics.csv";
  if (!fs::exists(metrics) || fs::file_size(metrics) < bytes)
    throw std::runtime_error(fmt::format("{} is shorter than its checkpoint expects ({} bytes)",
                                         metrics.string(), bytes));
  fs::resize_file(metrics, bytes);
  metrics_bytes_ = bytes;
}

}  // namespace mas
