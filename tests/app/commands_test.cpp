// The run lifecycle behind the `mas` command: what train, sweep, eval and plot promise about
// the files of a run when they are run twice, at once, on the wrong input or stopped.

#include "app/commands.hpp"
#include "app/programs.hpp"

#include "app/config.hpp"
#include "app/demo.hpp"
#include "app/drive.hpp"
#include "app/run_dir.hpp"
#include "app/stop_signal.hpp"
#include "app/sweep.hpp"
#include "app/sweep_team.hpp"
#include "batch_env/mujoco_batch.hpp"
#include "batch_env/registry.hpp"
#include "io/files.hpp"
#include "maps/road_map.hpp"
#include "tests/support/files.hpp"
#include "tests/support/stopped_run.hpp"

#include <doctest/doctest.h>
#include <fmt/core.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <csignal>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <string>
#include <vector>

using namespace mas;
namespace fs = std::filesystem;

namespace {

// A ToyHop MAS run of 8 agents, 800 transitions and 2 evaluations: about 0.1 s.
const char* kTinyRun = R"toml(
[run]
env = "toyhop"
num_agents = 8
total_steps = 800
warmup_steps = 200
eval_every = 400
eval_episodes = 8
replay_capacity = 2000
eval_alphas = [0.0, 0.5]
[sac]
algo = "mas"
alpha_dist = "unif(0, 2)"
hidden = [16, 16]
batch = 32
)toml";

// A folder with the tiny run's config as tiny.toml (a sweep's variant folder too).
struct Workspace {
  test::TempDir dir;
  fs::path config;
  explicit Workspace(const std::string& name)
      : dir(name), config(dir.path / "configs" / "tiny.toml") {
    fs::create_directories(config.parent_path());
    io::write_file_atomic(config, kTinyRun);
  }
  // A sweep of configs/ (tiny.toml and whatever else a test writes there) into out.
  SweepArgs sweep_into(const fs::path& out, int seeds, std::vector<std::string> sets = {}) const {
    SweepArgs s;
    s.config_dir = config.parent_path();
    s.seeds = seeds;
    s.sets = std::move(sets);
    s.out = out;
    return s;
  }
  TrainArgs new_run(const fs::path& out, std::vector<std::string> sets = {}) const {
    TrainArgs a;
    a.config_file = config;
    a.sets = std::move(sets);
    a.out = out;
    return a;
  }
};

TrainArgs resume(const fs::path& dir) {
  TrainArgs a;
  a.resume = dir;
  return a;
}

// Every file of a folder (but .lock) with its bytes.
std::vector<std::pair<std::string, std::string>> snapshot(const fs::path& dir) {
  std::vector<std::pair<std::string, std::string>> files;
  for (const auto& e : fs::recursive_directory_iterator(dir))
    if (e.is_regular_file() && e.path().filename() != ".lock")
      files.emplace_back(fs::relative(e.path(), dir).string(), test::read_text(e.path()));
  std::sort(files.begin(), files.end());
  return files;
}

}  // namespace

TEST_CASE("a finished run resumed again is left exactly as it was") {
  Workspace ws("mas_cmd_finished");
  const fs::path run = ws.dir.path / "run";
  REQUIRE(train(ws.new_run(run), Verbosity::kQuiet) == 0);
  const auto before = snapshot(run);
  CHECK(test::read_text(run / "summary.json").find("\"regular_return\"") != std::string::npos);
  CHECK(train(resume(run), Verbosity::kQuiet) == 0);
  CHECK(snapshot(run) == before);
}

TEST_CASE("a finished run whose summary.json was lost is complete: resume and sweep rebuild it") {
  Workspace ws("mas_cmd_lost_summary");
  const fs::path sweep = ws.dir.path / "sweep", run = sweep / "tiny" / "seed1";
  REQUIRE(mas::sweep(ws.sweep_into(sweep, 1)) == 0);
  const auto finished = snapshot(run);
  const std::string summary = test::read_text(run / "summary.json");
  // The summary is the final evaluation made again from the checkpoint: equal but for the
  // training time, which the checkpoint holds as of the last evaluation's end.
  auto without_wall = [](std::string text) {
    const std::size_t at = text.find("\"wall_s\"");
    REQUIRE(at != std::string::npos);
    return text.erase(at, text.find('\n', at) - at);
  };
  fs::remove(run / "summary.json");
  CHECK(train_run(resume(run), Verbosity::kQuiet) == TrainEnd::kAlreadyComplete);
  CHECK(without_wall(test::read_text(run / "summary.json")) == without_wall(summary));
  fs::remove(run / "summary.json");
  // The sweep reports the run it completed (once, as complete, not as trained).
  int status = -1;
  const std::string log = test::stdout_of(ws.dir.path / "sweep.log",
                                          [&] { status = mas::sweep(ws.sweep_into(sweep, 1)); });
  INFO(log);
  CHECK(status == 0);
  CHECK(log.find("tiny seed 1 already complete; 1/1 runs finished") != std::string::npos);
  CHECK(log.find("sweep: all 1 runs complete (0 trained now)") != std::string::npos);
  CHECK(without_wall(test::read_text(run / "summary.json")) == without_wall(summary));
  for (const auto& [name, text] : snapshot(run))
    if (name != "summary.json")
      CHECK(std::find(finished.begin(), finished.end(), std::pair{name, text}) != finished.end());
}

TEST_CASE("a metrics.csv changed after its checkpoint is refused on resume, and left as it is") {
  Workspace ws("mas_cmd_changed_metrics");
  const fs::path run = ws.dir.path / "run";
  test::stop_after_evaluations(run, load_config(ws.config, {}), 1);
  // A line inserted above the rows the checkpoint saw: cutting the file at the checkpoint's
  // byte count would leave half a row.
  std::string text = test::read_text(run / "metrics.csv");
  text.insert(text.find('\n') + 1, "0,0,0\n");
  io::write_file_atomic(run / "metrics.csv", text);
  const auto edited = snapshot(run);
  CHECK_THROWS_WITH_AS(train(resume(run), Verbosity::kQuiet),
                       doctest::Contains("was changed after its checkpoint was written"),
                       std::runtime_error);
  CHECK(snapshot(run) == edited);
  // Rows after the checkpoint's bytes (a kill between the two writes) are the usual case:
  // cut, and training goes on.
  text.erase(text.find('\n') + 1, 6);
  io::write_file_atomic(run / "metrics.csv", text + "1,2,3\n");
  CHECK(train(resume(run), Verbosity::kQuiet) == 0);
  CHECK(test::read_text(run / "metrics.csv").find("1,2,3") == std::string::npos);
}

TEST_CASE("a resume refuses a map or model changed since the checkpoint, unless told to go on") {
  Workspace ws("mas_cmd_changed_data");
  // The car on copies of the shipped maps, so that one can be changed.
  for (const char* map : {"town01.json", "town02.json"})
    fs::copy_file(maps::map_dir() / map, ws.dir.path / map);
  const fs::path run = ws.dir.path / "run", town02 = ws.dir.path / "town02.json";
  test::stop_after_evaluations(
      run,
      load_config(ws.config, {"run.env=car", "run.eval_episodes=25",
                              "car.map=\"" + (ws.dir.path / "town01.json").string() + "\"",
                              "car.eval_map=\"" + town02.string() + "\""}),
      1);
  io::append_file(town02, "\n");  // the same roads, another file
  const auto stopped = snapshot(run);
  const std::string changed = town02.string() + " changed since the checkpoint";
  CHECK_THROWS_WITH_AS(train(resume(run), Verbosity::kQuiet), doctest::Contains(changed.c_str()),
                       std::runtime_error);
  CHECK(snapshot(run) == stopped);
  TrainArgs accepting = resume(run);
  accepting.data_change = DataChange::kAccept;
  CHECK(train(accepting, Verbosity::kQuiet) == 0);
  CHECK(test::read_text(run / RunDirectory::kDataChangesFile).find(changed) != std::string::npos);
  // The environments say what they were built from: a map, an MJCF model, nothing.
  CHECK(env::make_env("car", 1)->data_files() ==
        std::vector<fs::path>{fs::absolute(maps::map_dir() / "town01.json")});
  CHECK(env::make_env("reach", 1)->data_files() ==
        std::vector<fs::path>{fs::absolute(env::model_dir() / "reach.xml")});
  CHECK(env::make_env("toyhop", 1)->data_files().empty());
}

namespace {

// Gives metrics.csv a header of another version, of the same length (the checkpoint records
// the file's length): one fixed column renamed.
void age_header(const fs::path& run) {
  std::string text = test::read_text(run / "metrics.csv");
  const std::size_t at = text.find(",stochastic_success_rate");
  REQUIRE(at != std::string::npos);
  text.replace(at, 24, ",stochastic_success_rat_");
  io::write_file_atomic(run / "metrics.csv", text);
}

}  // namespace

TEST_CASE("a finished run of an older version is complete; an unfinished one is refused as it is") {
  Workspace ws("mas_cmd_older");
  const fs::path sweep = ws.dir.path / "sweep", run = sweep / "tiny" / "seed1";
  REQUIRE(mas::sweep(ws.sweep_into(sweep, 1)) == 0);
  age_header(run);
  const auto finished = snapshot(run);
  CHECK(train_run(resume(run), Verbosity::kQuiet) == TrainEnd::kAlreadyComplete);
  CHECK(mas::sweep(ws.sweep_into(sweep, 1)) == 0);
  CHECK(snapshot(run) == finished);

  const fs::path stopped = ws.dir.path / "stopped";
  test::stop_after_evaluations(stopped, load_config(ws.config, {}), 1);
  age_header(stopped);
  const auto before = snapshot(stopped);
  CHECK_THROWS_WITH_AS(train(resume(stopped), Verbosity::kQuiet),
                       doctest::Contains("another version of mas"), std::invalid_argument);
  CHECK(snapshot(stopped) == before);
}

TEST_CASE("a run folder has one owner; a second process or command is told who holds it") {
  Workspace ws("mas_cmd_lock");
  const fs::path run = ws.dir.path / "run";
  REQUIRE(train(ws.new_run(run), Verbosity::kQuiet) == 0);
  const auto before = snapshot(run);
  {
    const io::DirLock other(run, "another mas train");
    CHECK_THROWS_WITH_AS(train(resume(run), Verbosity::kQuiet), doctest::Contains("in use by pid"),
                         std::runtime_error);
    CHECK_THROWS_WITH_AS(train(ws.new_run(run), Verbosity::kQuiet),
                         doctest::Contains("another mas train"), std::runtime_error);
  }
  CHECK(snapshot(run) == before);

  // Two processes creating the same new run: one trains it, the other is refused.
  const fs::path fresh = ws.dir.path / "fresh";
  const pid_t child = ::fork();
  if (child == 0) {
    int status = 3;
    try {
      status = train(ws.new_run(fresh), Verbosity::kQuiet);
    } catch (const std::exception&) {
      status = 1;
    }
    ::_exit(status);
  }
  int mine = 3;
  try {
    mine = train(ws.new_run(fresh), Verbosity::kQuiet);
  } catch (const std::exception&) {
    mine = 1;
  }
  int status = 0;
  REQUIRE(::waitpid(child, &status, 0) == child);
  REQUIRE(WIFEXITED(status));
  CHECK(((mine == 0) != (WEXITSTATUS(status) == 0)));
  CHECK(((mine == 1) != (WEXITSTATUS(status) == 1)));
  const std::string metrics = test::read_text(fresh / "metrics.csv");
  CHECK(std::count(metrics.begin(), metrics.end(), '\n') == 1 + 2 * 2);
}

TEST_CASE("a sweep folder has one owner") {
  Workspace ws("mas_cmd_sweep_lock");
  SweepArgs s;
  s.config_dir = ws.config.parent_path();
  s.out = ws.dir.path / "sweep";
  fs::create_directories(s.out);
  const io::DirLock other(s.out, "the first sweep");
  CHECK_THROWS_WITH_AS(sweep(s), doctest::Contains("the first sweep"), std::runtime_error);
  CHECK(!fs::exists(s.out / "tiny"));
}

TEST_CASE("--out refuses a folder of other files and leaves them alone") {
  Workspace ws("mas_cmd_foreign");
  const fs::path mine = ws.dir.path / "mine";
  fs::create_directories(mine);
  io::write_file_atomic(mine / "metrics.csv", "the user's own table\n");
  CHECK_THROWS_WITH_AS(train(ws.new_run(mine), Verbosity::kQuiet),
                       doctest::Contains("not empty (metrics.csv)"), std::invalid_argument);
  CHECK(test::read_text(mine / "metrics.csv") == "the user's own table\n");
  CHECK(!fs::exists(mine / "config.toml"));
  io::write_file_atomic(ws.dir.path / "a_file", "x");
  CHECK_THROWS_WITH_AS(train(ws.new_run(ws.dir.path / "a_file"), Verbosity::kQuiet),
                       doctest::Contains("is a file"), std::invalid_argument);
}

TEST_CASE("a run stopped before its first checkpoint resumes from step 0") {
  Workspace ws("mas_cmd_dead");
  const fs::path whole = ws.dir.path / "whole", dead = ws.dir.path / "dead";
  REQUIRE(train(ws.new_run(whole), Verbosity::kQuiet) == 0);
  RunDirectory::create(dead, load_config(ws.config, {}));   // config.toml and header, then a crash
  io::append_file(dead / "metrics.csv", "800,0.1,0,torn");  // and half a row
  CHECK_THROWS_WITH_AS(train(ws.new_run(dead), Verbosity::kQuiet), doctest::Contains("--resume"),
                       std::invalid_argument);
  CHECK(train(resume(dead), Verbosity::kQuiet) == 0);
  CHECK(test::without_timing(test::read_text(dead / "metrics.csv")) ==
        test::without_timing(test::read_text(whole / "metrics.csv")));
}

TEST_CASE("a checkpoint of another run is refused and the run is left as it was") {
  Workspace ws("mas_cmd_foreign_ckpt");
  const fs::path a = ws.dir.path / "a", b = ws.dir.path / "b";
  REQUIRE(train(ws.new_run(a, {"run.total_steps=400"}), Verbosity::kQuiet) == 0);
  REQUIRE(train(ws.new_run(b, {"run.total_steps=400", "run.seed=2"}), Verbosity::kQuiet) == 0);
  // The same shapes, so only the run's identity tells them apart.
  fs::copy_file(b / "checkpoint.bin", a / "checkpoint.bin", fs::copy_options::overwrite_existing);
  const auto before = snapshot(a);
  CHECK_THROWS_WITH_AS(train(resume(a), Verbosity::kQuiet),
                       doctest::Contains("belongs to another run"), std::runtime_error);
  CHECK(snapshot(a) == before);
  EvalArgs e;
  e.run = a;
  CHECK_THROWS_WITH_AS(eval(e), doctest::Contains("belongs to another run"), std::runtime_error);
}

TEST_CASE("a stopped run writes a checkpoint and resumes bitwise as if never stopped") {
  Workspace ws("mas_cmd_stop");
  const fs::path whole = ws.dir.path / "whole", split = ws.dir.path / "split";
  REQUIRE(train(ws.new_run(whole), Verbosity::kQuiet) == 0);
  request_stop(SIGINT);  // as Ctrl-C: stops after the first step, between two evaluations
  CHECK(train(ws.new_run(split), Verbosity::kQuiet) == 128 + SIGINT);
  clear_stop_request();
  CHECK(fs::exists(split / "checkpoint.bin"));
  CHECK(!fs::exists(split / "summary.json"));
  request_stop(SIGTERM);  // and once more, from 8 steps in
  CHECK(train(resume(split), Verbosity::kQuiet) == 128 + SIGTERM);
  clear_stop_request();
  CHECK(train(resume(split), Verbosity::kQuiet) == 0);
  CHECK(test::without_timing(test::read_text(split / "metrics.csv")) ==
        test::without_timing(test::read_text(whole / "metrics.csv")));
  CHECK(fs::exists(split / "summary.json"));
}

TEST_CASE("the first Ctrl-C asks to stop; the second ends the process at once") {
  const pid_t child = ::fork();
  if (child == 0) {
    const StopSignals signals;
    ::raise(SIGINT);
    if (stop_requested() != SIGINT) ::_exit(1);
    ::raise(SIGINT);
    ::_exit(2);  // not reached
  }
  int status = 0;
  REQUIRE(::waitpid(child, &status, 0) == child);
  REQUIRE(WIFEXITED(status));
  CHECK(WEXITSTATUS(status) == 128 + SIGINT);
}

TEST_CASE("stale temporary files of a dead writer are removed when the run is next opened") {
  Workspace ws("mas_cmd_stale");
  const fs::path run = ws.dir.path / "run";
  REQUIRE(train(ws.new_run(run, {"run.total_steps=400"}), Verbosity::kQuiet) == 0);
  io::write_file_atomic(run / "checkpoint.bin.tmp.99999", std::string(1000, 'x'));
  train(resume(run), Verbosity::kQuiet);
  CHECK(!fs::exists(run / "checkpoint.bin.tmp.99999"));
}

TEST_CASE("a write that fails is an error naming the file, and the run can be started again") {
  Workspace ws("mas_cmd_full");
  const fs::path run = ws.dir.path / "run";
  {
    rlimit saved{};
    ::getrlimit(RLIMIT_FSIZE, &saved);
    auto old = std::signal(SIGXFSZ, SIG_IGN);
    rlimit limit = saved;
    limit.rlim_cur = 200;  // config.toml is larger: a disk that is full
    REQUIRE(::setrlimit(RLIMIT_FSIZE, &limit) == 0);
    CHECK_THROWS_WITH_AS(train(ws.new_run(run), Verbosity::kQuiet),
                         doctest::Contains("config.toml"), std::runtime_error);
    ::setrlimit(RLIMIT_FSIZE, &saved);
    std::signal(SIGXFSZ, old);
  }
  CHECK(!fs::exists(run / "config.toml"));
  CHECK(train(ws.new_run(run), Verbosity::kQuiet) == 0);
}

TEST_CASE("a sweep rerun with other settings refuses, naming the keys, and keeps its runs") {
  Workspace ws("mas_cmd_sweep_diff");
  SweepArgs s;
  s.config_dir = ws.config.parent_path();
  s.seeds = 2;
  s.sets = {"run.total_steps=400"};
  s.out = ws.dir.path / "sweep";
  s.jobs = 2;
  REQUIRE(sweep(s) == 0);
  const auto before = snapshot(s.out);
  CHECK(sweep(s) == 0);  // complete: nothing changes
  CHECK(snapshot(s.out) == before);
  s.sets = {"run.total_steps=400", "sac.precision=\"bf16\""};
  CHECK_THROWS_WITH_AS(sweep(s), doctest::Contains("sac.precision: \"fp32\" -> \"bf16\""),
                       std::invalid_argument);
  CHECK(snapshot(s.out) == before);
}

TEST_CASE("eval reads a run without changing it") {
  Workspace ws("mas_cmd_eval");
  const fs::path run = ws.dir.path / "run";
  REQUIRE(train(ws.new_run(run, {"run.total_steps=400"}), Verbosity::kQuiet) == 0);
  io::append_file(run / "metrics.csv", "a row the checkpoint has not seen\n");
  const auto before = snapshot(run);
  EvalArgs e;
  e.run = run;
  e.alphas = {0.0f, 1.0f};
  e.csv = ws.dir.path / "eval.csv";
  CHECK(eval(e) == 0);
  CHECK(snapshot(run) == before);
  const std::string csv = test::read_text(e.csv);
  CHECK(std::count(csv.begin(), csv.end(), '\n') == 3);
}

TEST_CASE(
    "eval --set changes the evaluation's keys only, and a policy that cannot see is refused") {
  Workspace ws("mas_cmd_eval_set");
  const fs::path run = ws.dir.path / "run";
  REQUIRE(train(ws.new_run(run, {"run.env=car", "run.eval_episodes=25", "run.total_steps=400",
                                 "car.rays=3", "car.traffic=\"regular\""}),
                Verbosity::kQuiet) == 0);
  const auto before = snapshot(run);
  EvalArgs e;
  e.run = run;
  std::vector<std::string> csvs;
  for (const char* traffic : {"empty", "dense"}) {
    e.sets = {fmt::format("car.eval_traffic=\"{}\"", traffic)};
    e.csv = ws.dir.path / fmt::format("{}.csv", traffic);
    CHECK(eval(e) == 0);
    csvs.push_back(test::read_text(e.csv));
    CHECK(csvs.back().starts_with("alpha,"));
    CHECK(csvs.back().find("vehicle_collision") != std::string::npos);
  }
  CHECK(csvs[0] != csvs[1]);  // the traffic changed what the episodes met
  e.csv.clear();
  for (const char* training : {"sac.batch=3", "run.eval_every=5", "eval_episodes=3", "=1"}) {
    CAPTURE(training);
    e.sets = {training};
    CHECK_THROWS_WITH_AS(eval(e), doctest::Contains("is not a key of the evaluation alone"),
                         std::invalid_argument);
  }
  e.sets = {"run.eval_episodes=30", "car.eval_routes=\"test\""};
  CHECK(eval(e) == 0);
  e.sets = {"car.eval_traffic=\"jam\""};
  CHECK_THROWS_WITH_AS(eval(e), doctest::Contains("got 'jam'"), std::invalid_argument);
  CHECK(snapshot(run) == before);

  const fs::path blind = ws.dir.path / "blind";  // trained without traffic: no hit-kind rows
  REQUIRE(train(ws.new_run(blind, {"run.env=car", "run.eval_episodes=25", "run.total_steps=400",
                                   "car.rays=3"}),
                Verbosity::kQuiet) == 0);
  e.run = blind;
  e.sets = {"car.eval_traffic=\"dense\""};
  CHECK_THROWS_WITH_AS(eval(e), doctest::Contains("the policy observes 8 features"),
                       std::invalid_argument);
}

TEST_CASE("drive refuses a start that is not on the route, naming the option and the route") {
  Workspace ws("mas_cmd_drive_bad");
  const fs::path run = ws.dir.path / "run";
  REQUIRE(train(ws.new_run(run, {"run.env=car", "run.eval_episodes=25", "run.total_steps=400"}),
                Verbosity::kQuiet) == 0);
  const fs::path out = ws.dir.path / "drive.csv";
  auto fails = [&](DriveOptions o, const char* says) {
    CAPTURE(says);
    CHECK_THROWS_WITH_AS(drive(run, o, out), doctest::Contains(says), std::invalid_argument);
    CHECK_FALSE(fs::exists(out));
  };
  DriveOptions o;
  o.route = 25;  // Town02 has 25 test routes
  fails(o, "--route 25 is none of the 25 evaluation routes");
  o = {};
  o.start_m = 1e6;
  fails(o, "--start 1000000 m is not on route 0, which is");
  o.start_m = std::nan("");
  fails(o, "--start nan m");
  o = {};
  o.speed = std::nanf("");
  fails(o, "--speed nan m/s is outside");
  o.speed = 20.0f;
  fails(o, "--speed 20 m/s is outside");
  o = {};
  o.alpha = -1.0f;
  fails(o, "--alpha -1 is not an alpha");
  o = {};
  o.start_m = 10.0;
  drive(run, o, out);
  CHECK(test::read_text(out).starts_with("t,x,y,yaw,speed,reward,terminated,truncated\n0,"));
}

TEST_CASE("eval and drive refuse an output that is one of the run's own files, by any path") {
  Workspace ws("mas_cmd_eval_own");
  const fs::path run = ws.dir.path / "run";
  REQUIRE(train(ws.new_run(run, {"run.total_steps=400"}), Verbosity::kQuiet) == 0);
  fs::create_symlink(run / "checkpoint.bin", ws.dir.path / "ckpt_link");
  const auto before = snapshot(run);
  for (const fs::path& out :
       {run / "checkpoint.bin", run / "." / "metrics.csv",
        ws.dir.path / "run" / ".." / "run" / "config.toml", ws.dir.path / "ckpt_link"}) {
    CAPTURE(out);
    EvalArgs e;
    e.run = run;
    e.csv = out;
    CHECK_THROWS_WITH_AS(eval(e), doctest::Contains("is the run's own"), std::invalid_argument);
    e.csv.clear();
    e.trajectories = out;
    CHECK_THROWS_WITH_AS(eval(e), doctest::Contains("--trajectories"), std::invalid_argument);
    // drive refuses before it looks at the run's environment (a ToyHop run here).
    CHECK_THROWS_WITH_AS(drive(run, DriveOptions{}, out), doctest::Contains("is the run's own"),
                         std::invalid_argument);
  }
  CHECK(snapshot(run) == before);
  EvalArgs beside;  // a file of another name in the run's folder is the user's to choose
  beside.run = run;
  beside.csv = run / "family.csv";
  CHECK(eval(beside) == 0);
}

TEST_CASE("the expert is evaluated as a policy is, on the car config's evaluation routes") {
  const TrainConfig car =
      load_config(std::string(MAS_SOURCE_DIR) + "/configs/car/sacv1_reg.toml", {});
  const EvalPass pass = evaluate_expert(car, env::CarExpertConfig{}).pass;
  CHECK(pass.finished_episodes == car.eval_episodes);
  CHECK(pass.successful_episodes == car.eval_episodes);
  CHECK(pass.success_rate == 1.0);
  REQUIRE(pass.env_metrics.size() == 6);
  REQUIRE(pass.success_metrics.size() == 2);
  CHECK(pass.success_metrics[0] == pass.env_metrics[0]);  // every episode succeeded
  CHECK(pass.env_metrics[0] > 8.0);                       // avg_speed, m/s
  CHECK(pass.env_metrics[3] == 0.0);                      // off_road
  CHECK(pass.env_metrics[5] == 0.0);                      // timeout
  Workspace ws("mas_cmd_expert");
  CHECK(expert(car, env::CarExpertConfig{}, ws.dir.path / "expert.csv") == 0);
  const std::string csv = test::read_text(ws.dir.path / "expert.csv");
  CHECK(
      csv.starts_with("lateral_accel,decel,lookahead_min,lookahead_time,speed_lead,episodes,"
                      "regular_return,success_rate,avg_speed,"));
  CHECK(std::count(csv.begin(), csv.end(), '\n') == 2);
  CHECK_THROWS_WITH_AS(evaluate_expert(parse_config(kTinyRun, {}), env::CarExpertConfig{}),
                       doctest::Contains("toyhop"), std::invalid_argument);
}

TEST_CASE("train refuses a config that is a folder, sets nothing or names no environment") {
  Workspace ws("mas_cmd_bad_config");
  TrainArgs a = ws.new_run(ws.dir.path / "run");
  a.config_file = ws.config.parent_path();
  CHECK_THROWS_WITH_AS(train(a, Verbosity::kQuiet), doctest::Contains("is a folder"),
                       std::invalid_argument);
  io::write_file_atomic(ws.dir.path / "empty.toml", "# nothing\n");
  a.config_file = ws.dir.path / "empty.toml";
  CHECK_THROWS_WITH_AS(train(a, Verbosity::kQuiet), doctest::Contains("sets no key"),
                       std::invalid_argument);
  a.config_file = ws.dir.path / "missing.toml";
  CHECK_THROWS_WITH_AS(train(a, Verbosity::kQuiet), doctest::Contains("No such file"),
                       std::invalid_argument);
  // A config must say which environment it trains, in the file or by --set.
  io::write_file_atomic(ws.dir.path / "no_env.toml", "[run]\nnum_agents = 8\n");
  a.config_file = ws.dir.path / "no_env.toml";
  CHECK_THROWS_WITH_AS(train(a, Verbosity::kQuiet),
                       doctest::Contains("does not name run.env (one of "), std::invalid_argument);
  CHECK(load_config(a.config_file, {"run.env=toyhop"}).env == "toyhop");
  CHECK(!fs::exists(ws.dir.path / "run"));
}

TEST_CASE("--alpha lists name the item at fault") {
  CHECK(parse_alpha_list("0, 0.5,1") == std::vector<float>{0.0f, 0.5f, 1.0f});
  CHECK_THROWS_WITH_AS(parse_alpha_list("0,,1"), doctest::Contains("item 2 is empty"),
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(parse_alpha_list("0,"), doctest::Contains("item 2 is empty"),
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(parse_alpha_list("-1,0"), doctest::Contains("-1 is not an alpha"),
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(parse_alpha_list("0,nan"), doctest::Contains("nan is not an alpha"),
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(parse_alpha_list("inf"), doctest::Contains("inf is not an alpha"),
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(parse_alpha_list("0.1x"), doctest::Contains("\"0.1x\" is not a number"),
                       std::invalid_argument);
}

TEST_CASE("programs run without a shell: quotes and semicolons stay inside their argument") {
  test::TempDir dir("mas_cmd_spawn");
  const fs::path marker = dir.path / "pwned";
  const std::string evil = "'; touch " + marker.string() + "; echo '";
  CHECK(run_program("/bin/echo", {evil}) == 0);
  CHECK(!fs::exists(marker));
  CHECK(run_program("/bin/sh", {"-c", "exit 3"}) == 3);
  CHECK_THROWS_WITH_AS(run_program("/nonexistent/python3", {}),
                       doctest::Contains("/nonexistent/python3"), std::runtime_error);
}

TEST_CASE(
    "plot finds its script from a build outside the source tree and refuses an empty folder") {
  const fs::path script = find_plot_script("/nonexistent/build/mas");
  CHECK(script.filename() == "plot.py");
  CHECK(fs::exists(script));
  test::TempDir dir("mas_cmd_plot");
  CHECK_THROWS_WITH_AS(plot(dir.path), doctest::Contains("holds no run"), std::invalid_argument);
  CHECK_THROWS_WITH_AS(plot(dir.path / "missing"), doctest::Contains("is not a folder"),
                       std::invalid_argument);
}

TEST_CASE("plot uses MAS_PYTHON if set, else a python3 that imports matplotlib and scipy") {
  ::setenv("MAS_PYTHON", "/usr/bin/env", 1);
  CHECK(find_python() == "/usr/bin/env");
  ::unsetenv("MAS_PYTHON");
  const std::string python = find_python();
  CHECK(run_program(python, {"-c", "import matplotlib, scipy"}, Output::kDiscard) == 0);
  CHECK(run_program(python, {"-c", "import sys; sys.exit(4)"}, Output::kDiscard) == 4);
}

TEST_CASE("plot draws a sweep assembled from links to other sweeps' variant folders") {
  Workspace ws("mas_cmd_plot_links");
  REQUIRE(train(ws.new_run(ws.dir.path / "first" / "tiny" / "seed1"), Verbosity::kQuiet) == 0);
  const fs::path linked = ws.dir.path / "linked";
  fs::create_directories(linked);
  fs::create_directory_symlink("../first/tiny", linked / "tiny_first");
  CHECK(plot(linked) == 0);
  CHECK(fs::exists(linked / "learning_curves.png"));
  CHECK(fs::exists(linked / "final.md"));
}

TEST_CASE("demo refuses a heading noise that is not a number in range") {
  DemoArgs d;
  d.agents = 16;
  d.episodes = 1;
  d.heading_noise = std::nanf("");
  CHECK_THROWS_WITH_AS(demo(d), doctest::Contains("--heading-noise"), std::invalid_argument);
}

TEST_CASE("a sweep plans variants x seeds, each in out/<variant>/seed<N> with run.seed set") {
  Workspace ws("mas_cmd_sweep_plan");
  io::write_file_atomic(ws.config.parent_path() / "other.toml", kTinyRun);
  SweepArgs s = ws.sweep_into(ws.dir.path / "sweep", 2, {"run.total_steps=400"});
  const std::vector<SweepRun> plan = plan_sweep(s);
  REQUIRE(plan.size() == 4);
  CHECK(plan[0].variant == "other");  // every .toml, sorted
  CHECK(plan[3].variant == "tiny");
  CHECK(plan[3].seed == 2);
  CHECK(plan[3].dir == s.out / "tiny" / "seed2");
  CHECK(plan[3].sets == std::vector<std::string>{"run.total_steps=400", "run.seed=2"});
  s.variants = {"tiny", "missing"};
  CHECK_THROWS_WITH_AS(plan_sweep(s), doctest::Contains("missing.toml"), std::invalid_argument);
  s.variants = {};
  s.jobs = 0;
  CHECK_THROWS_WITH_AS(plan_sweep(s), doctest::Contains("--jobs (0)"), std::invalid_argument);
  // The seed is the sweep's to set: a --set of it would be silently overridden.
  s.jobs = 1;
  s.sets = {"run.seed=5"};
  CHECK_THROWS_WITH_AS(plan_sweep(s),
                       doctest::Contains("--set run.seed=5 would be overridden: a sweep trains "
                                         "seeds 1 to --seeds (2)"),
                       std::invalid_argument);
}

TEST_CASE("--jobs 2 trains every run once, each as --jobs 1 does") {
  Workspace ws("mas_cmd_sweep_jobs");
  io::write_file_atomic(ws.config.parent_path() / "other.toml", kTinyRun);
  SweepArgs s = ws.sweep_into(ws.dir.path / "one", 2, {"run.total_steps=400"});
  REQUIRE(sweep(s) == 0);
  s.out = ws.dir.path / "two";
  s.jobs = 2;
  s.threads = 2;
  REQUIRE(sweep(s) == 0);
  for (const SweepRun& r : plan_sweep(s)) {
    const fs::path one = ws.dir.path / "one" / r.variant / fmt::format("seed{}", r.seed);
    CAPTURE(r.dir);
    CHECK(fs::exists(r.dir / "summary.json"));
    CHECK(test::without_timing(test::read_text(r.dir / "metrics.csv")) ==
          test::without_timing(test::read_text(one / "metrics.csv")));
  }
}

TEST_CASE("a sweep keeps its finished runs, resumes a stopped one and ends as if never stopped") {
  Workspace ws("mas_cmd_sweep_resume");
  SweepArgs s = ws.sweep_into(ws.dir.path / "whole", 2);
  REQUIRE(sweep(s) == 0);
  const std::vector<SweepRun> whole = plan_sweep(s);

  s.out = ws.dir.path / "split";
  const std::vector<SweepRun> plan = plan_sweep(s);
  TrainArgs finished = ws.new_run(plan[1].dir, plan[1].sets);
  REQUIRE(train(finished, Verbosity::kQuiet) == 0);
  const auto finished_files = snapshot(plan[1].dir);
  request_stop(SIGINT);  // seed 1 stops after its first step, with a checkpoint
  REQUIRE(train(ws.new_run(plan[0].dir, plan[0].sets), Verbosity::kQuiet) == 128 + SIGINT);
  clear_stop_request();
  REQUIRE(!fs::exists(plan[0].dir / "summary.json"));

  REQUIRE(sweep(s) == 0);
  CHECK(snapshot(plan[1].dir) == finished_files);
  for (std::size_t k = 0; k < plan.size(); ++k)
    CHECK(test::without_timing(test::read_text(plan[k].dir / "metrics.csv")) ==
          test::without_timing(test::read_text(whole[k].dir / "metrics.csv")));
}

TEST_CASE("a run whose claim is held elsewhere is left, named incomplete, and trained on rerun") {
  Workspace ws("mas_cmd_sweep_claim");
  SweepArgs s = ws.sweep_into(ws.dir.path / "sweep", 2, {"run.total_steps=400"});
  const std::vector<SweepRun> plan = plan_sweep(s);
  fs::create_directories(s.out / ".claims");
  {
    const io::FileLock held(s.out / ".claims" / "tiny.seed2.lock", "a test", "tiny seed 2");
    CHECK(sweep(s) == 1);
    CHECK(fs::exists(plan[0].dir / "summary.json"));
    CHECK(!fs::exists(plan[1].dir));
  }
  CHECK(sweep(s) == 0);
  CHECK(fs::exists(plan[1].dir / "summary.json"));
}

TEST_CASE("a claim is one holder's at a time, in this process or another") {
  test::TempDir dir("mas_cmd_claim");
  const fs::path file = dir.path / "run.lock";
  {
    const io::FileLock first(file, "the first", "run");
    CHECK_THROWS_WITH_AS(io::FileLock(file, "the second", "run"),
                         doctest::Contains("run is in use by pid"), io::LockBusy);
  }
  CHECK_NOTHROW(io::FileLock(file, "the second", "run"));
}

TEST_CASE("sweep reports travel as bytes and back; other bytes are refused") {
  const RunReport r{RunReport::Kind::kFailed, 41, 3, 0, "tiny seed 2: no such file\nsecond line"};
  const RunReport back = decode_report(encode_report(r));
  CHECK(back.kind == r.kind);
  CHECK(back.run == 41);
  CHECK(back.member == 3);
  CHECK(back.message == r.message);
  const RunReport done = decode_report(encode_report({RunReport::Kind::kMemberDone, 0, 1, 143}));
  CHECK(done.status == 143);
  for (const char* bad : {"", "1 2 3 4", "9 0 0 0\n", "1 2 -1 0\n", "1 2 3 4 5\n", "x 2 3 4\n"})
    CHECK_THROWS_AS(decode_report(bad), std::invalid_argument);
}

TEST_CASE("an MPI launch is told by the launcher's variables") {
  for (const char* name : {"OMPI_COMM_WORLD_SIZE", "PMIX_RANK", "PMI_SIZE"})
    ::unsetenv(name);
  CHECK_FALSE(launched_by_mpi());
  ::setenv("PMIX_RANK", "1", 1);
  CHECK(launched_by_mpi());
  ::unsetenv("PMIX_RANK");
  const auto team = solo_team();
  CHECK(team->rank() == 0);
  CHECK(team->size() == 1);
  CHECK(team->agree(true));
  CHECK_FALSE(team->agree(false));
}
