#include "app/map_commands.hpp"

#include "batch_env/car.hpp"
#include "batch_env/traffic.hpp"
#include "io/text_file.hpp"
#include "maps/lane_graph.hpp"
#include "maps/road_geometry.hpp"

#include <fmt/core.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <memory>
#include <stdexcept>

namespace mas {

namespace {

std::vector<maps::Route> routes_of(const maps::LaneGraph& graph, const std::string& split) {
  std::vector<maps::Route> routes = graph.plan_routes(split);
  if (routes.empty() && !split.empty())
    throw std::invalid_argument(
        fmt::format("map {} has no routes of split \"{}\"", graph.map().name, split));
  return routes;
}

}  // namespace

void print_routes(std::FILE* out, const std::string& map, const std::string& split,
                  const std::string& waypoints_file) {
  const maps::LaneGraph graph(maps::load_road_map(maps::resolve_map(map)));
  const std::vector<maps::Route> routes = routes_of(graph, split);
  std::unique_ptr<io::TextFile> wp;
  if (!waypoints_file.empty()) {
    wp = std::make_unique<io::TextFile>(waypoints_file);
    wp->print("route,k,x,y,s\n");
  }
  fmt::print(out, "route,start,goal,length_m,timeout_s,waypoints\n");
  for (const maps::Route& r : routes) {
    fmt::print(out, "{},{},{},{:.2f},{:.2f},{}\n", r.name, r.start, r.goal, r.length, r.timeout_s,
               r.waypoints.size());
    if (wp)
      for (std::size_t k = 0; k < r.waypoints.size(); ++k)
        wp->print("{},{},{:.3f},{:.3f},{:.3f}\n", r.name, k, r.waypoints[k].x, r.waypoints[k].y,
                  r.waypoint_s[k]);
  }
  if (wp) wp->commit();
}

std::filesystem::path export_map(const std::string& map, const std::filesystem::path& dir) {
  const maps::RoadMap road_map = maps::load_road_map(maps::resolve_map(map));
  const maps::LaneGraph graph(road_map);
  std::filesystem::create_directories(dir);
  const std::string name = road_map.name;

  io::TextFile lanes(dir / (name + "_lanes.csv"));
  lanes.print("piece,kind,x,y\n");
  auto sample = [&](const maps::Piece& p, const std::string& id, const char* kind) {
    const int points = std::max(2, static_cast<int>(std::ceil(p.length / 1.0)) + 1);
    for (int k = 0; k < points; ++k) {
      const maps::Vec2 q = p.point(p.length * k / (points - 1));
      lanes.print("{},{},{:.3f},{:.3f}\n", id, kind, q.x, q.y);
    }
  };
  for (std::size_t l = 0; l < graph.lanes().size(); ++l)
    sample(graph.lanes()[l].piece, fmt::format("lane{}", l), "lane");
  for (std::size_t m = 0; m < graph.movements().size(); ++m) {
    const maps::Movement& mv = graph.movements()[m];
    sample(mv.piece, fmt::format("move{}", m),
           mv.turn == maps::Turn::kLeft    ? "left"
           : mv.turn == maps::Turn::kRight ? "right"
                                           : "straight");
  }

  io::TextFile curbs(dir / (name + "_curbs.csv"));
  curbs.print("x0,y0,x1,y1\n");
  for (const maps::Segment& s : maps::curb_segments(road_map))
    curbs.print("{:.3f},{:.3f},{:.3f},{:.3f}\n", s.a.x, s.a.y, s.b.x, s.b.y);

  io::TextFile spawns(dir / (name + "_spawns.csv"));
  spawns.print("index,x,y,yaw\n");
  for (std::size_t i = 0; i < road_map.spawn_points.size(); ++i) {
    const maps::Pose& p = road_map.spawn_points[i];
    spawns.print("{},{:.3f},{:.3f},{:.5f}\n", i, p.x, p.y, p.yaw);
  }

  io::TextFile routes(dir / (name + "_routes.csv"));
  routes.print("route,k,x,y\n");
  for (const maps::Route& r : graph.plan_routes(""))
    for (std::size_t k = 0; k < r.waypoints.size(); ++k)
      routes.print("{},{},{:.3f},{:.3f}\n", r.name, k, r.waypoints[k].x, r.waypoints[k].y);
  for (io::TextFile* f : {&lanes, &curbs, &spawns, &routes})
    f->commit();
  return dir / (name + ".png");
}

int run_traffic(const TrafficRunOptions& o) {
  const maps::RoadMap road_map = maps::load_road_map(maps::resolve_map(o.map));
  env::TrafficConfig config;
  config.worlds = o.worlds;
  config.vehicles = env::traffic_vehicles(o.traffic, road_map.name);
  const auto map = std::make_shared<const env::TrafficMap>(road_map, config);
  env::Traffic traffic(map, config);
  traffic.reset(o.seed);

  std::unique_ptr<io::TextFile> csv;
  const char* header = "step,collisions,respawns,goals,mean_speed,stopped,longest_stop_s\n";
  if (!o.csv.empty()) {
    csv = std::make_unique<io::TextFile>(o.csv);
    csv->print("{}", header);
  }
  std::unique_ptr<io::TextFile> boxes;  // opened first: a bad path fails before the run
  if (!o.boxes.empty()) boxes = std::make_unique<io::TextFile>(o.boxes);
  fmt::print(
      "{}: {} x {} vehicles ({}), {} steps of {} s, {} parking spawns, {} routes in the pool\n",
      road_map.name, o.worlds, config.vehicles, o.traffic, o.steps, env::CarModel::kDt,
      map->parking.size(), map->route_first.size());
  fmt::print("{}", header);
  const auto start = std::chrono::steady_clock::now();
  double speed_sum = 0;
  float longest = 0;
  const std::size_t every = std::max<std::size_t>(1, o.steps / 10);
  const auto& v = traffic.vehicles();
  for (std::size_t step = 1; step <= o.steps; ++step) {
    traffic.step();
    std::size_t stopped = 0;
    for (std::size_t i = 0; i < traffic.size(); ++i) {
      speed_sum += v.speed[i];
      longest = std::max(longest, v.stopped_steps[i]);
      stopped += v.active[i] != 0.0f && v.speed[i] < 0.1f;
    }
    if (step % every == 0 || step == o.steps) {
      const env::Traffic::Counters k = traffic.counters();
      const double mean =
          traffic.size() ? speed_sum / (double(step) * double(traffic.size())) : 0.0;
      const std::string row =
          fmt::format("{},{},{},{},{:.3f},{},{:.1f}\n", step, k.collisions, k.respawns, k.goals,
                      mean, stopped, longest * env::CarModel::kDt);
      fmt::print("{}", row);
      if (csv) csv->print("{}", row);
    }
  }
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  const env::Traffic::Counters k = traffic.counters();
  fmt::print(
      "{} vehicle-steps in {:.1f} s ({:.2f} M/s); {} collisions, {} watchdog respawns, {} goals\n",
      k.vehicle_steps, seconds, double(k.vehicle_steps) / seconds * 1e-6, k.collisions, k.respawns,
      k.goals);
  if (csv) csv->commit();
  if (boxes) {
    boxes->print("vehicle,cx,cy,hx,hy,half_length,half_width,speed\n");
    for (std::size_t i = 0; i < config.vehicles; ++i) {
      if (v.active[i] == 0.0f) continue;
      const env::OrientedBox& b = traffic.box(i);
      boxes->print("{},{},{},{},{},{},{},{}\n", i, b.cx, b.cy, b.hx, b.hy, b.half_length,
                   b.half_width, v.speed[i]);
    }
    boxes->commit();
  }
  return k.collisions == 0 ? 0 : 1;
}

}  // namespace mas
