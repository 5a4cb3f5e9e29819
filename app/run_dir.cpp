#include "app/run_dir.hpp"

#include "app/config.hpp"
#include "io/text_file.hpp"

#define XXH_INLINE_ALL
#include <xxhash.h>

#include <fmt/core.h>
#include <fmt/ranges.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <array>
#include <cctype>
#include <cmath>
#include <optional>
#include <sstream>
#include <stdexcept>

namespace mas {

namespace fs = std::filesystem;

namespace {

std::string g9(double v) {
  return fmt::format("{:.9g}", v);
}

// metrics.csv's fixed columns, before RunDirectory::episode_columns(): the header's name and
// the cell of a row.
struct MetricsColumn {
  const char* name;
  std::string (*cell)(const EvalRow&);
};
constexpr std::array<MetricsColumn, 23> kColumns = {{
    {"env_steps", [](const EvalRow& r) { return fmt::format("{}", r.env_steps); }},
    {"wall_s", [](const EvalRow& r) { return fmt::format("{:.3f}", r.wall_s); }},
    {"alpha_eval", [](const EvalRow& r) { return fmt::format("{}", r.alpha_eval); }},
    {"regular_return", [](const EvalRow& r) { return g9(r.deterministic.mean_return); }},
    {"stochastic_return", [](const EvalRow& r) { return g9(r.stochastic.mean_return); }},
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
    {"act_s", [](const EvalRow& r) { return fmt::format("{:.6f}", r.stages.act); }},
    {"env_s", [](const EvalRow& r) { return fmt::format("{:.6f}", r.stages.env); }},
    {"replay_s", [](const EvalRow& r) { return fmt::format("{:.6f}", r.stages.replay); }},
    {"update_s", [](const EvalRow& r) { return fmt::format("{:.6f}", r.stages.update); }},
    {"faults", [](const EvalRow& r) { return fmt::format("{}", r.faults); }},
    {"success_rate",
     [](const EvalRow& r) { return io::csv_cell(r.deterministic.success_rate, 6); }},
    {"stochastic_success_rate",
     [](const EvalRow& r) { return io::csv_cell(r.stochastic.success_rate, 6); }},
}};

std::vector<std::string> fixed_columns() {
  std::vector<std::string> names;
  for (const MetricsColumn& c : kColumns)
    names.emplace_back(c.name);
  return names;
}

// The columns after the fixed ones that metrics.csv's header names (none if the file is
// missing or empty); nullopt if the header's fixed columns are not this version's (a run
// made by an older mas).
std::optional<std::vector<std::string>> header_episode_columns(const fs::path& metrics) {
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
    return std::nullopt;
  return std::vector<std::string>(columns.begin() + static_cast<std::ptrdiff_t>(fixed.size()),
                                  columns.end());
}

}  // namespace

RunDirectory::RunDirectory(fs::path dir, TrainConfig config)
    : dir_(std::move(dir)), config_(std::move(config)) {}

std::vector<std::string> RunDirectory::episode_columns(
    const std::vector<std::string>& episode_metrics,
    const std::vector<std::string>& success_metrics) {
  std::vector<std::string> columns = pass_metric_names(episode_metrics, success_metrics);
  const std::size_t per_pass = columns.size();
  for (std::size_t k = 0; k < per_pass; ++k)
    columns.push_back("stochastic_" + columns[k]);
  return columns;
}

std::vector<double> RunDirectory::episode_cells(const EvalPass& deterministic,
                                                const EvalPass& stochastic) {
  std::vector<double> cells = pass_metric_values(deterministic);
  const std::vector<double> second = pass_metric_values(stochastic);
  cells.insert(cells.end(), second.begin(), second.end());
  return cells;
}

std::string RunDirectory::csv_header(const std::vector<std::string>& episode_metrics,
                                     const std::vector<std::string>& success_metrics) {
  std::vector<std::string> columns = fixed_columns();
  for (const std::string& name : episode_metrics)
    if (name.empty() || !std::all_of(name.begin(), name.end(), [](unsigned char ch) {
          return std::isalnum(ch) || ch == '_';
        }))
      throw std::invalid_argument(fmt::format(
          "episode metric '{}': a metrics.csv column needs a name of letters, digits and _", name));
  for (const std::string& name : episode_columns(episode_metrics, success_metrics)) {
    if (std::find(columns.begin(), columns.end(), name) != columns.end())
      throw std::invalid_argument(fmt::format(
          "episode metric column '{}' repeats a column of metrics.csv; it needs a new name", name));
    columns.push_back(name);
  }
  return fmt::format("{}\n", fmt::join(columns, ","));
}

RunDirectory RunDirectory::create(const fs::path& dir, const TrainConfig& config) {
  config.validate();
  // The evaluation environment's metrics name the extra columns; one agent tells them.
  const env::EnvSpec spec =
      env::make_env(config.env, 1, config.env_params.at(config.env), env::EnvRole::kEval)->spec();
  const std::string header = csv_header(spec.episode_metrics, spec.success_metrics);
  if (fs::exists(dir) && !fs::is_directory(dir))
    throw std::invalid_argument(fmt::format("--out {} is a file, not a folder", dir.string()));
  fs::create_directories(dir);
  RunDirectory run(dir, config);
  run.lock_ = std::make_unique<io::DirLock>(dir, io::command_line());
  if (fs::exists(dir / kConfigFile))
    throw std::invalid_argument(
        fmt::format("{} already holds a run; continue it with --resume {} or choose another --out",
                    dir.string(), dir.string()));
  io::remove_stale_temps(dir);
  std::vector<std::string> others;
  for (const fs::directory_entry& e : fs::directory_iterator(dir))
    if (e.path().filename() != io::DirLock::kFileName)
      others.push_back(e.path().filename().string());
  if (!others.empty()) {
    std::sort(others.begin(), others.end());
    if (others.size() > 5) others.resize(5), others.push_back("...");
    throw std::invalid_argument(
        fmt::format("{} is not empty ({}) and holds no run; --out takes a new or empty folder",
                    dir.string(), fmt::join(others, ", ")));
  }
  run.episode_columns_ = episode_columns(spec.episode_metrics, spec.success_metrics);
  const std::string toml = to_toml(config);
  io::write_file_atomic(dir / kConfigFile, toml);
  io::write_file_atomic(dir / kMetricsFile, header);
  run.metrics_bytes_ = header.size();
  run.identity_ = {XXH64(toml.data(), toml.size(), 0), config.seed};
  return run;
}

RunDirectory RunDirectory::open(const fs::path& dir, Access access) {
  if (!fs::is_directory(dir))
    throw std::invalid_argument(fmt::format("{} is not a folder", dir.string()));
  std::unique_ptr<io::DirLock> lock;
  if (access == Access::kOwner) lock = std::make_unique<io::DirLock>(dir, io::command_line());
  if (!fs::exists(dir / kConfigFile))
    throw std::invalid_argument(fmt::format("{} holds no run (no config.toml)", dir.string()));
  const std::string toml = io::read_file(dir / kConfigFile);
  RunDirectory run(dir, parse_config(toml, {}, (dir / kConfigFile).string()));
  run.lock_ = std::move(lock);
  if (run.lock_) io::remove_stale_temps(dir);
  run.metrics_bytes_ = fs::exists(dir / kMetricsFile) ? fs::file_size(dir / kMetricsFile) : 0;
  // Only an owner appends rows; a reader evaluates runs of older versions too.
  if (run.lock_) run.episode_columns_ = header_episode_columns(dir / kMetricsFile);
  run.identity_ = {XXH64(toml.data(), toml.size(), 0), run.config_.seed};
  return run;
}

namespace {

constexpr std::size_t kMaxMetricsBytes = std::size_t{1} << 30;  // what a metrics.csv is read to

constexpr std::size_t kMaxDataFileBytes = std::size_t{64} << 20;  // as the map loader's cap

// XXH64 of the first `bytes` bytes of a file (all of it where it is shorter).
uint64_t prefix_hash(const fs::path& file, uint64_t bytes) {
  const std::string text = io::read_file(file, kMaxMetricsBytes);
  return XXH64(text.data(), std::min<std::size_t>(text.size(), bytes), 0);
}

std::vector<uint64_t> data_hashes(const std::vector<fs::path>& files) {
  std::vector<uint64_t> hashes;
  for (const fs::path& f : files) {
    const std::string text = io::read_file(f, kMaxDataFileBytes);
    hashes.push_back(XXH64(text.data(), text.size(), 0));
  }
  return hashes;
}

}  // namespace

bool RunDirectory::has_checkpoint() const {
  return fs::exists(checkpoint());
}

bool RunDirectory::has_summary() const {
  return fs::exists(dir_ / kSummaryFile);
}

void RunDirectory::require_owner(const char* what) const {
  if (!lock_)
    throw std::logic_error(
        fmt::format("RunDirectory::{} on {} opened read-only", what, dir_.string()));
}

void RunDirectory::append_metrics(const std::vector<EvalRow>& rows) {
  require_owner("append_metrics");
  if (!episode_columns_)
    throw std::invalid_argument(
        fmt::format("{}'s header is not the one this version writes (a run made by an older mas); "
                    "start a new run",
                    (dir_ / kMetricsFile).string()));
  std::string lines;
  for (const EvalRow& r : rows) {
    const std::vector<double> cells = episode_cells(r.deterministic, r.stochastic);
    if (cells.size() != episode_columns_->size())
      throw std::invalid_argument(
          fmt::format("{} has {} columns after the fixed ones ({}), a row has {} cells",
                      (dir_ / kMetricsFile).string(), episode_columns_->size(),
                      fmt::join(*episode_columns_, ", "), cells.size()));
    for (std::size_t c = 0; c < kColumns.size(); ++c)
      lines += (c ? "," : "") + kColumns[c].cell(r);
    for (double m : cells)
      lines += "," + io::csv_cell(m);
    lines += '\n';
  }
  io::append_file(dir_ / kMetricsFile, lines);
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
  const env::EnvSpec& spec = trainer.env_spec();
  const std::vector<std::string> names =
      pass_metric_names(spec.episode_metrics, spec.success_metrics);
  auto metrics = [&](const EvalPass& pass) {
    nlohmann::json m = nlohmann::json::object();
    const std::vector<double> values = pass_metric_values(pass);
    for (std::size_t k = 0; k < std::min(names.size(), values.size()); ++k)
      m[names[k]] = number(values[k]);
    return m;
  };
  for (const EvalRow& r : last)
    evals.push_back({{"alpha", r.alpha_eval},
                     {"regular_return", r.deterministic.mean_return},
                     {"stochastic_return", r.stochastic.mean_return},
                     {"entropic_value", r.entropic_value},
                     {"success_rate", number(r.deterministic.success_rate)},
                     {"stochastic_success_rate", number(r.stochastic.success_rate)},
                     {"env_metrics", metrics(r.deterministic)},
                     {"stochastic_env_metrics", metrics(r.stochastic)}});
  j["final_eval"] = evals;
  if (!last.empty()) {
    j["wall_s"] = last.front().wall_s;
    j["train_alpha"] = last.front().train_alpha;
  }
  io::write_file_atomic(dir_ / kSummaryFile, j.dump(2) + "\n");
}

void RunDirectory::save(Trainer& trainer) {
  require_owner("save");
  std::vector<nn::Record> records = trainer.checkpoint_records();
  records.push_back({"run.metrics_bytes", std::span<uint64_t>(&metrics_bytes_, 1)});
  uint64_t metrics_hash = prefix_hash(dir_ / kMetricsFile, metrics_bytes_);
  records.push_back({"run.metrics_hash", std::span<uint64_t>(&metrics_hash, 1)});
  std::vector<uint64_t> data = data_hashes(trainer.data_files());
  records.push_back({"run.data_hashes", std::span<uint64_t>(data)});
  records.push_back({"run.identity", std::span<uint64_t>(identity_)});
  nn::save_records(checkpoint(), records);
}

void RunDirectory::load_identified(std::string_view checkpoint_bytes,
                                   std::vector<nn::Record> records, nn::OtherRecords others) const {
  std::array<uint64_t, 2> identity = identity_;
  records.push_back({"run.identity", std::span<uint64_t>(identity), nn::OnLoad::kMustMatch});
  try {
    nn::load_records_from_bytes(checkpoint_bytes, checkpoint().string(), records, others);
  } catch (const std::runtime_error& e) {
    if (std::string(e.what()).find("'run.identity' differs") == std::string::npos) throw;
    throw std::runtime_error(
        fmt::format("{} belongs to another run (its config.toml or seed differ from {}'s); "
                    "refusing to read it",
                    checkpoint().string(), dir_.string()));
  }
}

RunDirectory::CheckpointSaw RunDirectory::load_checked(Trainer& trainer) const {
  std::vector<nn::Record> records = trainer.checkpoint_records();
  CheckpointSaw saw;
  records.push_back({"run.metrics_bytes", std::span<uint64_t>(&saw.metrics_bytes, 1)});
  std::vector<nn::Record> current = records;
  uint64_t metrics_hash = 0;
  std::vector<uint64_t> data(trainer.data_files().size());
  current.push_back({"run.metrics_hash", std::span<uint64_t>(&metrics_hash, 1)});
  current.push_back({"run.data_hashes", std::span<uint64_t>(data)});
  const std::string bytes = io::read_file(checkpoint());
  try {
    load_identified(bytes, std::move(current), nn::OtherRecords::kRefuse);
    saw.metrics_hash = metrics_hash;
    saw.data_hashes = data;
  } catch (const std::runtime_error& e) {
    // Checkpoints written before these hashes were kept: what they cover cannot be verified.
    if (std::string(e.what()).find("has no record 'run.") == std::string::npos) throw;
    load_identified(bytes, std::move(records), nn::OtherRecords::kRefuse);
  }
  trainer.checkpoint_loaded();
  return saw;
}

std::unique_ptr<Policy> RunDirectory::load_policy(std::size_t act_batch,
                                                  TrainerProgress* progress) const {
  // The observation and action sizes from the actor's shape record (in = obs_dim + the alpha
  // features, out = 2 act_dim; nn::append_records' layout): no environment is built.
  SacConfig sac = config_.sac;
  const std::size_t hidden = sac.hidden.size();
  std::vector<uint64_t> shape(hidden + 5);
  const std::string bytes =
      io::read_file(checkpoint());  // once: a checkpoint holds the replay buffer
  load_identified(bytes,
                  {{std::string(Policy::kActorRecords) + ".shape", std::span<uint64_t>(shape)}},
                  nn::OtherRecords::kSkip);
  const uint64_t features = sac.conditioned() ? sac.conditioning.features() : 0;
  const uint64_t in = shape[0], out = shape[hidden + 1];
  if (in <= features || out == 0 || out % 2 != 0)  // Policy's networks check the widths
    throw std::runtime_error(fmt::format(
        "{}: its actor's shape (in {}, out {}) fits no policy of this run's config ({} alpha "
        "features)",
        checkpoint().string(), in, out, features));
  sac.obs_dim = static_cast<std::size_t>(in - features);
  sac.act_dim = static_cast<std::size_t>(out / 2);
  auto policy = std::make_unique<Policy>(sac, act_batch);
  std::vector<nn::Record> records;
  policy->append_records(records);
  if (progress) progress->append_records(records);
  load_identified(bytes, std::move(records), nn::OtherRecords::kSkip);
  return policy;
}

void RunDirectory::load(Trainer& trainer) const {
  load_checked(trainer);
}

void RunDirectory::restore(Trainer& trainer, DataChange data_change) {
  require_owner("restore");
  const fs::path metrics = dir_ / kMetricsFile;
  const uint64_t size = fs::exists(metrics) ? fs::file_size(metrics) : 0;
  const env::EnvSpec& spec = trainer.env_spec();
  const std::vector<std::string> columns_now =
      episode_columns(spec.episode_metrics, spec.success_metrics);
  if (episode_columns_ && *episode_columns_ != columns_now)
    throw std::invalid_argument(
        fmt::format("{} has the columns ({}) after the fixed ones, but {} now reports ({}); "
                    "start a new run",
                    metrics.string(), fmt::join(*episode_columns_, ", "), config_.env,
                    fmt::join(columns_now, ", ")));
  const CheckpointSaw saw = load_checked(trainer);
  const uint64_t bytes = saw.metrics_bytes;
  // An older version's header: a finished run gains no rows and restores; an unfinished one
  // would append rows under another header.
  if (!episode_columns_ && !trainer.done())
    throw std::invalid_argument(
        fmt::format("{}'s header is not the one this version writes for {} ({}): the run was "
                    "made by another version of mas; start a new run",
                    metrics.string(), config_.env, fmt::join(columns_now, ", ")));
  if (size < bytes)
    throw std::runtime_error(fmt::format("{} is shorter than its checkpoint expects ({} bytes)",
                                         metrics.string(), bytes));
  // (A header of another version is a run of that version, whose checkpoint kept no hash.)
  if (saw.metrics_hash && episode_columns_ && *saw.metrics_hash != prefix_hash(metrics, bytes))
    throw std::runtime_error(
        fmt::format("{} was changed after its checkpoint was written (its first {} bytes are not "
                    "the rows the checkpoint saw); restore it, or start a new run",
                    metrics.string(), bytes));
  const std::vector<std::string> changed = changed_data_files(trainer, saw);
  if (!changed.empty() && data_change == DataChange::kRefuse)
    throw std::runtime_error(fmt::format(
        "{} changed since the checkpoint of {} was written, so the run would go on with other "
        "data than it began with; restore it, or resume with --accept-changed-data (recorded in "
        "{})",
        fmt::join(changed, " and "), dir_.string(), kDataChangesFile));
  fs::resize_file(metrics, bytes);
  metrics_bytes_ = bytes;
  if (!changed.empty()) {
    std::string lines;
    for (const std::string& file : changed)
      lines += fmt::format("resumed at {} steps with {} changed since the checkpoint\n",
                           trainer.env_steps(), file);
    const fs::path log = dir_ / kDataChangesFile;
    if (fs::exists(log))
      io::append_file(log, lines);
    else
      io::write_file_atomic(log, lines);
    fmt::print(stderr, "{}: {}", dir_.string(), lines);
  }
}

std::vector<std::string> RunDirectory::changed_data_files(const Trainer& trainer,
                                                          const CheckpointSaw& saw) {
  std::vector<std::string> changed;
  if (!saw.data_hashes) return changed;
  const std::vector<fs::path> files = trainer.data_files();
  const std::vector<uint64_t> now = data_hashes(files);
  for (std::size_t k = 0; k < files.size(); ++k)
    if (now[k] != (*saw.data_hashes)[k]) changed.push_back(files[k].string());
  return changed;
}

void RunDirectory::start_over(const Trainer& trainer) {
  require_owner("start_over");
  const env::EnvSpec& spec = trainer.env_spec();
  episode_columns_ = episode_columns(spec.episode_metrics, spec.success_metrics);
  const std::string header = csv_header(spec.episode_metrics, spec.success_metrics);
  io::write_file_atomic(dir_ / kMetricsFile, header);
  metrics_bytes_ = header.size();
}

void RunDirectory::refuse_own_file(const fs::path& output, std::string_view option) const {
  std::error_code ec;
  const fs::path target = fs::weakly_canonical(output, ec);
  const fs::path dir = fs::weakly_canonical(dir_, ec);
  for (const char* name : kOwnFiles)
    if (target == dir / name)
      throw std::invalid_argument(fmt::format(
          "{} {} is the run's own {}: eval and drive only read the run; write elsewhere", option,
          output.string(), name));
}

}  // namespace mas
