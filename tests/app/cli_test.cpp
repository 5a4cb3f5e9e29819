// The `mas` command line (app/cli.hpp): what parse accepts, what it refuses and with which
// exit status and message, and that it runs nothing.

#include "app/cli.hpp"
#include "tests/support/files.hpp"

#include <doctest/doctest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <initializer_list>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

namespace fs = std::filesystem;

namespace {

// One parse of `mas WORDS...` with what it printed.
struct Parsed {
  std::optional<int> status;  // none: a command was chosen
  std::string out, err;
  std::string command;  // the chosen one's name
  int threads = -1;
  mas::CommandLine::OnSignal on_signal = mas::CommandLine::OnSignal::kEnd;
};

Parsed parse(std::initializer_list<const char*> words) {
  std::vector<const char*> argv = {"mas"};
  argv.insert(argv.end(), words.begin(), words.end());
  mas::CommandLine cli;
  std::ostringstream out, err;
  Parsed p;
  p.status = cli.parse(static_cast<int>(argv.size()), argv.data(), out, err);
  p.out = out.str();
  p.err = err.str();
  if (!p.status) {
    p.command = cli.command();
    p.threads = cli.threads();
    p.on_signal = cli.on_signal();
  }
  return p;
}

}  // namespace

TEST_CASE("parse chooses one command and its options, and runs none of them") {
  const mas::test::TempDir dir("mas_cli_parse");
  const std::string out = (dir.path / "new_run").string();
  const Parsed train = parse({"--threads", "3", "train", "--config", "missing.toml", "--out",
                              out.c_str(), "--set", "run.seed=2"});
  REQUIRE_FALSE(train.status);
  CHECK(train.command == "train");
  CHECK(train.threads == 3);
  CHECK(train.on_signal == mas::CommandLine::OnSignal::kCheckpoint);
  CHECK(train.err.empty());
  CHECK_FALSE(fs::exists(out));  // parsed, not trained

  const Parsed sweep = parse({"sweep", "--config", "configs/toyhop", "--seeds", "2", "--out",
                              out.c_str(), "--variants", "mas1,sacv1_reg", "--jobs", "2"});
  REQUIRE_FALSE(sweep.status);
  CHECK(sweep.command == "sweep");
  CHECK(sweep.threads == 0);
  CHECK(sweep.on_signal == mas::CommandLine::OnSignal::kCheckpoint);
  CHECK_FALSE(fs::exists(out));

  const Parsed eval = parse({"eval", "--run", "somewhere", "--alpha", "0,0.5"});
  REQUIRE_FALSE(eval.status);
  CHECK(eval.command == "eval");
  CHECK(eval.on_signal == mas::CommandLine::OnSignal::kEnd);
  for (const char* name : {"keys", "demo", "traffic"})
    CHECK(parse({name}).command == name);
}

TEST_CASE("bad options exit 2 with a message naming them; --help exits 0") {
  struct Case {
    std::initializer_list<const char*> words;
    const char* message;
  };
  const Case cases[] = {
      {{"frobnicate"}, "unknown command 'frobnicate'; the commands: demo, train, eval"},
      {{}, "A subcommand is required"},
      {{"--threads", "-1", "keys"}, "--threads"},
      {{"--threads", "many", "keys"}, "--threads"},
      {{"eval"}, "--run is required"},
      {{"eval", "--run", "r", "--alpha", "0,,1"}, "--alpha \"0,,1\": item 2 is empty"},
      {{"eval", "--run", "r", "--alpha", "-1"}, "-1 is not an alpha"},
      {{"eval", "--run", "r", "--bogus"}, "--bogus"},
      {{"train", "--config", "c.toml", "--out", "o", "--accept-changed-data"},
       "--accept-changed-data is for --resume"},
      {{"sweep", "--config", "c", "--out", "o", "--seeds", "0"}, "--seeds"},
      {{"sweep", "--config", "c", "--out", "o", "--jobs", "65"}, "--jobs"},
      {{"drive", "--run", "r", "--csv", "t.csv", "--route", "-1"},
       "must be a whole number >= 0, got -1"},
      {{"drive", "--run", "r", "--csv", "t.csv", "--start", "nan"},
       "must be a finite number, got nan"},
      {{"demo", "--agents", "0"}, "--agents"},
      {{"traffic", "--traffic", "heavy"},
       "traffic must be empty, regular, dense or a vehicle count in [0, 4096], got 'heavy'"},
      {{"traffic", "--traffic", "5000"}, "got '5000'"},
      {{"traffic", "--worlds", "0"}, "--worlds"},
      {{"keys", "extra"}, "extra"},
  };
  for (const Case& c : cases) {
    const Parsed p = parse(c.words);
    INFO(c.message);
    REQUIRE(p.status);
    CHECK(*p.status == 2);
    CHECK(p.err.find(c.message) != std::string::npos);
  }
  const Parsed help = parse({"--help"});
  REQUIRE(help.status);
  CHECK(*help.status == 0);
  CHECK(help.out.find("train") != std::string::npos);
  const Parsed train_help = parse({"train", "--help"});
  REQUIRE(train_help.status);
  CHECK(*train_help.status == 0);
  CHECK(train_help.out.find("--resume") != std::string::npos);
}

TEST_CASE("mas traffic runs scripted traffic and writes its progress rows") {
  const mas::test::TempDir dir("mas_cli_traffic");
  const std::string csv = (dir.path / "traffic.csv").string();
  const std::string boxes = (dir.path / "boxes.csv").string();
  mas::CommandLine cli;
  const char* argv[] = {"mas",     "traffic", "--map", "town02",    "--traffic", "regular",
                        "--steps", "50",      "--csv", csv.c_str(), "--boxes",   boxes.c_str()};
  std::ostringstream out, err;
  REQUIRE_FALSE(cli.parse(static_cast<int>(std::size(argv)), argv, out, err));
  CHECK(cli.run() == 0);  // no collision
  std::ifstream in(csv);
  std::string line;
  std::vector<std::string> lines;
  while (std::getline(in, line))
    lines.push_back(line);
  REQUIRE(lines.size() == 11);  // the header and a row every 5 steps
  CHECK(lines[0] == "step,collisions,respawns,goals,mean_speed,stopped,longest_stop_s");
  CHECK(lines[10].starts_with("50,0,0,"));
  std::ifstream box_file(boxes);
  std::vector<std::string> box_lines;
  while (std::getline(box_file, line))
    box_lines.push_back(line);
  REQUIRE(box_lines.size() == 1 + 15);  // the header and Town02's regular 15 vehicles
  CHECK(box_lines[0] == "vehicle,cx,cy,hx,hy,half_length,half_width,speed");
  CHECK(box_lines[1].starts_with("0,"));
  CHECK(std::count(box_lines[15].begin(), box_lines[15].end(), ',') == 7);
}

TEST_CASE("asking a CommandLine for its command before a parse chose one is a logic error") {
  mas::CommandLine cli;
  CHECK_THROWS_AS(cli.run(), std::logic_error);
  const char* argv[] = {"mas", "frobnicate"};
  std::ostringstream out, err;
  CHECK(cli.parse(2, argv, out, err) == 2);
  CHECK_THROWS_AS(static_cast<void>(cli.command()), std::logic_error);
}
