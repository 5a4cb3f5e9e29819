#include "batch_env/car.hpp"

#include "batch_env/car_internal.hpp"

#include "batch_env/rng_purpose.hpp"
#include "simd/parallel.hpp"

#include <fmt/core.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <optional>
#include <stdexcept>

namespace mas::env {

namespace {

// Cars per ray packet, and so the unit in which cars are observed.
constexpr std::size_t kRayBlock = maps::RayPacket16::kRays;

using simd::Batch;
using simd::Mask;
using BatchI = simd::BatchI32;
using simd::BatchU32;
using M = CarModel;
using namespace car_internal;

// The desired speed of action a in [-1, 1]: 0 at -1, v0 at 0, v_max at +1, linear between.
Batch desired_speed(Batch a, float v0) {
  return xsimd::select(a < Batch(0.0f), (a + Batch(1.0f)) * Batch(v0),
                       Batch(v0) + a * Batch(M::kSpeedMax - v0));
}

// Lane i: whether point (px, py) lies on the road, by the raster's cell of it (off outside).
Mask on_road(const maps::RoadMask& m, Batch px, Batch py) {
  const Batch fx = (px - Batch(m.origin_x)) * Batch(m.inv_cell);
  const Batch fy = (py - Batch(m.origin_y)) * Batch(m.inv_cell);
  const Mask inside = (fx >= Batch(0.0f)) & (fy >= Batch(0.0f)) &
                      (fx < Batch(static_cast<float>(m.width))) &
                      (fy < Batch(static_cast<float>(m.height)));
  const BatchI ix = xsimd::batch_cast<int32_t>(xsimd::select(inside, fx, Batch(0.0f)));
  const BatchI iy = xsimd::batch_cast<int32_t>(xsimd::select(inside, fy, Batch(0.0f)));
  const BatchI cell = iy * BatchI(m.width) + ix;
  const BatchU32 word = simd::gather(m.words.data(), cell >> 5);
  const BatchU32 bit = (word >> xsimd::bitwise_cast<BatchU32>(cell & BatchI(31))) & BatchU32(1u);
  return inside & (xsimd::batch_cast<float>(xsimd::bitwise_cast<BatchI>(bit)) != Batch(0.0f));
}

Batch gather(const std::vector<float>& v, BatchI index) {
  return simd::gather(v.data(), index);
}
BatchI to_index(Batch x) {
  return xsimd::batch_cast<int32_t>(x);
}

// Where a car is on its route, and what it sees of it (everything but the rays).
struct Track {
  Batch cx, cy, hx, hy;     // body centre, heading
  Batch lateral, progress;  // m
  Batch phi_near, phi_far;  // rad
  Mask at_goal, off_road;
};

// Advances `waypoint` past the route segments the body centre has left (at most
// kMaxAdvance) and measures the car against its route.
Track track(const CarWorld& w, Batch x, Batch y, Batch yaw, Batch route, Batch& waypoint) {
  Track t;
  t.hx = xsimd::cos(yaw);
  t.hy = xsimd::sin(yaw);
  t.cx = x + Batch(kHalfWheelbase) * t.hx;
  t.cy = y + Batch(kHalfWheelbase) * t.hy;
  const BatchI r = to_index(route);
  const Batch begin = gather(w.route_begin, r), last = gather(w.route_last, r);
  Batch ax, ay, ex, ey, along, len2;
  for (int k = 0;; ++k) {
    const BatchI ia = to_index(begin + waypoint);
    ax = gather(w.waypoint_x, ia);
    ay = gather(w.waypoint_y, ia);
    ex = gather(w.waypoint_x, ia + BatchI(1)) - ax;
    ey = gather(w.waypoint_y, ia + BatchI(1)) - ay;
    along = (t.cx - ax) * ex + (t.cy - ay) * ey;
    len2 = ex * ex + ey * ey;
    if (k == M::kMaxAdvance) break;
    const Mask advance = (along > len2) & (waypoint + Batch(1.0f) < last);
    if (!xsimd::any(advance)) break;
    waypoint = waypoint + xsimd::select(advance, Batch(1.0f), Batch(0.0f));
  }
  const Batch seg = xsimd::sqrt(len2);
  t.lateral = (ex * (t.cy - ay) - ey * (t.cx - ax)) / seg;
  const Batch frac = xsimd::clip(along / len2, Batch(0.0f), Batch(1.0f));
  t.progress = gather(w.waypoint_s, to_index(begin + waypoint)) + frac * seg;
  Batch sum_near(0.0f), sum_far(0.0f);
  for (int j = 1; j <= 10; ++j) {
    const BatchI iw = to_index(begin + xsimd::min(waypoint + Batch(static_cast<float>(j)), last));
    const Batch dx = gather(w.waypoint_x, iw) - t.cx, dy = gather(w.waypoint_y, iw) - t.cy;
    const Batch e = xsimd::atan2(t.hx * dy - t.hy * dx, t.hx * dx + t.hy * dy);
    (j <= 5 ? sum_near : sum_far) += e;
  }
  t.phi_near = sum_near * Batch(0.2f);
  t.phi_far = sum_far * Batch(0.2f);
  const Batch gx = gather(w.route_goal_x, r) - t.cx, gy = gather(w.route_goal_y, r) - t.cy;
  t.at_goal = gx * gx + gy * gy < Batch(kGoalRadius2);
  auto body_on_road = [&](std::size_t k) {
    const Batch a(kBodyPoints[k][0]), b(kBodyPoints[k][1]);
    return on_road(w.mask, t.cx + a * t.hx - b * t.hy, t.cy + a * t.hy + b * t.hx);
  };
  Mask on = body_on_road(0);
  for (std::size_t k = 1; k < kBodyPoints.size(); ++k)
    on = on & body_on_road(k);
  t.off_road = ~on;
  return t;
}

// The vehicle over one step of kDt, per lane: the controls (steering rate-limited toward
// its target, a PID on the speed error with the derivative on the measurement) and the
// motion along the arc of constant steer for the step's mean speed; past the tyres' grip
// the car runs wide, on the arc whose lateral acceleration is the grip limit.
struct VehicleStep {
  Batch steer, integral, speed;  // the controls' state after the step
  Batch x, y, yaw;               // the rear axle and heading (in [-pi, pi)) after it
};

VehicleStep vehicle_step(Batch x, Batch y, Batch yaw, Batch v, Batch v_prev, Batch steer,
                         Batch integral, Batch a0, Batch a1, float v0) {
  const Batch zero(0.0f), one(1.0f);
  VehicleStep next;
  const Batch steer_target = xsimd::clip(a0, -one, one) * Batch(M::kSteerMax);
  next.steer = steer + xsimd::clip(steer_target - steer, Batch(-kSteerStep), Batch(kSteerStep));
  const Batch error = desired_speed(xsimd::clip(a1, -one, one), v0) - v;
  const Batch resistance =
      xsimd::select(v > zero, Batch(M::kRolling) + Batch(M::kDrag) * v * v, zero);
  const Batch u_raw = Batch(M::kKp) * error + Batch(M::kKi) * integral -
                      Batch(M::kKd) * ((v - v_prev) * Batch(kInvDt)) +
                      resistance * Batch(kInvAccelMax);
  const Batch u = xsimd::clip(u_raw, -one, one);
  next.integral =
      xsimd::select((xsimd::abs(u_raw) < one) & (xsimd::abs(error) < Batch(M::kIntegralBand)),
                    integral + error * Batch(M::kDt), integral);
  const Batch accel =
      xsimd::select(u > zero, u * Batch(M::kAccelMax), u * Batch(M::kBrakeMax)) - resistance;
  next.speed = xsimd::max(zero, v + accel * Batch(M::kDt));

  const Batch ds = (v + next.speed) * Batch(0.5f * M::kDt);
  const Batch v_mean = (v + next.speed) * Batch(0.5f);
  const Batch grip = Batch(M::kLateralAccelMax) / xsimd::max(v_mean * v_mean, Batch(1e-6f));
  const Batch curvature = xsimd::clip(xsimd::tan(next.steer) * Batch(kInvWheelbase), -grip, grip);
  const Batch half = (ds * curvature) * Batch(0.5f);
  const Batch sinc = xsimd::select(xsimd::abs(half) < Batch(1e-3f),
                                   one - half * half * Batch(1.0f / 6.0f), xsimd::sin(half) / half);
  const Batch chord = ds * sinc, dir = yaw + half;
  next.x = x + chord * xsimd::cos(dir);
  next.y = y + chord * xsimd::sin(dir);
  const Batch yaw_new = yaw + (half + half);
  next.yaw = yaw_new - Batch(kTwoPi) * xsimd::floor(yaw_new * Batch(kInvTwoPi) + Batch(0.5f));
  return next;
}

// RouteOrder::kCyclic: the route after `route`, back to 0 after the last of `routes`.
Batch next_route_in_order(Batch route, float routes) {
  const Batch next = route + Batch(1.0f);
  return xsimd::select(next >= Batch(routes), Batch(0.0f), next);
}

// RouteOrder::kRandom: a route drawn uniformly from `routes` for the lanes of agent block
// `first_agent`, at (first_agent, kCarRoute, steps).
Batch drawn_route(const simd::Rng& rng, uint32_t first_agent, uint32_t steps, float routes) {
  const auto block = simd::draw_block(rng, first_agent, {purpose(Purpose::kCarRoute), steps}, 0);
  return xsimd::min(xsimd::floor(simd::unit_closed_open(block.w[0]) * Batch(routes)),
                    Batch(routes - 1.0f));
}

void write_obs(simd::MatView obs, std::size_t i, const Track& t, Batch speed, Batch steer,
               float inv_lane_offset) {
  simd::store(obs.row(0) + i, t.phi_near);
  simd::store(obs.row(1) + i, t.phi_far);
  simd::store(obs.row(2) + i, speed * Batch(1.0f / M::kSpeedMax));
  simd::store(obs.row(3) + i, t.lateral * Batch(inv_lane_offset));
  simd::store(obs.row(4) + i, steer * Batch(1.0f / M::kSteerMax));
}

// One step of the cars' motion; where an action is NaN or the result is not finite, the car
// stays where it was (ok is false there: a fault).
struct Motion {
  Batch x, y, yaw, speed, steer, integral;
  Mask ok;
};

Motion guarded_motion(Batch x, Batch y, Batch yaw, Batch v, Batch v_prev, Batch steer,
                      Batch integral, Batch a0, Batch a1, float v0) {
  const VehicleStep next = vehicle_step(x, y, yaw, v, v_prev, steer, integral, a0, a1, v0);
  const Batch big(1e30f);
  Motion m;
  m.ok = (a0 == a0) & (a1 == a1) & (xsimd::abs(next.x) < big) & (xsimd::abs(next.y) < big) &
         (xsimd::abs(next.yaw) < big) & (next.speed < big) & (xsimd::abs(next.integral) < big) &
         (xsimd::abs(next.steer) < big);
  m.x = xsimd::select(m.ok, next.x, x);
  m.y = xsimd::select(m.ok, next.y, y);
  m.yaw = xsimd::select(m.ok, next.yaw, yaw);
  m.speed = xsimd::select(m.ok, next.speed, v);
  m.steer = xsimd::select(m.ok, next.steer, steer);
  m.integral = xsimd::select(m.ok, next.integral, integral);
  return m;
}

// What a step earns and how it leaves the episode: the episode's sums through it, and its
// ends under NoCrash's rules (a collision fails the episode, also on the step that reaches
// the goal).
struct Outcome {
  Batch steps, reward, ret, speed_sum, speed_sq;
  Mask off_route, hit, terminated, truncated, faulted, success, done;
};

// steps, ret, speed_sum, speed_sq: the episode's sums before the step.
// hit: the body touches a traffic vehicle after the step.
Outcome step_outcome(const CarConfig& c, const CarWorld& w, const Motion& m, const Track& t,
                     Mask hit, Batch route, Batch steps, Batch ret, Batch speed_sum,
                     Batch speed_sq) {
  const Batch zero(0.0f), one(1.0f);
  Outcome o;
  o.steps = steps + one;
  o.reward = xsimd::select(m.ok, m.speed - Batch(c.lateral_cost) * xsimd::abs(t.lateral), zero);
  o.ret = ret + o.reward;
  o.speed_sum = speed_sum + xsimd::select(m.ok, m.speed, zero);
  o.speed_sq = speed_sq + xsimd::select(m.ok, m.speed * m.speed, zero);
  o.off_route = xsimd::abs(t.lateral) > Batch(c.max_deviation);
  o.hit = m.ok & hit;
  o.terminated = m.ok & (t.off_road | o.off_route | t.at_goal | hit);
  const Mask timeout = o.steps >= gather(w.route_timeout_steps, to_index(route));
  o.faulted = ~m.ok;
  o.truncated = o.faulted | (~o.terminated & timeout);
  o.done = o.terminated | o.truncated;
  o.success = m.ok & t.at_goal & ~t.off_road & ~o.off_route & ~hit;
  return o;
}

// Lanes [i, i + kLanes) of the step's outputs but the next observation: the observation the
// step reached, its reward, flags, episode sums and metrics.
void store_outcome(StepOutput& out, std::size_t i, const CarWorld& w, const Motion& m,
                   const Track& t, Batch route, const Outcome& o, float inv_lane_offset) {
  const Batch zero(0.0f), one(1.0f);
  write_obs(out.final_obs, i, t, m.speed, m.steer, inv_lane_offset);
  simd::store(out.reward.data + i, o.reward);
  simd::store(out.terminated.data + i, xsimd::select(o.terminated, one, zero));
  simd::store(out.truncated.data + i, xsimd::select(o.truncated, one, zero));
  simd::store(out.faulted.data + i, xsimd::select(o.faulted, one, zero));
  simd::store(out.success.data + i, xsimd::select(o.success, one, zero));
  simd::store(out.episode_return.data + i, o.ret);
  simd::store(out.episode_length.data + i, o.steps);
  const Batch mean = o.speed_sum / o.steps;
  simd::store(out.metrics.row(kAvgSpeed) + i, mean);
  simd::store(out.metrics.row(kSpeedStd) + i,
              xsimd::sqrt(xsimd::max(zero, o.speed_sq / o.steps - mean * mean)));
  simd::store(out.metrics.row(kCompletion) + i,
              xsimd::clip(t.progress / gather(w.route_length, to_index(route)), zero, one));
  simd::store(out.metrics.row(kOffRoad) + i, xsimd::select(m.ok & t.off_road, one, zero));
  simd::store(out.metrics.row(kOffRoute) + i, xsimd::select(m.ok & o.off_route, one, zero));
  simd::store(out.metrics.row(kTimeout) + i, xsimd::select(o.truncated & ~o.faulted, one, zero));
  if (out.metrics.rows > kVehicleCollision)
    simd::store(out.metrics.row(kVehicleCollision) + i, xsimd::select(o.hit, one, zero));
}

// The cars of `done` start their next episode on next_route: at its start, at rest, their
// episode sums zeroed (state: one register per field of State, the car's state layout); now
// becomes where they start, the others' stays where their step ended.
template <class State>
void restart_ended(const CarWorld& w, Batch next_route, Mask done, const Track& ended, Batch* state,
                   Track& now) {
  using F = State;
  const BatchI r = to_index(next_route);
  Batch fresh[F::kFields];
  for (Batch& f : fresh)
    f = Batch(0.0f);
  fresh[F::kRearX] = gather(w.route_rear_x, r);
  fresh[F::kRearY] = gather(w.route_rear_y, r);
  fresh[F::kYaw] = gather(w.route_yaw, r);
  fresh[F::kRoute] = next_route;
  for (int k = 0; k < F::kFields; ++k)
    state[k] = xsimd::select(done, fresh[k], state[k]);
  Batch start_waypoint = state[F::kWaypoint];
  const Track begun = track(w, state[F::kRearX], state[F::kRearY], state[F::kYaw], state[F::kRoute],
                            start_waypoint);
  state[F::kWaypoint] = xsimd::select(done, start_waypoint, state[F::kWaypoint]);
  now.cx = xsimd::select(done, begun.cx, ended.cx);
  now.cy = xsimd::select(done, begun.cy, ended.cy);
  now.hx = xsimd::select(done, begun.hx, ended.hx);
  now.hy = xsimd::select(done, begun.hy, ended.hy);
  now.phi_near = xsimd::select(done, begun.phi_near, ended.phi_near);
  now.phi_far = xsimd::select(done, begun.phi_far, ended.phi_far);
  now.lateral = xsimd::select(done, begun.lateral, ended.lateral);
}

}  // namespace

void CarConfig::validate() const {
  auto bad = [](const std::string& what) { throw std::invalid_argument("car: " + what); };
  if (num_agents == 0 || num_agents > kMaxAgents)
    bad(fmt::format("num_agents must be in [1, {}], got {}", kMaxAgents, num_agents));
  if (map.empty()) bad("map must name a map or a map file, got \"\"");
  if (routes.empty()) bad("routes must be a split of the map's routes or \"random\", got \"\"");
  check_fields(car_keys(), *this, "car.");
  try {
    traffic_vehicles(traffic, "town01");  // its form; the map's name is checked with the map
  } catch (const std::invalid_argument& e) {
    bad(e.what());
  }
}

CarWorld::CarWorld(const CarConfig& c) {
  c.validate();
  map = maps::load_road_map(maps::resolve_map(c.map));
  graph = std::make_unique<maps::LaneGraph>(map);
  if (c.routes == "random") {
    // Spawn pairs from a generator of their own, so that the pool is the same for any run seed.
    const simd::Rng pool{c.random_routes_seed};
    const std::size_t spawns = map.spawn_points.size();
    for (uint32_t k = 0; routes.size() < c.random_routes; ++k) {
      if (k > 100 * c.random_routes + 1000)
        throw std::invalid_argument(
            fmt::format("car: {} has too few plannable spawn pairs for {} random routes", map.name,
                        c.random_routes));
      const auto block =
          simd::ref::draw_block(pool, k, {purpose(Purpose::kCarRoute), 0xFFFFFFFFu}, 0);
      const auto start =
          static_cast<std::size_t>(simd::ref::unit_closed_open(block[0]) * float(spawns));
      const auto goal =
          static_cast<std::size_t>(simd::ref::unit_closed_open(block[1]) * float(spawns));
      if (start == goal || start >= spawns || goal >= spawns) continue;
      maps::Route route;
      try {
        route = graph->plan_spawns(start, goal);
      } catch (const std::invalid_argument&) {
        continue;  // no legal route between them (a dead end)
      }
      if (route.length < 20.0) continue;
      route.name = fmt::format("random_{:04}", routes.size());
      routes.push_back(std::move(route));
    }
  } else {
    routes = graph->plan_routes(c.routes);
    if (routes.empty()) {
      std::string splits;
      for (const auto& r : map.routes)
        if (splits.find("\"" + r.split + "\"") == std::string::npos)
          splits += (splits.empty() ? "" : ", ") + ("\"" + r.split + "\"");
      throw std::invalid_argument(
          fmt::format("car: map {} has no routes of split \"{}\"; it has {}{}", map.name, c.routes,
                      splits.empty() ? "none" : splits, ", or use \"random\""));
    }
  }
  for (const maps::Route& r : routes) {
    if (r.waypoints.size() < 2 || !(r.length > M::kGoalRadius))
      throw std::invalid_argument(
          fmt::format("car: route {} of {} is {:.2f} m long: it starts at its goal (within {} m)",
                      r.name, map.name, r.length, M::kGoalRadius));
    route_begin.push_back(static_cast<float>(waypoint_x.size()));
    route_last.push_back(static_cast<float>(r.waypoints.size() - 1));
    route_length.push_back(static_cast<float>(r.length));
    const double steps = std::ceil(r.timeout_s / M::kDt - 1e-9);
    route_timeout_steps.push_back(static_cast<float>(steps));
    max_episode_steps = std::max(max_episode_steps, static_cast<std::size_t>(steps));
    route_goal_x.push_back(static_cast<float>(r.waypoints.back().x));
    route_goal_y.push_back(static_cast<float>(r.waypoints.back().y));
    const maps::Vec2 p0 = r.waypoints[0], p1 = r.waypoints[1];
    const double yaw = std::atan2(p1.y - p0.y, p1.x - p0.x);
    route_rear_x.push_back(static_cast<float>(p0.x - kHalfWheelbase * std::cos(yaw)));
    route_rear_y.push_back(static_cast<float>(p0.y - kHalfWheelbase * std::sin(yaw)));
    route_yaw.push_back(static_cast<float>(yaw));
    for (std::size_t k = 0; k < r.waypoints.size(); ++k) {
      waypoint_x.push_back(static_cast<float>(r.waypoints[k].x));
      waypoint_y.push_back(static_cast<float>(r.waypoints[k].y));
      waypoint_s.push_back(static_cast<float>(r.waypoint_s[k]));
    }
  }
  constexpr std::size_t kMaxWaypoints = std::size_t{1} << 24;  // float gathers index exactly
  if (waypoint_x.size() >= kMaxWaypoints) {
    const double per_route =
        static_cast<double>(waypoint_x.size()) / static_cast<double>(routes.size());
    throw std::invalid_argument(fmt::format(
        "car: {} routes on {} are {} waypoints, more than the {} the car's route tables hold; "
        "{}",
        routes.size(), map.name, waypoint_x.size(), kMaxWaypoints - 1,
        c.routes == "random" ? fmt::format("car.random_routes must be at most about {} on this map",
                                           static_cast<std::size_t>(
                                               static_cast<double>(kMaxWaypoints - 1) / per_route))
                             : std::string("the map has too many routes")));
  }
  try {
    traffic_vehicles = env::traffic_vehicles(c.traffic, map.name);
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(fmt::format("car: {} (map {})", e.what(), map.name));
  }
  if (traffic_vehicles > 0) traffic_map = std::make_shared<const TrafficMap>(map, TrafficConfig{});
  mask = maps::RoadMask::build(map);
  curbs = std::make_unique<maps::CurbScene>(maps::curb_segments(map));
  const double fov = c.ray_fov_deg * std::numbers::pi / 180.0;
  for (std::size_t j = 0; j < c.rays; ++j) {
    // Evenly over the field of view; a full circle does not repeat its first direction.
    const double span = c.ray_fov_deg >= 360.0f ? fov * double(c.rays - 1) / double(c.rays) : fov;
    const double angle = c.rays == 1 ? 0.0 : -0.5 * span + span * double(j) / double(c.rays - 1);
    ray_cos.push_back(static_cast<float>(std::cos(angle)));
    ray_sin.push_back(static_cast<float>(std::sin(angle)));
  }
}

RouteLeader route_leader(const CarWorld& w, const Traffic& traffic, std::size_t i, std::size_t here,
                         std::size_t last, float cx, float cy) {
  // The car's centre along its route: projected on the segment it is on.
  const float ux = w.waypoint_x[here + 1] - w.waypoint_x[here];
  const float uy = w.waypoint_y[here + 1] - w.waypoint_y[here];
  const float centre =
      w.waypoint_s[here] + ((cx - w.waypoint_x[here]) * ux + (cy - w.waypoint_y[here]) * uy) /
                               std::max(std::hypot(ux, uy), 1e-6f);
  const float front = centre + 0.5f * M::kLength;
  const std::size_t n = traffic.config().vehicles;
  RouteLeader leader{std::numeric_limits<float>::infinity(), 0.0f};
  for (std::size_t j = i * n; j < (i + 1) * n; ++j) {
    if (traffic.vehicles().active[j] == 0.0f) continue;
    const OrientedBox& b = traffic.box(j);
    if (std::hypot(b.cx - cx, b.cy - cy) > kLeaderLookahead + M::kLength) continue;
    const PathBlock block =
        path_blocked(w.waypoint_x.data(), w.waypoint_y.data(), w.waypoint_s.data(), here, last,
                     front + kLeaderLookahead, b, kLeaderMargin);
    if (block.s <= centre || block.s - front >= leader.gap) continue;  // beside, behind, farther
    leader.gap = block.s - front;
    leader.speed = std::max(0.0f, traffic.vehicles().speed[j] * block.heading_along);
  }
  return leader;
}

EnvSpec car_spec(const CarConfig& c, const CarWorld& w) {
  EnvSpec s;
  s.name = "car";
  s.obs_dim = obs_rows(c, w);
  s.act_dim = 2;
  s.max_episode_steps = w.max_episode_steps;
  s.action_low = {-M::kSteerMax, 0.0f};
  s.action_high = {M::kSteerMax, M::kSpeedMax};
  s.has_success = true;
  s.episode_metrics = {"avg_speed", "speed_std", "route_completion",
                       "off_road",  "off_route", "timeout"};
  if (has_traffic_rows(c, w)) s.episode_metrics.push_back("vehicle_collision");
  s.success_metrics = {"avg_speed", "speed_std"};
  s.start_cycle = c.order == RouteOrder::kCyclic ? w.routes.size() : 0;
  return s;
}

Car::Car(const CarConfig& config) : config_(config) {
  world_ = std::make_shared<const CarWorld>(config_);
  spec_ = car_spec(config_, *world_);
  const std::size_t n = config_.num_agents;
  for (simd::MatView* v : s_.fields())
    *v = arena_.alloc<float>(1, n);
  for (simd::MatView* v : {&now_.x, &now_.y, &now_.hx, &now_.hy, &ended_.x, &ended_.y, &ended_.hx,
                           &ended_.hy, &ended_mask_, &ended_route_, &ended_waypoint_})
    *v = arena_.alloc<float>(1, n);
  chunk_faults_.assign(simd::chunk_count(n, kChunk), 0);
  if (world_->traffic_map) {
    if (n * world_->traffic_vehicles > kMaxAgents)
      throw std::invalid_argument(fmt::format(
          "car: num_agents {} x {} vehicles each is more traffic than one batch holds ({}); "
          "fewer cars or a lighter car.traffic",
          n, world_->traffic_vehicles, kMaxAgents));
    if (config_.rays > 0 && n > maps::kMaxLayers)
      throw std::invalid_argument(fmt::format(
          "car: num_agents must be at most {} with traffic and rays (one ray layer per car), "
          "got {}",
          maps::kMaxLayers, n));
    TrafficConfig traffic;
    traffic.worlds = n;
    traffic.vehicles = world_->traffic_vehicles;
    traffic_ = std::make_unique<Traffic>(world_->traffic_map, traffic);
    // Refitted, not rebuilt: the faster per step under moving traffic (BM_vehicle_scene,
    // docs/perf.md); the rays' results do not depend on the tree.
    if (config_.rays > 0 && traffic.vehicles > 0)
      vehicle_scene_ =
          std::make_unique<maps::BoxLayers>(n, traffic.vehicles, maps::BoxLayers::Update::kRefit);
  }
}

EgoBodies Car::ego_bodies() const {
  return {now_.x.data, now_.y.data, now_.hx.data, now_.hy.data, s_.speed.data};
}

void Car::reset(uint64_t seed, StepOutput& out) {
  assert(out.num_agents == config_.num_agents);
  seed_ = seed;
  rng_ = simd::Rng{seed};
  steps_taken_ = 0;
  faults_ = 0;
  const CarWorld& w = *world_;
  const std::size_t routes = w.routes.size();
  for (simd::MatView v :
       {out.obs, out.final_obs, out.reward, out.terminated, out.truncated, out.faulted, out.success,
        out.episode_return, out.episode_length, out.metrics})
    std::fill(v.data, v.data + v.rows * v.ld, 0.0f);
  for (std::size_t i = 0; i < s_.route.ld; ++i)
    start_route(i, config_.order == RouteOrder::kCyclic
                       ? i % routes
                       : static_cast<std::size_t>(route_draw(rng_, i, 0, routes)));
  simd::parallel_chunks(
      config_.num_agents, kChunk,
      [&](std::size_t, std::size_t begin, std::size_t end) { observe_range(out, begin, end); });
  if (traffic_) {
    const EgoBodies egos = ego_bodies();
    traffic_->reset(seed, &egos);
    // The first observation sees the traffic just placed.
    if (vehicle_scene_) refresh_vehicle_scene();
    simd::parallel_chunks(config_.num_agents, kChunk,
                          [&](std::size_t, std::size_t begin, std::size_t end) {
                            if (vehicle_scene_) cast_rays(now_, out.obs, begin, end);
                            observe_leaders(Origin::kNow, out.obs, begin, end);
                          });
  }
}

void Car::start_route(std::size_t i, std::size_t r) {
  const CarWorld& w = *world_;
  s_.route(0, i) = static_cast<float>(r);
  s_.rear_x(0, i) = w.route_rear_x[r];
  s_.rear_y(0, i) = w.route_rear_y[r];
  s_.yaw(0, i) = w.route_yaw[r];
  for (simd::MatView v : {s_.speed, s_.prev_speed, s_.steer, s_.pid_integral, s_.waypoint, s_.steps,
                          s_.ret, s_.speed_sum, s_.speed_sq})
    v(0, i) = 0.0f;
}

void Car::reset_agents(std::span<const uint8_t> mask, StepOutput& out) {
  assert(mask.size() == config_.num_agents && out.num_agents == config_.num_agents);
  const std::size_t n = config_.num_agents, routes = world_->routes.size();
  constexpr std::size_t kBlock = kRayBlock;  // observe_range's unit
  for (std::size_t i = 0; i < n; ++i) {
    if (!mask[i]) continue;
    start_route(i, config_.order == RouteOrder::kCyclic
                       ? static_cast<std::size_t>(s_.route(0, i))
                       : static_cast<std::size_t>(restart_draw(rng_, i, steps_taken_, routes)));
    out.clear_agent(i);
    if (traffic_) clear_traffic_at(i);  // before any ray looks
  }
  if (vehicle_scene_ && std::any_of(mask.begin(), mask.end(), [](uint8_t m) { return m; }))
    refresh_vehicle_scene();
  // observe_range() observes whole blocks: the others' observations and waypoints are put
  // back as they were.
  std::array<float, kBlock> waypoint;
  std::vector<float> obs(out.obs.rows * kBlock);
  for (std::size_t begin = 0; begin < n; begin += kBlock) {
    const std::size_t end = std::min(n, begin + kBlock);
    if (std::none_of(mask.begin() + begin, mask.begin() + end, [](uint8_t m) { return m; }))
      continue;
    for (std::size_t i = begin; i < end; ++i) {
      waypoint[i - begin] = s_.waypoint(0, i);
      for (std::size_t r = 0; r < out.obs.rows; ++r)
        obs[r * kBlock + i - begin] = out.obs(r, i);
    }
    observe_range(out, begin, end);
    for (std::size_t i = begin; i < end; ++i) {
      if (mask[i]) continue;
      s_.waypoint(0, i) = waypoint[i - begin];
      for (std::size_t r = 0; r < out.obs.rows; ++r)
        out.obs(r, i) = obs[r * kBlock + i - begin];
    }
  }
}

void Car::clear_traffic_at(std::size_t i) {
  const float hx = std::cos(s_.yaw(0, i)), hy = std::sin(s_.yaw(0, i));
  traffic_->clear_around(
      i, {s_.rear_x(0, i) + kHalfWheelbase * hx, s_.rear_y(0, i) + kHalfWheelbase * hy, hx, hy,
          kHalfLength, kHalfWidth});
}

void Car::observe_range(StepOutput& out, std::size_t begin, std::size_t end) {
  const CarWorld& w = *world_;
  const float inv_offset = 1.0f / static_cast<float>(w.map.lane_offset);
  for (std::size_t i = begin; i < end; i += simd::kLanes) {
    Batch waypoint = simd::load(s_.waypoint.data + i);
    const Track t = track(w, simd::load(s_.rear_x.data + i), simd::load(s_.rear_y.data + i),
                          simd::load(s_.yaw.data + i), simd::load(s_.route.data + i), waypoint);
    simd::store(s_.waypoint.data + i, waypoint);
    write_obs(out.obs, i, t, simd::load(s_.speed.data + i), simd::load(s_.steer.data + i),
              inv_offset);
    simd::store(now_.x.data + i, t.cx);
    simd::store(now_.y.data + i, t.cy);
    simd::store(now_.hx.data + i, t.hx);
    simd::store(now_.hy.data + i, t.hy);
  }
  if (config_.rays > 0) cast_rays(now_, out.obs, begin, end);
  observe_leaders(Origin::kNow, out.obs, begin, end);
}

std::vector<std::filesystem::path> Car::data_files() const {
  return {std::filesystem::absolute(maps::resolve_map(config_.map))};
}

void Car::place(std::size_t agent, std::size_t route, double s, float speed, StepOutput& out,
                double lateral) {
  const CarWorld& w = *world_;
  if (agent >= config_.num_agents || route >= w.routes.size())
    throw std::invalid_argument(fmt::format("car: place: car {} of {}, route {} of {}", agent,
                                            config_.num_agents, route, w.routes.size()));
  const maps::Route& r = w.routes[route];
  if (!(s >= 0.0 && s <= r.length))
    throw std::invalid_argument(fmt::format(
        "car: place: {} m is not on route {}, which is {:.1f} m long", s, route, r.length));
  if (!(speed >= 0.0f && speed <= CarModel::kSpeedMax))
    throw std::invalid_argument(
        fmt::format("car: place: speed {} m/s is outside [0, {:.2f}]", speed, CarModel::kSpeedMax));
  if (!std::isfinite(lateral))
    throw std::invalid_argument(fmt::format("car: place: lateral offset {} m", lateral));
  std::size_t k = 0;
  while (k + 2 < r.waypoints.size() && r.waypoint_s[k + 1] <= s)
    ++k;
  const maps::Vec2 a = r.waypoints[k], b = r.waypoints[k + 1];
  const double f =
      std::clamp((s - r.waypoint_s[k]) / (r.waypoint_s[k + 1] - r.waypoint_s[k]), 0.0, 1.0);
  const double yaw = std::atan2(b.y - a.y, b.x - a.x);
  const double cx = a.x + f * (b.x - a.x) - lateral * std::sin(yaw);
  const double cy = a.y + f * (b.y - a.y) + lateral * std::cos(yaw);
  s_.rear_x(0, agent) = static_cast<float>(cx - kHalfWheelbase * std::cos(yaw));
  s_.rear_y(0, agent) = static_cast<float>(cy - kHalfWheelbase * std::sin(yaw));
  s_.yaw(0, agent) = static_cast<float>(yaw);
  s_.speed(0, agent) = s_.prev_speed(0, agent) = speed;
  s_.route(0, agent) = static_cast<float>(route);
  s_.waypoint(0, agent) = static_cast<float>(k);
  for (simd::MatView v : {s_.steer, s_.pid_integral, s_.steps, s_.ret, s_.speed_sum, s_.speed_sq})
    v(0, agent) = 0.0f;
  if (traffic_) {
    clear_traffic_at(agent);
    if (vehicle_scene_) refresh_vehicle_scene();
  }
  const std::size_t begin = agent / kRayBlock * kRayBlock;
  observe_range(out, begin, std::min(config_.num_agents, begin + kRayBlock));
}

void Car::step(simd::ConstMatView actions, StepOutput& out) {
  assert(actions.rows == 2 && actions.ld == s_.rear_x.ld && out.num_agents == config_.num_agents);
  if (traffic_) {  // the traffic moves first, seeing the cars where the last step left them
    const EgoBodies egos = ego_bodies();
    traffic_->step(&egos);
  }
  simd::parallel_chunks(config_.num_agents, kChunk,
                        [&](std::size_t chunk, std::size_t begin, std::size_t end) {
                          step_chunk(actions, out, begin, end, chunk_faults_[chunk]);
                        });
  // After every car has moved and the traffic has made way for starts.
  if (config_.rays > 0 || config_.leader == LeaderObservation::kObserved) {
    if (vehicle_scene_) refresh_vehicle_scene();
    simd::parallel_chunks(
        config_.num_agents, kChunk,
        [&](std::size_t, std::size_t begin, std::size_t end) { step_rays(out, begin, end); });
  }
  ++steps_taken_;
  for (uint64_t f : chunk_faults_)
    faults_ += f;
}

namespace {

// The bodies of a register of cars, one box per lane.
std::array<OrientedBox, simd::kLanes> lane_bodies(const Track& t) {
  alignas(simd::kAlignBytes) float cx[simd::kLanes], cy[simd::kLanes], hx[simd::kLanes],
      hy[simd::kLanes];
  simd::store(cx, t.cx);
  simd::store(cy, t.cy);
  simd::store(hx, t.hx);
  simd::store(hy, t.hy);
  std::array<OrientedBox, simd::kLanes> bodies;
  for (std::size_t l = 0; l < simd::kLanes; ++l)
    bodies[l] = {cx[l], cy[l], hx[l], hy[l], kHalfLength, kHalfWidth};
  return bodies;
}

// Lane l: whether car i + l's body touches a vehicle of its world.
Mask touches_traffic(const Traffic& traffic, std::size_t n, std::size_t i, const Track& t) {
  const auto bodies = lane_bodies(t);
  alignas(simd::kAlignBytes) float hit[simd::kLanes];
  for (std::size_t l = 0; l < simd::kLanes; ++l)
    hit[l] = i + l < n && traffic.touches(i + l, bodies[l]) ? 1.0f : 0.0f;
  return simd::load(hit) != Batch(0.0f);
}

// The vehicles near where the cars of `started` begin their episode leave the road.
void clear_traffic_at_starts(Traffic& traffic, std::size_t n, std::size_t i, Mask started,
                             const Track& now) {
  const auto bodies = lane_bodies(now);
  alignas(simd::kAlignBytes) float go[simd::kLanes];
  simd::store(go, xsimd::select(started, Batch(1.0f), Batch(0.0f)));
  for (std::size_t l = 0; l < simd::kLanes && i + l < n; ++l)
    if (go[l] != 0.0f) traffic.clear_around(i + l, bodies[l]);
}

}  // namespace

// One step of the cars [begin, end); lanes = agents.
void Car::step_chunk(simd::ConstMatView actions, StepOutput& out, std::size_t begin,
                     std::size_t end, uint64_t& faults) {
  const CarWorld& w = *world_;
  const std::size_t n = config_.num_agents;
  const float inv_offset = 1.0f / static_cast<float>(w.map.lane_offset);
  const Batch zero(0.0f), one(1.0f);
  const auto next_steps = static_cast<uint32_t>(steps_taken_ + 1);
  const float routes = static_cast<float>(w.routes.size());
  const auto fields = s_.fields();
  using F = State::Field;
  uint64_t chunk_faults = 0;
  for (std::size_t i = begin; i < end; i += simd::kLanes) {
    // Motion, tracking along the route, and what the step earns.
    const Batch v = simd::load(s_.speed.data + i), v_prev = simd::load(s_.prev_speed.data + i);
    const Motion m = guarded_motion(
        simd::load(s_.rear_x.data + i), simd::load(s_.rear_y.data + i), simd::load(s_.yaw.data + i),
        v, v_prev, simd::load(s_.steer.data + i), simd::load(s_.pid_integral.data + i),
        simd::load(actions.row(0) + i), simd::load(actions.row(1) + i), config_.speed_at_zero);
    const Batch route = simd::load(s_.route.data + i);
    Batch waypoint = simd::load(s_.waypoint.data + i);
    const Track t = track(w, m.x, m.y, m.yaw, route, waypoint);
    const Mask hit = traffic_ ? touches_traffic(*traffic_, n, i, t) : Batch(0.0f) != Batch(0.0f);
    const Outcome o = step_outcome(config_, w, m, t, hit, route, simd::load(s_.steps.data + i),
                                   simd::load(s_.ret.data + i), simd::load(s_.speed_sum.data + i),
                                   simd::load(s_.speed_sq.data + i));
    store_outcome(out, i, w, m, t, route, o, inv_offset);
    simd::store(ended_mask_.data + i, xsimd::select(o.done, one, zero));

    // The state after the step; the cars whose episode ended start their next one.
    Batch state[F::kFields];
    state[F::kRearX] = m.x;
    state[F::kRearY] = m.y;
    state[F::kYaw] = m.yaw;
    state[F::kSpeed] = m.speed;
    state[F::kPrevSpeed] = xsimd::select(m.ok, v, v_prev);
    state[F::kSteer] = m.steer;
    state[F::kIntegral] = m.integral;
    state[F::kRoute] = route;
    state[F::kWaypoint] = waypoint;
    state[F::kSteps] = o.steps;
    state[F::kReturn] = o.ret;
    state[F::kSpeedSum] = o.speed_sum;
    state[F::kSpeedSq] = o.speed_sq;
    Track now = t;
    if (xsimd::any(o.done)) {
      // Where the ended episodes ended, for the rays of their final observations (read only
      // where ended_mask_ is set).
      simd::store(ended_.x.data + i, t.cx);
      simd::store(ended_.y.data + i, t.cy);
      simd::store(ended_.hx.data + i, t.hx);
      simd::store(ended_.hy.data + i, t.hy);
      simd::store(ended_route_.data + i, route);
      simd::store(ended_waypoint_.data + i, waypoint);
      const Batch next_route =
          config_.order == RouteOrder::kCyclic
              ? next_route_in_order(route, routes)
              : drawn_route(rng_, static_cast<uint32_t>(i), next_steps, routes);
      restart_ended<State>(w, next_route, o.done, t, state, now);
      if (traffic_) clear_traffic_at_starts(*traffic_, n, i, o.done, now);
    }

    // The next observation (rays aside) and where the rays start.
    write_obs(out.obs, i, now, state[F::kSpeed], state[F::kSteer], inv_offset);
    simd::store(now_.x.data + i, now.cx);
    simd::store(now_.y.data + i, now.cy);
    simd::store(now_.hx.data + i, now.hx);
    simd::store(now_.hy.data + i, now.hy);
    for (int k = 0; k < F::kFields; ++k)
      simd::store(fields[static_cast<std::size_t>(k)]->data + i, state[k]);

    if (!xsimd::all(m.ok)) {
      alignas(simd::kAlignBytes) float bad[simd::kLanes];
      simd::store(bad, xsimd::select(m.ok, zero, one));
      for (std::size_t l = 0; l < simd::kLanes && i + l < n; ++l)
        chunk_faults += bad[l] != 0.0f;
    }
  }
  faults = chunk_faults;
}

// The rays of cars [begin, end) after a step: from where they are now, and for the cars whose
// episode ended, from where it ended (the final observation's).
void Car::step_rays(StepOutput& out, std::size_t begin, std::size_t end) {
  if (config_.rays > 0) cast_rays(now_, out.obs, begin, end);
  observe_leaders(Origin::kNow, out.obs, begin, end);
  for (std::size_t j = kObsBase; j < out.obs.rows; ++j)
    std::copy(out.obs.row(j) + begin, out.obs.row(j) + end, out.final_obs.row(j) + begin);
  if (config_.rays > 0) cast_rays(ended_, out.final_obs, begin, end);
  observe_leaders(Origin::kEnded, out.final_obs, begin, end);
}

void Car::observe_leaders(Origin origin, simd::MatView obs, std::size_t begin,
                          std::size_t end) const {
  if (config_.leader != LeaderObservation::kObserved) return;
  const bool ended = origin == Origin::kEnded;
  const RayOrigins& at = ended ? ended_ : now_;
  const simd::ConstMatView route = ended ? ended_route_ : s_.route;
  const simd::ConstMatView segment = ended ? ended_waypoint_ : s_.waypoint;
  const std::size_t row = leader_row(config_, *world_);
  for (std::size_t i = begin; i < end; ++i) {
    if (ended && ended_mask_(0, i) == 0.0f) continue;
    const auto [gap, closing] = leader_values(*world_, traffic_.get(), i, route(0, i),
                                              segment(0, i), at.x(0, i), at.y(0, i), obs(2, i));
    obs(row, i) = gap;
    obs(row + 1, i) = closing;
  }
}

void Car::refresh_vehicle_scene() {
  const Traffic& t = *traffic_;
  for (std::size_t i = 0; i < t.size(); ++i) {
    if (t.vehicles().active[i] == 0.0f) {
      vehicle_scene_->hide(i);
      continue;
    }
    const OrientedBox& b = t.box(i);
    vehicle_scene_->set(i, b.cx, b.cy, b.hx, b.hy, b.half_length, b.half_width);
  }
  vehicle_scene_->commit();
}

// The rays of cars [begin, end) from `from` into rows kObsBase.. of obs, kRayBlock cars a packet.
// from = ended_: only the cars whose episode ended this step.
void Car::cast_rays(const RayOrigins& from, simd::MatView obs, std::size_t begin,
                    std::size_t end) const {
  const CarWorld& w = *world_;
  const bool only_ended = &from == &ended_;
  const bool kind_rows = has_traffic_rows(config_, w);  // kept without traffic: zeros
  const float range = config_.ray_range, inv_range = 1.0f / range;
  const maps::DenormalsZeroScope denormals_zero;
  alignas(64) int valid[kRayBlock];
  alignas(64) float dx[kRayBlock], dy[kRayBlock], dist[kRayBlock], vehicle_dist[kRayBlock],
      z[kRayBlock];
  for (std::size_t g = begin; g < end; g += kRayBlock) {
    bool any = false;
    for (std::size_t k = 0; k < kRayBlock; ++k) {
      const bool active = g + k < end && (!only_ended || ended_mask_(0, g + k) != 0.0f);
      valid[k] = active ? -1 : 0;
      any = any || active;
    }
    if (!any) continue;
    maps::RayPacket16 packet(*w.curbs, valid, from.x.data + g, from.y.data + g, range);
    std::optional<maps::RayPacket16> vehicles;
    if (vehicle_scene_) {  // car g + k's world is layer g + k of the vehicles' scene
      for (std::size_t k = 0; k < kRayBlock; ++k)
        z[k] = maps::BoxLayers::ray_z(g + k);
      vehicles.emplace(vehicle_scene_->scene(), valid, from.x.data + g, from.y.data + g, z, range);
    }
    const float* hx = from.hx.data + g;
    const float* hy = from.hy.data + g;
    for (std::size_t j = 0; j < config_.rays; ++j) {
      const float c = w.ray_cos[j], s = w.ray_sin[j];
      for (std::size_t k = 0; k < kRayBlock; ++k) {
        dx[k] = hx[k] * c - hy[k] * s;
        dy[k] = hy[k] * c + hx[k] * s;
      }
      packet.cast(dx, dy, dist);
      float* row = obs.row(kObsBase + j);
      if (!vehicles) {
        float* kind = kind_rows ? obs.row(kObsBase + config_.rays + j) : nullptr;
        for (std::size_t k = 0; k < kRayBlock; ++k) {
          if (valid[k] != -1) continue;
          row[g + k] = dist[k] * inv_range;
          if (kind) kind[g + k] = 0.0f;
        }
        continue;
      }
      vehicles->cast(dx, dy, vehicle_dist);
      float* kind = obs.row(kObsBase + config_.rays + j);
      for (std::size_t k = 0; k < kRayBlock; ++k) {
        if (valid[k] != -1) continue;
        const bool vehicle = vehicle_dist[k] < dist[k];  // false for NaN: an uncast ray
        row[g + k] = (vehicle ? vehicle_dist[k] : dist[k]) * inv_range;
        kind[g + k] = vehicle ? 1.0f : 0.0f;
      }
    }
  }
}

void Car::state_loaded() {
  const CarWorld& w = *world_;
  auto index = [](float v, float count) { return v >= 0.0f && v < count && v == std::floor(v); };
  for (std::size_t i = 0; i < s_.route.ld; ++i) {
    const float route = s_.route(0, i), waypoint = s_.waypoint(0, i);
    if (!index(route, static_cast<float>(w.routes.size())))
      throw std::runtime_error(
          fmt::format("car state: agent {} drives route {}, which the map's {} routes do not hold",
                      i, route, w.routes.size()));
    const float last = w.route_last[static_cast<std::size_t>(route)];
    if (!index(waypoint, last))
      throw std::runtime_error(
          fmt::format("car state: agent {} is at waypoint {} of route {}, which has {} segments", i,
                      waypoint, route, last));
    if (!(s_.steps(0, i) >= 0.0f && std::isfinite(s_.steps(0, i))))
      throw std::runtime_error(
          fmt::format("car state: agent {} has taken {} steps", i, s_.steps(0, i)));
  }
  rng_ = simd::Rng{seed_};
  if (traffic_) {
    traffic_->state_loaded();
    // The bodies the traffic sees next, as the last step left them (track()'s arithmetic).
    for (std::size_t i = 0; i < s_.rear_x.ld; i += simd::kLanes) {
      const Batch yaw = simd::load(s_.yaw.data + i), hx = xsimd::cos(yaw), hy = xsimd::sin(yaw);
      simd::store(now_.x.data + i, simd::load(s_.rear_x.data + i) + Batch(kHalfWheelbase) * hx);
      simd::store(now_.y.data + i, simd::load(s_.rear_y.data + i) + Batch(kHalfWheelbase) * hy);
      simd::store(now_.hx.data + i, hx);
      simd::store(now_.hy.data + i, hy);
    }
  }
}

std::vector<StateArray> Car::state() {
  std::vector<StateArray> arrays;
  const auto fields = s_.fields();
  for (std::size_t k = 0; k < fields.size(); ++k)
    arrays.push_back(
        {State::kNames[k], std::span<float>(fields[k]->data, fields[k]->rows * fields[k]->ld)});
  arrays.push_back({"steps_taken", std::span<uint64_t>(&steps_taken_, 1)});
  arrays.push_back({"seed", std::span<uint64_t>(&seed_, 1)});
  arrays.push_back({"faults", std::span<uint64_t>(&faults_, 1)});
  if (traffic_)
    for (StateArray& a : traffic_->state())
      arrays.push_back(std::move(a));
  return arrays;
}

// ---------------------------------------------------------------------------------------
// The registry entry: the car's config keys.

const std::vector<FieldKey<CarConfig>>& car_keys() {
  auto field = [](auto member) {
    return [member](auto& c) -> auto& {
      return c.*member;
    };
  };
  static const std::vector<FieldKey<CarConfig>> keys = {
      text_key<CarConfig>("map", "map driven in training (a maps/data name or a .json path)",
                          field(&CarConfig::map)),
      text_key<CarConfig>("routes", "training routes: a split of the map's routes, or random",
                          field(&CarConfig::routes)),
      number_key<CarConfig>("random_routes", "routes = random: spawn pairs planned once",
                            field(&CarConfig::random_routes), 1, 50000),
      number_key<CarConfig>("rays",
                            "lane rays to the curbs in the observation (0: the paper's MDP)",
                            field(&CarConfig::rays), 0, 64),
      number_key<CarConfig>("ray_fov_deg", "field of view of the rays (degrees)",
                            field(&CarConfig::ray_fov_deg), 1e-3, 360),
      number_key<CarConfig>("ray_range", "longest ray (m)", field(&CarConfig::ray_range), 1e-3,
                            1000),
      number_key<CarConfig>("lateral_cost", "c in the reward v - c |d|",
                            field(&CarConfig::lateral_cost), 0, 1000),
      number_key<CarConfig>("speed_at_zero", "speed (m/s) that the speed action 0 asks for",
                            field(&CarConfig::speed_at_zero), 0, CarModel::kSpeedMax, Upper::kOpen),
      number_key<CarConfig>("max_deviation", "distance from the route (m) that ends an episode",
                            field(&CarConfig::max_deviation), 1e-3, 1000),
      text_key<CarConfig>("traffic",
                          "traffic in training: empty, regular, dense (NoCrash's counts for "
                          "town01 and town02) or vehicles per car",
                          field(&CarConfig::traffic)),
      choice_key<CarConfig>(
          "leader",
          "observed: two more observation rows, the gap to the nearest traffic vehicle across "
          "the route ahead / 40 m (1: none) and the closing speed / v_max (0: none)",
          field(&CarConfig::leader),
          std::vector<std::pair<std::string, LeaderObservation>>{
              {"hidden", LeaderObservation::kHidden}, {"observed", LeaderObservation::kObserved}}),
  };
  return keys;
}

namespace {

// The evaluation's own map and routes, in place of map and routes where EnvRole::kEval.
const std::vector<ParamSpec>& car_eval_specs() {
  static const std::vector<ParamSpec> specs = {
      {"eval_map", ParamType::kString, std::string("town02"), "map the policy is evaluated on"},
      {"eval_routes", ParamType::kString, std::string("test"),
       "evaluation routes, one episode per route"},
      {"eval_traffic", ParamType::kString, std::string("empty"),
       "traffic in evaluation (as traffic)"}};
  return specs;
}

}  // namespace

CarConfig car_config(std::size_t num_agents, const EnvParams& p, EnvRole role) {
  CarConfig c;
  c.num_agents = num_agents;
  set_fields(car_keys(), p, c);
  if (role == EnvRole::kEval) {
    c.map = p.text("eval_map");
    c.routes = p.text("eval_routes");
    c.traffic = p.text("eval_traffic");
    c.order = RouteOrder::kCyclic;
  }
  // Training and evaluation observe the same rows (TrafficRows); whether a setting has
  // vehicles does not depend on the town (NoCrash's regular and dense have some on both).
  for (const char* key : {"traffic", "eval_traffic"}) {
    std::size_t vehicles = 0;
    try {
      vehicles = traffic_vehicles(p.text(key), "town01");
    } catch (const std::invalid_argument& e) {
      throw std::invalid_argument(fmt::format("car.{}: {}", key, e.what()));
    }
    if (vehicles > 0) c.traffic_rows = TrafficRows::kAlways;
  }
  return c;
}

EnvEntry car_entry() {
  EnvEntry e;
  e.name = "car";
  e.params = specs_of(car_keys());
  e.params.insert(e.params.begin() + 2, car_eval_specs().begin(), car_eval_specs().end());
  e.make = [](std::size_t n, const EnvParams& p, EnvRole role) -> std::unique_ptr<BatchEnv> {
    return std::make_unique<Car>(car_config(n, p, role));
  };
  return e;
}

}  // namespace mas::env
