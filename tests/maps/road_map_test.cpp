// Tests of maps/road_map.hpp: the shipped towns load with the CARLA data's counts, and every
// kind of malformed, truncated or hostile file fails with std::invalid_argument naming the
// field it is about.
#include "maps/road_map.hpp"

#include <doctest/doctest.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <numbers>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace {

using mas::maps::load_road_map;
using mas::maps::parse_road_map;
using mas::maps::resolve_map;
using mas::maps::RoadMap;

// A valid map as (key, JSON value text) pairs: a square loop of four corner nodes 100 m apart,
// one spawn point on the counter-clockwise lane of each side (lane_offset 2 m to the right of
// its heading) and two routes.
using Fields = std::vector<std::pair<std::string, std::string>>;

Fields loop_fields() {
  return {
      {"format", R"("mas-road-map")"},
      {"version", "1"},
      {"name", R"("loop")"},
      {"source", R"("tests/maps/road_map_test.cpp")"},
      {"lane_width", "4.0"},
      {"lane_offset", "2.0"},
      {"curb_offset", "4.25"},
      {"junction_setback", "6.5"},
      {"nodes", "[[0, 0], [100, 0], [100, 100], [0, 100]]"},
      {"roads", "[[0, 1], [0, 3], [1, 2], [2, 3]]"},
      {"spawn_points", "[[50, -2, 0], [102, 50, 90], [50, 102, 180], [-2, 50, -90]]"},
      {"routes", R"([{"name": "a", "split": "train", "start": 0, "goal": 2},
                     {"name": "b", "split": "test", "start": 3, "goal": 1}])"},
  };
}

std::string render(const Fields& fields) {
  std::string out = "{\n";
  for (std::size_t i = 0; i < fields.size(); ++i)
    out += " \"" + fields[i].first + "\": " + fields[i].second +
           (i + 1 < fields.size() ? ",\n" : "\n");
  return out + "}\n";
}

// The valid map with some fields' values replaced (std::nullopt removes the key).
using Changes = std::vector<std::pair<std::string, std::optional<std::string>>>;

std::string with(const Changes& changes) {
  Fields f = loop_fields();
  for (const auto& [key, value] : changes) {
    auto it = f.begin();
    while (it != f.end() && it->first != key)
      ++it;
    REQUIRE_MESSAGE(it != f.end(), "no field " << key);
    if (value)
      it->second = *value;
    else
      f.erase(it);
  }
  return render(f);
}
std::string with(const std::string& key, std::optional<std::string> value) {
  return with(Changes{{key, value}});
}

struct BadCase {
  std::string what;      // the mutation, in words
  std::string text;      // the file
  std::string expected;  // a substring of the message: the field, and what is wrong
};

std::vector<BadCase> bad_cases() {
  const std::string valid = render(loop_fields());
  std::vector<BadCase> cases;
  for (const auto& [key, value] : loop_fields())
    if (key != "source")  // the credit line is informational
      cases.push_back({"missing " + key, with(key, std::nullopt), key + ": missing"});
  const std::string routes_head = R"([{"name": "a", "split": "train", )";
  const std::vector<BadCase> more = {
      {"wrong format string", with("format", R"("osm")"), "format: expected \"mas-road-map\""},
      {"format not a string", with("format", "7"), "format: expected a string"},
      {"version 2", with("version", "2"), "version: this build reads version 1, got 2"},
      {"version as a string", with("version", R"("1")"), "version"},
      {"empty name", with("name", R"("")"), "name: must be 1 to 64 characters"},
      {"name not a string", with("name", "[1]"), "name: expected a string"},
      {"name a path", with("name", R"("../escaped")"),
       "name: \"../escaped\" may hold only letters"},
      {"route name with a comma",
       with("routes", R"([{"name": "a,b", "split": "train", "start": 0, "goal": 2}])"),
       "routes[0].name: \"a,b\" may hold only letters"},
      {"lane_width a string", with("lane_width", R"("4.0")"), "lane_width: expected a number"},
      {"lane_width negative", with("lane_width", "-4.0"), "lane_width: must be in"},
      {"lane_offset a list", with("lane_offset", "[2.0]"), "lane_offset: expected a number"},
      {"junction_setback huge", with("junction_setback", "1e9"), "junction_setback: must be in"},
      {"curb inside the lane", with("curb_offset", "3.0"), "curb_offset: 3 leaves no room"},
      {"setback inside the curb", with("junction_setback", "4.0"),
       "junction_setback: 4 must exceed"},
      {"nodes an object", with("nodes", R"({"a": [0, 0]})"), "nodes: expected a list"},
      {"a single node", with("nodes", "[[0, 0]]"), "nodes: expected 2 to"},
      {"node with one coordinate", with("nodes", "[[0, 0], [100], [100, 100], [0, 100]]"),
       "nodes[1]: expected 2 to 2 entries, got 1"},
      {"node coordinate a string", with("nodes", R"([[0, 0], [100, 0], [100, "100"], [0, 100]])"),
       "nodes[2][1]: expected a number"},
      {"node coordinate 1e9", with("nodes", "[[0, 0], [100, 0], [1e9, 100], [0, 100]]"),
       "nodes[2][0]: must be in"},
      {"node coordinate overflows to infinity",
       with("nodes", "[[0, 0], [100, 0], [100, 1e400], [0, 100]]"), "file: a number out of range"},
      {"roads an object", with("roads", R"({"0": 1})"), "roads: expected a list"},
      {"no roads", with("roads", "[]"), "roads: expected 1 to"},
      {"road with three nodes", with("roads", "[[0, 1], [0, 3, 2], [1, 2], [2, 3]]"),
       "roads[1]: expected 2 to 2 entries, got 3"},
      {"road to a missing node", with("roads", "[[0, 1], [0, 7], [1, 2], [2, 3]]"),
       "roads[1][1]: node 7 does not exist"},
      {"road to a negative node", with("roads", "[[0, 1], [-1, 3], [1, 2], [2, 3]]"),
       "roads[1][0]"},
      {"road node id not an integer", with("roads", "[[0, 1], [0.5, 3], [1, 2], [2, 3]]"),
       "roads[1][0]: expected an integer node id"},
      {"road to itself", with("roads", "[[0, 1], [3, 3], [1, 2], [2, 3]]"),
       "roads[1]: a road from node 3 to itself"},
      {"duplicate road", with("roads", "[[0, 1], [1, 0], [0, 3], [1, 2], [2, 3]]"),
       "roads[1]: a second road between nodes 1 and 0"},
      {"diagonal road", with("roads", "[[0, 1], [0, 2], [0, 3], [1, 2], [2, 3]]"),
       "roads[1]: road from (0, 0) to (100, 100) is not axis-aligned"},
      {"road shorter than two setbacks", with("nodes", "[[0, 0], [12, 0], [12, 100], [0, 100]]"),
       "roads[0]: road of 12.00 m is shorter than its two junctions (13 m)"},
      {"two roads leave a node the same way",
       with({{"nodes", "[[0, 0], [100, 0], [100, 100], [0, 100], [200, 0]]"},
             {"roads", "[[0, 1], [0, 4], [0, 3], [1, 2], [2, 3]]"}}),
       "roads[1]: node 0 already has a road leaving in this direction"},
      {"a node without roads",
       with("nodes", "[[0, 0], [100, 0], [100, 100], [0, 100], [300, 300]]"),
       "nodes[4]: no road reaches this node"},
      {"spawn_points an object", with("spawn_points", R"({"x": 1})"),
       "spawn_points: expected a list"},
      {"no spawn points", with("spawn_points", "[]"), "spawn_points: expected 1 to"},
      {"spawn point with 2 entries",
       with("spawn_points", "[[50, -2, 0], [102, 50], [50, 102, 180]]"),
       "spawn_points[1]: expected 3 to 3 entries, got 2"},
      {"spawn yaw a string", with("spawn_points", R"([[50, -2, "east"], [102, 50, 90]])"),
       "spawn_points[0][2]: expected a number"},
      {"spawn yaw out of range", with("spawn_points", "[[50, -2, 0], [102, 50, 720]]"),
       "spawn_points[1][2]: must be in"},
      {"spawn x 1e9", with("spawn_points", "[[50, -2, 0], [1e9, 50, 90]]"),
       "spawn_points[1][0]: must be in"},
      {"routes an object", with("routes", R"({"name": "a"})"), "routes: expected a list"},
      {"route a list", with("routes", "[[0, 2]]"), "routes[0]: expected an object"},
      {"route without goal", with("routes", routes_head + R"("start": 0}])"),
       "routes[0].goal: missing"},
      {"route start out of range", with("routes", routes_head + R"("start": 4, "goal": 2}])"),
       "routes[0].start: spawn point 4 does not exist (4 spawn points)"},
      {"route goal negative", with("routes", routes_head + R"("start": 0, "goal": -1}])"),
       "routes[0].goal"},
      {"route start a string", with("routes", routes_head + R"("start": "0", "goal": 2}])"),
       "routes[0].start: expected an integer spawn point id"},
      {"route start == goal", with("routes", routes_head + R"("start": 2, "goal": 2}])"),
       "routes[0]: starts and ends at spawn point 2"},
      {"route split empty",
       with("routes", R"([{"name": "a", "split": "", "start": 0, "goal": 2}])"),
       "routes[0].split: must be 1 to 64 characters"},
      {"duplicate route name",
       with("routes", R"([{"name": "a", "split": "train", "start": 0, "goal": 2},
                          {"name": "a", "split": "train", "start": 1, "goal": 3}])"),
       "routes[1].name: \"a\" is used twice"},
      {"not JSON", "this is not a map", "file: not valid JSON"},
      {"truncated file", valid.substr(0, valid.size() / 2), "file: not valid JSON"},
      {"trailing garbage", valid + "}", "file: not valid JSON"},
      {"100000 open brackets", std::string(100000, '['), "file: nested deeper than"},
      {"100000 nested lists, closed", std::string(100000, '[') + std::string(100000, ']'),
       "file: nested deeper than"},
      {"nesting inside a valid field",
       with("nodes", "[[0, 0], [100, 0], [100, 100], [[[[[[[[[[0]]]]]]]]]]]"),
       "file: nested deeper than"},
      {"top level a list", "[" + valid + "]", "file: expected a JSON object at the top level"},
      {"top level a number", "42", "file: expected a JSON object at the top level"},
      {"empty file", "", "file: not valid JSON"},
      {"NaN literal", with("lane_width", "NaN"), "file: not valid JSON"},
  };
  cases.insert(cases.end(), more.begin(), more.end());
  return cases;
}

}  // namespace

TEST_CASE("the synthetic loop map that the malformed cases mutate is itself valid") {
  const RoadMap m = parse_road_map(render(loop_fields()), "loop.json");
  CHECK(m.name == "loop");
  CHECK(m.lane_width == 4.0);
  CHECK(m.curb_offset == 4.25);
  REQUIRE(m.nodes.size() == 4);
  CHECK(m.nodes[2].x == 100.0);
  CHECK(m.nodes[2].y == 100.0);
  REQUIRE(m.roads.size() == 4);
  CHECK(m.roads[1] == std::array<std::size_t, 2>{0, 3});
  REQUIRE(m.spawn_points.size() == 4);
  // yaw is read in degrees and kept in radians
  CHECK(m.spawn_points[1].yaw == doctest::Approx(std::numbers::pi / 2).epsilon(1e-15));
  CHECK(m.spawn_points[2].yaw == doctest::Approx(std::numbers::pi).epsilon(1e-15));
  CHECK(m.spawn_points[3].yaw == doctest::Approx(-std::numbers::pi / 2).epsilon(1e-15));
  REQUIRE(m.routes.size() == 2);
  CHECK(m.routes[1].name == "b");
  CHECK(m.routes[1].split == "test");
  CHECK(m.routes[1].start == 3);
  CHECK(m.routes[1].goal == 1);
}

TEST_CASE(
    "every malformed, truncated or hostile map fails with std::invalid_argument naming the field") {
  for (const BadCase& c : bad_cases()) {
    CAPTURE(c.what);
    CHECK_THROWS_WITH_AS(parse_road_map(c.text, "bad.json"), doctest::Contains(c.expected.c_str()),
                         std::invalid_argument);
    // and the message starts with the source it came from
    CHECK_THROWS_WITH_AS(parse_road_map(c.text, "bad.json"), doctest::Contains("bad.json: "),
                         std::invalid_argument);
  }
}

TEST_CASE("a file over the 64 MiB limit is refused before it is parsed") {
  const std::string big(std::size_t{64} * 1024 * 1024 + 1, ' ');
  CHECK_THROWS_WITH_AS(parse_road_map(big, "big.json"), doctest::Contains("big.json: file:"),
                       std::invalid_argument);
}

TEST_CASE("a map read from a file of no known size stops at the limit (/dev/zero)") {
  CHECK_THROWS_WITH_AS(load_road_map("/dev/zero"),
                       doctest::Contains("/dev/zero: longer than the 67108864 bytes"),
                       std::invalid_argument);
}

TEST_CASE("both shipped towns load with the counts of the CARLA data") {
  struct Town {
    std::string name;
    std::size_t nodes, roads, spawns, routes;
    std::string split;
  };
  for (const Town& t :
       {Town{"town01", 16, 22, 152, 25, "train"}, Town{"town02", 12, 16, 83, 25, "test"}}) {
    CAPTURE(t.name);
    const RoadMap m = load_road_map(resolve_map(t.name));
    CHECK(m.name == t.name);
    CHECK(m.nodes.size() == t.nodes);
    CHECK(m.roads.size() == t.roads);
    CHECK(m.spawn_points.size() == t.spawns);
    REQUIRE(m.routes.size() == t.routes);
    for (std::size_t i = 0; i < m.routes.size(); ++i) {
      CHECK(m.routes[i].split == t.split);
      const std::string number = (i < 10 ? "0" : "") + std::to_string(i);
      CHECK(m.routes[i].name == "nocrash_" + t.split + "_" + number);
    }
    // the data's definition: 4 m lanes 2 m off the centreline, 4.25 m curbs, 6.5 m setback
    CHECK(m.lane_width == 4.0);
    CHECK(m.lane_offset == 2.0);
    CHECK(m.curb_offset == 4.25);
    CHECK(m.junction_setback == 6.5);
    // roads are written once each, a < b, sorted
    for (std::size_t i = 0; i < m.roads.size(); ++i) {
      CHECK(m.roads[i][0] < m.roads[i][1]);
      if (i > 0) CHECK(m.roads[i - 1] < m.roads[i]);
    }
    // yaws are multiples of 90 degrees in (-180, 180]
    for (const auto& p : m.spawn_points) {
      const double quarter = p.yaw / (std::numbers::pi / 2);
      CHECK(std::abs(quarter - std::round(quarter)) < 1e-12);
      CHECK(p.yaw > -std::numbers::pi);
      CHECK(p.yaw <= std::numbers::pi + 1e-12);
    }
  }
}

TEST_CASE("load_road_map of a missing file names the path") {
  const std::filesystem::path missing =
      std::filesystem::path("/nonexistent-mas-dir") / "town99.json";
  CHECK_THROWS_WITH_AS(load_road_map(missing), doctest::Contains(missing.string().c_str()),
                       std::invalid_argument);
}

TEST_CASE("load_road_map names the file in a parse error") {
  // one file per process: ctest may run the 1- and 2-thread suites at once
  const auto pid = std::to_string(::getpid());
  const auto file = std::filesystem::temp_directory_path() / ("mas_road_map_test_" + pid + ".json");
  {
    std::FILE* f = std::fopen(file.string().c_str(), "wb");
    REQUIRE(f != nullptr);
    const std::string text = with("version", "2");
    std::fwrite(text.data(), 1, text.size(), f);
    std::fclose(f);
  }
  CHECK_THROWS_WITH_AS(load_road_map(file),
                       doctest::Contains((file.string() + ": version").c_str()),
                       std::invalid_argument);
  std::filesystem::remove(file);
}

TEST_CASE("resolve_map turns a name into map_dir()/name.json and leaves paths alone") {
  CHECK(resolve_map("town01") == mas::maps::map_dir() / "town01.json");
  CHECK(resolve_map("some/dir/x") == std::filesystem::path("some/dir/x"));
  CHECK(resolve_map("mine.json") == std::filesystem::path("mine.json"));
  CHECK(std::filesystem::exists(resolve_map("town02")));

  // $MAS_MAP_DIR overrides the source tree's folder; restored afterwards
  const char* old = std::getenv("MAS_MAP_DIR");
  const std::optional<std::string> saved = old ? std::optional<std::string>(old) : std::nullopt;
  ::setenv("MAS_MAP_DIR", "/elsewhere/maps", 1);
  CHECK(resolve_map("town01") == std::filesystem::path("/elsewhere/maps/town01.json"));
  if (saved)
    ::setenv("MAS_MAP_DIR", saved->c_str(), 1);
  else
    ::unsetenv("MAS_MAP_DIR");
  CHECK(std::filesystem::exists(resolve_map("town01")));
}
