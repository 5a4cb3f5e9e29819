#include "mas/trainer.hpp"

#include "app/config.hpp"
#include "app/run_dir.hpp"
#include "simd/layout.hpp"
#include "tests/support/files.hpp"
#include "tests/support/stopped_run.hpp"
#include "tests/support/thread_counts.hpp"

#include <doctest/doctest.h>
#include <tbb/global_control.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <memory>
#include <span>
#include <sstream>
#include <stdexcept>
#include <string>
#include <tuple>
#include <vector>

using namespace mas;
namespace fs = std::filesystem;

namespace {

// A ToyHop MAS run small enough for a unit test: 8 agents, 1,600 transitions, 4 evaluations.
const char* kSmallRun = R"toml(
[run]
num_agents = 8
total_steps = 1600
warmup_steps = 400
eval_every = 400
eval_episodes = 8
replay_capacity = 4000
eval_alphas = [0.0, 0.5]
[sac]
algo = "mas"
alpha_dist = "unif(0, 2)"
hidden = [16, 16]
batch = 64
)toml";

// Agent i's episodes last first_length + i steps with a reward of 1 per step; each ended
// episode reports its length and its number (0: the agent's first) as episode metrics, and
// the episodes of even agents are successes (their length a success metric).
class EpisodeCounter final : public env::BatchEnv {
 public:
  EpisodeCounter(std::size_t num_agents, std::size_t first_length, std::size_t horizon)
      : first_length_(first_length), agent_step_(num_agents), agent_episode_(num_agents) {
    spec_ = {"counter", 1, 1, horizon, {-1.0f}, {1.0f}};
    spec_.has_success = true;
    spec_.episode_metrics = {"length", "episode"};
    spec_.success_metrics = {"length"};
  }
  const env::EnvSpec& spec() const override { return spec_; }
  std::size_t num_agents() const override { return agent_step_.size(); }
  void reset(uint64_t, env::StepOutput& out) override {
    std::fill(agent_step_.begin(), agent_step_.end(), 0);
    std::fill(agent_episode_.begin(), agent_episode_.end(), 0);
    for (simd::MatView v : {out.obs, out.final_obs, out.reward, out.terminated, out.truncated,
                            out.success, out.episode_return, out.episode_length, out.metrics})
      std::fill(v.data, v.data + v.rows * v.ld, 0.0f);
  }
  void step(simd::ConstMatView, env::StepOutput& out) override {
    for (std::size_t i = 0; i < num_agents(); ++i) {
      const auto steps = static_cast<float>(++agent_step_[i]);
      const bool done = agent_step_[i] >= first_length_ + i;
      out.reward(0, i) = 1.0f;
      out.episode_return(0, i) = steps;
      out.episode_length(0, i) = steps;
      out.final_obs(0, i) = steps;
      out.truncated(0, i) = done ? 1.0f : 0.0f;
      out.success(0, i) = done && i % 2 == 0 ? 1.0f : 0.0f;
      if (done) {
        out.metrics(0, i) = steps;
        out.metrics(1, i) = static_cast<float>(agent_episode_[i]++);
        agent_step_[i] = 0;
      }
      out.obs(0, i) = static_cast<float>(agent_step_[i]);
    }
  }
  void reset_agents(std::span<const uint8_t>, env::StepOutput&) override {
    throw std::logic_error("EpisodeCounter: the trainer never resets single agents");
  }
  uint64_t fault_count() const override { return 0; }
  std::vector<env::StateArray> state() override {
    return {{"step", std::span<uint64_t>(agent_step_)},
            {"episode", std::span<uint64_t>(agent_episode_)}};
  }

 private:
  env::EnvSpec spec_;
  std::size_t first_length_;
  std::vector<uint64_t> agent_step_, agent_episode_;  // (num_agents)
};

// kSmallRun with 4 training agents and 8 evaluation agents, for EpisodeCounter.
TrainConfig counter_config() {
  return parse_config(kSmallRun, {"run.num_agents=4", "run.eval_episodes=8", "run.total_steps=400",
                                  "run.warmup_steps=100", "run.eval_every=200", "sac.batch=32"});
}

Trainer counter_trainer(std::size_t first_length, std::size_t horizon) {
  const TrainConfig config = counter_config();
  return Trainer(config, std::make_unique<EpisodeCounter>(config.num_agents, first_length, horizon),
                 std::make_unique<EpisodeCounter>(config.eval_episodes, first_length, horizon));
}

std::string train_to(const fs::path& dir, const TrainConfig& config) {
  RunDirectory run = RunDirectory::create(dir, config);
  Trainer trainer(run.config());
  trainer.run({[&](const std::vector<EvalRow>& rows) {
                 run.append_metrics(rows);
                 run.save(trainer);
               },
               {}});
  return test::read_text(dir / "metrics.csv");
}

}  // namespace

TEST_CASE("the same config and seed give the same metrics on 1 and 2 threads") {
  // 16 x 16 networks update in the learner's one-thread arena; 128 x 128 ones at batch 256
  // split the twin critics' passes across threads (nn::worth_parallel).
  for (const std::vector<std::string>& sets :
       {std::vector<std::string>{},
        std::vector<std::string>{"sac.hidden=[128, 128]", "sac.batch=256", "run.total_steps=600",
                                 "run.eval_every=200"}}) {
    const TrainConfig config = parse_config(kSmallRun, sets);
    CAPTURE(config.sac.hidden[0]);
    test::TempDir one("mas_trainer_1t"), two("mas_trainer_2t");
    const std::string a = test::with_threads(1, [&] { return train_to(one.path, config); });
    const std::string b = test::with_threads(2, [&] { return train_to(two.path, config); });
    CHECK(std::count(a.begin(), a.end(), '\n') == 1 + (sets.empty() ? 4 : 3) * 2);
    CHECK(test::without_timing(a) == test::without_timing(b));
    const std::string c = test::without_timing(a);
    CHECK(c.find("nan") == std::string::npos);
  }
}

TEST_CASE("bf16 training gives the same metrics on 1 and 2 threads, and not fp32's") {
  // 128 x 128 networks at batch 256: the twin critics' passes split across threads (nn::Mlp's
  // threshold is 8M multiply-adds a pass) and run on AMX tiles where the CPU has them.
  const std::vector<std::string> big = {"sac.hidden=[128, 128]", "sac.batch=256",
                                        "run.total_steps=600", "run.eval_every=200"};
  auto with = [&](const char* precision) {
    std::vector<std::string> sets = big;
    sets.push_back(std::string("sac.precision=\"") + precision + "\"");
    return parse_config(kSmallRun, sets);
  };
  test::TempDir one("mas_trainer_bf16_1t"), two("mas_trainer_bf16_2t"), fp32("mas_trainer_fp32");
  const std::string a = test::with_threads(1, [&] { return train_to(one.path, with("bf16")); });
  const std::string b = test::with_threads(2, [&] { return train_to(two.path, with("bf16")); });
  const std::string c = test::with_threads(2, [&] { return train_to(fp32.path, with("fp32")); });
  CHECK(test::without_timing(a) == test::without_timing(b));
  if (nn::bf16_available())
    CHECK(test::without_timing(a) != test::without_timing(c));
  else
    CHECK(test::without_timing(a) == test::without_timing(c));
}

TEST_CASE("updates that take a core loan mid-run give the metrics the run's own thread gives") {
  // 128 x 128 networks at batch 256, so that the learner's ThreadChoice exists and times the
  // loan's two threads against one; the caller's arena has one thread, as a sweep job's does.
  // The loan does not depend on precision: under AddressSanitizer (27 s a precision) bf16 only.
  const std::vector<const char*> precisions = simd::kAddressSanitizer
                                                  ? std::vector<const char*>{"bf16"}
                                                  : std::vector<const char*>{"fp32", "bf16"};
  for (const char* precision : precisions) {
    CAPTURE(precision);
    const TrainConfig config = parse_config(
        kSmallRun, {"sac.hidden=[128, 128]", "sac.batch=256", "run.total_steps=600",
                    "run.eval_every=200", std::string("sac.precision=\"") + precision + "\""});
    struct Trained {
      std::string metrics;
      std::pair<uint64_t, uint64_t> one_thread_updates;
    };
    auto train = [&](const fs::path& dir, CoreLoan* loan) {
      RunDirectory run = RunDirectory::create(dir, config);
      Trainer trainer(run.config());
      trainer.lend_cores(loan);
      trainer.run({[&](const std::vector<EvalRow>& rows) {
                     run.append_metrics(rows);
                     run.save(trainer);
                   },
                   [&](uint64_t steps, uint64_t) {
                     if (loan != nullptr && steps >= 480) loan->open();
                   }});
      return Trained{test::read_text(dir / "metrics.csv"), trainer.learner().one_thread_updates()};
    };
    test::TempDir own("mas_trainer_own"), lent("mas_trainer_lent");
    CoreLoan loan(2);
    const Trained a = test::with_threads(1, [&] { return train(own.path, nullptr); });
    const Trained b = test::with_threads(1, [&] { return train(lent.path, &loan); });
    CHECK(loan.is_open());
    CHECK(test::without_timing(a.metrics) == test::without_timing(b.metrics));
    // Without the loan every update ran on one thread; with it, at least the probe's first
    // ThreadChoice::kProbe updates ran on both (the updates after step 480 are more than that),
    // unless the process is held to one thread (the suites' 1-thread pass, a 1-CPU runner).
    CHECK(a.one_thread_updates.second > 0);
    CHECK(a.one_thread_updates.first == a.one_thread_updates.second);
    CHECK(b.one_thread_updates.second == a.one_thread_updates.second);
    if (tbb::global_control::active_value(tbb::global_control::max_allowed_parallelism) >= 2)
      CHECK(b.one_thread_updates.first + ThreadChoice::kProbe <= b.one_thread_updates.second);
    else
      CHECK(b.one_thread_updates.first == b.one_thread_updates.second);
  }
}

TEST_CASE("each evaluation row says where the training time since the last one went") {
  Trainer trainer(counter_config());
  std::vector<EvalRow> rows;
  double wall_before = 0;
  trainer.run({[&](const std::vector<EvalRow>& r) {
                 const StageSeconds& s = r.front().stages;
                 for (double stage : {s.act, s.env, s.replay, s.update})
                   CHECK(stage >= 0.0);
                 // Within the interval's training time (evaluation and row-writing apart).
                 CHECK(s.act + s.env + s.replay + s.update <=
                       r.front().wall_s - wall_before + 1e-6);
                 wall_before = r.front().wall_s;
                 rows.push_back(r.front());
               },
               {}});
  REQUIRE(rows.size() == 2);           // at 200 and 400 transitions
  CHECK(rows[0].stages.update > 0.0);  // updates began after the warm-up's 100
  CHECK(rows[1].stages.replay > 0.0);  // every update samples a minibatch
  CHECK(rows[1].stages.env > 0.0);
  CHECK(rows[1].stages.act > 0.0);
}

TEST_CASE("SACV0 and SACV1 evaluate once, at the alpha they act with, whatever is asked") {
  for (const char* algo : {"sacv0", "sacv1"}) {
    CAPTURE(algo);
    Trainer trainer(parse_config(kSmallRun, {std::string("sac.algo=\"") + algo + "\"",
                                             "sac.alpha=0.3", "run.total_steps=400"}));
    trainer.run({});
    const std::vector<EvalRow> rows = trainer.evaluate({0.0f, 0.5f, 1.0f});
    REQUIRE(rows.size() == 1);
    CHECK(rows[0].alpha_eval == trainer.learner().current_alpha());
    if (std::string(algo) == "sacv0") CHECK(rows[0].alpha_eval == 0.3f);
  }
  Trainer mas(parse_config(kSmallRun, {"run.total_steps=400"}));
  mas.run({});
  const std::vector<EvalRow> rows = mas.evaluate({0.0f, 0.5f, 1.0f});
  REQUIRE(rows.size() == 3);
  CHECK(rows[1].alpha_eval == 0.5f);
}

TEST_CASE("Proj reshapes its distribution from the agents' episode returns") {
  const TrainConfig config =
      parse_config(kSmallRun, {"sac.alpha_dist=proj(1)", "sac.proj_grid=20",
                               "proj.refresh_every=200", "proj.fit_steps=50"});
  Trainer trainer(config);
  const std::vector<double> before = trainer.learner().alpha_distribution().probabilities();
  for (double p : before)
    CHECK(p == doctest::Approx(1.0 / 21));
  trainer.run({});
  const std::vector<double> after = trainer.learner().alpha_distribution().probabilities();
  CHECK(after != before);
  double total = 0;
  for (double p : after) {
    CHECK(p > 0.0);
    total += p;
  }
  CHECK(total == doctest::Approx(1.0));
}

TEST_CASE("a resumed run continues bitwise as if it had never stopped") {
  // ToyHop under Unif and under Proj, Reach (an environment whose state lives in MuJoCo,
  // stopped 40 steps into its 50-step episodes) and the car (mid-route, its next routes drawn
  // from the counter RNG).
  for (auto [env, dist, every] : {std::tuple{"toyhop", "unif(0, 2)", 400},
                                  {"toyhop", "proj(1)", 400},
                                  {"reach", "unif(0, 2)", 360},
                                  {"car", "unif(0, 2)", 400}}) {
    CAPTURE(env);
    CAPTURE(dist);
    std::vector<std::string> sets = {std::string("run.env=") + env,
                                     std::string("sac.alpha_dist=") + dist,
                                     "run.eval_every=" + std::to_string(every)};
    if (std::string(env) == "car") sets.push_back("run.eval_episodes=25");  // its 25 test routes
    if (std::string(dist).starts_with("proj"))
      sets.insert(sets.end(), {"proj.refresh_every=150", "proj.fit_steps=20"});
    const TrainConfig config = parse_config(kSmallRun, sets);
    test::TempDir whole("mas_trainer_whole"), split("mas_trainer_split");
    const std::string reference = train_to(whole.path, config);

    test::stop_after_evaluations(split.path, config, 2);
    // A row written after the checkpoint, as if the kill came between the two.
    std::ofstream(split.path / "metrics.csv", std::ios::app) << "1,2,3\n";
    RunDirectory run = RunDirectory::open(split.path, Access::kOwner);
    Trainer trainer(run.config());
    run.restore(trainer);
    CHECK(trainer.env_steps() == 2 * static_cast<uint64_t>(every));
    trainer.run({[&](const std::vector<EvalRow>& rows) {
                   run.append_metrics(rows);
                   run.save(trainer);
                 },
                 {}});
    CHECK(test::without_timing(test::read_text(split.path / "metrics.csv")) ==
          test::without_timing(reference));
  }
}

TEST_CASE("a loaded trainer state that no run can reach is refused before it is used") {
  // As a file with a valid checksum but hostile contents would leave it.
  Trainer trainer(parse_config(kSmallRun, {}));
  for (int t = 0; t < 60; ++t)
    trainer.step();
  auto record = [&](const std::string& name) {
    for (nn::Record& r : trainer.checkpoint_records())
      if (r.name == name) return r.data;
    FAIL("no record " << name);
    return decltype(nn::Record::data){};
  };
  CHECK_NOTHROW(trainer.checkpoint_loaded());
  double& credit = std::get<std::span<double>>(record("trainer.sums"))[7];  // kCredit
  const double kept = credit;
  credit = 1e300;  // would run 1e300 updates in the next step
  CHECK_THROWS_WITH_AS(trainer.checkpoint_loaded(), doctest::Contains("update credit"),
                       std::runtime_error);
  credit = kept;
  uint64_t& steps = std::get<std::span<uint64_t>>(record("trainer.counters"))[0];
  steps += 3;
  CHECK_THROWS_WITH_AS(trainer.checkpoint_loaded(), doctest::Contains("transitions do not make"),
                       std::runtime_error);
  steps -= 3;
  std::get<std::span<uint64_t>>(record("replay.counters"))[1] = 1u << 30;
  CHECK_THROWS_WITH_AS(trainer.checkpoint_loaded(), doctest::Contains("replay buffer"),
                       std::runtime_error);
}

TEST_CASE("a corrupted checkpoint is refused and leaves the run as it was") {
  const TrainConfig config = parse_config(kSmallRun, {});
  test::TempDir dir("mas_trainer_corrupt");
  train_to(dir.path, config);
  const std::string metrics = test::read_text(dir.path / "metrics.csv");
  {
    std::fstream f(dir.path / "checkpoint.bin", std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(100);
    f.put('\x7f');
  }
  RunDirectory run = RunDirectory::open(dir.path, Access::kOwner);
  Trainer trainer(run.config());
  CHECK_THROWS_WITH_AS(run.restore(trainer), doctest::Contains("checksum"), std::runtime_error);
  CHECK(trainer.env_steps() == 0);
  CHECK(test::read_text(dir.path / "metrics.csv") == metrics);
}

TEST_CASE("a new run refuses a directory that already holds one") {
  const TrainConfig config = parse_config(kSmallRun, {});
  test::TempDir dir("mas_trainer_twice");
  RunDirectory::create(dir.path, config);
  CHECK_THROWS_WITH_AS(RunDirectory::create(dir.path, config), doctest::Contains("--resume"),
                       std::invalid_argument);
}

TEST_CASE(
    "both policies average each episode metric over the first finished episode of each "
    "agent, and the success metrics over the successful ones") {
  // Horizon 6: agents 0..5 end their first episodes after 1..6 steps (agent 0 ends six), and
  // agents 6 and 7 end none; agents 0, 2 and 4 succeed.
  Trainer trainer = counter_trainer(1, 6);
  const std::vector<EvalRow> rows = trainer.evaluate();
  REQUIRE(rows.size() == 2);
  for (const EvalRow& row : rows)
    for (const EvalPass* pass : {&row.deterministic, &row.stochastic}) {
      CHECK(pass->finished_episodes == 6);
      CHECK(pass->successful_episodes == 3);
      CHECK(pass->success_rate == doctest::Approx(3.0 / 8));
      REQUIRE(pass->env_metrics.size() == 2);
      CHECK(pass->env_metrics[0] == doctest::Approx(3.5));  // mean length (1 + ... + 6) / 6
      CHECK(pass->env_metrics[1] == 0.0);                   // every agent's first episode
      REQUIRE(pass->success_metrics.size() == 1);
      CHECK(pass->success_metrics[0] == doctest::Approx(3.0));  // (1 + 3 + 5) / 3
      CHECK(pass->mean_return == doctest::Approx(21.0 / 8));
    }
}

TEST_CASE("an episode metric over no finished episode is NaN and an empty metrics.csv cell") {
  Trainer trainer = counter_trainer(7, 6);
  const std::vector<EvalRow> rows = trainer.evaluate();
  REQUIRE(rows.size() == 2);
  CHECK(rows[0].deterministic.finished_episodes == 0);
  REQUIRE(rows[0].deterministic.env_metrics.size() == 2);
  CHECK(std::isnan(rows[0].deterministic.env_metrics[0]));
  CHECK(std::isnan(rows[0].deterministic.env_metrics[1]));
  CHECK(std::isnan(rows[0].stochastic.success_metrics.at(0)));
  CHECK(rows[0].stochastic.success_rate == 0.0);

  test::TempDir dir("mas_trainer_nan_metric");
  RunDirectory::create(dir.path, trainer.config());
  std::ofstream(dir.path / "metrics.csv", std::ios::trunc)
      << RunDirectory::csv_header({"length", "episode"}, {"length"});
  RunDirectory run = RunDirectory::open(dir.path, Access::kOwner);
  run.append_metrics(rows);
  std::stringstream csv(test::read_text(dir.path / "metrics.csv"));
  std::string header, line;
  std::getline(csv, header);
  std::getline(csv, line);
  CHECK(
      header.ends_with(",success_rate,stochastic_success_rate,length,episode,length_successful,"
                       "stochastic_length,stochastic_episode,stochastic_length_successful"));
  CHECK(line.ends_with(",0,0,0,,,,,,"));  // faults, both success rates, then six empty cells
}

TEST_CASE("metrics.csv's header is the fixed columns, then one per episode metric") {
  const std::string fixed =
      "env_steps,wall_s,alpha_eval,regular_return,stochastic_return,entropic_value,"
      "critic_loss,actor_loss,alpha_loss,train_alpha,minibatch_alpha,entropy,q,updates,"
      "env_steps_per_s,updates_per_s,act_s,env_s,replay_s,update_s,faults,success_rate,"
      "stochastic_success_rate";
  CHECK(RunDirectory::csv_header({}) == fixed + "\n");
  CHECK(RunDirectory::csv_header({"avg_speed", "collisions"}) ==
        fixed + ",avg_speed,collisions,stochastic_avg_speed,stochastic_collisions\n");
  CHECK(RunDirectory::csv_header({"avg_speed", "collisions"}, {"avg_speed"}) ==
        fixed +
            ",avg_speed,collisions,avg_speed_successful,stochastic_avg_speed,"
            "stochastic_collisions,stochastic_avg_speed_successful\n");
  CHECK_THROWS_WITH_AS(RunDirectory::csv_header({"speed", "stochastic_speed"}),
                       doctest::Contains("'stochastic_speed'"), std::invalid_argument);
  CHECK_THROWS_WITH_AS(RunDirectory::csv_header({"speed"}, {"speed", "length"}),
                       doctest::Contains("success metric 'length'"), std::invalid_argument);
  CHECK_THROWS_WITH_AS(RunDirectory::csv_header({"q"}), doctest::Contains("'q'"),
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(RunDirectory::csv_header({"a,b"}), doctest::Contains("'a,b'"),
                       std::invalid_argument);
  // A ToyHop run's header is exactly what it was before environments had metrics.
  test::TempDir dir("mas_trainer_header");
  RunDirectory::create(dir.path, parse_config(kSmallRun, {}));
  CHECK(test::read_text(dir.path / "metrics.csv") == fixed + "\n");
}

TEST_CASE("episode metrics reach metrics.csv and summary.json by name, and survive a resume") {
  test::TempDir whole("mas_trainer_metrics_whole"), split("mas_trainer_metrics_split");
  auto open_with_metrics = [](const fs::path& dir) {
    RunDirectory::create(dir, counter_config());
    std::ofstream(dir / "metrics.csv", std::ios::trunc)
        << RunDirectory::csv_header({"length", "episode"}, {"length"});
    return RunDirectory::open(dir, Access::kOwner);
  };
  std::vector<EvalRow> last;
  {
    RunDirectory run = open_with_metrics(whole.path);
    Trainer trainer = counter_trainer(1, 6);
    trainer.run({[&](const std::vector<EvalRow>& rows) {
                   run.append_metrics(rows);
                   run.save(trainer);
                   last = rows;
                 },
                 {}});
    run.write_summary(trainer, last);
  }
  const std::string reference = test::read_text(whole.path / "metrics.csv");
  CHECK(std::count(reference.begin(), reference.end(), '\n') == 1 + 2 * 2);
  // Both success rates, then length, episode and the successful episodes' length, for each
  // policy.
  CHECK(reference.find(",0.375,0.375,3.5,0,3,3.5,0,3\n") != std::string::npos);
  const std::string summary = test::read_text(whole.path / "summary.json");
  CHECK(summary.find("\"length\": 3.5") != std::string::npos);
  CHECK(summary.find("\"episode\": 0.0") != std::string::npos);
  CHECK(summary.find("\"length_successful\": 3.0") != std::string::npos);
  CHECK(summary.find("\"stochastic_env_metrics\"") != std::string::npos);

  {  // Stop after the first evaluation and its checkpoint.
    RunDirectory run = open_with_metrics(split.path);
    Trainer trainer = counter_trainer(1, 6);
    struct Stop {};
    try {
      trainer.run({[&](const std::vector<EvalRow>& rows) {
                     run.append_metrics(rows);
                     run.save(trainer);
                     throw Stop{};
                   },
                   {}});
    } catch (const Stop&) {
    }
    std::ofstream(split.path / "metrics.csv", std::ios::app) << "1,2,3\n";
  }
  {
    RunDirectory run = RunDirectory::open(split.path, Access::kOwner);
    Trainer trainer = counter_trainer(1, 6);
    run.restore(trainer);
    CHECK(trainer.env_steps() == 200);
    trainer.run({[&](const std::vector<EvalRow>& rows) {
                   run.append_metrics(rows);
                   run.save(trainer);
                 },
                 {}});
    CHECK(test::without_timing(test::read_text(split.path / "metrics.csv")) ==
          test::without_timing(reference));
  }

  // A run whose metrics.csv has other metric columns than the environment reports is refused
  // before anything changes.
  const std::string metrics = test::read_text(split.path / "metrics.csv");
  RunDirectory other = RunDirectory::open(split.path, Access::kOwner);
  Trainer toyhop(counter_config());
  CHECK_THROWS_WITH_AS(other.restore(toyhop), doctest::Contains("length, episode"),
                       std::invalid_argument);
  CHECK(toyhop.env_steps() == 0);
  CHECK(test::read_text(split.path / "metrics.csv") == metrics);
}

TEST_CASE("a run's policy, loaded alone, acts and evaluates bitwise as its trainer does") {
  // MAS (alpha-conditioned) and SACV1 (its learned alpha); the car for an environment with
  // episode metrics.
  for (auto [env, algo] : {std::pair{"toyhop", "mas"}, {"toyhop", "sacv1"}, {"car", "mas"}}) {
    CAPTURE(env);
    CAPTURE(algo);
    std::vector<std::string> sets = {std::string("run.env=") + env,
                                     std::string("sac.algo=") + algo};
    if (std::string(env) == "car") sets.push_back("run.eval_episodes=25");  // its 25 test routes
    if (std::string(algo) == "sacv1") sets.push_back("sac.alpha=0.5");
    const TrainConfig config = parse_config(kSmallRun, sets);
    test::TempDir dir("mas_trainer_policy");
    train_to(dir.path, config);
    const RunDirectory run = RunDirectory::open(dir.path, Access::kReader);
    Trainer trainer(run.config());
    run.load(trainer);
    TrainerProgress progress;
    const std::unique_ptr<Policy> policy = run.load_policy(run.config().eval_episodes, &progress);
    CHECK(progress.env_steps() == trainer.env_steps());
    CHECK(progress.evaluations() == 4);
    CHECK(policy->own_alpha() == trainer.learner().policy().own_alpha());
    const nn::Mlp& trained = trainer.learner().policy().actor();
    CHECK(std::equal(trained.params().begin(), trained.params().end(),
                     policy->actor().params().begin()));
    // Acting: both choices, at several alphas, the same noise site.
    const std::size_t n = run.config().eval_episodes;
    simd::Arena arena;
    simd::MatView obs = arena.alloc<float>(policy->config().obs_dim, n),
                  alpha = arena.alloc<float>(1, n),
                  ours = arena.alloc<float>(policy->config().act_dim, n),
                  theirs = arena.alloc<float>(policy->config().act_dim, n);
    for (std::size_t i = 0; i < n; ++i) {
      alpha(0, i) = 0.25f * static_cast<float>(i);
      for (std::size_t r = 0; r < obs.rows; ++r)
        obs(r, i) = std::sin(static_cast<float>(3 * i + r));
    }
    for (ActionChoice choice : {ActionChoice::kDeterministic, ActionChoice::kSample}) {
      policy->act(obs, alpha.data, n, choice, simd::Rng{7}, 3, ours);
      trainer.learner().policy().act(obs, alpha.data, n, choice, simd::Rng{7}, 3, theirs);
      CHECK(std::equal(ours.data, ours.data + ours.rows * ours.ld, theirs.data));
    }
    // Evaluating: what `mas eval` computes is the trainer's next evaluation.
    Evaluator evaluator(
        env::make_env(config.env, n, run.config().env_params.at(config.env), env::EnvRole::kEval),
        config.seed, config.sac.gamma);
    const std::vector<float> alphas = eval_alphas_for(policy->conditioned_on_alpha(), {},
                                                      config.eval_alphas, policy->own_alpha());
    const std::vector<AlphaEvaluation> alone =
        evaluator.evaluate(*policy, alphas, progress.evaluations());
    const std::vector<EvalRow> rows = trainer.evaluate();
    REQUIRE(alone.size() == rows.size());
    for (std::size_t k = 0; k < rows.size(); ++k) {
      CHECK(alone[k].alpha == rows[k].alpha_eval);
      CHECK(alone[k].deterministic.mean_return == rows[k].deterministic.mean_return);
      CHECK(alone[k].stochastic.mean_return == rows[k].stochastic.mean_return);
      CHECK(alone[k].entropic_value == rows[k].entropic_value);
      CHECK(pass_metric_values(alone[k].deterministic).size() ==
            pass_metric_values(rows[k].deterministic).size());
    }
  }
}

TEST_CASE("a policy is refused from another configuration's checkpoint, naming the file") {
  test::TempDir a("mas_trainer_policy_a"), b("mas_trainer_policy_b");
  train_to(a.path, parse_config(kSmallRun, {"run.total_steps=400"}));
  const TrainConfig wider = parse_config(kSmallRun, {"run.total_steps=400", "sac.hidden=[16, 17]"});
  RunDirectory::create(b.path, wider);
  fs::copy_file(a.path / "checkpoint.bin", b.path / "checkpoint.bin");
  const RunDirectory run = RunDirectory::open(b.path, Access::kReader);
  const std::string file = (b.path / "checkpoint.bin").string();
  CHECK_THROWS_WITH_AS(run.load_policy(8), doctest::Contains(file.c_str()), std::runtime_error);
}

TEST_CASE("a run whose networks or replay buffer cannot fit in memory is refused by name") {
  // Three 65536-wide layers: about 0.5 TB of parameters, gradients and Adam state, more than
  // any machine this runs on; zeroing them would get the process killed instead.
  const TrainConfig config = parse_config(kSmallRun, {"sac.hidden=[65536, 65536, 65536]"});
  CHECK_THROWS_WITH_AS(Trainer{config},
                       doctest::Contains("the networks (sac.hidden = [65536, 65536, 65536]: "),
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(Trainer{config}, doctest::Contains("GiB of memory"), std::invalid_argument);
  CHECK(SacLearner::network_bytes(parse_config(kSmallRun, {}).sac) < 1e6);
  // The estimate is what a buffer holds: 2 obs + 2 actions + reward + terminated floats a
  // transition, in records of one 64-byte line (two for 9 obs and 3 actions).
  CHECK(ReplayBuffer::bytes_for(2, 2, 1000) == double(ReplayBuffer(2, 2, 1000).bytes()));
  CHECK(ReplayBuffer::bytes_for(2, 2, 1000) == 64.0 * 1000);
  CHECK(ReplayBuffer::bytes_for(9, 3, 1000) == double(ReplayBuffer(9, 3, 1000).bytes()));
  CHECK(ReplayBuffer::bytes_for(9, 3, 1000) == 128.0 * 1000);
}

TEST_CASE("the car's evaluation takes episodes in multiples of its test routes") {
  for (const char* bad : {"run.eval_episodes=8", "run.eval_episodes=26"}) {
    CAPTURE(bad);
    const TrainConfig config = parse_config(kSmallRun, {"run.env=car", bad});
    CHECK_THROWS_WITH_AS(Trainer{config},
                         doctest::Contains("car's evaluation starts its episodes on its 25 routes "
                                           "in turn, so it evaluates each route equally often "
                                           "only for a multiple of 25"),
                         std::invalid_argument);
  }
  CHECK_NOTHROW(Trainer{parse_config(kSmallRun, {"run.env=car", "run.eval_episodes=50"})});
  // ToyHop's episodes all start alike: any number.
  CHECK_NOTHROW(Trainer{parse_config(kSmallRun, {"run.eval_episodes=7"})});
}
