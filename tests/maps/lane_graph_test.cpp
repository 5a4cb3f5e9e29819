// Tests of maps/lane_graph.hpp: the lanes and movements of both towns join up with the
// geometry the format defines, every spawn pose snaps into its lane, and every NoCrash route
// is found, legal, shortest and sampled as the header promises.
#include "maps/lane_graph.hpp"

#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <stdexcept>
#include <string>
#include <vector>

namespace {

using namespace mas::maps;

constexpr double kPi = std::numbers::pi;

RoadMap town(const std::string& name) {
  return load_road_map(resolve_map(name));
}

double dist(Vec2 a, Vec2 b) {
  return std::hypot(a.x - b.x, a.y - b.y);
}
double dist(Vec2 a, const Pose& p) {
  return std::hypot(a.x - p.x, a.y - p.y);
}

// Distance from q to a piece (line segment or circular arc), from its closed form.
double distance_to_piece(const Piece& p, Vec2 q) {
  const Vec2 end = p.point(p.length);
  double best = std::min(dist(q, p.start), dist(q, end));
  double s = 0;
  if (p.curvature == 0.0) {
    s = (q.x - p.start.x) * std::cos(p.heading) + (q.y - p.start.y) * std::sin(p.heading);
  } else {
    const double radius = 1.0 / p.curvature;  // signed: the centre is to the left when > 0
    const Vec2 c{p.start.x - radius * std::sin(p.heading),
                 p.start.y + radius * std::cos(p.heading)};
    const double a0 = std::atan2(p.start.y - c.y, p.start.x - c.x),
                 a = std::atan2(q.y - c.y, q.x - c.x);
    s = wrap_angle(a - a0) / p.curvature;
  }
  if (s >= 0.0 && s <= p.length) best = std::min(best, dist(q, p.point(s)));
  return best;
}

// A small synthetic map: four corner nodes `side` metres apart in a square.
RoadMap square_loop(double side) {
  RoadMap m;
  m.name = "square";
  m.nodes = {{0, 0}, {side, 0}, {side, side}, {0, side}};
  m.roads = {{0, 1}, {0, 3}, {1, 2}, {2, 3}};
  m.spawn_points = {{side / 2, -2.0, 0.0}};
  return m;
}

// Reference: the shortest route length from lane position a to lane position b, by
// Bellman-Ford over lane starts (independent of the planner's Dijkstra).
double reference_length(const LaneGraph& g, const LanePosition& a, const LanePosition& b) {
  const auto& lanes = g.lanes();
  const double s0 = std::clamp(a.s, 0.0, lanes[a.lane].piece.length);
  const double s1 = std::clamp(b.s, 0.0, lanes[b.lane].piece.length);
  if (a.lane == b.lane && s1 >= s0) return s1 - s0;
  const double inf = std::numeric_limits<double>::infinity();
  std::vector<double> to_start(lanes.size(), inf);  // metres from the end of lane a
  for (std::size_t m : g.movements_from(a.lane))
    to_start[g.movements()[m].to_lane] =
        std::min(to_start[g.movements()[m].to_lane], g.movements()[m].piece.length);
  for (std::size_t round = 0; round < lanes.size(); ++round)
    for (const Movement& m : g.movements())
      if (std::isfinite(to_start[m.from_lane]))
        to_start[m.to_lane] =
            std::min(to_start[m.to_lane],
                     to_start[m.from_lane] + lanes[m.from_lane].piece.length + m.piece.length);
  return lanes[a.lane].piece.length - s0 + to_start[b.lane] + s1;
}

// Asserts everything a route promises; `spacing` is the one it was planned with.
void check_route(const LaneGraph& g, const Route& r, double spacing) {
  const auto& lanes = g.lanes();
  const auto& moves = g.movements();
  REQUIRE(r.waypoints.size() >= 2);
  REQUIRE(r.waypoint_s.size() == r.waypoints.size());
  CHECK(r.length > 0.0);
  CHECK(r.waypoint_s.front() == 0.0);
  CHECK(r.waypoint_s.back() == doctest::Approx(r.length).epsilon(1e-12));
  CHECK(r.timeout_s == doctest::Approx(r.length * 0.72 + 20.0).epsilon(1e-12));
  CHECK(std::abs(r.timeout_s - (r.length * 0.72 + 20.0)) < 1e-9);

  // equal gaps along the curve, at most `spacing`, and the fewest such gaps
  const std::size_t gaps = r.waypoints.size() - 1;
  const double gap = r.length / static_cast<double>(gaps);
  CHECK(gap <= spacing + 1e-9);
  if (gaps > 1) CHECK(r.length / static_cast<double>(gaps - 1) > spacing);
  // A curve whose curvature is at most 1/r_min has chord >= 2 r_min sin(arc / (2 r_min)).
  const double r_min = g.map().junction_setback - g.map().lane_offset;
  const double min_chord = 2.0 * r_min * std::sin(gap / (2.0 * r_min));
  for (std::size_t k = 0; k < gaps; ++k) {
    const double ds = r.waypoint_s[k + 1] - r.waypoint_s[k];
    CHECK(ds > 0.0);
    CHECK(std::abs(ds - gap) < 1e-6);
    const double chord = dist(r.waypoints[k], r.waypoints[k + 1]);
    CHECK(chord <= spacing + 1e-9);
    CHECK(chord <= ds + 1e-9);
    if (gap <= kPi * r_min) CHECK(chord >= min_chord - 1e-9);
  }

  // the lanes and movements form a legal chain
  REQUIRE(!r.lanes.empty());
  REQUIRE(r.movements.size() + 1 == r.lanes.size());
  for (std::size_t k = 0; k < r.movements.size(); ++k) {
    const Movement& m = moves[r.movements[k]];
    CHECK(m.from_lane == r.lanes[k]);
    CHECK(m.to_lane == r.lanes[k + 1]);
    const auto& legal = g.movements_from(r.lanes[k]);
    CHECK(std::find(legal.begin(), legal.end(), r.movements[k]) != legal.end());
  }

  // every waypoint lies on a lane or movement of the route
  std::vector<const Piece*> pieces;
  for (std::size_t l : r.lanes)
    pieces.push_back(&lanes[l].piece);
  for (std::size_t m : r.movements)
    pieces.push_back(&moves[m].piece);
  for (const Vec2& w : r.waypoints) {
    double d = std::numeric_limits<double>::infinity();
    for (const Piece* p : pieces)
      d = std::min(d, distance_to_piece(*p, w));
    CHECK(d < 1e-6);
  }

  // it starts and ends where the poses snap, and its length is the shortest
  CHECK(dist(r.waypoints.front(), r.start_pose) < 2.0);
  CHECK(dist(r.waypoints.back(), r.goal_pose) < 2.0);
  const LanePosition a = g.snap(r.start_pose), b = g.snap(r.goal_pose);
  CHECK(r.lanes.front() == a.lane);
  CHECK(r.lanes.back() == b.lane);
  CHECK(dist(r.waypoints.front(),
             lanes[a.lane].piece.point(std::clamp(a.s, 0.0, lanes[a.lane].piece.length))) < 1e-9);
  CHECK(dist(r.waypoints.back(),
             lanes[b.lane].piece.point(std::clamp(b.s, 0.0, lanes[b.lane].piece.length))) < 1e-9);
  CHECK(std::abs(r.length - reference_length(g, a, b)) < 1e-9);
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 == 1 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

}  // namespace

TEST_CASE("wrap_angle maps every angle into (-pi, pi]") {
  CHECK(wrap_angle(0.5) == 0.5);
  CHECK(wrap_angle(kPi) == kPi);
  CHECK(wrap_angle(-kPi) == kPi);
  CHECK(wrap_angle(3.0 * kPi) == doctest::Approx(kPi));
  CHECK(wrap_angle(2.0 * kPi + 0.25) == doctest::Approx(0.25));
  CHECK(wrap_angle(-2.0 * kPi - 0.25) == doctest::Approx(-0.25));
  for (double a = -20.0; a <= 20.0; a += 0.37) {
    const double w = wrap_angle(a);
    CHECK(w > -kPi);
    CHECK(w <= kPi);
    const double turns = (a - w) / (2.0 * kPi);
    CHECK(std::abs(turns - std::round(turns)) < 1e-12);
  }
}

TEST_CASE("nocrash_timeout_s is the time at 5 km/h plus 20 s") {
  CHECK(nocrash_timeout_s(0.0) == 20.0);
  CHECK(nocrash_timeout_s(1000.0) == doctest::Approx(720.0 + 20.0));
  CHECK(nocrash_timeout_s(5000.0) == doctest::Approx(3600.0 + 20.0));
}

TEST_CASE("a piece's point and heading follow the straight line or the arc") {
  const Piece line{{1.0, 2.0}, kPi / 2, 10.0, 0.0};
  CHECK(line.point(3.0).x == doctest::Approx(1.0));
  CHECK(line.point(3.0).y == doctest::Approx(5.0));
  // a left quarter circle of radius 4 from the origin heading +x ends at (4, 4) heading +y
  const Piece arc{{0.0, 0.0}, 0.0, 0.5 * kPi * 4.0, 0.25};
  CHECK(arc.point(arc.length).x == doctest::Approx(4.0));
  CHECK(arc.point(arc.length).y == doctest::Approx(4.0));
  CHECK(arc.heading_at(arc.length) == doctest::Approx(kPi / 2));
  for (double s = 0; s <= arc.length; s += 0.5)
    CHECK(dist(arc.point(s), Vec2{0.0, 4.0}) == doctest::Approx(4.0));
}

TEST_CASE("every lane of both towns lies lane_offset right of its road between the setbacks") {
  for (const std::string name : {"town01", "town02"}) {
    CAPTURE(name);
    const LaneGraph g(town(name));
    const RoadMap& m = g.map();
    REQUIRE(g.lanes().size() == 2 * m.roads.size());
    for (const Lane& lane : g.lanes()) {
      const Vec2 a = m.nodes[lane.from], b = m.nodes[lane.to];
      const double len = dist(a, b);
      const Vec2 u{(b.x - a.x) / len, (b.y - a.y) / len};
      CHECK(m.roads[lane.road] ==
            std::array<std::size_t, 2>{std::min(lane.from, lane.to), std::max(lane.from, lane.to)});
      CHECK(lane.piece.curvature == 0.0);
      CHECK(std::abs(lane.piece.length - (len - 2.0 * m.junction_setback)) < 1e-9);
      CHECK(std::abs(wrap_angle(lane.piece.heading - std::atan2(u.y, u.x))) < 1e-12);
      const Vec2 want{a.x + m.junction_setback * u.x + m.lane_offset * u.y,
                      a.y + m.junction_setback * u.y - m.lane_offset * u.x};
      CHECK(dist(lane.piece.start, want) < 1e-9);
    }
  }
}

TEST_CASE(
    "every movement joins its incoming lane's end to its outgoing lane's start, with no U-turns") {
  for (const std::string name : {"town01", "town02"}) {
    CAPTURE(name);
    const LaneGraph g(town(name));
    const RoadMap& m = g.map();
    const double setback = m.junction_setback, offset = m.lane_offset;
    std::vector<std::size_t> degree(m.nodes.size(), 0);
    for (const auto& r : m.roads)
      ++degree[r[0]], ++degree[r[1]];

    for (std::size_t l = 0; l < g.lanes().size(); ++l) {
      // one movement to every other road at the node
      CHECK(g.movements_from(l).size() == degree[g.lanes()[l].to] - 1);
      for (std::size_t id : g.movements_from(l))
        CHECK(g.movements()[id].from_lane == l);
    }
    std::size_t left = 0, right = 0, straight = 0;
    for (const Movement& mv : g.movements()) {
      const Lane &in = g.lanes()[mv.from_lane], &out = g.lanes()[mv.to_lane];
      CHECK(mv.node == in.to);
      CHECK(out.from == in.to);
      CHECK(in.road != out.road);
      CHECK(dist(mv.piece.start, in.piece.point(in.piece.length)) < 1e-9);
      CHECK(std::abs(wrap_angle(mv.piece.heading - in.piece.heading)) < 1e-9);
      CHECK(dist(mv.piece.point(mv.piece.length), out.piece.start) < 1e-9);
      CHECK(std::abs(wrap_angle(mv.piece.heading_at(mv.piece.length) - out.piece.heading)) < 1e-9);
      const double turn = wrap_angle(out.piece.heading - in.piece.heading);
      switch (mv.turn) {
        case Turn::kRight:
          ++right;
          CHECK(turn == doctest::Approx(-kPi / 2));
          CHECK(std::abs(-1.0 / mv.piece.curvature - (setback - offset)) < 1e-12);
          CHECK(std::abs(mv.piece.length - 0.5 * kPi * (setback - offset)) < 1e-12);
          break;
        case Turn::kLeft:
          ++left;
          CHECK(turn == doctest::Approx(kPi / 2));
          CHECK(std::abs(1.0 / mv.piece.curvature - (setback + offset)) < 1e-12);
          CHECK(std::abs(mv.piece.length - 0.5 * kPi * (setback + offset)) < 1e-12);
          break;
        case Turn::kStraight:
          ++straight;
          CHECK(std::abs(turn) < 1e-12);
          CHECK(mv.piece.curvature == 0.0);
          CHECK(std::abs(mv.piece.length - 2.0 * setback) < 1e-12);
          break;
      }
    }
    // Each T junction has 2 straight, 2 left and 2 right movements; each corner 1 left, 1 right.
    const auto t_junctions = static_cast<std::size_t>(std::count(degree.begin(), degree.end(), 3));
    const auto corners = static_cast<std::size_t>(std::count(degree.begin(), degree.end(), 2));
    CHECK(t_junctions + corners == m.nodes.size());
    CHECK(straight == 2 * t_junctions);
    CHECK(left == 2 * t_junctions + corners);
    CHECK(right == 2 * t_junctions + corners);
  }
}

TEST_CASE("every spawn pose of both towns snaps inside its lane, heading along it") {
  for (const std::string name : {"town01", "town02"}) {
    CAPTURE(name);
    const LaneGraph g(town(name));
    const RoadMap& m = g.map();
    std::vector<double> lateral;
    for (std::size_t i = 0; i < m.spawn_points.size(); ++i) {
      CAPTURE(i);
      const LanePosition p = g.snap(m.spawn_points[i]);
      const Lane& lane = g.lanes()[p.lane];
      CHECK(std::abs(p.lateral) < 0.5 * m.lane_width);
      CHECK(p.s >= 0.0);
      CHECK(p.s <= lane.piece.length);
      CHECK(std::abs(p.heading_error) < 1e-6);
      // s and lateral are the pose's coordinates in the lane's frame
      const Vec2 at = lane.piece.point(p.s);
      const Vec2 back{at.x - p.lateral * std::sin(lane.piece.heading),
                      at.y + p.lateral * std::cos(lane.piece.heading)};
      CHECK(dist(back, m.spawn_points[i]) < 1e-9);
      lateral.push_back(std::abs(p.lateral));
    }
    MESSAGE(name << ": |lateral| of the " << lateral.size()
                 << " spawn poses from their lane centres: median " << median(lateral) << " m, max "
                 << *std::max_element(lateral.begin(), lateral.end()) << " m");
  }
}

TEST_CASE("snap picks the nearest lane heading the pose's way, measured within the lane's extent") {
  const LaneGraph g(square_loop(100.0));
  // the bottom road (y = 0): eastbound lane at y = -2, westbound at y = +2
  const LanePosition east =
      g.snap({30.0, 1.5, 0.0});  // nearer the westbound lane, but heading east
  CHECK(g.lanes()[east.lane].piece.heading == doctest::Approx(0.0));
  CHECK(east.lateral == doctest::Approx(3.5));
  CHECK(east.s == doctest::Approx(30.0 - 6.5));
  const LanePosition west = g.snap({30.0, 1.5, kPi});
  CHECK(std::abs(wrap_angle(g.lanes()[west.lane].piece.heading - kPi)) < 1e-12);
  CHECK(west.lateral == doctest::Approx(0.5));
  // 44 degrees off still snaps, with its heading error
  const LanePosition skew = g.snap({30.0, -2.0, 44.0 * kPi / 180.0});
  CHECK(skew.heading_error == doctest::Approx(44.0 * kPi / 180.0));
}

TEST_CASE("snap throws naming the map when no lane heads that way") {
  const LaneGraph g(town("town02"));
  const Pose p = g.map().spawn_points[0];
  CHECK_THROWS_WITH_AS(g.snap({p.x, p.y, kPi / 4}), doctest::Contains("town02"),
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(g.snap({p.x, p.y, -3.0 * kPi / 4}), doctest::Contains("no lane heads"),
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(g.plan({p.x, p.y, kPi / 4}, p), doctest::Contains("town02"),
                       std::invalid_argument);
}

TEST_CASE("every NoCrash route of both towns is found, legal, shortest and evenly sampled") {
  struct Town {
    std::string name, split, other;
  };
  for (const Town& t : {Town{"town01", "train", "test"}, Town{"town02", "test", "train"}}) {
    CAPTURE(t.name);
    const LaneGraph g(town(t.name));
    const std::vector<Route> routes = g.plan_routes(t.split);
    REQUIRE(routes.size() == 25);
    CHECK(g.plan_routes(t.other).empty());
    CHECK(g.plan_routes("").size() == 25);
    for (std::size_t i = 0; i < routes.size(); ++i) {
      const Route& r = routes[i];
      CAPTURE(r.name);
      const RouteSpec& spec = g.map().routes[i];
      CHECK(r.name == spec.name);
      CHECK(r.start == spec.start);
      CHECK(r.goal == spec.goal);
      CHECK(r.start_pose.x == g.map().spawn_points[spec.start].x);
      CHECK(r.goal_pose.y == g.map().spawn_points[spec.goal].y);
      check_route(g, r, 2.0);
    }
  }
}

TEST_CASE("a route keeps its promises at any waypoint spacing") {
  const LaneGraph g(town("town01"));
  const RouteSpec& spec = g.map().routes[3];
  const Route base = g.plan_spawns(spec.start, spec.goal);
  for (double spacing : {0.25, 0.5, 1.0, 3.7, 10.0, 1e4}) {
    CAPTURE(spacing);
    const Route r = g.plan_spawns(spec.start, spec.goal, spacing);
    CHECK(std::abs(r.length - base.length) < 1e-9);
    CHECK(r.waypoints.size() ==
          static_cast<std::size_t>(std::max(1.0, std::ceil(r.length / spacing - 1e-9))) + 1);
    check_route(g, r, spacing);
  }
  CHECK_THROWS_AS(g.plan_spawns(spec.start, spec.goal, 0.0), std::invalid_argument);
  CHECK_THROWS_AS(g.plan_spawns(spec.start, spec.goal, -1.0), std::invalid_argument);
  CHECK_THROWS_AS(g.plan_spawns(spec.start, spec.goal, std::numeric_limits<double>::quiet_NaN()),
                  std::invalid_argument);
  CHECK_THROWS_WITH_AS(g.plan_spawns(0, g.map().spawn_points.size()), doctest::Contains("town01"),
                       std::invalid_argument);
}

TEST_CASE(
    "on a square loop a goal just behind the start drives round the loop, one ahead goes "
    "straight") {
  const double side = 100.0;
  const LaneGraph g(square_loop(side));
  const RoadMap& m = g.map();
  const double lane_length = side - 2.0 * m.junction_setback;
  // The counter-clockwise lanes (right of their heading, outside the square) turn left at
  // every corner: radius setback + offset, a quarter circle each.
  const double loop = 4.0 * lane_length + 4.0 * 0.5 * kPi * (m.junction_setback + m.lane_offset);
  const Pose start{50.0, -2.0, 0.0};

  const double gap = 5.0;
  const Route round = g.plan(start, {50.0 - gap, -2.0, 0.0});
  CHECK(std::abs(round.length - (loop - gap)) < 1e-9);
  REQUIRE(round.lanes.size() == 5);
  CHECK(round.lanes.front() == round.lanes.back());
  for (std::size_t id : round.movements)
    CHECK(g.movements()[id].turn == Turn::kLeft);
  check_route(g, round, 2.0);

  const Route ahead = g.plan(start, {50.0 + 20.0, -2.0, 0.0});
  CHECK(std::abs(ahead.length - 20.0) < 1e-9);
  CHECK(ahead.lanes.size() == 1);
  CHECK(ahead.movements.empty());
  CHECK(ahead.waypoints.size() == 11);
  check_route(g, ahead, 2.0);

  // the clockwise way round turns right at every corner: radius setback - offset
  const Route cw = g.plan({50.0, 2.0, kPi}, {50.0 + gap, 2.0, kPi});
  CHECK(std::abs(cw.length - (4.0 * lane_length + 2.0 * kPi * (m.junction_setback - m.lane_offset) -
                              gap)) < 1e-9);
  for (std::size_t id : cw.movements)
    CHECK(g.movements()[id].turn == Turn::kRight);
  check_route(g, cw, 2.0);

  // a start and goal at the same spot: a route of length 0 with both ends at it
  const Route same = g.plan(start, start);
  CHECK(same.length == 0.0);
  CHECK(same.waypoints.size() == 2);

  // poses beyond the lane's ends are clamped onto it
  const Route past = g.plan({1.0, -2.0, 0.0}, {side - 1.0, -2.0, 0.0});
  CHECK(std::abs(past.length - lane_length) < 1e-9);
}

TEST_CASE("a goal that only a U-turn reaches cannot be planned, and plan says so") {
  // one road between two dead ends: the eastbound lane never becomes the westbound one
  RoadMap m;
  m.name = "dead-end";
  m.nodes = {{0, 0}, {100, 0}};
  m.roads = {{0, 1}};
  m.spawn_points = {{50, -2, 0}, {50, 2, kPi}};
  const LaneGraph g(m);
  CHECK(g.movements().empty());
  CHECK_THROWS_WITH_AS(g.plan_spawns(0, 1), doctest::Contains("dead-end: no legal route"),
                       std::invalid_argument);
  CHECK(g.plan({20, -2, 0}, {80, -2, 0}).length == doctest::Approx(60.0));
}

TEST_CASE("a spawn point farther than a lane width from every lane heading its way is refused") {
  RoadMap m = square_loop(100.0);
  m.spawn_points.push_back({50.0, 50.0, 0.0});  // in the middle of the block
  CHECK_THROWS_WITH_AS(LaneGraph{m}, doctest::Contains("spawn_points[1]"), std::invalid_argument);
}
