#pragma once
// The car's scripted expert: a hand-written driver that learned policies are measured
// against (docs/results/car.md). It reads each car's state, not its observation:
//   steering  pure pursuit: the front wheels turn towards the first route waypoint at least
//             a lookahead ahead of the rear axle (atan(2 L sin(e) / l), e the bearing of that
//             point from the heading, l its distance), the lookahead growing with speed
//   speed     a profile planned once per route from its waypoints: in a curve of curvature
//             kappa at most sqrt(lateral_accel / kappa), before it slow enough to brake down
//             to it at `decel`, everywhere at most v_max; the car asks for the least of the
//             profile over the next 2 m and speed_lead seconds of road (the PID's lag)
//   traffic   in traffic it also brakes for its leader, as the traffic's drivers do: the IDM
//             (IdmParams' defaults) against the nearest vehicle whose body lies across its
//             route within 40 m ahead

#include "batch_env/car.hpp"
#include "simd/layout.hpp"

#include <cstddef>
#include <vector>

namespace mas::env {

// The defaults are the fastest setting of a grid on Town01's training routes whose
// neighbours in the grid (one setting changed one step) also finish every route
// (scripts/car_expert, docs/results/car.md "The expert").
struct CarExpertConfig {
  float lateral_accel = 8.0f;   // m/s^2 planned in curves (the tyres grip up to 8)
  float decel = 5.0f;           // m/s^2 planned when slowing down for a curve
  float lookahead_min = 4.0f;   // m: pure pursuit's lookahead at low speed
  float lookahead_time = 0.6f;  // s: the lookahead is max(lookahead_min, v * lookahead_time)
  float speed_lead = 0.0f;      // s of road ahead at the current speed (beyond 2 m) over
                                // which the profile's least speed is asked for

  // Throws std::invalid_argument naming the offending field and value.
  void validate() const;
};

class CarExpert {
 public:
  // Plans the speed profile of every route of world.
  CarExpert(const CarWorld& world, const CarExpertConfig& config);

  // Writes every car's steer and speed action into actions (2 x ld), in [-1, 1].
  void act(const Car& car, simd::MatView actions) const;

  const CarExpertConfig& config() const { return config_; }
  // (all waypoints, as CarWorld::waypoint_x) m/s: the profile's speed at each waypoint.
  const std::vector<float>& profile() const { return profile_; }

 private:
  // The speed to ask for behind car i's route_leader (target without one).
  float follow(const Traffic& traffic, std::size_t i, std::size_t here, std::size_t last, float cx,
               float cy, float target, float v) const;

  const CarWorld& world_;
  CarExpertConfig config_;
  std::vector<float> profile_;
};

// The expert's speed profile of one route (m/s at each waypoint; x, y, s as CarWorld's
// waypoint arrays, n >= 1): at most sqrt(lateral_accel / kappa) in a curve of curvature
// kappa (from one waypoint before it to one after), slow enough before it to brake down to
// it at decel, everywhere at most v_max. Traffic drives the same profile.
void plan_speed_profile(const float* x, const float* y, const float* s, std::size_t n,
                        float lateral_accel, float decel, float* profile);

// The speed action that asks for v m/s (the inverse of the car's desired-speed map),
// clipped to [-1, 1].
float speed_action(float v, float speed_at_zero);

}  // namespace mas::env
