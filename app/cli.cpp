// The `mas` command line (app/cli.hpp): one function per subcommand declares its options and
// returns its work; CommandLine::parse checks them all before anything runs.

#include "app/cli.hpp"

#include "app/commands.hpp"
#include "app/config.hpp"
#include "app/demo.hpp"
#include "app/drive.hpp"
#include "app/map_commands.hpp"
#include "app/sweep.hpp"
#include "app/sweep_team.hpp"
#include "batch_env/car.hpp"
#include "batch_env/toyhop.hpp"
#include "batch_env/traffic.hpp"
#include "mas/alpha_dist.hpp"

#include <fmt/core.h>
#include <fmt/ranges.h>
#include <CLI/CLI.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <stdexcept>
#include <string_view>

namespace mas {

using OnSignal = CommandLine::OnSignal;

struct CommandLine::Command {
  CLI::App* cli;
  std::function<int()> run;
  OnSignal on_signal = OnSignal::kEnd;
  // Checks of the options together, after CLI11 has parsed them (throws
  // std::invalid_argument naming the option); may complete the arguments run reads.
  std::function<void()> check = {};
};

namespace {

using Command = CommandLine::Command;

// CLI11 answers an unknown command word with "A subcommand is required"; name it instead.
// Returns the unknown word, or an empty string.
std::string unknown_command(const CLI::App& app, int argc, const char* const* argv) {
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

// An index or count given as text: digits only, so that "-1" is not read as 2^64 - 1.
const auto kWholeNumber = CLI::Validator(
    [](const std::string& text) {
      const bool digits = !text.empty() && std::all_of(text.begin(), text.end(),
                                                       [](char c) { return c >= '0' && c <= '9'; });
      return digits ? std::string() : "must be a whole number >= 0, got " + text;
    },
    "WHOLE");

Command demo_command(CLI::App& app) {
  auto demo = std::make_shared<mas::DemoArgs>();
  auto* cmd = app.add_subcommand("demo", "Step a ToyHop batch under a scripted policy");
  cmd->add_option("--agents", demo->agents, "Agents stepped together")
      ->check(CLI::Range(std::size_t{1}, env::ToyHopConfig::kMaxAgents))
      ->capture_default_str();
  cmd->add_option("--episodes", demo->episodes, "Episodes per agent")
      ->check(CLI::Range(std::size_t{1}, std::size_t{1} << 20))
      ->capture_default_str();
  cmd->add_option("--heading-noise", demo->heading_noise, "Std-dev of the heading (rad)")
      ->check(kFinite & CLI::Range(0.0f, DemoArgs::kMaxHeadingNoise))
      ->capture_default_str();
  cmd->add_option("--seed", demo->seed, "Random seed")->capture_default_str();
  return {cmd, [demo] { return mas::demo(*demo); }};
}

Command train_command(CLI::App& app) {
  auto train = std::make_shared<mas::TrainArgs>();
  auto* cmd = app.add_subcommand("train", "Train SACV0, SACV1 or MAS from a TOML config");
  cmd->add_option("--config", train->config_file, "TOML config (configs/...)");
  cmd->add_option("--set", train->sets, "Override a key: section.key=value (repeatable)");
  cmd->add_option("--out", train->out, "New run directory");
  cmd->add_option("--resume", train->resume,
                  "Continue the run in this directory from its checkpoint");
  auto accept = std::make_shared<bool>(false);
  cmd->add_flag("--accept-changed-data", *accept,
                "--resume: go on where a map or model file changed since the checkpoint "
                "(recorded in the run's data_changes.txt)");
  return {cmd, [train] { return mas::train(*train); }, OnSignal::kCheckpoint,
          [train, accept] {
            if (!*accept) return;
            if (train->resume.empty())
              throw std::invalid_argument("--accept-changed-data is for --resume");
            train->data_change = mas::DataChange::kAccept;
          }};
}

Command eval_command(CLI::App& app) {
  struct Options {
    mas::EvalArgs eval;
    std::string alphas;
  };
  auto o = std::make_shared<Options>();
  auto* cmd = app.add_subcommand("eval", "Evaluate a run's checkpoint at chosen alphas");
  cmd->add_option("--run", o->eval.run, "Run directory")->required();
  cmd->add_option("--alpha", o->alphas, "Alphas, comma-separated (default: the run's own)");
  cmd->add_option("--csv", o->eval.csv, "Also write the table to this CSV file");
  cmd->add_option("--trajectories", o->eval.trajectories,
                  "Write every evaluation step's observations to this CSV file");
  cmd->add_option("--set", o->eval.sets,
                  "Override an evaluation key of the run's config, section.eval_*=value "
                  "(repeatable; e.g. car.eval_traffic=\"dense\")");
  return {cmd, [o] { return mas::eval(o->eval); }, OnSignal::kEnd,
          [o, cmd] {
            if (cmd->count("--alpha") > 0) o->eval.alphas = mas::parse_alpha_list(o->alphas);
          }};
}

// threads: the --threads every subcommand takes, read when the sweep runs.
Command sweep_command(CLI::App& app, const int& threads) {
  auto sweep = std::make_shared<mas::SweepArgs>();
  auto* cmd = app.add_subcommand("sweep", "Train variants x seeds");
  cmd->add_option("--config", sweep->config_dir, "Folder of variant configs (configs/toyhop)")
      ->required();
  cmd->add_option("--variants", sweep->variants, "Variant names, comma-separated (default: all)")
      ->delimiter(',');
  cmd->add_option("--seeds", sweep->seeds, "Seeds 1..N per variant")
      ->check(CLI::Range(1, 1000))
      ->capture_default_str();
  cmd->add_option("--set", sweep->sets, "Override a key in every run (repeatable)");
  cmd->add_option("--out", sweep->out, "Sweep directory")->required();
  cmd->add_option("--jobs", sweep->jobs, "Runs trained at once, sharing the --threads")
      ->check(CLI::Range(1, 64))
      ->capture_default_str();
  return {cmd,
          [sweep, &threads] {
            sweep->threads = static_cast<std::size_t>(threads);
            const std::unique_ptr<mas::SweepTeam> team = mas::join_sweep_team();
            return mas::sweep(*sweep, *team);
          },
          OnSignal::kCheckpoint};
}

Command plot_command(CLI::App& app) {
  auto dir = std::make_shared<std::string>();
  auto* cmd = app.add_subcommand("plot", "Plot a run or a sweep into PNG files (scripts/plot.py)");
  cmd->add_option("dir", *dir, "Run or sweep directory")->required();
  return {cmd, [dir] { return mas::plot(*dir); }};
}

Command keys_command(CLI::App& app) {
  auto* cmd =
      app.add_subcommand("keys", "List every config key with its type, default and meaning");
  return {cmd, [] {
            for (const std::string& line : mas::config_key_docs())
              fmt::print("{}\n", line);
            return 0;
          }};
}

Command routes_command(CLI::App& app) {
  struct Options {
    std::string map, split, waypoints;
  };
  auto o = std::make_shared<Options>();
  auto* cmd = app.add_subcommand("routes", "Print every route of a road map as CSV");
  cmd->add_option("--map", o->map, "Map name (maps/data) or map file")->required();
  cmd->add_option("--split", o->split, "Only the routes of this split (train, test)");
  cmd->add_option("--waypoints", o->waypoints,
                  "Also write every route's waypoints to this CSV file");
  return {cmd, [o] {
            mas::print_routes(stdout, o->map, o->split, o->waypoints);
            return 0;
          }};
}

Command map_command(CLI::App& app) {
  struct Options {
    std::string map, out;
  };
  auto o = std::make_shared<Options>();
  auto* cmd = app.add_subcommand("map", "Draw a road map with its lanes, curbs and routes");
  cmd->add_option("--map", o->map, "Map name (maps/data) or map file")->required();
  cmd->add_option("--out", o->out, "Folder for the CSV files and <map>.png")->required();
  return {cmd, [o] { return mas::draw_map(o->map, o->out); }};
}

Command traffic_command(CLI::App& app) {
  auto o = std::make_shared<mas::TrafficRunOptions>();
  auto* cmd = app.add_subcommand("traffic", "Run scripted traffic alone on a road map");
  cmd->add_option("--map", o->map, "Map name (maps/data) or map file")->capture_default_str();
  cmd->add_option("--traffic", o->traffic, "empty, regular, dense (NoCrash's counts) or a count")
      ->capture_default_str();
  cmd->add_option("--worlds", o->worlds, "Independent worlds")
      ->check(CLI::Range(std::size_t{1}, std::size_t{1} << 16))
      ->capture_default_str();
  cmd->add_option("--steps", o->steps, "Steps of 0.1 s")
      ->check(CLI::Range(std::size_t{1}, std::size_t{100000000}))
      ->capture_default_str();
  cmd->add_option("--seed", o->seed, "Seed of the placement and the routes drawn")
      ->capture_default_str();
  cmd->add_option("--csv", o->csv, "Write the progress rows to this CSV file");
  cmd->add_option("--boxes", o->boxes,
                  "Write world 0's vehicles after the last step to this CSV file");
  // The setting's form (a NoCrash name or a count); whether the map is a NoCrash town is
  // known once it is read.
  auto check = [o] { mas::env::traffic_vehicles(o->traffic, "town01"); };
  return {cmd, [o] { return mas::run_traffic(*o); }, OnSignal::kEnd, check};
}

Command drive_command(CLI::App& app) {
  struct Options {
    std::string run, csv;
    mas::DriveOptions drive;
  };
  auto o = std::make_shared<Options>();
  auto* cmd = app.add_subcommand("drive",
                                 "Drive one car of a car run's evaluation map from a common state");
  cmd->add_option("--run", o->run, "Run directory (a car run)")->required();
  cmd->add_option("--route", o->drive.route, "Evaluation route id")
      ->check(kWholeNumber)
      ->capture_default_str();
  cmd->add_option("--start", o->drive.start_m, "Metres along the route")
      ->check(kFinite & CLI::Range(0.0, 1e6))
      ->capture_default_str();
  cmd->add_option("--speed", o->drive.speed, "Speed at the start (m/s)")
      ->check(kFinite & CLI::Range(0.0f, mas::env::CarModel::kSpeedMax))
      ->capture_default_str();
  cmd->add_option("--alpha", o->drive.alpha, "MAS: the policy's alpha")
      ->check(kFinite & CLI::Range(0.0f, static_cast<float>(kMaxAlpha)))
      ->capture_default_str();
  cmd->add_option("--steps", o->drive.steps, "Steps of 0.1 s")
      ->check(CLI::Range(std::size_t{1}, std::size_t{100000}))
      ->capture_default_str();
  cmd->add_option("--csv", o->csv, "Trajectory CSV to write")->required();
  return {cmd, [o] {
            mas::drive(o->run, o->drive, o->csv);
            return 0;
          }};
}

Command expert_command(CLI::App& app) {
  struct Options {
    std::string config, csv;
    std::vector<std::string> sets;
    mas::env::CarExpertConfig expert;
  };
  auto o = std::make_shared<Options>();
  auto* cmd = app.add_subcommand(
      "expert", "Evaluate the car's scripted expert on a car config's evaluation routes");
  cmd->add_option("--config", o->config, "A car config (TOML)")->required();
  cmd->add_option("--set", o->sets, "Override a config key: section.key=value");
  cmd->add_option("--lateral-accel", o->expert.lateral_accel, "m/s^2 planned in curves")
      ->check(kFinite)
      ->capture_default_str();
  cmd->add_option("--decel", o->expert.decel, "m/s^2 planned before curves")
      ->check(kFinite)
      ->capture_default_str();
  cmd->add_option("--lookahead", o->expert.lookahead_min, "Pure pursuit's least lookahead (m)")
      ->check(kFinite)
      ->capture_default_str();
  cmd->add_option("--lookahead-time", o->expert.lookahead_time, "Lookahead per m/s (s)")
      ->check(kFinite)
      ->capture_default_str();
  cmd->add_option("--speed-lead", o->expert.speed_lead, "Seconds of road the speed plans for")
      ->check(kFinite)
      ->capture_default_str();
  cmd->add_option("--csv", o->csv, "Write the result as a CSV row");
  return {cmd,
          [o] { return mas::expert(mas::load_config(o->config, o->sets), o->expert, o->csv); }};
}

}  // namespace

CommandLine::CommandLine()
    : app_(std::make_unique<CLI::App>(
          "mas: Multi-Alpha Soft Actor-Critic on batched CPU environments")) {
  CLI::App& app = *app_;
  app.require_subcommand(1);
  app.add_option("--threads", threads_, "TBB threads (0: all cores)")
      ->check(CLI::Range(0, 4096))
      ->capture_default_str();
  commands_ = {
      demo_command(app),  train_command(app),  eval_command(app),   sweep_command(app, threads_),
      plot_command(app),  keys_command(app),   routes_command(app), map_command(app),
      drive_command(app), expert_command(app), traffic_command(app)};
}

CommandLine::~CommandLine() = default;

std::optional<int> CommandLine::parse(int argc, const char* const* argv, std::ostream& out,
                                      std::ostream& err) {
  CLI::App& app = *app_;
  if (const std::string word = unknown_command(app, argc, argv); !word.empty()) {
    std::vector<std::string> names;
    for (const CLI::App* sub : app.get_subcommands({}))
      names.push_back(sub->get_name());
    err << fmt::format("mas: unknown command '{}'; the commands: {} (mas --help)\n", word,
                       fmt::join(names, ", "));
    return 2;
  }
  try {
    app.parse(argc, argv);
    for (std::size_t k = 0; k < commands_.size(); ++k) {
      if (!*commands_[k].cli) continue;
      if (commands_[k].check) commands_[k].check();
      chosen_ = k;
      return std::nullopt;
    }
  } catch (const CLI::ParseError& e) {
    // CLI11's own statuses (105 a failed check, 106 a missing option, ...) are all "bad
    // options" to the caller; --help is CLI11's success.
    return app.exit(e, out, err) == 0 ? 0 : 2;
  } catch (const std::invalid_argument& e) {
    err << "mas: " << e.what() << "\n";
    return 2;
  }
  err << "mas: no command given (mas --help)\n";
  return 2;
}

const CommandLine::Command& CommandLine::chosen() const {
  if (!chosen_) throw std::logic_error("CommandLine: no command was parsed");
  return commands_[*chosen_];
}
const std::string& CommandLine::command() const {
  return chosen().cli->get_name();
}
CommandLine::OnSignal CommandLine::on_signal() const {
  return chosen().on_signal;
}
int CommandLine::run() const {
  return chosen().run();
}

}  // namespace mas
