#include "batch_env/car_expert.hpp"

#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <stdexcept>
#include <vector>

using namespace mas;
using namespace mas::env;
using M = CarModel;

namespace {

CarConfig town02_test(std::size_t agents) {
  CarConfig c;
  c.num_agents = agents;
  c.map = "town02";
  c.routes = "test";
  c.order = RouteOrder::kCyclic;
  return c;
}

}  // namespace

TEST_CASE("the speed action asks the car's desired-speed map for the given speed") {
  for (float v0 : {0.5f, 1.0f, 3.0f})
    for (float v : {0.0f, 0.25f, 0.5f, 1.0f, 2.0f, 5.0f, 9.0f, M::kSpeedMax}) {
      CAPTURE(v0);
      CAPTURE(v);
      const float a = speed_action(v, v0);
      CHECK(a >= -1.0f);
      CHECK(a <= 1.0f);
      CHECK(desired_speed(a, v0) == doctest::Approx(v).epsilon(1e-5));
    }
  CHECK(speed_action(2 * M::kSpeedMax, 1.0f) == 1.0f);
  CHECK(speed_action(-1.0f, 1.0f) == -1.0f);
}

TEST_CASE("the expert's speed profile keeps the planned lateral acceleration and braking") {
  Car car(town02_test(1));
  const CarWorld& w = car.world();
  CarExpertConfig config;
  config.lateral_accel = 4.0f;
  config.decel = 3.0f;
  const CarExpert expert(w, config);
  REQUIRE(expert.profile().size() == w.waypoint_x.size());
  const std::vector<float>& v = expert.profile();
  std::size_t curves = 0;
  for (std::size_t r = 0; r < w.route_begin.size(); ++r) {
    const auto begin = static_cast<std::size_t>(w.route_begin[r]);
    const auto last = begin + static_cast<std::size_t>(w.route_last[r]);
    for (std::size_t k = begin; k <= last; ++k) {
      CAPTURE(r);
      CAPTURE(k);
      CHECK(v[k] > 0.0f);
      CHECK(v[k] <= M::kSpeedMax);
      if (k < last)  // braking from v[k] to v[k + 1] over the segment takes at most decel
        CHECK(v[k] * v[k] - v[k + 1] * v[k + 1] <=
              doctest::Approx(2.0f * config.decel * (w.waypoint_s[k + 1] - w.waypoint_s[k])));
      if (k > begin && k < last) {
        const double h0 = std::atan2(w.waypoint_y[k] - w.waypoint_y[k - 1],
                                     w.waypoint_x[k] - w.waypoint_x[k - 1]);
        const double h1 = std::atan2(w.waypoint_y[k + 1] - w.waypoint_y[k],
                                     w.waypoint_x[k + 1] - w.waypoint_x[k]);
        const double turn = std::abs(std::remainder(h1 - h0, 2 * std::numbers::pi));
        const double kappa = turn / (0.5 * (w.waypoint_s[k + 1] - w.waypoint_s[k - 1]));
        if (kappa > 0.05) {  // a junction's turn: v^2 kappa at most the planned accel
          ++curves;
          CHECK(v[k] * v[k] * kappa <= doctest::Approx(config.lateral_accel).epsilon(1e-4));
        }
      }
    }
  }
  CHECK(curves > 25);  // Town02's test routes turn at junctions
}

TEST_CASE("the expert finishes every Town02 test route, faster than a fixed 5 m/s") {
  const std::size_t n = 25;
  Car car(town02_test(n));
  const CarExpert expert(car.world(), CarExpertConfig{});
  StepOutput out(car.spec(), n);
  simd::Arena arena;
  simd::MatView actions = arena.alloc<float>(2, n);
  car.reset(1, out);
  std::vector<int> finished(n, 0);
  double mean_speed = 0;
  for (std::size_t t = 0;
       t < car.spec().max_episode_steps && std::count(finished.begin(), finished.end(), 0) > 0;
       ++t) {
    expert.act(car, actions);
    for (std::size_t i = 0; i < n; ++i) {
      CHECK(std::abs(actions(0, i)) <= 1.0f);
      CHECK(std::abs(actions(1, i)) <= 1.0f);
    }
    car.step(actions, out);
    for (std::size_t i = 0; i < n; ++i) {
      if (finished[i] || (out.terminated(0, i) == 0.0f && out.truncated(0, i) == 0.0f)) continue;
      CAPTURE(i);
      CHECK(out.success(0, i) == 1.0f);
      CHECK(out.metrics(3, i) == 0.0f);  // off_road
      finished[i] = 1;
      mean_speed += out.metrics(0, i) / n;
    }
  }
  CHECK(std::count(finished.begin(), finished.end(), 1) == static_cast<long>(n));
  CHECK(mean_speed > 8.0);  // pure pursuit at a fixed 5 m/s averages below 5
  MESSAGE("expert: average speed over the 25 Town02 routes " << mean_speed << " m/s");
}

TEST_CASE("expert settings out of range are refused, naming the field") {
  Car car(town02_test(1));
  CarExpertConfig c;
  c.lateral_accel = 0.0f;
  CHECK_THROWS_WITH_AS(CarExpert(car.world(), c), doctest::Contains("lateral_accel"),
                       std::invalid_argument);
  c = {};
  c.decel = std::nanf("");
  CHECK_THROWS_WITH_AS(CarExpert(car.world(), c), doctest::Contains("decel"),
                       std::invalid_argument);
  c = {};
  c.speed_lead = -1.0f;
  CHECK_THROWS_WITH_AS(CarExpert(car.world(), c), doctest::Contains("speed_lead"),
                       std::invalid_argument);
}
