// The `mas` command: option parsing; the work is in app/commands.hpp.
//   mas train --config F [--set key=value ...] --out DIR | --resume DIR
//   mas eval --run DIR [--alpha a,b,c]
//   mas sweep --config DIR [--variants a,b] --seeds N [--set key=value ...] --out DIR
//   mas plot DIR
//   mas keys                    every config key, its type, default and meaning
//   mas routes --map M          every route of a road map as CSV
//   mas map --map M --out DIR   a road map's geometry as CSV files and a PNG
//   mas drive --run DIR ...     one car from a common state under a run's policy, as CSV
//   mas expert --config F       the car's scripted expert on the config's evaluation routes
//   mas demo                    steps a ToyHop batch under a scripted policy
// Exit status: 0 done, 1 an error (its message on stderr), 2 bad options, 130 / 143 stopped
// by Ctrl-C / SIGTERM after writing a checkpoint.

#include "app/commands.hpp"
#include "app/config.hpp"
#include "app/demo.hpp"
#include "app/drive.hpp"
#include "app/map_commands.hpp"
#include "app/stop_signal.hpp"
#include "app/sweep.hpp"
#include "app/sweep_team.hpp"
#include "batch_env/car.hpp"

#include <fmt/core.h>
#include <fmt/ranges.h>
#include <tbb/global_control.h>
#include <CLI/CLI.hpp>

#include <cmath>
#include <cstdio>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace {

// CLI11 answers an unknown command word with "A subcommand is required"; name it instead.
// Returns the unknown word, or an empty string.
std::string unknown_command(const CLI::App& app, int argc, char** argv) {
  for (int i = 1; i < argc; ++i) {
    const std::string_view word = argv[i];
    if (word == "--threads") {
      ++i;
      continue;
    }
    if (word.starts_with("-")) continue;
    for (const CLI::App* sub : app.get_subcommands({}))
      if (sub->get_name() == word) return {};
    return std::string(word);
  }
  return {};
}

const auto kFinite = CLI::Validator(
    [](const std::string& text) {
      const double v = std::strtod(text.c_str(), nullptr);
      return std::isfinite(v) ? std::string() : "must be a finite number, got " + text;
    },
    "FINITE");

}  // namespace

int main(int argc, char** argv) {
  std::setvbuf(stdout, nullptr, _IOLBF, 0);  // progress lines appear as they happen, also in logs
  CLI::App app{"mas: Multi-Alpha Soft Actor-Critic on batched CPU environments"};
  app.require_subcommand(1);
  int threads = 0;
  app.add_option("--threads", threads, "TBB threads (0: all cores)")
      ->check(CLI::Range(0, 4096))
      ->capture_default_str();

  mas::DemoArgs demo;
  auto* demo_cmd = app.add_subcommand("demo", "Step a ToyHop batch under a scripted policy");
  demo_cmd->add_option("--agents", demo.agents, "Agents stepped together")
      ->check(CLI::Range(std::size_t{1}, std::size_t{1} << 30))
      ->capture_default_str();
  demo_cmd->add_option("--episodes", demo.episodes, "Episodes per agent")
      ->check(CLI::Range(std::size_t{1}, std::size_t{1} << 20))
      ->capture_default_str();
  demo_cmd->add_option("--heading-noise", demo.heading_noise, "Std-dev of the heading (rad)")
      ->check(kFinite & CLI::Range(0.0f, 10.0f))
      ->capture_default_str();
  demo_cmd->add_option("--seed", demo.seed, "Random seed")->capture_default_str();

  std::string config_file, out, resume;
  std::vector<std::string> sets;
  auto* train_cmd = app.add_subcommand("train", "Train SACV0, SACV1 or MAS from a TOML config");
  train_cmd->add_option("--config", config_file, "TOML config (configs/...)");
  train_cmd->add_option("--set", sets, "Override a key: section.key=value (repeatable)");
  train_cmd->add_option("--out", out, "New run directory");
  train_cmd->add_option("--resume", resume,
                        "Continue the run in this directory from its checkpoint");

  std::string eval_run, eval_alphas;
  auto* eval_cmd = app.add_subcommand("eval", "Evaluate a run's checkpoint at chosen alphas");
  eval_cmd->add_option("--run", eval_run, "Run directory")->required();
  eval_cmd->add_option("--alpha", eval_alphas, "Alphas, comma-separated (default: the run's own)");
  std::string eval_csv, eval_traj;
  eval_cmd->add_option("--csv", eval_csv, "Also write the table to this CSV file");
  eval_cmd->add_option("--trajectories", eval_traj,
                       "Write every evaluation step's observations to this CSV file");

  std::string sweep_dir, sweep_out;
  std::vector<std::string> sweep_variants, sweep_sets;
  int sweep_seeds = 1;
  int sweep_jobs = 1;
  auto* sweep_cmd = app.add_subcommand("sweep", "Train variants x seeds");
  sweep_cmd->add_option("--config", sweep_dir, "Folder of variant configs (configs/toyhop)")
      ->required();
  sweep_cmd
      ->add_option("--variants", sweep_variants, "Variant names, comma-separated (default: all)")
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
  auto* plot_cmd =
      app.add_subcommand("plot", "Plot a run or a sweep into PNG files (scripts/plot.py)");
  plot_cmd->add_option("dir", plot_dir, "Run or sweep directory")->required();

  auto* keys_cmd =
      app.add_subcommand("keys", "List every config key with its type, default and meaning");

  std::string routes_map, routes_split, routes_waypoints;
  auto* routes_cmd = app.add_subcommand("routes", "Print every route of a road map as CSV");
  routes_cmd->add_option("--map", routes_map, "Map name (maps/data) or map file")->required();
  routes_cmd->add_option("--split", routes_split, "Only the routes of this split (train, test)");
  routes_cmd->add_option("--waypoints", routes_waypoints,
                         "Also write every route's waypoints to this CSV file");

  std::string map_name, map_out;
  auto* map_cmd = app.add_subcommand("map", "Draw a road map with its lanes, curbs and routes");
  map_cmd->add_option("--map", map_name, "Map name (maps/data) or map file")->required();
  map_cmd->add_option("--out", map_out, "Folder for the CSV files and <map>.png")->required();

  std::string drive_run, drive_csv;
  mas::DriveOptions drive;
  auto* drive_cmd = app.add_subcommand(
      "drive", "Drive one car of a car run's evaluation map from a common state");
  drive_cmd->add_option("--run", drive_run, "Run directory (a car run)")->required();
  drive_cmd->add_option("--route", drive.route, "Evaluation route id")->capture_default_str();
  drive_cmd->add_option("--start", drive.start_m, "Metres along the route")
      ->check(CLI::Range(0.0, 1e6))
      ->capture_default_str();
  drive_cmd->add_option("--speed", drive.speed, "Speed at the start (m/s)")
      ->check(CLI::Range(0.0f, mas::env::CarModel::kSpeedMax))
      ->capture_default_str();
  drive_cmd->add_option("--alpha", drive.alpha, "MAS: the policy's alpha")
      ->check(kFinite & CLI::Range(0.0f, 1e6f))
      ->capture_default_str();
  drive_cmd->add_option("--steps", drive.steps, "Steps of 0.1 s")
      ->check(CLI::Range(std::size_t{1}, std::size_t{100000}))
      ->capture_default_str();
  drive_cmd->add_option("--csv", drive_csv, "Trajectory CSV to write")->required();

  std::string expert_config, expert_csv;
  std::vector<std::string> expert_sets;
  mas::env::CarExpertConfig expert;
  auto* expert_cmd = app.add_subcommand(
      "expert", "Evaluate the car's scripted expert on a car config's evaluation routes");
  expert_cmd->add_option("--config", expert_config, "A car config (TOML)")->required();
  expert_cmd->add_option("--set", expert_sets, "Override a config key: section.key=value");
  expert_cmd->add_option("--lateral-accel", expert.lateral_accel, "m/s^2 planned in curves")
      ->check(kFinite)
      ->capture_default_str();
  expert_cmd->add_option("--decel", expert.decel, "m/s^2 planned before curves")
      ->check(kFinite)
      ->capture_default_str();
  expert_cmd->add_option("--lookahead", expert.lookahead_min, "Pure pursuit's least lookahead (m)")
      ->check(kFinite)
      ->capture_default_str();
  expert_cmd->add_option("--lookahead-time", expert.lookahead_time, "Lookahead per m/s (s)")
      ->check(kFinite)
      ->capture_default_str();
  expert_cmd->add_option("--speed-lead", expert.speed_lead, "Seconds of road the speed plans for")
      ->check(kFinite)
      ->capture_default_str();
  expert_cmd->add_option("--csv", expert_csv, "Write the result as a CSV row");

  if (const std::string word = unknown_command(app, argc, argv); !word.empty()) {
    std::vector<std::string> names;
    for (const CLI::App* sub : app.get_subcommands({}))
      names.push_back(sub->get_name());
    fmt::print(stderr, "mas: unknown command '{}'; the commands: {} (mas --help)\n", word,
               fmt::join(names, ", "));
    return 2;
  }
  CLI11_PARSE(app, argc, argv);

  std::unique_ptr<tbb::global_control> limit;
  if (threads > 0)
    limit = std::make_unique<tbb::global_control>(tbb::global_control::max_allowed_parallelism,
                                                  static_cast<std::size_t>(threads));
  // Training stops cleanly on the first Ctrl-C; everything else writes atomically and may
  // end at once.
  std::optional<mas::StopSignals> stop_signals;
  if (*train_cmd || *sweep_cmd) stop_signals.emplace();
  try {
    if (*demo_cmd) return mas::demo(demo);
    if (*train_cmd) return mas::train({config_file, sets, out, resume});
    if (*eval_cmd)
      return mas::eval({eval_run,
                        eval_cmd->count("--alpha") > 0 ? mas::parse_alpha_list(eval_alphas)
                                                       : std::vector<float>{},
                        eval_csv, eval_traj});
    if (*sweep_cmd) {
      const std::unique_ptr<mas::SweepTeam> team = mas::join_sweep_team();
      return mas::sweep({sweep_dir, sweep_variants, sweep_seeds, sweep_sets, sweep_out, sweep_jobs,
                         static_cast<std::size_t>(threads)},
                        *team);
    }
    if (*plot_cmd) return mas::plot(plot_dir);
    if (*routes_cmd) {
      mas::print_routes(stdout, routes_map, routes_split, routes_waypoints);
      return 0;
    }
    if (*map_cmd) return mas::draw_map(map_name, map_out);
    if (*drive_cmd) {
      mas::drive(drive_run, drive, drive_csv);
      return 0;
    }
    if (*expert_cmd)
      return mas::expert(mas::load_config(expert_config, expert_sets), expert, expert_csv);
    if (*keys_cmd) {
      for (const std::string& line : mas::config_key_docs())
        fmt::print("{}\n", line);
      return 0;
    }
  } catch (const std::exception& e) {
    fmt::print(stderr, "mas: {}\n", e.what());
    return 1;
  }
  return 0;
}
