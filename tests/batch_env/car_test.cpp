#include "batch_env/car.hpp"
#include "batch_env/registry.hpp"
#include "simd/layout.hpp"

#include "tests/support/thread_counts.hpp"

#include <doctest/doctest.h>

#include <unistd.h>
#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <numbers>
#include <random>
#include <sstream>
#include <stdexcept>

using namespace mas;
using namespace mas::env;
using M = CarModel;

namespace {

CarConfig town02(std::size_t agents, RouteOrder order = RouteOrder::kCyclic,
                 std::string routes = "test") {
  CarConfig c;
  c.num_agents = agents;
  c.map = "town02";
  c.routes = std::move(routes);
  c.order = order;
  return c;
}

// Actions that wander: steer and speed follow slow random walks, so that cars speed up,
// turn, leave the road and start new episodes.
class WanderingActions {
 public:
  WanderingActions(std::size_t agents, uint32_t seed) : state_(agents, {0.0f, 0.3f}), gen_(seed) {}
  std::vector<std::array<float, 2>> next() {
    std::normal_distribution<float> noise(0.0f, 0.25f);
    for (auto& a : state_) {
      a[0] = std::clamp(0.9f * a[0] + noise(gen_), -1.2f, 1.2f);
      a[1] = std::clamp(a[1] + 0.5f * noise(gen_), -1.0f, 1.0f);
    }
    return state_;
  }

 private:
  std::vector<std::array<float, 2>> state_;
  std::mt19937 gen_;
};

// The row of StepOutput::metrics that the spec names `name`.
std::size_t metric_row(const EnvSpec& spec, const std::string& name) {
  const auto& m = spec.episode_metrics;
  const auto it = std::find(m.begin(), m.end(), name);
  REQUIRE(it != m.end());
  return static_cast<std::size_t>(it - m.begin());
}

void to_view(const std::vector<std::array<float, 2>>& a, simd::MatView v) {
  for (std::size_t i = 0; i < a.size(); ++i) {
    v(0, i) = a[i][0];
    v(1, i) = a[i][1];
  }
}

// The first field in which agent i of a batched output differs from the reference's step r
// (bitwise in everything but the rays, rows 5.., which Embree's packet and single-ray paths may
// round differently), or "" where none does. Plain comparisons: one doctest assertion per field
// made the 4097-car comparison take twice as long in Release (2.3 s against 1.3).
std::string first_difference(const StepOutput& out, const CarReference::Step& r, std::size_t i,
                             std::size_t obs_dim, float ray_tolerance) {
  std::ostringstream what;
  what << std::setprecision(9);
  const auto equal = [](auto a, auto b) { return a == b; };
  const auto within_tolerance = [&](float a, float b) { return std::abs(a - b) <= ray_tolerance; };
  auto differs = [&](const char* field, auto got, auto want, auto same) {
    if (same(got, want)) return false;
    what << field << ": batched " << got << ", reference " << want;
    return true;
  };
  auto differs_in_row = [&](std::size_t f, auto same) {
    if (!differs("obs", out.obs(f, i), r.obs[f], same) &&
        !differs("final_obs", out.final_obs(f, i), r.final_obs[f], same))
      return false;
    what << " (row " << f << ")";
    return true;
  };
  for (std::size_t f = 0; f < obs_dim; ++f)
    if (f < 5 ? differs_in_row(f, equal) : differs_in_row(f, within_tolerance)) return what.str();
  if (differs("reward", out.reward(0, i), r.reward, equal) ||
      differs("terminated", out.terminated(0, i) != 0.0f, r.terminated, equal) ||
      differs("truncated", out.truncated(0, i) != 0.0f, r.truncated, equal) ||
      differs("success", out.success(0, i) != 0.0f, r.success, equal) ||
      differs("episode_return", out.episode_return(0, i), r.episode_return, equal) ||
      differs("episode_length", out.episode_length(0, i), r.episode_length, equal))
    return what.str();
  if (r.terminated || r.truncated)
    for (std::size_t m = 0; m < r.metrics.size(); ++m)
      if (differs("metric", out.metrics(m, i), r.metrics[m], equal)) {
        what << " (row " << m << ")";
        return what.str();
      }
  return "";
}

// Every agent of a batched output against the reference's step t (first_difference).
void check_same(const StepOutput& out, const std::vector<CarReference::Step>& ref,
                std::size_t obs_dim, std::size_t t, float ray_tolerance = 1e-5f) {
  for (std::size_t i = 0; i < ref.size(); ++i) {
    const std::string difference = first_difference(out, ref[i], i, obs_dim, ray_tolerance);
    if (!difference.empty()) FAIL("step " << t << ", agent " << i << ": " << difference);
  }
}

}  // namespace

TEST_CASE("constant steer drives the rear axle on a circle of radius L / tan(delta)") {
  for (float a0 : {0.3f, -0.6f, 1.0f}) {
    CAPTURE(a0);
    const float delta = a0 * M::kSteerMax;
    const double radius = M::kWheelbase / std::tan(static_cast<double>(delta));
    VehicleState s;
    s.rear_x = 10.0f;
    s.rear_y = -3.0f;
    s.yaw = 0.4f;
    s.steer = delta;  // already at the target: no rate limit in play
    const double cx = s.rear_x - radius * std::sin(s.yaw), cy = s.rear_y + radius * std::cos(s.yaw);
    double turned = 0;
    for (int t = 0; t < 300; ++t) {
      const float yaw = s.yaw;
      s = vehicle_step(s, a0, 0.4f, 1.0f);
      turned += std::remainder(double(s.yaw) - yaw, 2 * std::numbers::pi);
      REQUIRE(std::hypot(s.rear_x - cx, s.rear_y - cy) ==
              doctest::Approx(std::abs(radius)).epsilon(1e-4));
      REQUIRE(s.steer == delta);
    }
    // The heading turned by the arc length over the radius: the car really went round.
    CHECK(std::abs(turned) > 2 * std::numbers::pi);
  }
}

TEST_CASE("past the grip limit the car runs wide, turning at lateral acceleration a_max") {
  // Full steer at about 10 m/s asks for v^2 tan(delta) / L = 24 m/s^2.
  VehicleState s;
  s.speed = s.prev_speed = 10.0f;
  s.steer = M::kSteerMax;
  const float a1 = (10.0f - 1.0f) / (M::kSpeedMax - 1.0f);
  for (int t = 0; t < 100; ++t) {
    const VehicleState n = vehicle_step(s, 1.0f, a1, 1.0f);
    const double v_mean = 0.5 * (double(s.speed) + n.speed), ds = v_mean * M::kDt;
    const double turned = std::remainder(double(n.yaw) - s.yaw, 2 * std::numbers::pi);
    REQUIRE(v_mean * v_mean * std::tan(double(M::kSteerMax)) / M::kWheelbase > M::kLateralAccelMax);
    // curvature turned / ds = a_max / v^2
    REQUIRE(turned / ds == doctest::Approx(M::kLateralAccelMax / (v_mean * v_mean)).epsilon(1e-3));
    s = n;
  }
}

TEST_CASE("the PID reaches a commanded speed within 6 s and overshoots it by less than 2 %") {
  for (auto [from, to] :
       {std::pair{0.0f, 8.0f}, {0.0f, M::kSpeedMax}, {11.0f, 3.0f}, {5.0f, 0.0f}}) {
    CAPTURE(from);
    CAPTURE(to);
    // The speed action that asks for `to`.
    const float v0 = 1.0f;
    const float a1 = to < v0 ? to / v0 - 1.0f : (to - v0) / (M::kSpeedMax - v0);
    REQUIRE(desired_speed(a1, v0) == doctest::Approx(to).epsilon(1e-5));
    VehicleState s;
    s.speed = s.prev_speed = from;
    int settled = -1;
    for (int t = 1; t <= 300; ++t) {
      s = vehicle_step(s, 0.0f, a1, v0);
      if (to > from) REQUIRE(s.speed <= to * 1.02f + 1e-3f);
      if (to < from) REQUIRE(s.speed >= to * 0.98f - 1e-3f);
      const bool close = std::abs(s.speed - to) <= 0.02f * std::max(to, 1.0f);
      if (close && settled < 0) settled = t;
      if (settled >= 0) REQUIRE(close);  // and holds it
    }
    REQUIRE(settled > 0);
    CHECK(settled * M::kDt <= 6.0f);
  }
}

TEST_CASE("the speed action maps -1 to rest, 0 to a small speed and +1 to 40 km/h") {
  CHECK(desired_speed(-1.0f, 1.0f) == 0.0f);
  CHECK(desired_speed(0.0f, 1.0f) == 1.0f);
  CHECK(desired_speed(1.0f, 1.0f) == doctest::Approx(40.0 / 3.6));
}

TEST_CASE("the car's spec declares its observation, actions, goal and per-episode metrics") {
  CarConfig c = town02(3);
  c.rays = 8;
  Car car(c);
  CHECK(car.spec().name == "car");
  CHECK(car.spec().obs_dim == 13);
  CHECK(car.spec().act_dim == 2);
  CHECK(car.spec().has_success);
  CHECK(car.spec().episode_metrics == std::vector<std::string>{"avg_speed", "speed_std",
                                                               "route_completion", "off_road",
                                                               "off_route", "timeout"});
  // The episode limit is the longest route's timeout.
  double longest = 0;
  for (const auto& r : car.world().routes)
    longest = std::max(longest, r.timeout_s);
  CHECK(car.spec().max_episode_steps ==
        static_cast<std::size_t>(std::ceil(longest / M::kDt - 1e-9)));
}

TEST_CASE(
    "the batched car equals the scalar reference bitwise, at 1, 15, 16, 17 and 4097 cars (1025 "
    "under AddressSanitizer)") {
  // The large count spans several 512-car chunks and a tail of one. Under AddressSanitizer this
  // case took 61 of the suite's 130 s at 4097, 80 % of it in the reference's one-lane
  // trigonometry; 1025 (19 s) keeps two chunks and the tail.
  const std::size_t many = simd::kAddressSanitizer ? 1025 : 4097;
  for (std::size_t n : {std::size_t{1}, std::size_t{15}, std::size_t{16}, std::size_t{17}, many}) {
    for (RouteOrder order : {RouteOrder::kRandom, RouteOrder::kCyclic}) {
      for (int threads : {1, 2}) {
        CAPTURE(n);
        CAPTURE(threads);
        const CarConfig c = town02(n, order, order == RouteOrder::kRandom ? "random" : "test");
        mas::test::with_threads(threads, [&] {
          Car car(c);
          CarReference ref(c);
          StepOutput out(car.spec(), n);
          std::vector<CarReference::Step> expected;
          simd::Arena arena;
          simd::MatView actions = arena.alloc<float>(2, n);
          car.reset(7, out);
          ref.reset(7, expected);
          check_same(out, expected, car.spec().obs_dim, 0);
          WanderingActions wander(n, 3);
          const std::size_t steps = n > 1000 ? 120 : 400;
          for (std::size_t t = 1; t <= steps; ++t) {
            auto a = wander.next();
            if (t == 50) a[n / 2][1] = std::nanf("");
            to_view(a, actions);
            car.step(actions, out);
            ref.step(a, expected);
            check_same(out, expected, car.spec().obs_dim, t);
          }
          CHECK(car.fault_count() == 1);
        });
      }
    }
  }
}

TEST_CASE("with lane rays the batched car still follows the reference") {
  CarConfig c = town02(33, RouteOrder::kRandom, "random");
  c.rays = 16;
  c.ray_fov_deg = 270.0f;
  Car car(c);
  CarReference ref(c);
  StepOutput out(car.spec(), c.num_agents);
  std::vector<CarReference::Step> expected;
  simd::Arena arena;
  simd::MatView actions = arena.alloc<float>(2, c.num_agents);
  car.reset(11, out);
  ref.reset(11, expected);
  check_same(out, expected, car.spec().obs_dim, 0);
  WanderingActions wander(c.num_agents, 5);
  std::size_t ended = 0;
  for (std::size_t t = 1; t <= 300; ++t) {
    const auto a = wander.next();
    to_view(a, actions);
    car.step(actions, out);
    ref.step(a, expected);
    check_same(out, expected, car.spec().obs_dim, t);
    for (const auto& e : expected)
      ended += e.terminated || e.truncated;
  }
  CHECK(ended > 10);  // the final observations of ended episodes were compared too
}

TEST_CASE("rays on a straight road measure the distance to both curbs") {
  CarConfig c = town02(1, RouteOrder::kCyclic, "test");
  c.rays = 3;
  c.ray_fov_deg = 180.0f;  // right, ahead, left
  c.ray_range = 30.0f;
  c.max_deviation = 1000.0f;  // the car is placed away from its route
  Car car(c);
  StepOutput out(car.spec(), 1);
  car.reset(1, out);
  // Put the car in the middle of the longest lane, on its centre line, heading along it.
  const maps::LaneGraph& g = *car.world().graph;
  const maps::Lane* lane = &g.lanes()[0];
  for (const auto& l : g.lanes())
    if (l.piece.length > lane->piece.length) lane = &l;
  const maps::Vec2 mid = lane->piece.point(0.5 * lane->piece.length);
  const double yaw = lane->piece.heading;
  auto state = car.state();
  auto set = [&](const std::string& name, float value) {
    for (auto& a : state)
      if (a.name == name) std::get<std::span<float>>(a.data)[0] = value;
  };
  set("rear_x", static_cast<float>(mid.x - 0.5 * M::kWheelbase * std::cos(yaw)));
  set("rear_y", static_cast<float>(mid.y - 0.5 * M::kWheelbase * std::sin(yaw)));
  set("yaw", static_cast<float>(yaw));
  simd::Arena arena;
  simd::MatView actions = arena.alloc<float>(2, 1);
  actions(1, 0) = -1.0f;  // stay at rest
  car.step(actions, out);
  const maps::RoadMap& m = car.world().map;
  REQUIRE(out.terminated(0, 0) == 0.0f);
  CHECK(out.final_obs(5, 0) * c.ray_range ==
        doctest::Approx(m.curb_offset - m.lane_offset).epsilon(1e-4));
  CHECK(out.final_obs(6, 0) == 1.0f);  // nothing ahead within 30 m: the lane is longer than 60 m
  CHECK(out.final_obs(7, 0) * c.ray_range ==
        doctest::Approx(m.curb_offset + m.lane_offset).epsilon(1e-4));
}

TEST_CASE("a body that crosses the curb ends the episode as off-road; one just inside does not") {
  for (double margin : {0.1, -0.1}) {
    CAPTURE(margin);
    CarConfig c = town02(1, RouteOrder::kCyclic, "test");
    c.max_deviation = 1000.0f;  // the car is placed away from its route
    Car car(c);
    StepOutput out(car.spec(), 1);
    car.reset(1, out);
    const maps::RoadMap& m = car.world().map;
    const maps::Lane* lane = &car.world().graph->lanes()[0];
    for (const auto& l : car.world().graph->lanes())
      if (l.piece.length > lane->piece.length) lane = &l;
    // Shift the car to the right of its lane until its right side is `margin` beyond the curb.
    const double shift = (m.curb_offset - m.lane_offset) - 0.5 * M::kWidth + margin;
    const double yaw = lane->piece.heading;
    const maps::Vec2 mid = lane->piece.point(0.5 * lane->piece.length);
    const double cx = mid.x + shift * std::sin(yaw), cy = mid.y - shift * std::cos(yaw);
    for (auto& a : car.state()) {
      auto v = std::get_if<std::span<float>>(&a.data);
      if (!v) continue;
      if (a.name == "rear_x")
        (*v)[0] = static_cast<float>(cx - 0.5 * M::kWheelbase * std::cos(yaw));
      if (a.name == "rear_y")
        (*v)[0] = static_cast<float>(cy - 0.5 * M::kWheelbase * std::sin(yaw));
      if (a.name == "yaw") (*v)[0] = static_cast<float>(yaw);
    }
    simd::Arena arena;
    simd::MatView actions = arena.alloc<float>(2, 1);
    actions(1, 0) = -1.0f;
    car.step(actions, out);
    CHECK((out.terminated(0, 0) != 0.0f) == (margin > 0));
    CHECK((out.metrics(3, 0) != 0.0f) == (margin > 0));  // off_road
  }
}

TEST_CASE("a NaN action ends only that car's episode, keeping its last observation") {
  const std::size_t n = 40;
  Car car(town02(n));
  StepOutput out(car.spec(), n);
  simd::Arena arena;
  simd::MatView actions = arena.alloc<float>(2, n);
  simd::MatView before = arena.alloc<float>(car.spec().obs_dim, n);
  car.reset(3, out);
  for (std::size_t i = 0; i < n; ++i)
    actions(1, i) = 0.5f;
  for (int t = 0; t < 20; ++t)
    car.step(actions, out);
  for (std::size_t f = 0; f < before.rows; ++f)
    std::memcpy(before.row(f), out.obs.row(f), before.ld * sizeof(float));
  actions(0, 17) = std::nanf("");
  car.step(actions, out);
  CHECK(car.fault_count() == 1);
  for (std::size_t i = 0; i < n; ++i) {
    CAPTURE(i);
    CHECK((out.truncated(0, i) != 0.0f) == (i == 17));
    CHECK((out.faulted(0, i) != 0.0f) == (i == 17));
    CHECK(out.terminated(0, i) == 0.0f);
  }
  CHECK(out.reward(0, 17) == 0.0f);
  CHECK(out.metrics(metric_row(car.spec(), "timeout"), 17) == 0.0f);  // a fault, not the timeout
  for (std::size_t f = 0; f < before.rows; ++f)
    CHECK(out.final_obs(f, 17) == before(f, 17));
  CHECK(out.episode_length(0, 16) == 21.0f);
}

TEST_CASE("a car at rest is truncated at its route's NoCrash timeout") {
  Car car(town02(2));
  StepOutput out(car.spec(), 2);
  simd::Arena arena;
  simd::MatView actions = arena.alloc<float>(2, 2);
  actions(1, 0) = actions(1, 1) = -1.0f;
  car.reset(1, out);
  const auto limit = static_cast<std::size_t>(car.world().route_timeout_steps[0]);
  CHECK(limit ==
        static_cast<std::size_t>(std::ceil(car.world().routes[0].timeout_s / M::kDt - 1e-9)));
  const std::size_t timeout = metric_row(car.spec(), "timeout");
  for (std::size_t t = 1; t < limit; ++t) {
    car.step(actions, out);
    REQUIRE(out.truncated(0, 0) == 0.0f);
    REQUIRE(out.metrics(timeout, 0) == 0.0f);
  }
  car.step(actions, out);
  CHECK(out.truncated(0, 0) == 1.0f);
  CHECK(out.terminated(0, 0) == 0.0f);
  CHECK(out.metrics(0, 0) == 0.0f);  // avg_speed
  CHECK(out.metrics(2, 0) == 0.0f);  // route_completion
  CHECK(out.metrics(timeout, 0) == 1.0f);
  CHECK(car.route()(0, 0) == 1.0f);  // cyclic: the next route
}

TEST_CASE("pure pursuit at a fixed speed completes every Town02 test route on the road") {
  const std::size_t n = 25;
  Car car(town02(n));
  REQUIRE(car.world().routes.size() == n);
  StepOutput out(car.spec(), n);
  simd::Arena arena;
  simd::MatView actions = arena.alloc<float>(2, n);
  car.reset(1, out);
  const float speed = 5.0f, lookahead = 6.0f, v0 = car.config().speed_at_zero;
  const float a1 = (speed - v0) / (M::kSpeedMax - v0);
  const CarWorld& w = car.world();
  std::vector<int> finished(n, 0);
  std::vector<float> avg_speed(n, 0.0f);
  for (std::size_t t = 0;
       t < car.spec().max_episode_steps && std::count(finished.begin(), finished.end(), 0) > 0;
       ++t) {
    for (std::size_t i = 0; i < n; ++i) {
      // The first waypoint ahead of the current one at least `lookahead` from the rear axle.
      const auto r = static_cast<std::size_t>(car.route()(0, i));
      const auto begin = static_cast<std::size_t>(w.route_begin[r]),
                 last = static_cast<std::size_t>(w.route_last[r]);
      const float x = car.rear_x()(0, i), y = car.rear_y()(0, i), yaw = car.yaw()(0, i);
      std::size_t k = static_cast<std::size_t>(car.waypoint()(0, i));
      while (k < last &&
             std::hypot(w.waypoint_x[begin + k] - x, w.waypoint_y[begin + k] - y) < lookahead)
        ++k;
      const float dx = w.waypoint_x[begin + k] - x, dy = w.waypoint_y[begin + k] - y;
      const float alpha = std::atan2(dy, dx) - yaw;
      const float delta = std::atan2(2.0f * M::kWheelbase * std::sin(alpha), std::hypot(dx, dy));
      actions(0, i) = std::clamp(delta / M::kSteerMax, -1.0f, 1.0f);
      actions(1, i) = a1;
    }
    car.step(actions, out);
    for (std::size_t i = 0; i < n; ++i) {
      if (finished[i] || (out.terminated(0, i) == 0.0f && out.truncated(0, i) == 0.0f)) continue;
      CAPTURE(i);
      CHECK(out.success(0, i) == 1.0f);
      CHECK(out.metrics(3, i) == 0.0f);  // off_road
      CHECK(out.metrics(4, i) == 0.0f);  // off_route
      CHECK(out.metrics(2, i) > 0.98f);  // route_completion
      finished[i] = 1;
      avg_speed[i] = out.metrics(0, i);
    }
  }
  CHECK(std::count(finished.begin(), finished.end(), 1) == static_cast<long>(n));
  double mean = 0;
  for (float v : avg_speed)
    mean += v / n;
  MESSAGE("pure pursuit at 5 m/s: average speed over the 25 Town02 routes " << mean << " m/s");
}

TEST_CASE("a restored state steps on bitwise as if never stopped, in traffic too") {
  for (const char* traffic : {"empty", "dense"}) {
    CAPTURE(traffic);
    CarConfig c = town02(20, RouteOrder::kRandom, "random");
    c.rays = 4;
    c.traffic = traffic;
    Car a(c), b(c);
    StepOutput out_a(a.spec(), c.num_agents), out_b(b.spec(), c.num_agents);
    simd::Arena arena;
    simd::MatView actions = arena.alloc<float>(2, c.num_agents);
    WanderingActions wander(c.num_agents, 9);
    a.reset(5, out_a);
    for (int t = 0; t < 60; ++t) {
      to_view(wander.next(), actions);
      a.step(actions, out_a);
    }
    b.reset(99, out_b);  // another seed and state, all overwritten below
    auto sa = a.state(), sb = b.state();
    REQUIRE(sa.size() == sb.size());
    for (std::size_t k = 0; k < sa.size(); ++k)
      std::visit(
          [&](auto src) {
            auto dst = std::get<decltype(src)>(sb[k].data);
            REQUIRE(dst.size() == src.size());
            std::copy(src.begin(), src.end(), dst.begin());
          },
          sa[k].data);
    b.state_loaded();
    for (int t = 0; t < 80; ++t) {
      to_view(wander.next(), actions);
      a.step(actions, out_a);
      b.step(actions, out_b);
      for (std::size_t i = 0; i < c.num_agents; ++i) {
        for (std::size_t f = 0; f < a.spec().obs_dim; ++f) {
          CAPTURE(t);
          CAPTURE(i);
          CAPTURE(f);
          REQUIRE(out_a.obs(f, i) == out_b.obs(f, i));
          REQUIRE(out_a.final_obs(f, i) == out_b.final_obs(f, i));
        }
        for (simd::MatView StepOutput::*field :
             {&StepOutput::reward, &StepOutput::terminated, &StepOutput::truncated,
              &StepOutput::success, &StepOutput::episode_return, &StepOutput::episode_length})
          REQUIRE((out_a.*field)(0, i) == (out_b.*field)(0, i));
        if (out_a.terminated(0, i) != 0.0f || out_a.truncated(0, i) != 0.0f)
          for (std::size_t m = 0; m < out_a.metrics.rows; ++m)
            REQUIRE(out_a.metrics(m, i) == out_b.metrics(m, i));
      }
    }
    CHECK(a.fault_count() == b.fault_count());
    if (a.traffic()) {
      CHECK(a.traffic()->vehicles().rear_x == b.traffic()->vehicles().rear_x);
      CHECK(a.traffic()->counters().goals == b.traffic()->counters().goals);
      CHECK(a.traffic()->counters().cleared == b.traffic()->counters().cleared);
    }
  }
}

TEST_CASE("a loaded state with a route or waypoint the map lacks is refused, naming the agent") {
  Car car(town02(3));
  StepOutput out(car.spec(), 3);
  car.reset(1, out);
  auto field = [&](const char* name) {
    for (StateArray& a : car.state())
      if (a.name == name) return std::get<std::span<float>>(a.data);
    FAIL("no state array " << name);
    return std::span<float>();
  };
  const std::size_t routes = car.world().routes.size();
  field("route")[1] = static_cast<float>(routes);
  CHECK_THROWS_WITH_AS(car.state_loaded(), doctest::Contains("agent 1 drives route"),
                       std::runtime_error);
  field("route")[1] = 0.5f;
  CHECK_THROWS_AS(car.state_loaded(), std::runtime_error);
  field("route")[1] = 0.0f;
  field("waypoint")[2] = 1e9f;
  CHECK_THROWS_WITH_AS(car.state_loaded(), doctest::Contains("agent 2 is at waypoint"),
                       std::runtime_error);
  field("waypoint")[2] = std::nanf("");
  CHECK_THROWS_AS(car.state_loaded(), std::runtime_error);
  field("waypoint")[2] = 0.0f;
  CHECK_NOTHROW(car.state_loaded());
}

TEST_CASE("car configs out of range, and a route split the map lacks, fail naming the value") {
  auto fails = [](CarConfig c, const char* needle) {
    CHECK_THROWS_WITH_AS(Car{c}, doctest::Contains(needle), std::invalid_argument);
  };
  CarConfig c = town02(4);
  c.num_agents = 0;
  fails(c, "num_agents");
  c = town02(4);
  c.rays = 65;
  fails(c, "rays");
  c = town02(4);
  c.ray_range = -1;
  fails(c, "ray_range");
  c = town02(4);
  c.speed_at_zero = 20;
  fails(c, "speed_at_zero");
  c = town02(4, RouteOrder::kRandom, "train");
  fails(c, "\"test\"");  // Town02 has test routes only: the message lists them
  c = town02(4);
  c.map = "town99";
  fails(c, "town99");
}

TEST_CASE(
    "a placed car sits on its route's centre line at the given speed, and drives on from there") {
  Car car(town02(3));
  StepOutput out(car.spec(), 3);
  car.reset(1, out);
  const auto& route = car.world().routes[4];
  car.place(1, 4, 0.5 * route.length, 6.0f, out);
  CHECK(car.route()(0, 1) == 4.0f);
  CHECK(car.speed()(0, 1) == 6.0f);
  CHECK(out.obs(2, 1) == doctest::Approx(6.0 / M::kSpeedMax));
  CHECK(std::abs(out.obs(3, 1)) < 1e-3f);  // on the route
  CHECK(out.obs(4, 1) == 0.0f);            // straight steering
  simd::Arena arena;
  simd::MatView actions = arena.alloc<float>(2, 3);
  for (std::size_t i = 0; i < 3; ++i)
    actions(1, i) = (6.0f - 1.0f) / (M::kSpeedMax - 1.0f);
  car.step(actions, out);
  CHECK(out.reward(0, 1) == doctest::Approx(6.0).epsilon(0.05));  // v - |d| at about 6 m/s
  CHECK(out.episode_length(0, 1) == 1.0f);
  CHECK_THROWS_AS(car.place(3, 0, 0.0, 1.0f, out), std::invalid_argument);
  // Off the route, too fast, or not a number: refused, naming what is wrong.
  CHECK_THROWS_WITH_AS(car.place(1, 4, route.length + 1.0, 6.0f, out),
                       doctest::Contains("is not on route 4"), std::invalid_argument);
  CHECK_THROWS_WITH_AS(car.place(1, 4, -1.0, 6.0f, out), doctest::Contains("is not on route 4"),
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(car.place(1, 4, std::nan(""), 6.0f, out),
                       doctest::Contains("nan m is not on route"), std::invalid_argument);
  CHECK_THROWS_WITH_AS(car.place(1, 4, 1.0, std::nanf(""), out), doctest::Contains("speed nan"),
                       std::invalid_argument);
  CHECK_THROWS_WITH_AS(car.place(1, 4, 1.0, M::kSpeedMax + 1.0f, out),
                       doctest::Contains("is outside [0, 11.11]"), std::invalid_argument);
  CHECK_THROWS_WITH_AS(car.place(1, 4, 1.0, 6.0f, out, std::nan("")),
                       doctest::Contains("lateral offset nan"), std::invalid_argument);
  CHECK(car.route()(0, 1) == 4.0f);  // a refused place leaves the car where it was
}

TEST_CASE("a car that touches a curb on the step it reaches the goal has failed (NoCrash)") {
  // Both cars start 0.5 m before route 4's goal, at rest: car 0 on the lane centre, car 1
  // 1.6 m to its right, where its body (2.13 m wide) reaches over the curb 2.25 m from the
  // lane centre while its centre (1.68 m from the goal) is within the goal's 2 m.
  Car car(town02(2));
  StepOutput out(car.spec(), 2);
  car.reset(1, out);
  const double s = car.world().routes[4].length - 0.5;
  car.place(0, 4, s, 0.0f, out);
  car.place(1, 4, s, 0.0f, out, -1.6);
  CHECK(out.obs(3, 1) == doctest::Approx(-1.6 / 2.0).epsilon(0.01));  // d / lane_offset
  simd::Arena arena;
  simd::MatView actions = arena.alloc<float>(2, 2);
  actions(1, 0) = actions(1, 1) = -1.0f;
  car.step(actions, out);
  for (std::size_t i = 0; i < 2; ++i) {
    CAPTURE(i);
    CHECK(out.terminated(0, i) == 1.0f);
    CHECK(out.metrics(2, i) > 0.99f);  // route_completion: both are at the goal
  }
  CHECK(out.success(0, 0) == 1.0f);
  CHECK(out.metrics(3, 0) == 0.0f);  // off_road
  CHECK(out.success(0, 1) == 0.0f);
  CHECK(out.metrics(3, 1) == 1.0f);
}

namespace {

// A map file in the test's temporary folder: the square loop of tests/maps, with a spur to
// a dead end when `dead_end` is set, and spawn points and one route as given.
std::string write_map(const std::string& file, bool dead_end, const std::string& spawns,
                      const std::string& routes) {
  const std::string path = (std::filesystem::temp_directory_path() / file).string();
  std::ofstream out(path);
  out << R"({"format": "mas-road-map", "version": 1, "name": "square", "lane_width": 4.0,
             "lane_offset": 2.0, "curb_offset": 4.25, "junction_setback": 6.5,
             "nodes": [[0, 0], [100, 0], [100, 100], [0, 100])"
      << (dead_end
              ? R"(, [50, 100], [50, 160]], "roads": [[0, 1], [0, 3], [1, 2], [2, 4], [4, 3], [4, 5]],)"
              : R"(], "roads": [[0, 1], [0, 3], [1, 2], [2, 3]],)")
      << R"("spawn_points": )" << spawns << R"(, "routes": )" << routes << "}";
  return path;
}

}  // namespace

TEST_CASE("a route that starts at its goal is refused, naming it") {
  CarConfig c;
  c.num_agents = 2;
  c.map = write_map("car_test_zero_route_" + std::to_string(::getpid()) + ".json", false,
                    "[[50, -2, 0], [50, -2, 0]]",
                    R"([{"name": "nowhere", "split": "train", "start": 0, "goal": 1}])");
  CHECK_THROWS_WITH_AS(Car{c}, doctest::Contains("route nowhere"), std::invalid_argument);
}

TEST_CASE("random routes skip spawn pairs that no legal route joins (a dead end)") {
  CarConfig c;
  c.num_agents = 4;
  c.routes = "random";
  c.random_routes = 20;
  // spawn 2 heads into the dead-end spur: no U-turn brings a car back out
  c.map = write_map("car_test_dead_end_" + std::to_string(::getpid()) + ".json", true,
                    "[[30, -2, 0], [102, 50, 90], [52, 130, 90]]", "[]");
  Car car(c);
  CHECK(car.world().routes.size() == 20);
  for (const auto& r : car.world().routes)
    CHECK(r.start != 2);
}

TEST_CASE("a car farther than max_deviation from its route ends as off_route, on the road") {
  CarConfig c = town02(1);
  c.max_deviation = 3.0f;
  Car car(c);
  StepOutput out(car.spec(), 1);
  car.reset(1, out);
  car.place(0, 4, 0.5 * car.world().routes[4].length, 0.0f, out);
  // 3.5 m to the left of the lane centre: over the centreline, still 2.75 m from the far curb
  const float yaw = car.yaw()(0, 0);
  for (auto& a : car.state()) {
    if (a.name == "rear_x") std::get<std::span<float>>(a.data)[0] -= 3.5f * std::sin(yaw);
    if (a.name == "rear_y") std::get<std::span<float>>(a.data)[0] += 3.5f * std::cos(yaw);
  }
  simd::Arena arena;
  simd::MatView actions = arena.alloc<float>(2, 1);
  actions(1, 0) = -1.0f;
  car.step(actions, out);
  CHECK(out.terminated(0, 0) == 1.0f);
  CHECK(out.metrics(4, 0) == 1.0f);  // off_route
  CHECK(out.metrics(3, 0) == 0.0f);  // not off_road
  CHECK(out.success(0, 0) == 0.0f);
}

TEST_CASE("a NaN in the PID's state is a fault, in the batched car and in the reference") {
  CarConfig c = town02(3);
  Car car(c);
  StepOutput out(car.spec(), 3);
  car.reset(1, out);
  for (auto& a : car.state())
    if (a.name == "pid_integral") std::get<std::span<float>>(a.data)[1] = std::nanf("");
  simd::Arena arena;
  simd::MatView actions = arena.alloc<float>(2, 3);
  car.step(actions, out);
  CHECK(car.fault_count() == 1);
  CHECK(out.truncated(0, 1) == 1.0f);
  CHECK(out.truncated(0, 0) == 0.0f);
  // The next episode starts clean.
  car.step(actions, out);
  CHECK(car.fault_count() == 1);
}

TEST_CASE("in traffic the batched car equals the reference bitwise, collisions included") {
  for (std::size_t n : {1, 17, 529}) {  // 529: two chunks, so two threads step concurrently
    for (int threads : {1, 2}) {
      CAPTURE(n);
      CAPTURE(threads);
      CarConfig c = town02(n, RouteOrder::kRandom, "random");
      c.traffic = n > 100 ? "3" : "dense";
      mas::test::with_threads(threads, [&] {
        Car car(c);
        CarReference ref(c);
        REQUIRE(car.spec().episode_metrics.back() == "vehicle_collision");
        StepOutput out(car.spec(), n);
        std::vector<CarReference::Step> expected;
        simd::Arena arena;
        simd::MatView actions = arena.alloc<float>(2, n);
        car.reset(7, out);
        ref.reset(7, expected);
        check_same(out, expected, car.spec().obs_dim, 0);
        WanderingActions wander(n, 3);
        const std::size_t collision = metric_row(car.spec(), "vehicle_collision");
        std::size_t collisions = 0;
        for (std::size_t t = 1; t <= (n > 100 ? 300u : 800u); ++t) {
          const auto a = wander.next();
          to_view(a, actions);
          car.step(actions, out);
          ref.step(a, expected);
          check_same(out, expected, car.spec().obs_dim, t);
          for (const auto& e : expected)
            if ((e.terminated || e.truncated) && e.metrics[collision] == 1.0f) {
              REQUIRE(e.terminated);  // a collision ends the episode, a failure
              REQUIRE_FALSE(e.success);
              ++collisions;
            }
        }
        const Traffic::Counters k = car.traffic()->counters();
        CHECK(k.collisions == 0);  // vehicle against vehicle: the script's own
        CHECK(k.goals > 0);
        const Traffic::Counters kr = ref.traffic()->counters();
        CHECK(kr.goals == k.goals);
        CHECK(kr.cleared == k.cleared);
        if (n >= 17) CHECK(collisions > 0);  // the comparison covered cars hitting traffic
        MESSAGE(n << " cars: " << collisions << " episodes ended by a vehicle, " << k.cleared
                  << " vehicles cleared from starts, " << k.goals << " vehicle goals");
      });
    }
  }
}

TEST_CASE(
    "the lead vehicle's rows equal the reference's, at the SIMD tails, in traffic and without") {
  for (const std::string traffic : {"dense", "empty"}) {
    for (std::size_t n : {1, 15, 16, 17}) {
      CAPTURE(traffic);
      CAPTURE(n);
      CarConfig c = town02(n, RouteOrder::kRandom, "random");
      c.traffic = traffic;
      c.rays = 3;
      c.leader = LeaderObservation::kObserved;
      Car car(c);
      CarReference ref(c);
      const std::size_t rows = car.spec().obs_dim;
      REQUIRE(rows == 5 + (traffic == "dense" ? 6 : 3) + 2);
      StepOutput out(car.spec(), n);
      std::vector<CarReference::Step> expected;
      simd::Arena arena;
      simd::MatView actions = arena.alloc<float>(2, n);
      car.reset(11, out);
      ref.reset(11, expected);
      check_same(out, expected, rows, 0, 1e-3f);
      WanderingActions wander(n, 7);
      std::size_t seen = 0, closing = 0, seen_at_end = 0;
      for (std::size_t t = 1; t <= 150; ++t) {
        const auto a = wander.next();
        to_view(a, actions);
        car.step(actions, out);
        ref.step(a, expected);
        check_same(out, expected, rows, t, 1e-3f);
        for (std::size_t i = 0; i < n; ++i) {
          CAPTURE(t);
          CAPTURE(i);
          for (std::size_t r : {rows - 2, rows - 1}) {  // the same scalar search on equal state
            REQUIRE(out.obs(r, i) == expected[i].obs[r]);
            REQUIRE(out.final_obs(r, i) == expected[i].final_obs[r]);
          }
          const float gap = out.obs(rows - 2, i), close = out.obs(rows - 1, i);
          REQUIRE(gap >= 0.0f);
          REQUIRE(gap <= 1.0f);
          if (gap == 1.0f) REQUIRE(close == 0.0f);  // no leader, no closing speed
          seen += gap < 1.0f;
          closing += close != 0.0f;
          const bool ended = expected[i].terminated || expected[i].truncated;
          seen_at_end += ended && out.final_obs(rows - 2, i) < 1.0f;
        }
      }
      if (traffic == "dense" && n >= 15) {
        CHECK(seen > 0);  // the comparison covered leaders
        CHECK(closing > 0);
        CHECK(seen_at_end > 0);  // and final observations with a leader where an episode ended
      }
      if (traffic == "empty") CHECK(seen == 0);
      MESSAGE(traffic << ", " << n << " cars: a leader in " << seen << " observations");
    }
  }
}

TEST_CASE("traffic brakes for a car standing on its lane, and never runs into it") {
  CarConfig c = town02(1, RouteOrder::kCyclic, "test");
  c.traffic = "dense";
  Car car(c);
  StepOutput out(car.spec(), 1);
  simd::Arena arena;
  simd::MatView actions = arena.alloc<float>(2, 1);
  car.reset(1, out);
  actions(0, 0) = 0.0f;
  actions(1, 0) = -1.0f;  // stand: desired speed 0
  const Traffic& traffic = *car.traffic();
  const std::size_t collision = metric_row(car.spec(), "vehicle_collision");
  const std::size_t timeout = metric_row(car.spec(), "timeout");
  float nearest = 1e9f;  // centre to centre, a vehicle heading the car's way behind it
  for (int t = 0; t < 3000; ++t) {
    car.step(actions, out);
    REQUIRE(out.metrics(collision, 0) == 0.0f);
    if (out.terminated(0, 0) != 0.0f) FAIL("a standing car's episode ends only by its timeout");
    REQUIRE(out.metrics(timeout, 0) == out.truncated(0, 0));
    const float cx = car.rear_x()(0, 0) + 0.5f * M::kWheelbase * std::cos(car.yaw()(0, 0));
    const float cy = car.rear_y()(0, 0) + 0.5f * M::kWheelbase * std::sin(car.yaw()(0, 0));
    const float hx = std::cos(car.yaw()(0, 0)), hy = std::sin(car.yaw()(0, 0));
    for (std::size_t j = 0; j < traffic.size(); ++j) {
      if (traffic.vehicles().active[j] == 0.0f) continue;
      const OrientedBox& b = traffic.box(j);
      const float along = (b.cx - cx) * hx + (b.cy - cy) * hy;
      const float across = -(b.cx - cx) * hy + (b.cy - cy) * hx;
      if (b.hx * hx + b.hy * hy > 0.9f && along < 0.0f && std::abs(across) < 1.0f)
        nearest = std::min(nearest, -along);
    }
  }
  CHECK(nearest < 8.0f);  // one came up behind it in its lane and stopped short of it
  CHECK(traffic.counters().collisions == 0);
}

TEST_CASE("car.traffic takes NoCrash's names or a count, and refuses anything else") {
  CarConfig c = town02(1);
  c.traffic = "heavy";
  CHECK_THROWS_WITH_AS(c.validate(), doctest::Contains("got 'heavy'"), std::invalid_argument);
  c.traffic = "regular";
  const Car regular(c);
  REQUIRE(regular.traffic() != nullptr);
  CHECK(regular.traffic()->config().vehicles == 15);
  CHECK(regular.traffic()->config().worlds == 1);
  c.traffic = "3";
  CHECK(Car(c).traffic()->config().vehicles == 3);
  c.traffic = "empty";
  const Car empty(c);
  CHECK(empty.traffic() == nullptr);
  CHECK(empty.spec().episode_metrics.back() == "timeout");
}

TEST_CASE("training and evaluation in different traffic observe the same rows") {
  EnvParams p = default_params("car");
  p.set("map", std::string("town02"));
  p.set("routes", std::string("test"));
  p.set("rays", int64_t{4});
  p.set("traffic", std::string("regular"));
  const CarConfig eval_empty = car_config(3, p, EnvRole::kEval);
  CHECK(eval_empty.traffic == "empty");
  CHECK(eval_empty.traffic_rows == TrafficRows::kAlways);
  const Car trained(car_config(3, p, EnvRole::kTrain)), evaluated(eval_empty);
  CHECK(trained.traffic() != nullptr);
  CHECK(evaluated.traffic() == nullptr);
  CHECK(evaluated.spec().obs_dim == trained.spec().obs_dim);
  CHECK(evaluated.spec().episode_metrics == trained.spec().episode_metrics);
  p.set("traffic", std::string("empty"));
  p.set("eval_traffic", std::string("dense"));
  CHECK(car_config(3, p, EnvRole::kTrain).traffic_rows == TrafficRows::kAlways);
  p.set("eval_traffic", std::string("empty"));
  CHECK(car_config(3, p, EnvRole::kTrain).traffic_rows == TrafficRows::kWithTraffic);
  p.set("eval_traffic", std::string("jammed"));
  CHECK_THROWS_WITH_AS(car_config(3, p, EnvRole::kEval), doctest::Contains("car.eval_traffic"),
                       std::invalid_argument);
}

TEST_CASE("without traffic, the rows kept for it read no vehicle, as in the reference") {
  for (std::size_t n : {1, 15, 16, 17}) {  // the SIMD tails
    CAPTURE(n);
    CarConfig c = town02(n, RouteOrder::kRandom, "random");
    c.rays = 5;
    c.traffic_rows = TrafficRows::kAlways;
    Car car(c);
    CarReference ref(c);
    REQUIRE(car.spec().obs_dim == 5 + 2 * 5);
    const std::size_t collision = metric_row(car.spec(), "vehicle_collision");
    StepOutput out(car.spec(), n);
    std::vector<CarReference::Step> expected;
    simd::Arena arena;
    simd::MatView actions = arena.alloc<float>(2, n);
    car.reset(3, out);
    ref.reset(3, expected);
    check_same(out, expected, car.spec().obs_dim, 0);
    WanderingActions wander(n, 5);
    for (std::size_t t = 1; t <= 300; ++t) {
      const auto a = wander.next();
      to_view(a, actions);
      for (std::size_t i = 0; i < n; ++i)  // a value the step must overwrite
        for (std::size_t j = 0; j < 5; ++j)
          out.obs(5 + 5 + j, i) = out.final_obs(5 + 5 + j, i) = 7.0f;
      car.step(actions, out);
      ref.step(a, expected);
      check_same(out, expected, car.spec().obs_dim, t);
      for (std::size_t i = 0; i < n; ++i) {
        for (std::size_t j = 0; j < 5; ++j) {
          REQUIRE(out.obs(5 + 5 + j, i) == 0.0f);
          REQUIRE(out.final_obs(5 + 5 + j, i) == 0.0f);
        }
        REQUIRE(out.metrics(collision, i) == 0.0f);
      }
    }
  }
}

TEST_CASE("in traffic the rays see vehicles, and equal the reference's plain ray-box test") {
  CarConfig c = town02(33, RouteOrder::kRandom, "random");
  c.traffic = "dense";
  c.rays = 8;
  c.ray_fov_deg = 360.0f;
  c.ray_range = 30.0f;
  Car car(c);
  CarReference ref(c);
  REQUIRE(car.spec().obs_dim == 5 + 2 * 8);
  StepOutput out(car.spec(), c.num_agents);
  std::vector<CarReference::Step> expected;
  simd::Arena arena;
  simd::MatView actions = arena.alloc<float>(2, c.num_agents);
  car.reset(4, out);
  ref.reset(4, expected);
  check_same(out, expected, car.spec().obs_dim, 0);
  WanderingActions wander(c.num_agents, 8);
  std::size_t vehicle_hits = 0, curb_hits = 0;
  float worst = 0.0f;  // m, over the vehicle rays
  for (std::size_t t = 1; t <= 400; ++t) {
    const auto a = wander.next();
    to_view(a, actions);
    car.step(actions, out);
    ref.step(a, expected);
    // Embree's float quad test against the reference's double slab test: within a millimetre.
    check_same(out, expected, car.spec().obs_dim, t, 1e-3f / c.ray_range);
    for (std::size_t i = 0; i < c.num_agents; ++i)
      for (std::size_t j = 0; j < c.rays; ++j)
        if (expected[i].obs[5 + 8 + j] == 1.0f)
          worst =
              std::max(worst, std::abs(out.obs(5 + j, i) - expected[i].obs[5 + j]) * c.ray_range);
    for (std::size_t i = 0; i < c.num_agents; ++i)
      for (std::size_t j = 0; j < c.rays; ++j) {
        const bool vehicle = out.obs(5 + 8 + j, i) == 1.0f;
        REQUIRE((vehicle || out.obs(5 + 8 + j, i) == 0.0f));
        vehicle_hits += vehicle;
        curb_hits += !vehicle && out.obs(5 + j, i) < 1.0f;
        if (vehicle) REQUIRE(out.obs(5 + j, i) < 1.0f);  // a vehicle met within range
      }
  }
  CHECK(vehicle_hits > 1000);
  CHECK(curb_hits > 1000);
  MESSAGE(vehicle_hits << " rays met a vehicle, " << curb_hits << " a curb; the vehicle rays "
                       << "within " << worst << " m of the reference");
}
