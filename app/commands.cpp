#include "app/commands.hpp"

#include "app/config.hpp"
#include "app/map_commands.hpp"
#include "app/programs.hpp"
#include "app/progress.hpp"
#include "app/run_dir.hpp"
#include "app/stop_signal.hpp"
#include "io/files.hpp"
#include "io/text_file.hpp"
#include "mas/alpha_dist.hpp"
#include "mas/trainer.hpp"

#include <fmt/core.h>
#include <fmt/ranges.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <memory>
#include <stdexcept>

namespace mas {

namespace fs = std::filesystem;

namespace {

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
    if (it->path().filename() == RunDirectory::kMetricsFile) return true;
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
      run->restore(*trainer, a.data_change);
      if (trainer->done()) {
        // Complete is the final checkpoint in place; a summary lost after it is rebuilt.
        const bool rebuilt = !run->has_summary();
        if (rebuilt) run->write_summary(*trainer, trainer->repeat_last_evaluation());
        if (!quiet)
          fmt::print("{} is complete ({} steps, {} updates); {}\n", a.resume.string(),
                     trainer->env_steps(), trainer->updates(),
                     rebuilt ? "summary.json rebuilt from its checkpoint" : "nothing to do");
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
  trainer->lend_cores(a.core_loan);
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
                                              // The final checkpoint is what makes the run
                                              // complete; the summary follows it, so that a
                                              // summary implies it.
                                              run->save(*trainer);
                                              if (trainer->done())
                                                run->write_summary(*trainer, rows);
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
  return train_run(args, verbosity) == TrainEnd::kStopped ? signal_exit_status(stop_requested())
                                                          : 0;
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
    if (!std::isfinite(v) || errno == ERANGE || v < 0.0 || v > kMaxAlpha)
      throw std::invalid_argument(
          fmt::format("--alpha \"{}\": {} is not an alpha in [0, {:g}]", text, item, kMaxAlpha));
    alphas.push_back(static_cast<float>(v));
    if (end == text.size()) break;
    begin = end + 1;
  }
  return alphas;
}

namespace {

// An observer that writes every evaluation step's observations to `file` as
// alpha,policy,episode,t,obs... rows.
EvalObserver trajectory_writer(io::TextFile& file) {
  file.print("alpha,policy,episode,t,obs...\n");
  return [&file](float alpha, ActionChoice choice, std::size_t t, simd::ConstMatView obs) {
    const char* which = choice == ActionChoice::kDeterministic ? "deterministic" : "stochastic";
    for (std::size_t i = 0; i < obs.cols; ++i) {
      file.print("{},{},{},{}", alpha, which, i, t);
      for (std::size_t r = 0; r < obs.rows; ++r)
        file.print(",{}", obs(r, i));
      file.print("\n");
    }
  };
}

// The evaluation as CSV: one row per alpha, both policies' returns and success rates, the
// entropic value and every episode metric (metrics.csv's episode columns).
void write_eval_csv(const fs::path& path, const env::EnvSpec& spec,
                    const std::vector<AlphaEvaluation>& rows) {
  io::TextFile csv(path);
  csv.print(
      "alpha,regular_return,stochastic_return,entropic_value,success_rate,"
      "stochastic_success_rate");
  for (const std::string& c :
       RunDirectory::episode_columns(spec.episode_metrics, spec.success_metrics))
    csv.print(",{}", c);
  csv.print("\n");
  for (const AlphaEvaluation& r : rows) {
    csv.print("{},{:.9g},{:.9g},{:.9g},{},{}", r.alpha, r.deterministic.mean_return,
              r.stochastic.mean_return, r.entropic_value,
              io::csv_cell(r.deterministic.success_rate, 6),
              io::csv_cell(r.stochastic.success_rate, 6));
    for (double v : RunDirectory::episode_cells(r.deterministic, r.stochastic))
      csv.print(",{}", io::csv_cell(v));
    csv.print("\n");
  }
  csv.commit();
}

// One line per alpha and policy: the regular return, the success rate and every episode
// metric; the entropic value on the stochastic policy's line.
void print_eval_table(const env::EnvSpec& spec, const std::vector<AlphaEvaluation>& rows) {
  std::vector<std::string> names = {"regular_return", "entropic_value"};
  if (spec.has_success) names.push_back("success_rate");
  for (const std::string& m : pass_metric_names(spec.episode_metrics, spec.success_metrics))
    names.push_back(m);
  fmt::print("{:>10} {:>13}", "alpha", "policy");
  for (const std::string& n : names)
    fmt::print(" {:>15}", n);
  fmt::print("\n");
  for (const AlphaEvaluation& r : rows)
    for (const EvalPass* pass : {&r.deterministic, &r.stochastic}) {
      const bool stochastic = pass == &r.stochastic;
      std::vector<double> values = {pass->mean_return,
                                    stochastic ? r.entropic_value : std::nan("")};
      if (spec.has_success) values.push_back(pass->success_rate);
      for (double v : pass_metric_values(*pass))
        values.push_back(v);
      fmt::print("{:>10.4g} {:>13}", r.alpha, stochastic ? "stochastic" : "deterministic");
      for (std::size_t k = 0; k < values.size(); ++k)
        fmt::print(" {:>{}}", std::isnan(values[k]) ? "-" : fmt::format("{:.4f}", values[k]),
                   std::max<std::size_t>(15, names[k].size()));
      fmt::print("\n");
    }
}

}  // namespace

namespace {

// The run's config with `sets` applied, each a key that only the evaluation reads: the
// run's evaluation episodes and alphas, and an environment's eval_* keys (the car's
// eval_map, eval_routes, eval_traffic).
TrainConfig eval_config(const TrainConfig& trained, const std::vector<std::string>& sets) {
  if (sets.empty()) return trained;
  for (const std::string& set : sets) {
    const std::string key = set.substr(0, set.find('='));
    const std::size_t dot = key.find('.');
    const std::string section = key.substr(0, dot), name = key.substr(dot + 1);
    const bool evaluation = dot != std::string::npos &&
                            (section == "run" ? name == "eval_episodes" || name == "eval_alphas"
                                              : name.starts_with("eval_"));
    if (!evaluation)
      throw std::invalid_argument(fmt::format(
          "mas eval --set {}: '{}' is not a key of the evaluation alone (run.eval_episodes, "
          "run.eval_alphas, <env>.eval_*)",
          set, key));
  }
  return parse_config(to_toml(trained), sets, "the run's config.toml with --set");
}

}  // namespace

int eval(const EvalArgs& a) {
  const RunDirectory run = RunDirectory::open(a.run, Access::kReader);
  if (!a.csv.empty()) run.refuse_own_file(a.csv, "--csv");
  if (!a.trajectories.empty()) run.refuse_own_file(a.trajectories, "--trajectories");
  if (!run.has_checkpoint())
    throw std::invalid_argument(a.run.string() + " has no checkpoint.bin to evaluate");
  const TrainConfig config = eval_config(run.config(), a.sets);
  TrainerProgress progress;
  const std::unique_ptr<Policy> policy = run.load_policy(config.eval_episodes, &progress);
  if (!a.alphas.empty() && !policy->conditioned_on_alpha())
    fmt::print(stderr, "mas eval: {} acts at its own alpha ({}); --alpha is ignored\n",
               algo_name(config.sac.mode).display, policy->own_alpha());
  std::unique_ptr<io::TextFile> traj;
  EvalObserver observe;
  if (!a.trajectories.empty()) {
    traj = std::make_unique<io::TextFile>(a.trajectories);
    observe = trajectory_writer(*traj);
  }
  // As the trainer's next evaluation would be: the same episodes, the same noise.
  Evaluator evaluator(env::make_env(config.env, config.eval_episodes,
                                    config.env_params.at(config.env), env::EnvRole::kEval),
                      config.seed, config.sac.gamma);
  const std::vector<float> alphas = eval_alphas_for(policy->conditioned_on_alpha(), a.alphas,
                                                    config.eval_alphas, policy->own_alpha());
  const std::vector<AlphaEvaluation> rows =
      evaluator.evaluate(*policy, alphas, progress.evaluations(), observe);
  if (traj) traj->commit();
  if (!a.csv.empty()) write_eval_csv(a.csv, evaluator.spec(), rows);
  fmt::print("{} at {} steps ({} episodes per alpha and policy):\n", a.run.string(),
             progress.env_steps(), config.eval_episodes);
  print_eval_table(evaluator.spec(), rows);
  return 0;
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
