#include "batch_env/car.hpp"

#include "batch_env/car_internal.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace mas::env {

using namespace car_internal;

float desired_speed(float a, float v0) {
  return a < 0.0f ? (a + 1.0f) * v0 : v0 + a * (M::kSpeedMax - v0);
}

VehicleState vehicle_step(const VehicleState& s, float a0, float a1, float speed_at_zero) {
  const float steer_target = std::clamp(a0, -1.0f, 1.0f) * M::kSteerMax;
  const float steer_new = s.steer + std::clamp(steer_target - s.steer, -kSteerStep, kSteerStep);
  const float error = desired_speed(std::clamp(a1, -1.0f, 1.0f), speed_at_zero) - s.speed;
  const float resistance = s.speed > 0.0f ? M::kRolling + M::kDrag * s.speed * s.speed : 0.0f;
  const float u_raw = M::kKp * error + M::kKi * s.pid_integral -
                      M::kKd * ((s.speed - s.prev_speed) * kInvDt) + resistance * kInvAccelMax;
  const float u = std::clamp(u_raw, -1.0f, 1.0f);
  const float accel = (u > 0.0f ? u * M::kAccelMax : u * M::kBrakeMax) - resistance;
  VehicleState n;
  n.speed = std::max(0.0f, s.speed + accel * M::kDt);
  n.prev_speed = s.speed;
  n.steer = steer_new;
  n.pid_integral = std::abs(u_raw) < 1.0f && std::abs(error) < M::kIntegralBand
                       ? s.pid_integral + error * M::kDt
                       : s.pid_integral;
  const float ds = (s.speed + n.speed) * (0.5f * M::kDt);
  const float v_mean = (s.speed + n.speed) * 0.5f;
  const float grip = M::kLateralAccelMax / std::max(v_mean * v_mean, 1e-6f);
  const float curvature = std::clamp(vtan(steer_new) * kInvWheelbase, -grip, grip);
  const float half = (ds * curvature) * 0.5f;
  const float sinc =
      std::abs(half) < 1e-3f ? 1.0f - half * half * (1.0f / 6.0f) : vsin(half) / half;
  const float chord = ds * sinc, dir = s.yaw + half;
  n.rear_x = s.rear_x + chord * vcos(dir);
  n.rear_y = s.rear_y + chord * vsin(dir);
  const float yaw = s.yaw + (half + half);
  n.yaw = yaw - kTwoPi * std::floor(yaw * kInvTwoPi + 0.5f);
  return n;
}

// The scalar reference: one car at a time, the same model, the same draws.

CarReference::CarReference(const CarConfig& config) : config_(config), world_(config) {
  const std::size_t n = config_.num_agents;
  agents_.resize(n);
  ended_at_.resize(n);
  for (std::vector<float>* v : {&body_cx_, &body_cy_, &body_hx_, &body_hy_, &body_speed_})
    v->assign(n, 0.0f);
  if (world_.traffic_map) {
    TrafficConfig traffic;
    traffic.worlds = n;
    traffic.vehicles = world_.traffic_vehicles;
    traffic_ = std::make_unique<Traffic>(world_.traffic_map, traffic);
  }
}

void CarReference::refresh_bodies() {
  for (std::size_t i = 0; i < agents_.size(); ++i) {
    const Agent& a = agents_[i];
    body_hx_[i] = vcos(a.yaw);
    body_hy_[i] = vsin(a.yaw);
    body_cx_[i] = a.rear_x + kHalfWheelbase * body_hx_[i];
    body_cy_[i] = a.rear_y + kHalfWheelbase * body_hy_[i];
    body_speed_[i] = a.speed;
  }
}

void CarReference::begin_episode(std::size_t i, EpisodeStart start) {
  const std::size_t routes = world_.routes.size();
  Agent& a = agents_[i];
  float route;
  if (config_.order == RouteOrder::kCyclic)
    route = start == EpisodeStart::kFirst
                ? static_cast<float>(i % routes)
                : (a.route + 1.0f >= static_cast<float>(routes) ? 0.0f : a.route + 1.0f);
  else
    route = route_draw(rng_, i, start == EpisodeStart::kFirst ? 0 : steps_taken_ + 1, routes);
  const auto k = static_cast<std::size_t>(route);
  a = Agent{};
  a.route = route;
  a.rear_x = world_.route_rear_x[k];
  a.rear_y = world_.route_rear_y[k];
  a.yaw = world_.route_yaw[k];
}

void CarReference::observe(Agent& a, float* obs, float& lateral, float& progress, bool& off_road,
                           bool& at_goal) {
  const CarWorld& w = world_;
  const auto r = static_cast<std::size_t>(a.route);
  const float hx = vcos(a.yaw), hy = vsin(a.yaw);
  const float cx = a.rear_x + kHalfWheelbase * hx, cy = a.rear_y + kHalfWheelbase * hy;
  const float begin = w.route_begin[r], last = w.route_last[r];
  float ax, ay, ex, ey, along, len2;
  for (int k = 0;; ++k) {
    const auto ia = static_cast<std::size_t>(begin + a.waypoint);
    ax = w.waypoint_x[ia];
    ay = w.waypoint_y[ia];
    ex = w.waypoint_x[ia + 1] - ax;
    ey = w.waypoint_y[ia + 1] - ay;
    along = (cx - ax) * ex + (cy - ay) * ey;
    len2 = ex * ex + ey * ey;
    if (k == M::kMaxAdvance || !(along > len2 && a.waypoint + 1.0f < last)) break;
    a.waypoint += 1.0f;
  }
  const float seg = std::sqrt(len2);
  lateral = (ex * (cy - ay) - ey * (cx - ax)) / seg;
  progress = w.waypoint_s[static_cast<std::size_t>(begin + a.waypoint)] +
             std::clamp(along / len2, 0.0f, 1.0f) * seg;
  float sum_near = 0.0f, sum_far = 0.0f;
  for (int j = 1; j <= 10; ++j) {
    const auto iw =
        static_cast<std::size_t>(begin + std::min(a.waypoint + static_cast<float>(j), last));
    const float dx = w.waypoint_x[iw] - cx, dy = w.waypoint_y[iw] - cy;
    (j <= 5 ? sum_near : sum_far) += vatan2(hx * dy - hy * dx, hx * dx + hy * dy);
  }
  const float gx = w.route_goal_x[r] - cx, gy = w.route_goal_y[r] - cy;
  at_goal = gx * gx + gy * gy < kGoalRadius2;
  off_road = false;
  for (const auto& [p, q] : kBodyPoints)
    off_road = off_road || !w.mask.on_road(cx + p * hx - q * hy, cy + p * hy + q * hx);
  obs[0] = sum_near * 0.2f;
  obs[1] = sum_far * 0.2f;
  obs[2] = a.speed * (1.0f / M::kSpeedMax);
  obs[3] = lateral * (1.0f / static_cast<float>(w.map.lane_offset));
  obs[4] = a.steer * (1.0f / M::kSteerMax);
}

namespace {

// The plain reference of a ray against an oriented box: the slab test in the box's frame,
// in double. The distance to where the ray first meets the box's boundary at t >= 0 (from
// inside, where it leaves), or infinity.
double ray_box_distance(double x, double y, double dx, double dy, const OrientedBox& b) {
  const double rx = x - b.cx, ry = y - b.cy;
  const double o[2] = {rx * b.hx + ry * b.hy, -rx * b.hy + ry * b.hx};  // along, across
  const double d[2] = {dx * b.hx + dy * b.hy, -dx * b.hy + dy * b.hx};
  const double half[2] = {b.half_length, b.half_width};
  double enter = -std::numeric_limits<double>::infinity();
  double leave = std::numeric_limits<double>::infinity();
  for (int k = 0; k < 2; ++k) {
    if (d[k] == 0.0) {
      if (std::abs(o[k]) > half[k]) return std::numeric_limits<double>::infinity();
      continue;
    }
    const double t0 = (-half[k] - o[k]) / d[k], t1 = (half[k] - o[k]) / d[k];
    enter = std::max(enter, std::min(t0, t1));
    leave = std::min(leave, std::max(t0, t1));
  }
  if (enter > leave || leave < 0.0) return std::numeric_limits<double>::infinity();
  return enter >= 0.0 ? enter : leave;
}

}  // namespace

void CarReference::cast_rays(std::size_t i, float cx, float cy, float hx, float hy,
                             float* obs) const {
  const CarWorld& w = world_;
  const maps::DenormalsZeroScope denormals_zero;
  for (std::size_t j = 0; j < config_.rays; ++j) {
    const float dx = hx * w.ray_cos[j] - hy * w.ray_sin[j],
                dy = hy * w.ray_cos[j] + hx * w.ray_sin[j];
    const float curb = w.curbs->cast(cx, cy, dx, dy, config_.ray_range);
    if (!traffic_) {
      obs[kObsBase + j] = curb * (1.0f / config_.ray_range);
      if (has_traffic_rows(config_, w)) obs[kObsBase + config_.rays + j] = 0.0f;
      continue;
    }
    double vehicle = std::numeric_limits<double>::infinity();
    const Traffic& t = *traffic_;
    for (std::size_t v = i * t.config().vehicles; v < (i + 1) * t.config().vehicles; ++v)
      if (t.vehicles().active[v] != 0.0f)
        vehicle = std::min(vehicle, ray_box_distance(cx, cy, dx, dy, t.box(v)));
    const bool hit_vehicle = vehicle < curb;  // false for a NaN (uncast) ray
    obs[kObsBase + j] =
        (hit_vehicle ? static_cast<float>(vehicle) : curb) * (1.0f / config_.ray_range);
    obs[kObsBase + config_.rays + j] = hit_vehicle ? 1.0f : 0.0f;
  }
}

void CarReference::cast_rays(std::size_t i, const Agent& a, float* obs) const {
  const float hx = vcos(a.yaw), hy = vsin(a.yaw);
  const float cx = a.rear_x + kHalfWheelbase * hx, cy = a.rear_y + kHalfWheelbase * hy;
  cast_rays(i, cx, cy, hx, hy, obs);
  if (config_.leader == LeaderObservation::kObserved) {
    const auto [gap, closing] =
        leader_values(world_, traffic_.get(), i, a.route, a.waypoint, cx, cy, obs[2]);
    obs[leader_row(config_, world_)] = gap;
    obs[leader_row(config_, world_) + 1] = closing;
  }
}

void CarReference::reset(uint64_t seed, std::vector<Step>& out) {
  rng_ = simd::Rng{seed};
  steps_taken_ = 0;
  const std::size_t obs_dim = obs_rows(config_, world_);
  out.assign(agents_.size(), Step{});
  for (std::size_t i = 0; i < agents_.size(); ++i) {
    begin_episode(i, EpisodeStart::kFirst);
    Step& s = out[i];
    s.obs.assign(obs_dim, 0.0f);
    s.final_obs.assign(obs_dim, 0.0f);
    s.metrics.assign(kMetrics + (has_traffic_rows(config_, world_) ? 1 : 0), 0.0f);
    float lateral, progress;
    bool off_road, at_goal;
    observe(agents_[i], s.obs.data(), lateral, progress, off_road, at_goal);
  }
  if (traffic_) {
    refresh_bodies();
    const EgoBodies egos{body_cx_.data(), body_cy_.data(), body_hx_.data(), body_hy_.data(),
                         body_speed_.data()};
    traffic_->reset(seed, &egos);
  }
  for (std::size_t i = 0; i < agents_.size(); ++i)
    cast_rays(i, agents_[i], out[i].obs.data());
}

void CarReference::step(const std::vector<std::array<float, 2>>& actions, std::vector<Step>& out) {
  const std::size_t obs_dim = obs_rows(config_, world_);
  out.resize(agents_.size());
  if (traffic_) {  // the traffic first, seeing the agents where the last step left them
    refresh_bodies();
    const EgoBodies egos{body_cx_.data(), body_cy_.data(), body_hx_.data(), body_hy_.data(),
                         body_speed_.data()};
    traffic_->step(&egos);
  }
  for (std::size_t i = 0; i < agents_.size(); ++i) {
    Agent& a = agents_[i];
    Step& s = out[i];
    s.obs.assign(obs_dim, 0.0f);
    s.final_obs.assign(obs_dim, 0.0f);
    s.metrics.assign(kMetrics + (has_traffic_rows(config_, world_) ? 1 : 0), 0.0f);
    const float a0 = actions[i][0], a1 = actions[i][1];
    const VehicleState n =
        vehicle_step({a.rear_x, a.rear_y, a.yaw, a.speed, a.prev_speed, a.steer, a.pid_integral},
                     a0, a1, config_.speed_at_zero);
    const bool ok = !std::isnan(a0) && !std::isnan(a1) && std::abs(n.rear_x) < 1e30f &&
                    std::abs(n.rear_y) < 1e30f && std::abs(n.yaw) < 1e30f && n.speed < 1e30f &&
                    std::abs(n.pid_integral) < 1e30f && std::abs(n.steer) < 1e30f;
    if (ok) {
      a.rear_x = n.rear_x;
      a.rear_y = n.rear_y;
      a.yaw = n.yaw;
      a.speed = n.speed;
      a.prev_speed = n.prev_speed;
      a.steer = n.steer;
      a.pid_integral = n.pid_integral;
    }
    float lateral, progress;
    bool off_road, at_goal;
    observe(a, s.final_obs.data(), lateral, progress, off_road, at_goal);
    ended_at_[i] = a;  // where the episode stands after the step, for its rays below
    a.steps += 1.0f;
    s.reward = ok ? a.speed - config_.lateral_cost * std::abs(lateral) : 0.0f;
    a.ret += s.reward;
    if (ok) {
      a.speed_sum += a.speed;
      a.speed_sq += a.speed * a.speed;
    }
    const bool off_route = std::abs(lateral) > config_.max_deviation;
    const auto r = static_cast<std::size_t>(a.route);
    bool hit = false;
    if (traffic_) {
      const float hx = vcos(a.yaw), hy = vsin(a.yaw);
      hit = ok &&
            traffic_->touches(i, {a.rear_x + kHalfWheelbase * hx, a.rear_y + kHalfWheelbase * hy,
                                  hx, hy, kHalfLength, kHalfWidth});
    }
    if (has_traffic_rows(config_, world_)) s.metrics[kVehicleCollision] = hit ? 1.0f : 0.0f;
    s.terminated = ok && (off_road || off_route || at_goal || hit);
    s.truncated = !ok || (!s.terminated && a.steps >= world_.route_timeout_steps[r]);
    s.success = ok && at_goal && !off_road && !off_route && !hit;
    s.episode_return = a.ret;
    s.episode_length = a.steps;
    const float mean = a.speed_sum / a.steps;
    s.metrics[kAvgSpeed] = mean;
    s.metrics[kSpeedStd] = std::sqrt(std::max(0.0f, a.speed_sq / a.steps - mean * mean));
    s.metrics[kCompletion] = std::clamp(progress / world_.route_length[r], 0.0f, 1.0f);
    s.metrics[kOffRoad] = ok && off_road ? 1.0f : 0.0f;
    s.metrics[kOffRoute] = ok && off_route ? 1.0f : 0.0f;
    s.metrics[kTimeout] = ok && s.truncated ? 1.0f : 0.0f;
    if (s.terminated || s.truncated) {
      begin_episode(i, EpisodeStart::kNext);
      observe(a, s.obs.data(), lateral, progress, off_road, at_goal);
      if (traffic_) {
        const float hx = vcos(a.yaw), hy = vsin(a.yaw);
        traffic_->clear_around(i, {a.rear_x + kHalfWheelbase * hx, a.rear_y + kHalfWheelbase * hy,
                                   hx, hy, kHalfLength, kHalfWidth});
      }
    } else {
      s.obs = s.final_obs;
    }
  }
  // The rays, once every agent has moved and the traffic has made way at the starts.
  for (std::size_t i = 0; i < agents_.size(); ++i) {
    cast_rays(i, agents_[i], out[i].obs.data());
    cast_rays(i, ended_at_[i], out[i].final_obs.data());
  }
  ++steps_taken_;
}

}  // namespace mas::env
