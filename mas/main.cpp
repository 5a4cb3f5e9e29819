// The `mas` command.
//   mas train --config F [--set key=value ...] --out DIR | --resume DIR
//   mas keys                    every config key, its type, default and meaning
//   mas demo                    steps a ToyHop batch under a scripted policy

#include "batch_env/toyhop.hpp"
#include "mas/config.hpp"
#include "mas/run_dir.hpp"
#include "mas/trainer.hpp"
#include "simd/random.hpp"

#include <CLI/CLI.hpp>
#include <fmt/core.h>
#include <tbb/global_control.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <memory>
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
               "train alpha {:.4f}  {:.0f} steps/s  {:.0f} updates/s\n",
               r.env_steps, r.alpha_eval, r.regular_return, r.stochastic_return, r.entropic_value,
               r.train_alpha, r.env_steps_per_s, r.updates_per_s);
}

int run_train(const std::string& config_file, const std::vector<std::string>& sets,
              const std::string& out, const std::string& resume) {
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
  fmt::print("training {} -> {}\n", format_alpha_dist(run->config().sac.alpha), run->path().string());
  Progress progress(trainer.env_steps());
  std::vector<EvalRow> last;
  trainer.run({[&](const std::vector<EvalRow>& rows) {
                 run->append_metrics(rows);
                 run->save(trainer);
                 last = rows;
                 if (!::isatty(STDERR_FILENO)) print_eval(rows);
               },
               [&](uint64_t steps, uint64_t total) { progress.update(steps, total); }});
  if (::isatty(STDERR_FILENO)) print_eval(last);
  run->write_summary(trainer, last);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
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

  auto* keys_cmd = app.add_subcommand("keys", "List every config key with its type, default and meaning");

  CLI11_PARSE(app, argc, argv);

  std::unique_ptr<tbb::global_control> limit;
  if (threads > 0)
    limit = std::make_unique<tbb::global_control>(tbb::global_control::max_allowed_parallelism, threads);
  try {
    if (*demo_cmd) return run_demo(demo);
    if (*train_cmd) return run_train(config_file, sets, out, resume);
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
