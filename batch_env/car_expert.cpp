#include "batch_env/car_expert.hpp"

#include <fmt/core.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <stdexcept>

namespace mas::env {

namespace {

using M = CarModel;

// The heading change from segment (a -> b) to segment (b -> c), in (-pi, pi].
double turn(double ax, double ay, double bx, double by, double cx, double cy) {
  double d = std::atan2(cy - by, cx - bx) - std::atan2(by - ay, bx - ax);
  while (d > std::numbers::pi)
    d -= 2 * std::numbers::pi;
  while (d <= -std::numbers::pi)
    d += 2 * std::numbers::pi;
  return d;
}

}  // namespace

void CarExpertConfig::validate() const {
  auto positive = [](const char* name, float v, float hi) {
    if (!(v > 0.0f && v <= hi))
      throw std::invalid_argument(
          fmt::format("car expert: {} must be in (0, {}], got {}", name, hi, v));
  };
  positive("lateral_accel", lateral_accel, M::kLateralAccelMax);
  positive("decel", decel, M::kBrakeMax);
  positive("lookahead_min", lookahead_min, 100.0f);
  positive("lookahead_time", lookahead_time, 10.0f);
  if (!(speed_lead >= 0.0f && speed_lead <= 10.0f))
    throw std::invalid_argument(
        fmt::format("car expert: speed_lead must be in [0, 10], got {}", speed_lead));
}

float CarExpert::follow(const Traffic& traffic, std::size_t i, std::size_t here, std::size_t last,
                        float cx, float cy, float target, float v) const {
  const RouteLeader leader = route_leader(world_, traffic, i, here, last, cx, cy);
  if (!std::isfinite(leader.gap)) return target;
  const IdmParams idm;  // the traffic's own drivers' law and parameters
  return idm_speed_target(v, idm_acceleration(idm, v, target, leader.gap, leader.speed), target,
                          leader.gap);
}

float speed_action(float v, float speed_at_zero) {
  const float a = v <= speed_at_zero ? v / speed_at_zero - 1.0f
                                     : (v - speed_at_zero) / (M::kSpeedMax - speed_at_zero);
  return std::clamp(a, -1.0f, 1.0f);
}

void plan_speed_profile(const float* x, const float* y, const float* s, std::size_t n,
                        float lateral_accel, float decel, float* profile) {
  // Curvature at each inner waypoint: its turn over the arclength it stands for; a curve's
  // speed limit holds from one waypoint before it to one after (the body is 4.9 m long).
  std::vector<float> limit(n, M::kSpeedMax);
  for (std::size_t k = 1; k + 1 < n; ++k) {
    const double kappa = std::abs(turn(x[k - 1], y[k - 1], x[k], y[k], x[k + 1], y[k + 1])) /
                         std::max(1e-3, 0.5 * double(s[k + 1] - s[k - 1]));
    const float v =
        kappa > 1e-6 ? static_cast<float>(std::sqrt(lateral_accel / kappa)) : M::kSpeedMax;
    for (std::size_t j = k - 1; j <= k + 1; ++j)
      limit[j] = std::min({limit[j], v, M::kSpeedMax});
  }
  // Backwards from the goal: slow enough to brake down to every limit ahead.
  for (std::size_t k = n; k-- > 0;) {
    float v = limit[k];
    if (k + 1 < n)
      v = std::min(v,
                   std::sqrt(profile[k + 1] * profile[k + 1] + 2.0f * decel * (s[k + 1] - s[k])));
    profile[k] = v;
  }
}

CarExpert::CarExpert(const CarWorld& world, const CarExpertConfig& config)
    : world_(world), config_(config), profile_(world.waypoint_x.size(), M::kSpeedMax) {
  config_.validate();
  for (std::size_t r = 0; r < world.route_begin.size(); ++r) {
    const auto begin = static_cast<std::size_t>(world.route_begin[r]);
    const auto n = static_cast<std::size_t>(world.route_last[r]) + 1;
    plan_speed_profile(world.waypoint_x.data() + begin, world.waypoint_y.data() + begin,
                       world.waypoint_s.data() + begin, n, config_.lateral_accel, config_.decel,
                       profile_.data() + begin);
  }
}

void CarExpert::act(const Car& car, simd::MatView actions) const {
  const CarWorld& w = world_;
  const float v0 = car.config().speed_at_zero;
  for (std::size_t i = 0; i < car.num_agents(); ++i) {
    const auto r = static_cast<std::size_t>(car.route()(0, i));
    const auto begin = static_cast<std::size_t>(w.route_begin[r]);
    const auto last = begin + static_cast<std::size_t>(w.route_last[r]);
    const float x = car.rear_x()(0, i), y = car.rear_y()(0, i), yaw = car.yaw()(0, i);
    const float v = car.speed()(0, i);
    const std::size_t here = begin + static_cast<std::size_t>(car.waypoint()(0, i));

    const float lookahead = std::max(config_.lookahead_min, v * config_.lookahead_time);
    std::size_t k = here;
    while (k < last && std::hypot(w.waypoint_x[k] - x, w.waypoint_y[k] - y) < lookahead)
      ++k;
    const float dx = w.waypoint_x[k] - x, dy = w.waypoint_y[k] - y;
    const float bearing = std::atan2(dy, dx) - yaw;
    const float steer =
        std::atan2(2.0f * M::kWheelbase * std::sin(bearing), std::max(std::hypot(dx, dy), 1e-3f));
    actions(0, i) = std::clamp(steer / M::kSteerMax, -1.0f, 1.0f);

    float target = profile_[here];
    const float horizon = w.waypoint_s[here] + 2.0f + v * config_.speed_lead;
    for (std::size_t j = here; j <= last && w.waypoint_s[j] <= horizon; ++j)
      target = std::min(target, profile_[j]);
    if (const Traffic* traffic = car.traffic())
      target = follow(*traffic, i, here, last, x + 0.5f * M::kWheelbase * std::cos(yaw),
                      y + 0.5f * M::kWheelbase * std::sin(yaw), target, v);
    actions(1, i) = speed_action(target, v0);
  }
}

}  // namespace mas::env
