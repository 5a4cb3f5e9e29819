// The `mas` command.
//   mas train --config F [--set key=value ...] --out DIR | --resume DIR
//   mas eval --run DIR [--alpha a,b,c]
//   mas sweep --config DIR [--variants a,b] --seeds N [--set key=value ...] --out DIR
//   mas plot DIR
//   mas keys                    every config key, its type, default and meaning
//   mas routes --map M          every route of a road map as CSV
//   mas map --map M --out DIR   a road map's geometry as CSV files and a PNG
//   mas drive --run DIR ...     one car from a common state under a run's policy, as CSV
//   mas demo                    steps a ToyHop batch under a scripted policy

#include "batch_env/toyhop.hpp"
#include "mas/config.hpp"
#include "mas/drive.hpp"
#include "mas/map_commands.hpp"
#include "mas/run_dir.hpp"
#include "mas/trainer.hpp"
#include "simd/random.hpp"

#include <CLI/CLI.hpp>
#include <fmt/core.h>
#include <tbb/global_control.h>
#include <tbb/task_arena.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <cstdio>
#include <memory>
#include <mutex>
#include <thread>
#include <numbers>

namespace {

struct DemoOptions {
  std::size_t agents = 4096;
  std::size_t episodes = 200;
  float heading_noise = 0.15f;
  uint64_t seed = 1;
};

// Every agent hops at full length with its heading perturbed by N(0, heading_noise^2)
// radians: a scripted stand-in for a stochastic policy.
int run_demo(const DemoOptions& opt) {
  using namespace mas;
  env::ToyHopConfig config;
  config.num_agents = opt.agents;
  env::ToyHop toyhop(config);
  env::StepOutput out(toyhop.spec(), opt.agents);
  simd::Arena arena;
  simd::MatView actions = arena.alloc<float>(2, opt.agents);
  std::fill(actions.row(1), actions.row(1) + actions.ld, 1.0f);

  const std::size_t steps = opt.episodes * config.episode_steps;
  double step_seconds = 0.0, return_sum = 0.0;
  std::size_t episodes_done = 0;
  const simd::Rng rng{opt.seed};
  toyhop.reset(opt.seed, out);
  for (std::size_t t = 0; t < steps; ++t) {
    simd::MatView heading{actions.row(0), 1, opt.agents, actions.ld};
    simd::fill_normal(rng, {1, static_cast<uint32_t>(t)}, heading);
    const float to_action = opt.heading_noise / std::numbers::pi_v<float>;
    for (std::size_t i = 0; i < opt.agents; ++i) heading(0, i) *= to_action;

    const auto start = std::chrono::steady_clock::now();
    toyhop.step(actions, out);
    step_seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();

    for (std::size_t i = 0; i < opt.agents; ++i)
      if (out.truncated(0, i) != 0.0f || out.terminated(0, i) != 0.0f) {
        return_sum += out.episode_return(0, i);
        ++episodes_done;
      }
  }
  const double agent_steps = static_cast<double>(steps) * static_cast<double>(opt.agents);
  fmt::print("ToyHop demo: {} agents x {} steps ({} episodes of {} steps), seed {}\n", opt.agents,
             steps, episodes_done, config.episode_steps, opt.seed);
  fmt::print("policy: full hops, heading noise N(0, {:.3f}^2) rad\n", opt.heading_noise);
  fmt::print("throughput: {:.1f}M agent-steps/s (env.step only, {:.3f} s)\n",
             agent_steps / step_seconds / 1e6, step_seconds);
  fmt::print("mean return: {:.4f} (optimal {:.4f}); faults: {}\n",
             return_sum / static_cast<double>(episodes_done), config.optimal_return(),
             toyhop.fault_count());
  return 0;
}

// A progress bar with steps/s and ETA on a terminal; a plain line every 10 % otherwise.
class Progress {
 public:
  explicit Progress(uint64_t start) : tty_(::isatty(STDERR_FILENO)), start_steps_(start) {}
  void update(uint64_t steps, uint64_t total) {
    const double elapsed = std::chrono::duration<double>(Clock::now() - start_).count();
    const double rate = double(steps - start_steps_) / std::max(elapsed, 1e-9);
    const double eta = double(total - steps) / std::max(rate, 1e-9);
    const double frac = double(steps) / double(total);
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

void print_eval(const std::vector<mas::EvalRow>& rows) {
  for (const mas::EvalRow& r : rows)
    fmt::print("eval  steps {:>9}  alpha {:<6} regular {:>9.4f}  stochastic {:>9.4f}  entropic {:>9.3f}  "
               "{}train alpha {:.4f}  {:.0f} steps/s  {:.0f} updates/s\n",
               r.env_steps, r.alpha_eval, r.regular_return, r.stochastic_return, r.entropic_value,
               std::isnan(r.success_rate) ? std::string() : fmt::format("success {:.2f}  ", r.success_rate),
               r.train_alpha, r.env_steps_per_s, r.updates_per_s);
}

int run_train(const std::string& config_file, const std::vector<std::string>& sets,
              const std::string& out, const std::string& resume, bool quiet = false) {
  using namespace mas;
  std::unique_ptr<RunDirectory> run;
  if (!resume.empty()) {
    if (!config_file.empty() || !sets.empty())
      throw std::invalid_argument("--resume continues a run with its own config.toml; drop --config and --set");
    run = std::make_unique<RunDirectory>(RunDirectory::open(resume));
  } else {
    if (config_file.empty() || out.empty())
      throw std::invalid_argument("train needs --config FILE and --out DIR (or --resume DIR)");
    run = std::make_unique<RunDirectory>(RunDirectory::create(out, load_config(config_file, sets)));
  }
  Trainer trainer(run->config());
  if (!resume.empty()) {
    if (!run->has_checkpoint())
      throw std::invalid_argument(resume + " has no checkpoint.bin yet: nothing to resume");
    run->restore(trainer);
    fmt::print("resumed {} at {} steps, {} updates\n", resume, trainer.env_steps(), trainer.updates());
  }
  const SacConfig& sac = trainer.config().sac;
  fmt::print("training {} -> {}\n",
             sac.mode == AlphaMode::kSampled  ? "MAS, alpha ~ " + format_alpha_dist(sac.alpha)
             : sac.mode == AlphaMode::kLearned ? fmt::format("SACV1, initial alpha {}, target entropy {}", sac.alpha.a, sac.target_entropy())
                                               : fmt::format("SACV0, alpha {}", sac.alpha.a),
             run->path().string());
  Progress progress(trainer.env_steps());
  const bool tty = ::isatty(STDERR_FILENO) && !quiet;
  std::vector<EvalRow> last;
  trainer.run({[&](const std::vector<EvalRow>& rows) {
                 run->append_metrics(rows);
                 run->save(trainer);
                 last = rows;
                 if (!tty && !quiet) print_eval(rows);
               },
               [&](uint64_t steps, uint64_t total) {
                 if (!quiet) progress.update(steps, total);
               }});
  if (tty || quiet) print_eval(last);
  run->write_summary(trainer, last);
  return 0;
}

int run_eval(const std::string& dir, const std::vector<float>& alphas, const std::string& csv,
             const std::string& trajectories) {
  using namespace mas;
  RunDirectory run = RunDirectory::open(dir);
  if (!run.has_checkpoint()) throw std::invalid_argument(dir + " has no checkpoint.bin to evaluate");
  Trainer trainer(run.config());
  run.restore(trainer);
  if (!alphas.empty() && run.config().sac.mode != AlphaMode::kSampled)
    fmt::print(stderr, "mas eval: {} acts at its own alpha ({}); --alpha is ignored\n",
               run.config().sac.mode == AlphaMode::kLearned ? "SACV1" : "SACV0",
               trainer.learner().current_alpha());
  std::unique_ptr<std::FILE, int (*)(std::FILE*)> traj(nullptr, &std::fclose);
  if (!trajectories.empty()) {
    traj.reset(std::fopen(trajectories.c_str(), "w"));
    if (!traj) throw std::runtime_error("cannot write " + trajectories);
    fmt::print(traj.get(), "alpha,policy,episode,t,obs...\n");
  }
  Trainer::EvalObserver observe;
  if (traj)
    observe = [&](float alpha, bool deterministic, std::size_t t, simd::ConstMatView obs) {
      for (std::size_t i = 0; i < obs.cols; ++i) {
        fmt::print(traj.get(), "{},{},{},{}", alpha, deterministic ? "deterministic" : "stochastic", i, t);
        for (std::size_t r = 0; r < obs.rows; ++r) fmt::print(traj.get(), ",{}", obs(r, i));
        fmt::print(traj.get(), "\n");
      }
    };
  const std::vector<EvalRow> rows = trainer.evaluate(alphas, observe);
  const std::vector<std::string>& metrics = trainer.env_spec().episode_metrics;
  auto cell = [](double v, int digits) {
    return std::isnan(v) ? std::string() : fmt::format("{:.{}g}", v, digits);
  };
  if (!csv.empty()) {
    std::unique_ptr<std::FILE, int (*)(std::FILE*)> f(std::fopen(csv.c_str(), "w"), &std::fclose);
    if (!f) throw std::runtime_error("cannot write " + csv);
    fmt::print(f.get(), "alpha,regular_return,stochastic_return,entropic_value,success_rate");
    for (const std::string& m : metrics)
      fmt::print(f.get(), ",{}", m);
    fmt::print(f.get(), "\n");
    for (const EvalRow& r : rows) {
      fmt::print(f.get(), "{},{:.9g},{:.9g},{:.9g},{}", r.alpha_eval, r.regular_return,
                 r.stochastic_return, r.entropic_value, cell(r.success_rate, 6));
      for (double v : r.env_metrics)
        fmt::print(f.get(), ",{}", cell(v, 9));
      fmt::print(f.get(), "\n");
    }
  }
  fmt::print("{} at {} steps ({} episodes per alpha):\n", dir, trainer.env_steps(),
             run.config().eval_episodes);
  const bool has_success = !rows.empty() && !std::isnan(rows.front().success_rate);
  fmt::print("{:>10} {:>15} {:>18} {:>15}{}", "alpha", "regular_return", "stochastic_return",
             "entropic_value", has_success ? "    success_rate" : "");
  for (const std::string& m : metrics)
    fmt::print(" {:>15}", m);
  fmt::print("\n");
  for (const EvalRow& r : rows) {
    fmt::print("{:>10.4g} {:>15.4f} {:>18.4f} {:>15.3f}{}", r.alpha_eval, r.regular_return,
               r.stochastic_return, r.entropic_value,
               has_success ? fmt::format(" {:>15.3f}", r.success_rate) : std::string());
    for (std::size_t m = 0; m < r.env_metrics.size() && m < metrics.size(); ++m)
      fmt::print(" {:>{}.4g}", r.env_metrics[m], std::max<std::size_t>(15, metrics[m].size()));
    fmt::print("\n");
  }
  return 0;
}

// Variants x seeds: DIR/<variant>/seed<k>, each a run directory. Finished runs are kept,
// interrupted ones resumed, so a sweep can be rerun until it is complete.
// With jobs > 1, that many runs train at once, each on its own thread in a TBB arena of
// threads / jobs workers (results do not depend on it).
int run_sweep(const std::string& config_dir, std::vector<std::string> variants, int seeds,
              const std::vector<std::string>& sets, const std::string& out, int jobs, std::size_t threads) {
  namespace fs = std::filesystem;
  if (!fs::is_directory(config_dir))
    throw std::invalid_argument("sweep --config takes a folder of variant configs, got " + config_dir);
  if (variants.empty()) {
    for (const auto& e : fs::directory_iterator(config_dir))
      if (e.path().extension() == ".toml") variants.push_back(e.path().stem().string());
    std::sort(variants.begin(), variants.end());
  }
  for (const std::string& v : variants) {  // validate everything before the first run
    const fs::path file = fs::path(config_dir) / (v + ".toml");
    if (!fs::exists(file)) throw std::invalid_argument("sweep: no variant config " + file.string());
    std::vector<std::string> all = sets;
    all.push_back("run.seed=1");
    mas::load_config(file, all);
  }
  std::vector<std::pair<std::string, int>> runs;
  for (const std::string& v : variants)
    for (int seed = 1; seed <= seeds; ++seed) runs.emplace_back(v, seed);
  const auto start = std::chrono::steady_clock::now();
  std::atomic<std::size_t> next{0};
  std::mutex print;
  std::exception_ptr failure;
  auto train_one = [&](const std::string& v, int seed, std::size_t k) {
    const fs::path dir = fs::path(out) / v / fmt::format("seed{}", seed);
    {
      std::lock_guard lock(print);
      fmt::print("[{}/{}] {} seed {}{}\n", k + 1, runs.size(), v, seed,
                 fs::exists(dir / "summary.json") ? ": already complete" : "");
    }
    if (fs::exists(dir / "summary.json")) return;
    std::vector<std::string> all = sets;
    all.push_back(fmt::format("run.seed={}", seed));
    if (fs::exists(dir / "checkpoint.bin")) {
      run_train("", {}, "", dir.string(), true);
    } else {
      fs::remove_all(dir);
      run_train((fs::path(config_dir) / (v + ".toml")).string(), all, dir.string(), "", true);
    }
    std::lock_guard lock(print);
    fmt::print("  {} seed {} done; sweep: {:.0f} s elapsed\n", v, seed,
               std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
  };
  const std::size_t cores = threads > 0 ? threads : std::max(1u, std::thread::hardware_concurrency());
  const int per_job = static_cast<int>(std::max<std::size_t>(1, cores / static_cast<std::size_t>(jobs)));
  auto worker = [&] {
    tbb::task_arena arena(per_job);
    for (std::size_t k = next++; k < runs.size(); k = next++) {
      try {
        arena.execute([&] { train_one(runs[k].first, runs[k].second, k); });
      } catch (...) {
        std::lock_guard lock(print);
        if (!failure) failure = std::current_exception();
        next = runs.size();  // hand out no more runs; the others finish theirs
      }
    }
  };
  std::vector<std::thread> workers;
  for (int j = 1; j < jobs; ++j) workers.emplace_back(worker);
  worker();
  for (std::thread& t : workers) t.join();
  if (failure) std::rethrow_exception(failure);
  return 0;
}

// Runs scripts/plot.py (found above the executable) with the given arguments.
int run_plot_script(const std::string& args) {
  namespace fs = std::filesystem;
  const fs::path self = fs::canonical("/proc/self/exe");
  fs::path script;
  for (fs::path p = self.parent_path(); !p.empty() && p != p.root_path(); p = p.parent_path())
    if (fs::exists(p / "scripts" / "plot.py")) {
      script = p / "scripts" / "plot.py";
      break;
    }
  if (script.empty()) throw std::runtime_error("cannot find scripts/plot.py above " + self.string());
  const std::string cmd = fmt::format("/usr/bin/python3 '{}' {}", script.string(), args);
  return std::system(cmd.c_str()) == 0 ? 0 : 1;
}

int run_plot(const std::string& dir) { return run_plot_script(fmt::format("'{}'", dir)); }

int run_map(const std::string& map, const std::string& out) {
  const std::filesystem::path png = mas::export_map(map, out);
  return run_plot_script(fmt::format("map '{}' '{}'", out, png.stem().string()));
}

}  // namespace

int main(int argc, char** argv) {
  std::setvbuf(stdout, nullptr, _IOLBF, 0);  // progress lines appear as they happen, also in logs
  CLI::App app{"mas: Multi-Alpha Soft Actor-Critic on batched CPU environments"};
  app.require_subcommand(1);
  std::size_t threads = 0;
  app.add_option("--threads", threads, "TBB threads (0: all cores)")->capture_default_str();

  DemoOptions demo;
  auto* demo_cmd = app.add_subcommand("demo", "Step a ToyHop batch under a scripted policy");
  demo_cmd->add_option("--agents", demo.agents, "Agents stepped together")
      ->check(CLI::Range(std::size_t{1}, std::size_t{1} << 30))
      ->capture_default_str();
  demo_cmd->add_option("--episodes", demo.episodes, "Episodes per agent")
      ->check(CLI::Range(std::size_t{1}, std::size_t{1} << 20))
      ->capture_default_str();
  demo_cmd->add_option("--heading-noise", demo.heading_noise, "Std-dev of the heading (rad)")
      ->check(CLI::Range(0.0f, 10.0f))
      ->capture_default_str();
  demo_cmd->add_option("--seed", demo.seed, "Random seed")->capture_default_str();

  std::string config_file, out, resume;
  std::vector<std::string> sets;
  auto* train_cmd = app.add_subcommand("train", "Train SACV0, SACV1 or MAS from a TOML config");
  train_cmd->add_option("--config", config_file, "TOML config (configs/...)");
  train_cmd->add_option("--set", sets, "Override a key: section.key=value (repeatable)");
  train_cmd->add_option("--out", out, "New run directory");
  train_cmd->add_option("--resume", resume, "Continue the run in this directory from its checkpoint");

  std::string eval_run;
  std::vector<float> eval_alphas;
  auto* eval_cmd = app.add_subcommand("eval", "Evaluate a run's checkpoint at chosen alphas");
  eval_cmd->add_option("--run", eval_run, "Run directory")->required();
  eval_cmd->add_option("--alpha", eval_alphas, "Alphas, comma-separated (default: the run's own)")
      ->delimiter(',');
  std::string eval_csv, eval_traj;
  eval_cmd->add_option("--csv", eval_csv, "Also write the table to this CSV file");
  eval_cmd->add_option("--trajectories", eval_traj,
                       "Write every evaluation step's observations to this CSV file");

  std::string sweep_dir, sweep_out;
  std::vector<std::string> sweep_variants, sweep_sets;
  int sweep_seeds = 1;
  int sweep_jobs = 1;
  auto* sweep_cmd = app.add_subcommand("sweep", "Train variants x seeds");
  sweep_cmd->add_option("--config", sweep_dir, "Folder of variant configs (configs/toyhop)")->required();
  sweep_cmd->add_option("--variants", sweep_variants, "Variant names, comma-separated (default: all)")
      ->delimiter(',');
  sweep_cmd->add_option("--seeds", sweep_seeds, "Seeds 1..N per variant")
      ->check(CLI::Range(1, 1000))
      ->capture_default_str();
  sweep_cmd->add_option("--set", sweep_sets, "Override a key in every run (repeatable)");
  sweep_cmd->add_option("--out", sweep_out, "Sweep directory")->required();
  sweep_cmd->add_option("--jobs", sweep_jobs, "Runs trained at once, sharing the --threads")
      ->check(CLI::Range(1, 64))
      ->capture_default_str();

  std::string plot_dir;
  auto* plot_cmd = app.add_subcommand("plot", "Plot a run or a sweep into PNG files (scripts/plot.py)");
  plot_cmd->add_option("dir", plot_dir, "Run or sweep directory")->required();

  auto* keys_cmd = app.add_subcommand("keys", "List every config key with its type, default and meaning");

  std::string routes_map, routes_split, routes_waypoints;
  auto* routes_cmd = app.add_subcommand("routes", "Print every route of a road map as CSV");
  routes_cmd->add_option("--map", routes_map, "Map name (maps/data) or map file")->required();
  routes_cmd->add_option("--split", routes_split, "Only the routes of this split (train, test)");
  routes_cmd->add_option("--waypoints", routes_waypoints, "Also write every route's waypoints to this CSV file");

  std::string map_name, map_out;
  auto* map_cmd = app.add_subcommand("map", "Draw a road map with its lanes, curbs and routes");
  map_cmd->add_option("--map", map_name, "Map name (maps/data) or map file")->required();
  map_cmd->add_option("--out", map_out, "Folder for the CSV files and <map>.png")->required();

  std::string drive_run, drive_csv;
  mas::DriveOptions drive;
  auto* drive_cmd = app.add_subcommand("drive", "Drive one car of a car run's evaluation map from a common state");
  drive_cmd->add_option("--run", drive_run, "Run directory (a car run)")->required();
  drive_cmd->add_option("--route", drive.route, "Evaluation route id")->capture_default_str();
  drive_cmd->add_option("--start", drive.start_m, "Metres along the route")->check(CLI::Range(0.0, 1e6))->capture_default_str();
  drive_cmd->add_option("--speed", drive.speed, "Speed at the start (m/s)")->check(CLI::Range(0.0f, 11.1f))->capture_default_str();
  drive_cmd->add_option("--alpha", drive.alpha, "MAS: the policy's alpha")->check(CLI::Range(0.0f, 1e6f))->capture_default_str();
  drive_cmd->add_option("--steps", drive.steps, "Steps of 0.1 s")->check(CLI::Range(std::size_t{1}, std::size_t{100000}))->capture_default_str();
  drive_cmd->add_option("--csv", drive_csv, "Trajectory CSV to write")->required();

  CLI11_PARSE(app, argc, argv);

  std::unique_ptr<tbb::global_control> limit;
  if (threads > 0)
    limit = std::make_unique<tbb::global_control>(tbb::global_control::max_allowed_parallelism, threads);
  try {
    if (*demo_cmd) return run_demo(demo);
    if (*train_cmd) return run_train(config_file, sets, out, resume);
    if (*eval_cmd) return run_eval(eval_run, eval_alphas, eval_csv, eval_traj);
    if (*sweep_cmd) return run_sweep(sweep_dir, sweep_variants, sweep_seeds, sweep_sets, sweep_out, sweep_jobs, threads);
    if (*plot_cmd) return run_plot(plot_dir);
    if (*routes_cmd) {
      mas::print_routes(stdout, routes_map, routes_split, routes_waypoints);
      return 0;
    }
    if (*map_cmd) return run_map(map_name, map_out);
    if (*drive_cmd) {
      mas::drive(drive_run, drive, drive_csv);
      return 0;
    }
    if (*keys_cmd) {
      for (const std::string& line : mas::config_key_docs()) fmt::print("{}\n", line);
      return 0;
    }
  } catch (const std::exception& e) {
    fmt::print(stderr, "mas: {}\n", e.what());
    return 1;
  }
  return 0;
}
