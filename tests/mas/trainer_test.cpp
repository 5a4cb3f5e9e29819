#include "mas/trainer.hpp"

#include "mas/config.hpp"
#include "mas/run_dir.hpp"
#include "tests/support/thread_counts.hpp"

#include <doctest/doctest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <tuple>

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

struct TempDir {
  fs::path path;
  explicit TempDir(const std::string& name) {
    path = fs::temp_directory_path() / (name + "_" + std::to_string(::getpid()));
    fs::remove_all(path);
  }
  ~TempDir() { fs::remove_all(path); }
};

std::string read(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// metrics.csv without the timing columns (wall_s, env_steps_per_s, updates_per_s), which
// are the only ones allowed to differ between two runs of one config.
std::string without_timing(const std::string& csv) {
  std::stringstream in(csv), out;
  std::string line;
  while (std::getline(in, line)) {
    std::stringstream fields(line);
    std::string f;
    int col = 0;
    while (std::getline(fields, f, ',')) {
      if (col != 1 && col != 14 && col != 15) out << f << ',';
      ++col;
    }
    out << '\n';
  }
  return out.str();
}

std::string train_to(const fs::path& dir, const TrainConfig& config) {
  RunDirectory run = RunDirectory::create(dir, config);
  Trainer trainer(run.config());
  trainer.run({[&](const std::vector<EvalRow>& rows) {
                 run.append_metrics(rows);
                 run.save(trainer);
               },
               {}});
  return read(dir / "metrics.csv");
}

}  // namespace

TEST_CASE("the same config and seed give the same metrics on 1 and 2 threads") {
  const TrainConfig config = parse_config(kSmallRun, {});
  TempDir one("mas_trainer_1t"), two("mas_trainer_2t");
  const std::string a = test::with_threads(1, [&] { return train_to(one.path, config); });
  const std::string b = test::with_threads(2, [&] { return train_to(two.path, config); });
  CHECK(std::count(a.begin(), a.end(), '\n') == 1 + 4 * 2);
  CHECK(without_timing(a) == without_timing(b));
  const std::string c = without_timing(a);
  CHECK(c.find("nan") == std::string::npos);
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
  // ToyHop under Unif and under Proj, and Reach: an environment whose state lives in MuJoCo,
  // stopped 40 steps into its 50-step episodes.
  for (auto [env, dist, every] : {std::tuple{"toyhop", "unif(0, 2)", 400}, {"toyhop", "proj(1)", 400},
                                  {"reach", "unif(0, 2)", 360}}) {
    CAPTURE(env);
    CAPTURE(dist);
    const TrainConfig config = parse_config(
        kSmallRun, {std::string("run.env=") + env, std::string("sac.alpha_dist=") + dist,
                    "run.eval_every=" + std::to_string(every), "proj.refresh_every=150", "proj.fit_steps=20"});
    TempDir whole("mas_trainer_whole"), split("mas_trainer_split");
    const std::string reference = train_to(whole.path, config);

    {  // Stop after the second evaluation, as a kill right after its checkpoint would.
      RunDirectory run = RunDirectory::create(split.path, config);
      Trainer trainer(run.config());
      int evals = 0;
      struct Stop {};
      try {
        trainer.run({[&](const std::vector<EvalRow>& rows) {
                       run.append_metrics(rows);
                       run.save(trainer);
                       if (++evals == 2) throw Stop{};
                     },
                     {}});
      } catch (const Stop&) {
      }
      // A row written after the checkpoint, as if the kill came between the two.
      std::ofstream(split.path / "metrics.csv", std::ios::app) << "1,2,3\n";
    }
    RunDirectory run = RunDirectory::open(split.path);
    Trainer trainer(run.config());
    run.restore(trainer);
    CHECK(trainer.env_steps() == 2 * static_cast<uint64_t>(every));
    trainer.run({[&](const std::vector<EvalRow>& rows) {
                   run.append_metrics(rows);
                   run.save(trainer);
                 },
                 {}});
    CHECK(without_timing(read(split.path / "metrics.csv")) == without_timing(reference));
  }
}

TEST_CASE("a corrupted checkpoint is refused and leaves the run as it was") {
  const TrainConfig config = parse_config(kSmallRun, {});
  TempDir dir("mas_trainer_corrupt");
  train_to(dir.path, config);
  const std::string metrics = read(dir.path / "metrics.csv");
  {
    std::fstream f(dir.path / "checkpoint.bin", std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(100);
    f.put('\x7f');
  }
  RunDirectory run = RunDirectory::open(dir.path);
  Trainer trainer(run.config());
  CHECK_THROWS_WITH_AS(run.restore(trainer), doctest::Contains("checksum"), std::runtime_error);
  CHECK(trainer.env_steps() == 0);
  CHECK(read(dir.path / "metrics.csv") == metrics);
}

TEST_CASE("a new run refuses a directory that already holds one") {
  const TrainConfig config = parse_config(kSmallRun, {});
  TempDir dir("mas_trainer_twice");
  RunDirectory::create(dir.path, config);
  CHECK_THROWS_WITH_AS(RunDirectory::create(dir.path, config), doctest::Contains("--resume"),
                       std::invalid_argument);
}
