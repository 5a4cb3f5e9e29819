#pragma once
// What the batched car (car.cpp) and its scalar reference (car_reference.cpp) share: the
// constants derived from CarModel, the lane-0 transcendental functions that keep the two
// bitwise equal, and the route draw. Included by those two files only.

#include "batch_env/car.hpp"
#include "batch_env/rng_purpose.hpp"
#include "simd/layout.hpp"
#include "simd/random.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>

namespace mas::env::car_internal {

using M = CarModel;

inline constexpr std::size_t kMaxAgents = std::size_t{1} << 24;
inline constexpr float kTwoPi = 6.28318530717958647f;
inline constexpr float kInvTwoPi = 1.0f / kTwoPi;
inline constexpr float kHalfWheelbase = 0.5f * M::kWheelbase;
inline constexpr float kInvWheelbase = 1.0f / M::kWheelbase;
inline constexpr float kInvDt = 1.0f / M::kDt;
inline constexpr float kInvAccelMax = 1.0f / M::kAccelMax;
inline constexpr float kSteerStep = M::kSteerRate * M::kDt;
inline constexpr float kGoalRadius2 = M::kGoalRadius * M::kGoalRadius;
inline constexpr int kObsBase = 5;  // phi_near, phi_far, v, d, steer; the rays follow
// Whether the observation has the hit-kind rows and the metrics vehicle_collision.
inline bool has_traffic_rows(const CarConfig& c, const CarWorld& w) {
  return w.traffic_vehicles > 0 || c.traffic_rows == TrafficRows::kAlways;
}
// Observation rows of the rays: a distance each, and with traffic rows what each met.
inline std::size_t ray_rows(std::size_t rays, bool traffic_rows) {
  return traffic_rows ? 2 * rays : rays;
}
// The first of the leader's rows (LeaderObservation), after the rays'; and every row.
inline std::size_t leader_row(const CarConfig& c, const CarWorld& w) {
  return kObsBase + ray_rows(c.rays, has_traffic_rows(c, w));
}
inline std::size_t obs_rows(const CarConfig& c, const CarWorld& w) {
  return leader_row(c, w) + (c.leader == LeaderObservation::kObserved ? 2 : 0);
}
// The leader's two rows from route_leader's answer and the car's own v / v_max row.
inline std::array<float, 2> leader_values(const RouteLeader& l, float v_row) {
  if (!(l.gap < std::numeric_limits<float>::infinity())) return {1.0f, 0.0f};
  // A gap below 0: the leader's rear is already beside the car's front (touching it).
  return {std::clamp(l.gap, 0.0f, kLeaderLookahead) * (1.0f / kLeaderLookahead),
          v_row - l.speed * (1.0f / M::kSpeedMax)};
}
// Car i's leader rows, on the route segment `segment` of `route` (the state's indices).
inline std::array<float, 2> leader_values(const CarWorld& w, const Traffic* traffic, std::size_t i,
                                          float route, float segment, float cx, float cy,
                                          float v_row) {
  if (!traffic) return {1.0f, 0.0f};
  const auto r = static_cast<std::size_t>(route);
  const auto begin = static_cast<std::size_t>(w.route_begin[r]);
  const auto last = begin + static_cast<std::size_t>(w.route_last[r]);
  return leader_values(
      route_leader(w, *traffic, i, begin + static_cast<std::size_t>(segment), last, cx, cy), v_row);
}

// The body's check points, (along, across) from its centre: corners and side midpoints.
inline constexpr float kHalfLength = 0.5f * M::kLength, kHalfWidth = 0.5f * M::kWidth;
inline constexpr std::array<std::array<float, 2>, 6> kBodyPoints = {{{kHalfLength, kHalfWidth},
                                                                     {kHalfLength, -kHalfWidth},
                                                                     {-kHalfLength, kHalfWidth},
                                                                     {-kHalfLength, -kHalfWidth},
                                                                     {0.0f, kHalfWidth},
                                                                     {0.0f, -kHalfWidth}}};

// The rows of StepOutput::metrics, as EnvSpec::episode_metrics names them.
// With traffic rows a seventh row follows: kVehicleCollision.
enum Metric {
  kAvgSpeed,
  kSpeedStd,
  kCompletion,
  kOffRoad,
  kOffRoute,
  kTimeout,
  kMetrics,
  kVehicleCollision = kMetrics
};

// The scalar reference evaluates the transcendental functions through the same vector code,
// lane 0 of a broadcast register, so that both implementations agree bitwise.
inline float vsin(float x) {
  return xsimd::sin(simd::Batch(x)).get(0);
}
inline float vcos(float x) {
  return xsimd::cos(simd::Batch(x)).get(0);
}
inline float vtan(float x) {
  return xsimd::tan(simd::Batch(x)).get(0);
}
inline float vatan2(float y, float x) {
  return xsimd::atan2(simd::Batch(y), simd::Batch(x)).get(0);
}

// The route an agent's episode takes under RouteOrder::kRandom, drawn at (agent, kCarRoute,
// steps taken when it starts): the scalar form of the batched draw.
inline float drawn_route_ref(const simd::Rng& rng, std::size_t agent, Purpose purpose_word,
                             uint64_t steps_taken, std::size_t routes) {
  const auto block =
      simd::ref::draw_block(rng, static_cast<uint32_t>(agent),
                            {purpose(purpose_word), static_cast<uint32_t>(steps_taken)}, 0);
  const float r = std::floor(simd::ref::unit_closed_open(block[0]) * static_cast<float>(routes));
  return std::min(r, static_cast<float>(routes - 1));
}
inline float route_draw(const simd::Rng& rng, std::size_t agent, uint64_t steps_taken,
                        std::size_t routes) {
  return drawn_route_ref(rng, agent, Purpose::kCarRoute, steps_taken, routes);
}
// The route a car that reset_agents() restarts takes under RouteOrder::kRandom, drawn at
// (agent, kCarRestart, steps taken): apart from the episodes' own draws.
inline float restart_draw(const simd::Rng& rng, std::size_t agent, uint64_t steps_taken,
                          std::size_t routes) {
  return drawn_route_ref(rng, agent, Purpose::kCarRestart, steps_taken, routes);
}

}  // namespace mas::env::car_internal
