#include "maps/road_map.hpp"

#include "io/files.hpp"

#include <fmt/core.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdlib>
#include <numbers>
#include <set>
#include <stdexcept>

namespace mas::maps {

namespace {

using json = nlohmann::json;

constexpr std::size_t kMaxFileBytes = std::size_t{64} << 20;
constexpr std::size_t kMaxDepth = 8;  // the format nests 4 deep
constexpr std::size_t kMaxItems = 100000;
constexpr double kMaxCoordinate = 1e5;  // m: float car states keep about 1 cm there

class Reader {
 public:
  explicit Reader(std::string source) : source_(std::move(source)) {}

  [[noreturn]] void fail(const std::string& field, const std::string& what) const {
    throw std::invalid_argument(fmt::format("{}: {}: {}", source_, field, what));
  }

  const json& member(const json& object, const std::string& key, const std::string& where) const {
    const auto it = object.find(key);
    if (it == object.end()) fail(where.empty() ? key : where + "." + key, "missing");
    return *it;
  }

  double number(const json& v, const std::string& field, double lo, double hi) const {
    if (!v.is_number()) fail(field, fmt::format("expected a number, got {}", brief(v)));
    const double x = v.get<double>();
    if (!std::isfinite(x) || x < lo || x > hi)
      fail(field, fmt::format("must be in [{}, {}], got {}", lo, hi, x));
    return x;
  }

  std::size_t index(const json& v, const std::string& field, std::size_t count,
                    const char* what) const {
    if (!v.is_number_integer())
      fail(field, fmt::format("expected an integer {} id, got {}", what, brief(v)));
    const auto i = v.get<int64_t>();
    if (i < 0 || static_cast<uint64_t>(i) >= count)
      fail(field, fmt::format("{} {} does not exist ({} {}s)", what, i, count, what));
    return static_cast<std::size_t>(i);
  }

  // Names become file names and CSV cells: letters, digits, '_', '-' and '.' only.
  std::string name(const json& v, const std::string& field) const {
    if (!v.is_string()) fail(field, fmt::format("expected a string, got {}", brief(v)));
    const std::string s = v.get<std::string>();
    if (s.empty() || s.size() > 64) fail(field, "must be 1 to 64 characters");
    const bool plain = std::all_of(s.begin(), s.end(), [](unsigned char c) {
      return std::isalnum(c) || c == '_' || c == '-' || c == '.';
    });
    if (!plain || s == "." || s == "..")
      fail(field, fmt::format("{} may hold only letters, digits, '_', '-' and '.'", brief(v)));
    return s;
  }

  const json& array(const json& v, const std::string& field, std::size_t min_size,
                    std::size_t max_size) const {
    if (!v.is_array()) fail(field, fmt::format("expected a list, got {}", brief(v)));
    if (v.size() < min_size || v.size() > max_size)
      fail(field, fmt::format("expected {} to {} entries, got {}", min_size, max_size, v.size()));
    return v;
  }

  static std::string brief(const json& v) {
    std::string s = v.dump();
    if (s.size() > 40) s = s.substr(0, 37) + "...";
    return s;
  }

 private:
  std::string source_;
};

bool axis_aligned(Vec2 a, Vec2 b) {
  return std::abs(a.x - b.x) < 1e-6 || std::abs(a.y - b.y) < 1e-6;
}

}  // namespace

RoadMap parse_road_map(std::string_view text, const std::string& source) {
  const Reader r(source);
  if (text.size() > kMaxFileBytes)
    r.fail("file",
           fmt::format("{} bytes, more than the {} a map may have", text.size(), kMaxFileBytes));
  json doc;
  try {
    // The callback sees every nesting level before the parser descends: a hostile file of
    // deeply nested lists fails here instead of exhausting the stack.
    doc = json::parse(text.begin(), text.end(), [&](int depth, json::parse_event_t, json&) {
      if (static_cast<std::size_t>(depth) > kMaxDepth)
        r.fail("file", fmt::format("nested deeper than {} levels", kMaxDepth));
      return true;
    });
  } catch (const json::parse_error& e) {
    r.fail("file", fmt::format("not valid JSON (byte {}): {}", e.byte, e.what()));
  } catch (const json::out_of_range& e) {  // a number beyond double's range, e.g. 1e400
    r.fail("file", fmt::format("a number out of range: {}", e.what()));
  }
  if (!doc.is_object()) r.fail("file", "expected a JSON object at the top level");

  if (r.name(r.member(doc, "format", ""), "format") != "mas-road-map")
    r.fail("format",
           fmt::format("expected \"mas-road-map\", got {}", Reader::brief(doc["format"])));
  const json& version = r.member(doc, "version", "");
  if (!version.is_number_integer() || version.get<int64_t>() != kRoadMapVersion)
    r.fail("version", fmt::format("this build reads version {}, got {}", kRoadMapVersion,
                                  Reader::brief(version)));

  RoadMap m;
  m.name = r.name(r.member(doc, "name", ""), "name");
  m.lane_width = r.number(r.member(doc, "lane_width", ""), "lane_width", 1.0, 10.0);
  m.lane_offset = r.number(r.member(doc, "lane_offset", ""), "lane_offset", 0.5, 10.0);
  m.curb_offset = r.number(r.member(doc, "curb_offset", ""), "curb_offset", 1.0, 20.0);
  m.junction_setback =
      r.number(r.member(doc, "junction_setback", ""), "junction_setback", 1.0, 50.0);
  if (!(m.curb_offset >= m.lane_offset + 0.5 * m.lane_width))
    r.fail("curb_offset",
           fmt::format("{} leaves no room for a {} m lane centred {} m from the centreline",
                       m.curb_offset, m.lane_width, m.lane_offset));
  if (!(m.junction_setback > m.curb_offset))
    r.fail("junction_setback",
           fmt::format("{} must exceed curb_offset {} (junction corners need a radius)",
                       m.junction_setback, m.curb_offset));

  const json& nodes = r.array(r.member(doc, "nodes", ""), "nodes", 2, kMaxItems);
  for (std::size_t i = 0; i < nodes.size(); ++i) {
    const std::string f = fmt::format("nodes[{}]", i);
    const json& n = r.array(nodes[i], f, 2, 2);
    m.nodes.push_back({r.number(n[0], f + "[0]", -kMaxCoordinate, kMaxCoordinate),
                       r.number(n[1], f + "[1]", -kMaxCoordinate, kMaxCoordinate)});
  }

  const json& roads = r.array(r.member(doc, "roads", ""), "roads", 1, kMaxItems);
  std::set<std::pair<std::size_t, std::size_t>> seen;
  // arms[node][direction]: whether a road leaves the node to the E, N, W, S
  std::vector<std::array<bool, 4>> arms(m.nodes.size(), {false, false, false, false});
  for (std::size_t i = 0; i < roads.size(); ++i) {
    const std::string f = fmt::format("roads[{}]", i);
    const json& e = r.array(roads[i], f, 2, 2);
    const std::size_t a = r.index(e[0], f + "[0]", m.nodes.size(), "node");
    const std::size_t b = r.index(e[1], f + "[1]", m.nodes.size(), "node");
    if (a == b) r.fail(f, fmt::format("a road from node {} to itself", a));
    if (!seen.insert({std::min(a, b), std::max(a, b)}).second)
      r.fail(f, fmt::format("a second road between nodes {} and {}", a, b));
    const Vec2 pa = m.nodes[a], pb = m.nodes[b];
    if (!axis_aligned(pa, pb))
      r.fail(f, fmt::format("road from ({}, {}) to ({}, {}) is not axis-aligned", pa.x, pa.y, pb.x,
                            pb.y));
    const double length = std::hypot(pb.x - pa.x, pb.y - pa.y);
    if (!(length > 2.0 * m.junction_setback))
      r.fail(f, fmt::format("road of {:.2f} m is shorter than its two junctions ({} m)", length,
                            2.0 * m.junction_setback));
    auto direction = [](Vec2 from, Vec2 to) {
      if (std::abs(to.y - from.y) < 1e-6) return to.x > from.x ? 0 : 2;
      return to.y > from.y ? 1 : 3;
    };
    for (auto [from, to, node] : {std::tuple{pa, pb, a}, std::tuple{pb, pa, b}}) {
      bool& arm = arms[node][static_cast<std::size_t>(direction(from, to))];
      if (arm) r.fail(f, fmt::format("node {} already has a road leaving in this direction", node));
      arm = true;
    }
    m.roads.push_back({a, b});
  }
  for (std::size_t i = 0; i < m.nodes.size(); ++i)
    if (std::none_of(arms[i].begin(), arms[i].end(), [](bool x) { return x; }))
      r.fail(fmt::format("nodes[{}]", i), "no road reaches this node");

  const json& spawns = r.array(r.member(doc, "spawn_points", ""), "spawn_points", 1, kMaxItems);
  for (std::size_t i = 0; i < spawns.size(); ++i) {
    const std::string f = fmt::format("spawn_points[{}]", i);
    const json& s = r.array(spawns[i], f, 3, 3);
    const double yaw_deg = r.number(s[2], f + "[2]", -360.0, 360.0);
    m.spawn_points.push_back({r.number(s[0], f + "[0]", -kMaxCoordinate, kMaxCoordinate),
                              r.number(s[1], f + "[1]", -kMaxCoordinate, kMaxCoordinate),
                              yaw_deg * std::numbers::pi / 180.0});
  }

  const json& routes = r.array(r.member(doc, "routes", ""), "routes", 0, kMaxItems);
  std::set<std::string> names;
  for (std::size_t i = 0; i < routes.size(); ++i) {
    const std::string f = fmt::format("routes[{}]", i);
    const json& e = routes[i];
    if (!e.is_object()) r.fail(f, fmt::format("expected an object, got {}", Reader::brief(e)));
    RouteSpec route;
    route.name = r.name(r.member(e, "name", f), f + ".name");
    route.split = r.name(r.member(e, "split", f), f + ".split");
    route.start =
        r.index(r.member(e, "start", f), f + ".start", m.spawn_points.size(), "spawn point");
    route.goal = r.index(r.member(e, "goal", f), f + ".goal", m.spawn_points.size(), "spawn point");
    if (route.start == route.goal)
      r.fail(f, fmt::format("starts and ends at spawn point {}", route.start));
    if (!names.insert(route.name).second)
      r.fail(f + ".name", fmt::format("\"{}\" is used twice", route.name));
    m.routes.push_back(route);
  }
  return m;
}

RoadMap load_road_map(const std::filesystem::path& file) {
  std::string text;
  try {
    text = io::read_file(file, kMaxFileBytes);
  } catch (const std::runtime_error& e) {
    throw std::invalid_argument(fmt::format("map file: {}", e.what()));
  }
  return parse_road_map(text, file.string());
}

std::filesystem::path map_dir() {
  if (const char* dir = std::getenv("MAS_MAP_DIR"); dir != nullptr && *dir != '\0') return dir;
  return MAS_DEFAULT_MAP_DIR;
}

std::filesystem::path resolve_map(std::string_view name) {
  const std::string s(name);
  if (s.find('/') != std::string::npos || (s.size() > 5 && s.ends_with(".json"))) return s;
  return map_dir() / (s + ".json");
}

}  // namespace mas::maps
