#pragma once
// The lane graph of a road map, and the global planner over it.
//
// Every two-way road carries two lanes, one per direction, each a straight piece along the
// road's centreline shifted lane_offset to the right of its heading, ending junction_setback
// from either node. Inside a junction, movements join the end of an incoming lane to the start
// of an outgoing one: a straight piece through it, a right turn of radius
// setback - lane_offset (4.5 m in the shipped towns) or a left turn of radius
// setback + lane_offset (8.5 m). U-turns are not legal movements.
//
// The planner (Dijkstra over lanes) turns a start and a goal pose into a route: waypoints
// about 2 m apart along the lane centres, its length and the NoCrash timeout.

#include "maps/road_map.hpp"

#include <cstddef>
#include <string>
#include <vector>

namespace mas::maps {

// A curve of constant curvature: a straight line (curvature 0) or a circular arc
// (curvature > 0 turns left). point(s) is the position after arclength s in [0, length].
struct Piece {
  Vec2 start;
  double heading = 0;    // radians, at s = 0
  double length = 0;     // m
  double curvature = 0;  // 1/m, signed

  Vec2 point(double s) const;
  double heading_at(double s) const { return heading + curvature * s; }
};

enum class Turn { kStraight, kLeft, kRight };

struct Lane {
  std::size_t road = 0;
  std::size_t from = 0, to = 0;  // node ids, in driving direction
  Piece piece;
};

struct Movement {
  std::size_t node = 0;
  std::size_t from_lane = 0, to_lane = 0;
  Turn turn = Turn::kStraight;
  Piece piece;
};

// Where a pose sits on its lane.
struct LanePosition {
  std::size_t lane = 0;
  double s = 0;              // m along the lane piece, unclamped
  double lateral = 0;        // m from the lane centre, positive to the left
  double heading_error = 0;  // radians, pose yaw minus lane heading, in (-pi, pi]
};

struct Route {
  std::string name;
  std::size_t start = 0, goal = 0;     // spawn-point ids (when planned from spawn points)
  Pose start_pose, goal_pose;          // the poses as given
  std::vector<Vec2> waypoints;         // (n) along the lane centres, equally spaced, ends included
  std::vector<double> waypoint_s;      // (n) arclength of each waypoint from the start
  double length = 0;                   // m, start to goal along the lanes
  double timeout_s = 0;                // NoCrash: the time to drive it at 5 km/h, plus 20 s
  std::vector<std::size_t> lanes;      // lanes driven, in order
  std::vector<std::size_t> movements;  // movements taken, in order: lanes[k] -> lanes[k + 1]
};

// NoCrash's timeout for a route of length_m metres: (d / 1000) / 5 * 3600 + 20 seconds.
double nocrash_timeout_s(double length_m);

class LaneGraph {
 public:
  explicit LaneGraph(const RoadMap& map);

  const RoadMap& map() const { return map_; }
  const std::vector<Lane>& lanes() const { return lanes_; }
  const std::vector<Movement>& movements() const { return movements_; }
  // Ids of the movements that leave lane l at its end node.
  const std::vector<std::size_t>& movements_from(std::size_t lane) const { return from_[lane]; }

  // The lane whose heading is within 45 degrees of the pose's and whose centre is nearest,
  // measured within the lane's extent. Throws std::invalid_argument if no lane heads that way.
  LanePosition snap(const Pose& pose) const;

  // The shortest legal route from start to goal, both snapped to their lanes, sampled every
  // `spacing` metres or a little less. Throws std::invalid_argument when the goal cannot be
  // reached.
  Route plan(const Pose& start, const Pose& goal, double spacing = 2.0) const;
  // The route between two spawn points of the map.
  Route plan_spawns(std::size_t start, std::size_t goal, double spacing = 2.0) const;
  // Every route of the map whose split is `split` (all of them for "").
  std::vector<Route> plan_routes(const std::string& split, double spacing = 2.0) const;

 private:
  RoadMap map_;
  std::vector<Lane> lanes_;
  std::vector<Movement> movements_;
  std::vector<std::vector<std::size_t>> from_;
};

// Wraps an angle into (-pi, pi].
double wrap_angle(double a);

}  // namespace mas::maps
