#include "maps/lane_graph.hpp"

#include <fmt/core.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <queue>
#include <stdexcept>

namespace mas::maps {

namespace {

constexpr double kPi = std::numbers::pi;

Vec2 unit(double heading) {
  return {std::cos(heading), std::sin(heading)};
}
double dot(Vec2 a, Vec2 b) {
  return a.x * b.x + a.y * b.y;
}
double cross(Vec2 a, Vec2 b) {
  return a.x * b.y - a.y * b.x;
}
Vec2 sub(Vec2 a, Vec2 b) {
  return {a.x - b.x, a.y - b.y};
}

// A part [s0, s1] of a piece, as a route is made of.
struct Span {
  const Piece* piece;
  double s0, s1;
};

}  // namespace

double wrap_angle(double a) {
  a = std::remainder(a, 2.0 * kPi);
  return a <= -kPi ? a + 2.0 * kPi : a;
}

double nocrash_timeout_s(double length_m) {
  return length_m / 1000.0 / 5.0 * 3600.0 + 20.0;
}

Vec2 Piece::point(double s) const {
  if (std::abs(curvature) < 1e-12)
    return {start.x + s * std::cos(heading), start.y + s * std::sin(heading)};
  const double h1 = heading + curvature * s;
  return {start.x + (std::sin(h1) - std::sin(heading)) / curvature,
          start.y - (std::cos(h1) - std::cos(heading)) / curvature};
}

LaneGraph::LaneGraph(const RoadMap& map) : map_(map) {
  const double setback = map_.junction_setback, offset = map_.lane_offset;
  for (std::size_t k = 0; k < map_.roads.size(); ++k) {
    const auto [a, b] = map_.roads[k];
    for (auto [from, to] : {std::pair{a, b}, std::pair{b, a}}) {
      const Vec2 p0 = map_.nodes[from], p1 = map_.nodes[to];
      const double length = std::hypot(p1.x - p0.x, p1.y - p0.y);
      const Vec2 u{(p1.x - p0.x) / length, (p1.y - p0.y) / length};
      const Vec2 right{u.y, -u.x};
      Lane lane;
      lane.road = k;
      lane.from = from;
      lane.to = to;
      lane.piece.start = {p0.x + setback * u.x + offset * right.x,
                          p0.y + setback * u.y + offset * right.y};
      lane.piece.heading = std::atan2(u.y, u.x);
      lane.piece.length = length - 2.0 * setback;
      lanes_.push_back(lane);
    }
  }
  from_.resize(lanes_.size());
  std::vector<std::vector<std::size_t>> leaving(map_.nodes.size());  // lanes starting at a node
  for (std::size_t l = 0; l < lanes_.size(); ++l)
    leaving[lanes_[l].from].push_back(l);
  for (std::size_t in = 0; in < lanes_.size(); ++in) {
    for (std::size_t out : leaving[lanes_[in].to]) {
      const Lane &li = lanes_[in], &lo = lanes_[out];
      if (lo.road == li.road) continue;  // a U-turn
      const Vec2 di = unit(li.piece.heading), d_out = unit(lo.piece.heading);
      Movement m;
      m.node = li.to;
      m.from_lane = in;
      m.to_lane = out;
      m.piece.start = li.piece.point(li.piece.length);
      m.piece.heading = li.piece.heading;
      const double turn = cross(di, d_out);
      if (turn > 0.5) {
        m.turn = Turn::kLeft;
        m.piece.curvature = 1.0 / (setback + offset);
        m.piece.length = 0.5 * kPi * (setback + offset);
      } else if (turn < -0.5) {
        m.turn = Turn::kRight;
        m.piece.curvature = -1.0 / (setback - offset);
        m.piece.length = 0.5 * kPi * (setback - offset);
      } else {
        m.turn = Turn::kStraight;
        m.piece.length = 2.0 * setback;
      }
      from_[in].push_back(movements_.size());
      movements_.push_back(m);
    }
  }
  for (std::size_t i = 0; i < map_.spawn_points.size(); ++i) {
    const Pose& p = map_.spawn_points[i];
    const LanePosition at = snap(p);
    const double length = lanes_[at.lane].piece.length;
    const double beyond = at.s < 0 ? -at.s : at.s > length ? at.s - length : 0.0;
    if (std::hypot(beyond, at.lateral) > map_.lane_width)
      throw std::invalid_argument(
          fmt::format("{}: spawn_points[{}]: ({:.2f}, {:.2f}) is {:.2f} m from the nearest lane "
                      "heading its way (at most "
                      "lane_width {} m)",
                      map_.name, i, p.x, p.y, std::hypot(beyond, at.lateral), map_.lane_width));
  }
}

LanePosition LaneGraph::snap(const Pose& pose) const {
  LanePosition best;
  double best_distance = std::numeric_limits<double>::infinity();
  for (std::size_t l = 0; l < lanes_.size(); ++l) {
    const Piece& p = lanes_[l].piece;
    const double heading_error = wrap_angle(pose.yaw - p.heading);
    if (std::abs(heading_error) >= 0.25 * kPi) continue;
    const Vec2 u = unit(p.heading), rel = sub({pose.x, pose.y}, p.start);
    const double s = dot(rel, u), lateral = cross(u, rel);
    const double beyond = s < 0 ? -s : s > p.length ? s - p.length : 0.0;
    const double distance = std::hypot(beyond, lateral);
    if (distance < best_distance) {
      best_distance = distance;
      best = {l, s, lateral, heading_error};
    }
  }
  if (!std::isfinite(best_distance))
    throw std::invalid_argument(
        fmt::format("{}: no lane heads along the pose ({:.2f}, {:.2f}, {:.1f} deg)", map_.name,
                    pose.x, pose.y, pose.yaw * 180.0 / kPi));
  return best;
}

Route LaneGraph::plan(const Pose& start, const Pose& goal, double spacing) const {
  if (!(spacing > 0.0))
    throw std::invalid_argument(fmt::format("waypoint spacing must be positive, got {}", spacing));
  const LanePosition a = snap(start), b = snap(goal);
  const double s0 = std::clamp(a.s, 0.0, lanes_[a.lane].piece.length);
  const double s1 = std::clamp(b.s, 0.0, lanes_[b.lane].piece.length);
  Route route;
  route.start_pose = start;
  route.goal_pose = goal;
  std::vector<Span> spans;
  if (a.lane == b.lane && s1 >= s0) {
    route.lanes = {a.lane};
    spans.push_back({&lanes_[a.lane].piece, s0, s1});
  } else {
    // Dijkstra over lanes: cost[l] = metres driven to the start of lane l. The start lane is
    // left at its end; it is a target again only by driving round a loop.
    const double inf = std::numeric_limits<double>::infinity();
    std::vector<double> cost(lanes_.size(), inf);
    std::vector<std::size_t> via(lanes_.size(), 0);  // movement that reached lane l
    std::vector<char> from_start(lanes_.size(), 0);  // ...straight from the start lane
    using Item = std::pair<double, std::size_t>;
    std::priority_queue<Item, std::vector<Item>, std::greater<>> queue;
    const double leave = lanes_[a.lane].piece.length - s0;
    for (std::size_t m : from_[a.lane]) {
      const std::size_t l = movements_[m].to_lane;
      const double c = leave + movements_[m].piece.length;
      if (c < cost[l]) {
        cost[l] = c;
        via[l] = m;
        from_start[l] = 1;
        queue.push({c, l});
      }
    }
    while (!queue.empty()) {
      const auto [c, l] = queue.top();
      queue.pop();
      if (c > cost[l]) continue;
      if (l == b.lane) break;
      for (std::size_t m : from_[l]) {
        const std::size_t next = movements_[m].to_lane;
        const double nc = c + lanes_[l].piece.length + movements_[m].piece.length;
        if (nc < cost[next]) {
          cost[next] = nc;
          via[next] = m;
          from_start[next] = 0;
          queue.push({nc, next});
        }
      }
    }
    if (!std::isfinite(cost[b.lane]))
      throw std::invalid_argument(
          fmt::format("{}: no legal route from lane {} to lane {}", map_.name, a.lane, b.lane));
    std::vector<std::size_t> moves;
    for (std::size_t l = b.lane;;) {
      moves.push_back(via[l]);
      if (from_start[l]) break;
      l = movements_[via[l]].from_lane;
    }
    std::reverse(moves.begin(), moves.end());
    route.movements = moves;
    route.lanes = {a.lane};
    spans.push_back({&lanes_[a.lane].piece, s0, lanes_[a.lane].piece.length});
    for (std::size_t k = 0; k < moves.size(); ++k) {
      const Movement& m = movements_[moves[k]];
      spans.push_back({&m.piece, 0.0, m.piece.length});
      route.lanes.push_back(m.to_lane);
      const Piece& next = lanes_[m.to_lane].piece;
      spans.push_back({&next, 0.0, k + 1 == moves.size() ? s1 : next.length});
    }
  }
  for (const Span& sp : spans)
    route.length += sp.s1 - sp.s0;
  route.timeout_s = nocrash_timeout_s(route.length);

  const auto segments =
      static_cast<std::size_t>(std::max(1.0, std::ceil(route.length / spacing - 1e-9)));
  const double step = route.length / static_cast<double>(segments);
  std::size_t k = 0;
  double done = 0.0;  // arclength of the spans before spans[k]
  for (std::size_t w = 0; w <= segments; ++w) {
    const double s = w == segments ? route.length : static_cast<double>(w) * step;
    while (k + 1 < spans.size() && s > done + (spans[k].s1 - spans[k].s0)) {
      done += spans[k].s1 - spans[k].s0;
      ++k;
    }
    const double local = std::min(spans[k].s0 + (s - done), spans[k].s1);
    route.waypoints.push_back(spans[k].piece->point(local));
    route.waypoint_s.push_back(s);
  }
  return route;
}

Route LaneGraph::plan_spawns(std::size_t start, std::size_t goal, double spacing) const {
  if (start >= map_.spawn_points.size() || goal >= map_.spawn_points.size())
    throw std::invalid_argument(fmt::format("{}: spawn points {} and {} (the map has {})",
                                            map_.name, start, goal, map_.spawn_points.size()));
  Route r = plan(map_.spawn_points[start], map_.spawn_points[goal], spacing);
  r.start = start;
  r.goal = goal;
  return r;
}

std::vector<Route> LaneGraph::plan_routes(const std::string& split, double spacing) const {
  std::vector<Route> routes;
  for (const RouteSpec& spec : map_.routes) {
    if (!split.empty() && spec.split != split) continue;
    Route r = plan_spawns(spec.start, spec.goal, spacing);
    r.name = spec.name;
    routes.push_back(std::move(r));
  }
  return routes;
}

}  // namespace mas::maps
