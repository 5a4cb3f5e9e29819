#pragma once
// The batched NoCrash-empty car: a kinematic bicycle driving planned routes on a road map
// (maps/), thousands of cars at once, lanes are agents. The paper's CARLA MDP (Section IV-B).
//
//   state        rear-axle position and yaw, speed, steer angle, the PID's integral and last
//                speed, the route and the index of the route segment the car is on
//   action (2)   in [-1, 1]: desired steer a0 * steer_max; desired speed piecewise linear,
//                -1 -> 0, 0 -> speed_at_zero (small, not 0: the paper's bias), +1 -> v_max
//                (40 km/h); steering moves towards its target at most steer_rate * dt per step,
//                and a PID turns the speed error into throttle (up to accel_max) or brake (up
//                to brake_max), less rolling and air resistance (which the PID feeds forward)
//   motion       rear-axle bicycle, wheelbase L: yaw rate v tan(delta) / L, integrated exactly
//                along the arc for the step's mean speed (constant steer drives a circle of
//                radius L / tan(delta)); past the grip limit (v^2 tan(delta) / L above
//                lateral_accel_max) the car runs wide on the arc of radius v^2 /
//                lateral_accel_max; dt = 0.1 s
//   observation  (5 + rays, + rays with traffic rows, + 2 with the leader observed)
//                phi_near, phi_far: mean heading error (rad) from the body centre
//                to route waypoints 1-5 and 6-10 ahead; v / v_max; d / lane_offset, d the
//                signed lateral distance of the body centre to the route (positive: left);
//                steer / steer_max; then per lane ray the distance to the curb / ray_range,
//                rays fanned evenly over ray_fov_deg around the heading (Embree rtcIntersect16,
//                one packet = one ray direction for 16 cars); with traffic the rays also meet
//                the car's world's vehicles (maps::BoxLayers, the worlds as layers of one
//                scene), each measures the nearer of curb and vehicle, and with traffic rows
//                (TrafficRows) a second row per ray says what it met (1 a vehicle, 0 a curb
//                or nothing); with car.leader =
//                "observed" two rows more, the lead vehicle's gap and closing speed
//                (LeaderObservation, route_leader)
//   reward       v - lateral_cost * |d|
//   traffic      with car.traffic = "regular" or "dense" (NoCrash's counts for the town) or a
//                count, every car drives in a world of its own with that many scripted
//                vehicles (batch_env/traffic.hpp), which brake for it and spawn clear of it;
//                touching one (the exact box test) ends the episode as a failure
//                (vehicle_collision); a car starting an episode has the vehicles near its
//                start taken off the road
//   episodes     terminated when the body touches a curb (any of its corners or side
//                midpoints off the road: off_road), when it strays max_deviation from its
//                route (off_route), or at the goal (the body centre within 2 m of the route's
//                end); truncated at NoCrash's timeout (0.72 s per metre + 20 s); success: the
//                goal reached with no collision on that step (NoCrash: any collision fails)
//   routes       each episode drives one route of the map's `routes` split ("train", "test")
//                or of a pool of random spawn pairs ("random"); in random order, drawn from the
//                counter RNG keyed by (seed, agent, steps so far), or cyclic (agent i drives
//                route i, then i + 1, ...: one episode per route for evaluation)
//   metrics      per episode: avg_speed (m/s, mean over steps), speed_std (m/s),
//                route_completion (fraction of the route's length), off_road, off_route,
//                timeout (truncated at the route's timeout), with traffic rows
//                (TrafficRows) vehicle_collision;
//                evaluation also averages avg_speed and speed_std over the successful
//                episodes alone (EnvSpec::success_metrics)
//
// A numerical fault (a NaN action, a non-finite state) keeps the car where it was, ends the
// episode as truncated with reward 0 and is counted.

#include "batch_env/batch_env.hpp"
#include "batch_env/registry.hpp"
#include "batch_env/traffic.hpp"
#include "maps/box_scene.hpp"
#include "maps/curb_scene.hpp"
#include "maps/lane_graph.hpp"
#include "maps/road_geometry.hpp"
#include "simd/layout.hpp"
#include "simd/random.hpp"

#include <array>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace mas::env {

// The vehicle and its controllers: a Lincoln MKZ 2017 (CARLA's lincoln.mkz_2017).
struct CarModel {
  static constexpr float kDt = 0.1f;                // s per step
  static constexpr float kWheelbase = 2.871f;       // m
  static constexpr float kLength = 4.902f;          // m, body; centred on the wheelbase's middle
  static constexpr float kWidth = 2.128f;           // m
  static constexpr float kSteerMax = 0.61086524f;   // rad (35 degrees) at the front wheels
  static constexpr float kSteerRate = 1.0f;         // rad/s
  static constexpr float kSpeedMax = 40.0f / 3.6f;  // m/s
  static constexpr float kAccelMax = 3.5f;          // m/s^2 at full throttle
  static constexpr float kBrakeMax = 8.0f;          // m/s^2 at full brake
  static constexpr float kLateralAccelMax = 8.0f;   // m/s^2: the tyres' grip (about 0.8 g)
  static constexpr float kRolling = 0.1f;           // m/s^2 while moving
  static constexpr float kDrag = 0.0005f;           // 1/m: air resistance kDrag * v^2
  static constexpr float kKp = 1.0f;                // per m/s of speed error
  static constexpr float kKi = 0.3f;                // per m of integrated error
  static constexpr float kKd = 0.05f;               // per m/s^2, on the measured speed
  static constexpr float kIntegralBand = 0.5f;      // m/s: the integral runs only this close
  static constexpr float kGoalRadius = 2.0f;        // m (NoCrash)
  static constexpr int kMaxAdvance = 4;             // route segments passed per step, at most
};

// The vehicle alone: one step of its controllers and its motion (what the scalar reference
// steps; the batched Car computes the same operations on registers).
struct VehicleState {
  float rear_x = 0, rear_y = 0, yaw = 0;  // m, m, rad in [-pi, pi)
  float speed = 0, prev_speed = 0;        // m/s, now and one step before
  float steer = 0;                        // rad
  float pid_integral = 0;                 // m
};
// a0, a1: the steer and speed actions, clipped to [-1, 1].
VehicleState vehicle_step(const VehicleState& s, float a0, float a1, float speed_at_zero);
// The speed (m/s) that speed action a asks for.
float desired_speed(float a, float speed_at_zero);

enum class RouteOrder { kRandom, kCyclic };
// Whether the observation has the rays' hit-kind rows and the metrics vehicle_collision:
// kWithTraffic where the car's world has traffic; kAlways also where it has none (car_config
// sets it when training or evaluation has traffic, so that a policy trained in traffic is
// evaluated on an empty town with the observation it learned on, and the reverse).
enum class TrafficRows { kWithTraffic, kAlways };
// kObserved: the observation ends with two rows on the lead vehicle (route_leader): the gap
// to it / kLeaderLookahead (1: none within it) and the closing speed (v - its speed along
// the route) / v_max (0: none).
enum class LeaderObservation { kHidden, kObserved };

struct CarConfig {
  std::size_t num_agents = 64;
  std::string map = "town01";    // a map of maps/data, or a path to a map file
  std::string routes = "train";  // a split of the map's routes, or "random"
  RouteOrder order = RouteOrder::kRandom;
  std::size_t random_routes = 256;  // routes = "random": spawn pairs planned at construction
  uint64_t random_routes_seed = 1;
  std::size_t rays = 0;
  float ray_fov_deg = 180.0f;
  float ray_range = 20.0f;        // m
  float lateral_cost = 1.0f;      // c in the reward v - c |d|
  float speed_at_zero = 1.0f;     // m/s that speed action 0 asks for
  float max_deviation = 10.0f;    // m from the route before the episode ends as off_route
  std::string traffic = "empty";  // empty, regular, dense (NoCrash's counts) or a count
  TrafficRows traffic_rows = TrafficRows::kWithTraffic;
  LeaderObservation leader = LeaderObservation::kHidden;

  // Throws std::invalid_argument naming the offending field and value.
  void validate() const;
};

// What every car shares, read-only: the map, its lanes and routes, the road raster and the
// curb scene. Built once per environment.
struct CarWorld {
  explicit CarWorld(const CarConfig& config);

  maps::RoadMap map;
  std::unique_ptr<maps::LaneGraph> graph;
  std::vector<maps::Route> routes;
  maps::RoadMask mask;
  std::unique_ptr<maps::CurbScene> curbs;
  // Route table, one entry per route, as floats for gathers (all exact integers < 2^24).
  std::vector<float> route_begin;                         // (routes) index of the first waypoint
  std::vector<float> route_last;                          // (routes) waypoints - 1
  std::vector<float> route_length;                        // (routes) m
  std::vector<float> route_timeout_steps;                 // (routes) ceil(timeout_s / dt)
  std::vector<float> route_goal_x, route_goal_y;          // (routes) the last waypoint
  std::vector<float> route_rear_x, route_rear_y;          // (routes) start: rear axle
  std::vector<float> route_yaw;                           // (routes) start: heading
  std::vector<float> waypoint_x, waypoint_y, waypoint_s;  // (all waypoints) s = m from the start
  std::vector<float> ray_cos, ray_sin;                    // (rays) direction relative to heading
  std::size_t max_episode_steps = 0;
  std::size_t traffic_vehicles = 0;               // per car's world (0: no traffic)
  std::shared_ptr<const TrafficMap> traffic_map;  // with traffic
};

// The lead vehicle of car i: the nearest active vehicle of traffic world i whose body lies
// across the car's route ahead, its rear within kLeaderLookahead m of the car's front. here:
// the route segment the car is on (as CarWorld's waypoint arrays index it), last: the
// route's last waypoint; (cx, cy): the car's body centre.
inline constexpr float kLeaderLookahead = 40.0f;  // m of route searched for a leader
inline constexpr float kLeaderMargin = 0.3f;      // m either side of the body's width
struct RouteLeader {
  float gap;    // m from the car's front to the leader's rear; infinity: no leader
  float speed;  // m/s, the leader's speed along the route (>= 0); 0 without one
};
RouteLeader route_leader(const CarWorld& w, const Traffic& traffic, std::size_t i, std::size_t here,
                         std::size_t last, float cx, float cy);

EnvSpec car_spec(const CarConfig& config, const CarWorld& world);
// The keys car.* bound to CarConfig's fields (the registry entry adds eval_map and
// eval_routes, which stand in for map and routes in the evaluation's config).
const std::vector<FieldKey<CarConfig>>& car_keys();
EnvEntry car_entry();
// The config the registry entry builds from the car's keys: training (map, routes, random
// order) or evaluation (eval_map, eval_routes, cyclic order).
CarConfig car_config(std::size_t num_agents, const EnvParams& params, EnvRole role);

class Car final : public BatchEnv {
 public:
  explicit Car(const CarConfig& config);

  const EnvSpec& spec() const override { return spec_; }
  std::size_t num_agents() const override { return config_.num_agents; }
  void reset(uint64_t seed, StepOutput& out) override;
  void step(simd::ConstMatView actions, StepOutput& out) override;
  // A reset car starts its current route again (cyclic order) or one drawn at (agent,
  // kCarRestart, steps taken) (random order).
  void reset_agents(std::span<const uint8_t> mask, StepOutput& out) override;
  uint64_t fault_count() const override { return faults_; }
  std::vector<StateArray> state() override;
  std::vector<std::filesystem::path> data_files() const override;  // the road map
  // Throws std::runtime_error naming the agent if a loaded route or waypoint index is not
  // one of the map's (a hostile or mismatched checkpoint): step() indexes with them.
  void state_loaded() override;

  // Puts car `agent` on `route`, `s` metres from its start, `lateral` metres left of the
  // lane centre (negative: right) and heading along it, at `speed` m/s with straight
  // steering, as at the start of an episode (figures start policies from such a common
  // state), and writes its observation into out.obs.
  void place(std::size_t agent, std::size_t route, double s, float speed, StepOutput& out,
             double lateral = 0.0);

  const CarConfig& config() const { return config_; }
  const CarWorld& world() const { return *world_; }
  // Per-agent state, (1 x ld) each, for scripted controllers and figures.
  simd::ConstMatView rear_x() const { return s_.rear_x; }
  simd::ConstMatView rear_y() const { return s_.rear_y; }
  simd::ConstMatView yaw() const { return s_.yaw; }
  simd::ConstMatView speed() const { return s_.speed; }
  simd::ConstMatView route() const { return s_.route; }
  simd::ConstMatView waypoint() const { return s_.waypoint; }
  // The traffic of every car's world, or null without traffic.
  const Traffic* traffic() const { return traffic_.get(); }

  static constexpr std::size_t kChunk = 512;  // agents per parallel task

 private:
  struct State {
    simd::MatView rear_x, rear_y, yaw;  // (1 x ld) m, m, rad in [-pi, pi)
    simd::MatView speed, prev_speed;    // (1 x ld) m/s now and before the last step
    simd::MatView steer;                // (1 x ld) rad
    simd::MatView pid_integral;         // (1 x ld) m
    simd::MatView route;                // (1 x ld) route id
    simd::MatView waypoint;             // (1 x ld) index in the route of the segment's start
    simd::MatView steps;                // (1 x ld) steps of the episode
    simd::MatView ret;                  // (1 x ld) reward summed over the episode
    simd::MatView speed_sum, speed_sq;  // (1 x ld) sums of v and v^2 over the episode

    // Every field, in one order: step() holds them in registers by these indices, state()
    // saves them under kNames.
    enum Field {
      kRearX,
      kRearY,
      kYaw,
      kSpeed,
      kPrevSpeed,
      kSteer,
      kIntegral,
      kRoute,
      kWaypoint,
      kSteps,
      kReturn,
      kSpeedSum,
      kSpeedSq,
      kFields
    };
    static constexpr std::array<const char*, kFields> kNames = {
        "rear_x", "rear_y",   "yaw",   "speed",  "prev_speed", "steer",   "pid_integral",
        "route",  "waypoint", "steps", "return", "speed_sum",  "speed_sq"};
    std::array<simd::MatView*, kFields> fields() {
      return {&rear_x, &rear_y,   &yaw,   &speed, &prev_speed, &steer,   &pid_integral,
              &route,  &waypoint, &steps, &ret,   &speed_sum,  &speed_sq};
    }
  };
  // Where each car's rays start and point, (1 x ld) each: now and, for cars whose episode
  // ended this step, where it ended.
  struct RayOrigins {
    simd::MatView x, y, hx, hy;
  };

  void step_chunk(simd::ConstMatView actions, StepOutput& out, std::size_t begin, std::size_t end,
                  uint64_t& faults);
  // Car i at the start of route r, at rest, its episode sums zeroed (not its observation).
  void start_route(std::size_t i, std::size_t r);
  // out.obs of the cars [begin, end) from their state; begin a multiple of 16.
  void observe_range(StepOutput& out, std::size_t begin, std::size_t end);
  void cast_rays(const RayOrigins& from, simd::MatView obs, std::size_t begin,
                 std::size_t end) const;
  // The leader's rows of obs for the cars [begin, end) (LeaderObservation::kObserved), from
  // where they are now or, for the cars whose episode ended this step, where it ended.
  enum class Origin { kNow, kEnded };
  void observe_leaders(Origin origin, simd::MatView obs, std::size_t begin, std::size_t end) const;
  // The cars' bodies after the last step, as the traffic sees them.
  EgoBodies ego_bodies() const;
  void step_rays(StepOutput& out, std::size_t begin, std::size_t end);
  // The traffic's bodies into vehicle_scene_, car i's world as layer i.
  void refresh_vehicle_scene();
  // Car i's world's vehicles near its body (as its state puts it) leave the road.
  void clear_traffic_at(std::size_t i);

  CarConfig config_;
  std::shared_ptr<const CarWorld> world_;
  EnvSpec spec_;
  simd::Arena arena_;
  State s_;
  RayOrigins now_, ended_;
  simd::MatView ended_mask_;                    // (1 x ld) 1 where the episode ended this step
  simd::MatView ended_route_, ended_waypoint_;  // (1 x ld) the ended episode's route, segment
  std::vector<uint64_t> chunk_faults_;          // (chunks)
  simd::Rng rng_;
  uint64_t steps_taken_ = 0;  // batched steps since reset
  uint64_t faults_ = 0;
  uint64_t seed_ = 0;
  std::unique_ptr<Traffic> traffic_;                // world i is car i's
  std::unique_ptr<maps::BoxLayers> vehicle_scene_;  // with traffic and rays
};

// The plain reference: one car at a time, scalar code, the same vector math functions (sin,
// cos, tan, atan2 evaluated through xsimd so that results agree bitwise) and rtcIntersect1
// for the rays.
class CarReference {
 public:
  explicit CarReference(const CarConfig& config);

  struct Agent {
    float rear_x = 0, rear_y = 0, yaw = 0, speed = 0, prev_speed = 0, steer = 0, pid_integral = 0;
    float route = 0, waypoint = 0, steps = 0, ret = 0, speed_sum = 0, speed_sq = 0;
  };
  struct Step {
    std::vector<float> obs, final_obs, metrics;
    float reward = 0, episode_return = 0, episode_length = 0;
    bool terminated = false, truncated = false, success = false;
  };

  void reset(uint64_t seed, std::vector<Step>& out);
  // actions[i] = (steer, speed) of agent i.
  void step(const std::vector<std::array<float, 2>>& actions, std::vector<Step>& out);
  const std::vector<Agent>& agents() const { return agents_; }
  const Traffic* traffic() const { return traffic_.get(); }
  const CarWorld& world() const { return world_; }

 private:
  // kFirst: the agent's first episode after reset; kNext: the one after an episode ended.
  enum class EpisodeStart { kFirst, kNext };
  void begin_episode(std::size_t i, EpisodeStart start);
  void observe(Agent& a, float* obs, float& lateral, float& progress, bool& off_road,
               bool& at_goal);

  // The agents' bodies (the traffic's egos), from their state.
  void refresh_bodies();
  // Agent i's rays from its body (centre and heading, or as its state puts it) into
  // obs[kObsBase..]: curbs by rtcIntersect1, the world's vehicles by a plain ray-box test;
  // from its state, its leader's rows too.
  void cast_rays(std::size_t i, float cx, float cy, float hx, float hy, float* obs) const;
  void cast_rays(std::size_t i, const Agent& a, float* obs) const;

  CarConfig config_;
  CarWorld world_;
  std::vector<Agent> agents_;
  std::vector<Agent> ended_at_;  // (agents) each agent's state right after the last step
  simd::Rng rng_;
  uint64_t steps_taken_ = 0;
  std::unique_ptr<Traffic> traffic_;
  std::vector<float> body_cx_, body_cy_, body_hx_, body_hy_, body_speed_;  // (agents)
};

}  // namespace mas::env
