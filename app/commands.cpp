#include "app/commands.hpp"

#include "app/config.hpp"
#include "app/map_commands.hpp"
#include "app/run_dir.hpp"
#include "app/stop_signal.hpp"
#include "io/files.hpp"
#include "io/text_file.hpp"
#include "mas/trainer.hpp"

#include <fcntl.h>
#include <fmt/core.h>
#include <fmt/ranges.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <stdexcept>

extern char** environ;

namespace mas {

namespace fs = std::filesystem;

namespace {

// A progress bar with steps/s and ETA on a terminal; a plain line every 10 % otherwise.
class Progress {
 public:
  explicit Progress(uint64_t start) : tty_(::isatty(STDERR_FILENO)), start_steps_(start) {}
  void update(uint64_t steps, uint64_t total) {
    const double elapsed = std::chrono::duration<double>(Clock::now() - start_).count();
    const double rate = double(steps - start_steps_) / std::max(elapsed, 1e-9);
    // The last batched step may overshoot total by up to num_agents - 1 transitions.
    const double eta = double(total - std::min(steps, total)) / std::max(rate, 1e-9);
    const double frac = std::min(1.0, double(steps) / double(total));
    if (tty_) {
      if (elapsed - last_ < 0.2 && steps < total) return;
      last_ = elapsed;
      const int width = 30, fill = static_cast<int>(frac * width);
      fmt::print(stderr, "\r[{}{}] {:5.1f}%  {}/{} steps  {:.0f} steps/s  ETA {:.0f} s ",
                 std::string(fill, '#'), std::string(width - fill, ' '), 100 * frac, steps, total,
                 rate, eta);
      if (steps >= total) fmt::print(stderr, "\n");
    } else {
      const int decile = static_cast<int>(frac * 10);
      if (decile <= last_decile_) return;
      last_decile_ = decile;
      fmt::print(stderr, "progress: {}/{} steps ({:.0f}%), {:.0f} steps/s, ETA {:.0f} s\n", steps,
                 total, 100 * frac, rate, eta);
    }
  }

 private:
  using Clock = std::chrono::steady_clock;
  bool tty_;
  uint64_t start_steps_;
  Clock::time_point start_ = Clock::now();
  double last_ = -1;
  int last_decile_ = -1;
};

void print_eval(const std::vector<EvalRow>& rows) {
  for (const EvalRow& r : rows)
    fmt::print(
        "eval  steps {:>9}  alpha {:<6} regular {:>9.4f}  stochastic {:>9.4f}  entropic {:>9.3f}  "
        "{}train alpha {:.4f}  {:.0f} steps/s  {:.0f} updates/s\n",
        r.env_steps, r.alpha_eval, r.deterministic.mean_return, r.stochastic.mean_return,
        r.entropic_value,
        std::isnan(r.deterministic.success_rate)
            ? std::string()
            : fmt::format("success {:.2f} / {:.2f}  ", r.deterministic.success_rate,
                          r.stochastic.success_rate),
        r.train_alpha, r.env_steps_per_s, r.updates_per_s);
}

// Whether dir, or a folder at most two levels below it, holds a metrics.csv: a run a plot
// can draw.
bool holds_a_run(const fs::path& dir) {
  std::error_code ec;
  // Sweeps assembled from links to other sweeps' variant folders count too.
  for (auto it = fs::recursive_directory_iterator(
           dir, fs::directory_options::follow_directory_symlink, ec);
       it != fs::recursive_directory_iterator(); it.increment(ec)) {
    if (ec) break;
    if (it.depth() >= 2) it.disable_recursion_pending();
    if (it->path().filename() == "metrics.csv") return true;
  }
  return false;
}

}  // namespace

TrainEnd train_run(const TrainArgs& a, Verbosity verbosity) {
  const bool resuming = !a.resume.empty();
  if (resuming && (!a.config_file.empty() || !a.sets.empty()))
    throw std::invalid_argument(
        "--resume continues a run with its own config.toml; drop --config and --set");
  if (!resuming && (a.config_file.empty() || a.out.empty()))
    throw std::invalid_argument("train needs --config FILE and --out DIR (or --resume DIR)");
  const bool quiet = verbosity == Verbosity::kQuiet;
  std::unique_ptr<RunDirectory> run;
  std::unique_ptr<Trainer> trainer;
  if (resuming) {
    run = std::make_unique<RunDirectory>(RunDirectory::open(a.resume, Access::kOwner));
    trainer = std::make_unique<Trainer>(run->config());
    if (run->has_checkpoint()) {
      run->restore(*trainer);
      if (trainer->done()) {
        if (!quiet)
          fmt::print("{} is complete ({} steps, {} updates); nothing to do\n", a.resume.string(),
                     trainer->env_steps(), trainer->updates());
        return TrainEnd::kAlreadyComplete;
      }
      if (!quiet)
        fmt::print("resumed {} at {} steps, {} updates\n", a.resume.string(), trainer->env_steps(),
                   trainer->updates());
    } else {
      run->start_over(*trainer);
      if (!quiet)
        fmt::print("{} stopped before its first checkpoint; training it from step 0\n",
                   a.resume.string());
    }
  } else {
    const TrainConfig config = load_config(a.config_file, a.sets);
    // The environments and buffers exist before the run folder does: a failure here (a
    // missing model file, too little memory) leaves nothing behind.
    trainer = std::make_unique<Trainer>(config);
    run = std::make_unique<RunDirectory>(RunDirectory::create(a.out, config));
  }
  const SacConfig& sac = trainer->config().sac;
  if (!quiet)
    fmt::print("training {} -> {}\n",
               sac.mode == AlphaMode::kSampled ? "MAS, alpha ~ " + format_alpha_dist(sac.alpha)
               : sac.mode == AlphaMode::kLearned
                   ? fmt::format("SACV1, initial alpha {}, target entropy {}", sac.alpha.a,
                                 sac.target_entropy())
                   : fmt::format("SACV0, alpha {}", sac.alpha.a),
               run->path().string());
  Progress progress(trainer->env_steps());
  const bool tty = ::isatty(STDERR_FILENO) && !quiet;
  std::vector<EvalRow> last;
  const Trainer::RunEnd end = trainer->run({[&](const std::vector<EvalRow>& rows) {
                                              run->append_metrics(rows);
                                              // The summary before the checkpoint: a checkpoint of
                                              // a finished run implies one.
                                              if (trainer->done())
                                                run->write_summary(*trainer, rows);
                                              run->save(*trainer);
                                              last = rows;
                                              if (!tty && !quiet) print_eval(rows);
                                            },
                                            [&](uint64_t steps, uint64_t total) {
                                              if (!quiet) progress.update(steps, total);
                                            },
                                            [] { return stop_requested() != 0; }});
  if (end == Trainer::RunEnd::kStopped) {
    run->save(*trainer);
    fmt::print(stderr,
               "\n{}: stopped by {} at {} of {} steps; checkpoint written. Continue with: mas "
               "train --resume {}\n",
               run->path().string(), signal_name(stop_requested()), trainer->env_steps(),
               trainer->config().total_steps, run->path().string());
    return TrainEnd::kStopped;
  }
  if (tty && !quiet) print_eval(last);
  return TrainEnd::kTrained;
}

int train(const TrainArgs& args, Verbosity verbosity) {
  return train_run(args, verbosity) == TrainEnd::kStopped ? 128 + stop_requested() : 0;
}

std::vector<float> parse_alpha_list(const std::string& text) {
  std::vector<float> alphas;
  for (std::size_t begin = 0;;) {
    const std::size_t end = std::min(text.find(',', begin), text.size());
    std::string item = text.substr(begin, end - begin);
    item.erase(0, item.find_first_not_of(" \t"));
    item.erase(item.find_last_not_of(" \t") + 1);
    if (item.empty())
      throw std::invalid_argument(
          fmt::format("--alpha \"{}\": item {} is empty", text, alphas.size() + 1));
    char* stop = nullptr;
    errno = 0;
    const double v = std::strtod(item.c_str(), &stop);
    if (stop != item.c_str() + item.size())
      throw std::invalid_argument(
          fmt::format("--alpha \"{}\": \"{}\" is not a number", text, item));
    if (!std::isfinite(v) || errno == ERANGE || v < 0.0 || v > 1e6)
      throw std::invalid_argument(
          fmt::format("--alpha \"{}\": {} is not an alpha in [0, 1e6]", text, item));
    alphas.push_back(static_cast<float>(v));
    if (end == text.size()) break;
    begin = end + 1;
  }
  return alphas;
}

int eval(const EvalArgs& a) {
  const RunDirectory run = RunDirectory::open(a.run, Access::kReader);
  if (!run.has_checkpoint())
    throw std::invalid_argument(a.run.string() + " has no checkpoint.bin to evaluate");
  Trainer trainer(run.config());
  run.load(trainer);
  if (!a.alphas.empty() && run.config().sac.mode != AlphaMode::kSampled)
    fmt::print(stderr, "mas eval: {} acts at its own alpha ({}); --alpha is ignored\n",
               algo_name(run.config().sac.mode).display, trainer.learner().current_alpha());
  std::unique_ptr<io::TextFile> traj;
  if (!a.trajectories.empty()) {
    traj = std::make_unique<io::TextFile>(a.trajectories);
    traj->print("alpha,policy,episode,t,obs...\n");
  }
  Trainer::EvalObserver observe;
  if (traj)
    observe = [&](float alpha, ActionChoice choice, std::size_t t, simd::ConstMatView obs) {
      const char* policy = choice == ActionChoice::kDeterministic ? "deterministic" : "stochastic";
      for (std::size_t i = 0; i < obs.cols; ++i) {
        traj->print("{},{},{},{}", alpha, policy, i, t);
        for (std::size_t r = 0; r < obs.rows; ++r)
          traj->print(",{}", obs(r, i));
        traj->print("\n");
      }
    };
  const std::vector<EvalRow> rows = trainer.evaluate(a.alphas, observe);
  if (traj) traj->commit();
  const env::EnvSpec& spec = trainer.env_spec();
  auto cell = [](double v, int digits) {
    return std::isnan(v) ? std::string() : fmt::format("{:.{}g}", v, digits);
  };
  if (!a.csv.empty()) {
    io::TextFile csv(a.csv);
    csv.print(
        "alpha,regular_return,stochastic_return,entropic_value,success_rate,"
        "stochastic_success_rate");
    for (const std::string& c :
         RunDirectory::episode_columns(spec.episode_metrics, spec.success_metrics))
      csv.print(",{}", c);
    csv.print("\n");
    for (const EvalRow& r : rows) {
      csv.print("{},{:.9g},{:.9g},{:.9g},{},{}", r.alpha_eval, r.deterministic.mean_return,
                r.stochastic.mean_return, r.entropic_value, cell(r.deterministic.success_rate, 6),
                cell(r.stochastic.success_rate, 6));
      for (double v : RunDirectory::episode_cells(r))
        csv.print(",{}", cell(v, 9));
      csv.print("\n");
    }
    csv.commit();
  }
  // One line per alpha and policy: the regular return, the success rate and every episode
  // metric; the entropic value on the stochastic policy's line.
  fmt::print("{} at {} steps ({} episodes per alpha and policy):\n", a.run.string(),
             trainer.env_steps(), run.config().eval_episodes);
  std::vector<std::string> names = {"regular_return", "entropic_value"};
  if (spec.has_success) names.push_back("success_rate");
  for (const std::string& m : pass_metric_names(spec.episode_metrics, spec.success_metrics))
    names.push_back(m);
  fmt::print("{:>10} {:>13}", "alpha", "policy");
  for (const std::string& n : names)
    fmt::print(" {:>15}", n);
  fmt::print("\n");
  for (const EvalRow& r : rows)
    for (const EvalPass* pass : {&r.deterministic, &r.stochastic}) {
      const bool stochastic = pass == &r.stochastic;
      std::vector<double> values = {pass->mean_return,
                                    stochastic ? r.entropic_value : std::nan("")};
      if (spec.has_success) values.push_back(pass->success_rate);
      for (double v : pass_metric_values(*pass))
        values.push_back(v);
      fmt::print("{:>10.4g} {:>13}", r.alpha_eval, stochastic ? "stochastic" : "deterministic");
      for (std::size_t k = 0; k < values.size(); ++k)
        fmt::print(" {:>{}}", std::isnan(values[k]) ? "-" : fmt::format("{:.4f}", values[k]),
                   std::max<std::size_t>(15, names[k].size()));
      fmt::print("\n");
    }
  return 0;
}

// With jobs > 1, that many runs train at once, each on its own thread in a TBB arena of
// threads / jobs workers (results do not depend on it).
int run_program(const std::string& program, const std::vector<std::string>& args, Output output) {
  std::vector<std::string> words = {program};
  words.insert(words.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (std::string& w : words)
    argv.push_back(w.data());
  argv.push_back(nullptr);
  posix_spawn_file_actions_t actions;
  ::posix_spawn_file_actions_init(&actions);
  if (output == Output::kDiscard) {
    ::posix_spawn_file_actions_addopen(&actions, STDOUT_FILENO, "/dev/null", O_WRONLY, 0);
    ::posix_spawn_file_actions_adddup2(&actions, STDOUT_FILENO, STDERR_FILENO);
  }
  pid_t pid = 0;
  const int rc = ::posix_spawnp(&pid, program.c_str(), &actions, nullptr, argv.data(), environ);
  ::posix_spawn_file_actions_destroy(&actions);
  if (rc != 0)
    throw std::runtime_error(fmt::format("cannot run {}: {}", program, std::strerror(rc)));
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0)
    if (errno != EINTR)
      throw std::runtime_error(fmt::format("waiting for {}: {}", program, std::strerror(errno)));
  return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
}

fs::path find_plot_script(const fs::path& executable) {
  std::error_code ec;
  fs::path self = fs::canonical(executable, ec);
  if (ec) self = executable;
  for (fs::path p = self.parent_path(); !p.empty() && p != p.root_path(); p = p.parent_path())
    if (fs::exists(p / "scripts" / "plot.py")) return p / "scripts" / "plot.py";
  const fs::path source = fs::path(MAS_SOURCE_DIR) / "scripts" / "plot.py";
  if (fs::exists(source)) return source;
  throw std::runtime_error(
      fmt::format("cannot find scripts/plot.py above {} nor in the source tree {}", self.string(),
                  MAS_SOURCE_DIR));
}

std::string find_python() {
  if (const char* chosen = std::getenv("MAS_PYTHON"); chosen && *chosen) return chosen;
  for (const char* candidate : {"python3", "/usr/bin/python3"}) {
    try {
      if (run_program(candidate, {"-c", "import matplotlib, scipy"}, Output::kDiscard) == 0)
        return candidate;
    } catch (const std::runtime_error&) {
      // not installed: try the next one
    }
  }
  throw std::runtime_error(
      "no python3 with matplotlib and scipy: neither PATH's python3 nor /usr/bin/python3 imports "
      "them; install Debian's python3-matplotlib and python3-scipy (scripts/install-deps) or set "
      "MAS_PYTHON");
}

int plot(const fs::path& dir) {
  if (!fs::is_directory(dir))
    throw std::invalid_argument(fmt::format("plot: {} is not a folder", dir.string()));
  if (!holds_a_run(dir))
    throw std::invalid_argument(fmt::format(
        "plot: {} holds no run (no metrics.csv in it or two levels below)", dir.string()));
  return run_program(find_python(), {find_plot_script().string(), dir.string()}) == 0 ? 0 : 1;
}

int draw_map(const std::string& map, const fs::path& out) {
  const fs::path png = export_map(map, out);
  return run_program(find_python(),
                     {find_plot_script().string(), "map", out.string(), png.stem().string()}) == 0
             ? 0
             : 1;
}

}  // namespace mas
