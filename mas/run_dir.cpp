#include "mas/run_dir.hpp"

#include "mas/config.hpp"

#define XXH_INLINE_ALL
#include <xxhash.h>

#include <fmt/core.h>
#include <fmt/ranges.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <array>
#include <cctype>
#include <cmath>
#include <sstream>
#include <stdexcept>

namespace mas {

namespace fs = std::filesystem;

namespace {

// A number, or an empty cell for NaN (a rate or mean over no episodes).
std::string cell(double v, const char* format) {
  return std::isnan(v) ? std::string() : fmt::format(fmt::runtime(format), v);
}
std::string g9(double v) {
  return fmt::format("{:.9g}", v);
}

// metrics.csv's columns before the environment's episode metrics (EnvSpec::episode_metrics,
// which follow in the spec's order): the header's name and the cell of a row.
struct MetricsColumn {
  const char* name;
  std::string (*cell)(const EvalRow&);
};
constexpr std::array<MetricsColumn, 18> kColumns = {{
    {"env_steps", [](const EvalRow& r) { return fmt::format("{}", r.env_steps); }},
    {"wall_s", [](const EvalRow& r) { return fmt::format("{:.3f}", r.wall_s); }},
    {"alpha_eval", [](const EvalRow& r) { return fmt::format("{}", r.alpha_eval); }},
    {"regular_return", [](const EvalRow& r) { return g9(r.regular_return); }},
    {"stochastic_return", [](const EvalRow& r) { return g9(r.stochastic_return); }},
    {"entropic_value", [](const EvalRow& r) { return g9(r.entropic_value); }},
    {"critic_loss", [](const EvalRow& r) { return g9(r.train.critic_loss); }},
    {"actor_loss", [](const EvalRow& r) { return g9(r.train.actor_loss); }},
    {"alpha_loss", [](const EvalRow& r) { return g9(r.train.alpha_loss); }},
    {"train_alpha", [](const EvalRow& r) { return g9(r.train_alpha); }},
    {"minibatch_alpha", [](const EvalRow& r) { return g9(r.train.alpha); }},
    {"entropy", [](const EvalRow& r) { return g9(r.train.entropy); }},
    {"q", [](const EvalRow& r) { return g9(r.train.q); }},
    {"updates", [](const EvalRow& r) { return fmt::format("{}", r.updates); }},
    {"env_steps_per_s", [](const EvalRow& r) { return fmt::format("{:.1f}", r.env_steps_per_s); }},
    {"updates_per_s", [](const EvalRow& r) { return fmt::format("{:.1f}", r.updates_per_s); }},
    {"faults", [](const EvalRow& r) { return fmt::format("{}", r.faults); }},
    {"success_rate", [](const EvalRow& r) { return cell(r.success_rate, "{:.6g}"); }},
}};

std::vector<std::string> fixed_columns() {
  std::vector<std::string> names;
  for (const MetricsColumn& c : kColumns)
    names.emplace_back(c.name);
  return names;
}

// The episode metrics named by metrics.csv's header (none if the file is missing or empty).
std::vector<std::string> header_metrics(const fs::path& metrics) {
  if (!fs::exists(metrics)) return {};
  std::istringstream in(io::read_file(metrics));
  std::string line;
  if (!std::getline(in, line)) return {};
  std::vector<std::string> columns;
  for (std::size_t begin = 0; begin <= line.size();) {
    const std::size_t end = std::min(line.find(',', begin), line.size());
    columns.push_back(line.substr(begin, end - begin));
    begin = end + 1;
  }
  const std::vector<std::string> fixed = fixed_columns();
  if (columns.size() < fixed.size() || !std::equal(fixed.begin(), fixed.end(), columns.begin()))
    throw std::runtime_error(
        fmt::format("{}'s header is not a metrics header: {}", metrics.string(), line));
  return {columns.begin() + static_cast<std::ptrdiff_t>(fixed.size()), columns.end()};
}

}  // namespace

RunDirectory::RunDirectory(fs::path dir, TrainConfig config)
    : dir_(std::move(dir)), config_(std::move(config)) {}

std::string RunDirectory::csv_header(const std::vector<std::string>& episode_metrics) {
  std::vector<std::string> columns = fixed_columns();
  for (const std::string& name : episode_metrics) {
    const bool word = !name.empty() && std::all_of(name.begin(), name.end(), [](unsigned char ch) {
      return std::isalnum(ch) || ch == '_';
    });
    if (!word || std::find(columns.begin(), columns.end(), name) != columns.end())
      throw std::invalid_argument(fmt::format(
          "episode metric '{}': a metrics.csv column needs a new name of letters, digits and _",
          name));
    columns.push_back(name);
  }
  return fmt::format("{}\n", fmt::join(columns, ","));
}

RunDirectory RunDirectory::create(const fs::path& dir, const TrainConfig& config) {
  config.validate();
  // The evaluation environment's metrics name the extra columns; one agent tells them.
  const std::vector<std::string> metrics =
      env::make_env(config.env, 1, config.env_params.at(config.env), env::EnvRole::kEval)
          ->spec()
          .episode_metrics;
  const std::string header = csv_header(metrics);
  if (fs::exists(dir) && !fs::is_directory(dir))
    throw std::invalid_argument(fmt::format("--out {} is a file, not a folder", dir.string()));
  fs::create_directories(dir);
  RunDirectory run(dir, config);
  run.lock_ = std::make_unique<io::DirLock>(dir, io::command_line());
  if (fs::exists(dir / "config.toml"))
    throw std::invalid_argument(
        fmt::format("{} already holds a run; continue it with --resume {} or choose another --out",
                    dir.string(), dir.string()));
  io::remove_stale_temps(dir);
  std::vector<std::string> others;
  for (const fs::directory_entry& e : fs::directory_iterator(dir))
    if (e.path().filename() != ".lock") others.push_back(e.path().filename().string());
  if (!others.empty()) {
    std::sort(others.begin(), others.end());
    if (others.size() > 5) others.resize(5), others.push_back("...");
    throw std::invalid_argument(
        fmt::format("{} is not empty ({}) and holds no run; --out takes a new or empty folder",
                    dir.string(), fmt::join(others, ", ")));
  }
  run.episode_metrics_ = metrics;
  const std::string toml = to_toml(config);
  io::write_file_atomic(dir / "config.toml", toml);
  io::write_file_atomic(dir / "metrics.csv", header);
  run.metrics_bytes_ = header.size();
  run.identity_ = {XXH64(toml.data(), toml.size(), 0), config.seed};
  return run;
}

RunDirectory RunDirectory::open(const fs::path& dir, Access access) {
  if (!fs::is_directory(dir))
    throw std::invalid_argument(fmt::format("{} is not a folder", dir.string()));
  std::unique_ptr<io::DirLock> lock;
  if (access == Access::kOwner) lock = std::make_unique<io::DirLock>(dir, io::command_line());
  if (!fs::exists(dir / "config.toml"))
    throw std::invalid_argument(fmt::format("{} holds no run (no config.toml)", dir.string()));
  const std::string toml = io::read_file(dir / "config.toml");
  RunDirectory run(dir, parse_config(toml, {}, (dir / "config.toml").string()));
  run.lock_ = std::move(lock);
  if (run.lock_) io::remove_stale_temps(dir);
  run.metrics_bytes_ = fs::exists(dir / "metrics.csv") ? fs::file_size(dir / "metrics.csv") : 0;
  run.episode_metrics_ = header_metrics(dir / "metrics.csv");
  run.identity_ = {XXH64(toml.data(), toml.size(), 0), run.config_.seed};
  return run;
}

bool RunDirectory::has_checkpoint() const {
  return fs::exists(checkpoint());
}

void RunDirectory::require_owner(const char* what) const {
  if (!lock_)
    throw std::logic_error(
        fmt::format("RunDirectory::{} on {} opened read-only", what, dir_.string()));
}

void RunDirectory::append_metrics(const std::vector<EvalRow>& rows) {
  require_owner("append_metrics");
  for (const EvalRow& r : rows)
    if (r.env_metrics.size() != episode_metrics_.size())
      throw std::invalid_argument(
          fmt::format("{} has columns for {} episode metrics ({}), a row has {}",
                      (dir_ / "metrics.csv").string(), episode_metrics_.size(),
                      fmt::join(episode_metrics_, ", "), r.env_metrics.size()));
  std::string lines;
  for (const EvalRow& r : rows) {
    for (std::size_t c = 0; c < kColumns.size(); ++c)
      lines += (c ? "," : "") + kColumns[c].cell(r);
    for (double m : r.env_metrics)
      lines += "," + cell(m, "{:.9g}");
    lines += '\n';
  }
  io::append_file(dir_ / "metrics.csv", lines);
  metrics_bytes_ += lines.size();
}

void RunDirectory::write_summary(const Trainer& trainer, const std::vector<EvalRow>& last) const {
  require_owner("write_summary");
  nlohmann::json j;
  j["algo"] = algo_name(config_.sac.mode).key;
  j["alpha_dist"] = format_alpha_dist(config_.sac.alpha);
  j["env"] = config_.env;
  j["seed"] = config_.seed;
  j["env_steps"] = trainer.env_steps();
  j["updates"] = trainer.updates();
  nlohmann::json evals = nlohmann::json::array();
  auto number = [](double v) { return std::isnan(v) ? nlohmann::json() : nlohmann::json(v); };
  const std::vector<std::string>& names = trainer.env_spec().episode_metrics;
  for (const EvalRow& r : last) {
    nlohmann::json metrics = nlohmann::json::object();
    for (std::size_t m = 0; m < std::min(names.size(), r.env_metrics.size()); ++m)
      metrics[names[m]] = number(r.env_metrics[m]);
    evals.push_back({{"alpha", r.alpha_eval},
                     {"regular_return", r.regular_return},
                     {"stochastic_return", r.stochastic_return},
                     {"entropic_value", r.entropic_value},
                     {"success_rate", number(r.success_rate)},
                     {"env_metrics", metrics}});
  }
  j["final_eval"] = evals;
  if (!last.empty()) {
    j["wall_s"] = last.front().wall_s;
    j["train_alpha"] = last.front().train_alpha;
  }
  io::write_file_atomic(dir_ / "summary.json", j.dump(2) + "\n");
}

void RunDirectory::save(Trainer& trainer) {
  require_owner("save");
  std::vector<nn::Record> records = trainer.checkpoint_records();
  records.push_back({"run.metrics_bytes", std::span<uint64_t>(&metrics_bytes_, 1)});
  records.push_back({"run.identity", std::span<uint64_t>(identity_)});
  nn::save_records(checkpoint(), records);
}

uint64_t RunDirectory::load_checked(Trainer& trainer) const {
  const std::vector<std::string>& metrics_now = trainer.env_spec().episode_metrics;
  if (episode_metrics_ != metrics_now)
    throw std::invalid_argument(fmt::format(
        "{} has columns for the episode metrics ({}), but {} now reports ({}); start a new run",
        (dir_ / "metrics.csv").string(), fmt::join(episode_metrics_, ", "), config_.env,
        fmt::join(metrics_now, ", ")));
  std::vector<nn::Record> records = trainer.checkpoint_records();
  uint64_t bytes = 0;
  std::array<uint64_t, 2> identity = identity_;
  records.push_back({"run.metrics_bytes", std::span<uint64_t>(&bytes, 1)});
  records.push_back({"run.identity", std::span<uint64_t>(identity), true});
  try {
    nn::load_records(checkpoint(), records);
  } catch (const std::runtime_error& e) {
    if (std::string(e.what()).find("'run.identity' differs") == std::string::npos) throw;
    throw std::runtime_error(
        fmt::format("{} belongs to another run (its config.toml or seed differ from {}'s); "
                    "refusing to resume from it",
                    checkpoint().string(), dir_.string()));
  }
  trainer.checkpoint_loaded();
  return bytes;
}

void RunDirectory::load(Trainer& trainer) const {
  load_checked(trainer);
}

void RunDirectory::restore(Trainer& trainer) {
  require_owner("restore");
  const fs::path metrics = dir_ / "metrics.csv";
  const uint64_t size = fs::exists(metrics) ? fs::file_size(metrics) : 0;
  const uint64_t bytes = load_checked(trainer);
  if (size < bytes)
    throw std::runtime_error(fmt::format("{} is shorter than its checkpoint expects ({} bytes)",
                                         metrics.string(), bytes));
  fs::resize_file(metrics, bytes);
  metrics_bytes_ = bytes;
}

void RunDirectory::start_over(const Trainer& trainer) {
  require_owner("start_over");
  episode_metrics_ = trainer.env_spec().episode_metrics;
  const std::string header = csv_header(episode_metrics_);
  io::write_file_atomic(dir_ / "metrics.csv", header);
  metrics_bytes_ = header.size();
}

}  // namespace mas
