#include "batch_env/halfcheetah.hpp"
#include "batch_env/reach.hpp"

#include "simd/random.hpp"
#include "tests/support/thread_counts.hpp"

#include <doctest/doctest.h>

#include <cmath>
#include <cstring>
#include <memory>
#include <vector>

using namespace mas;
using namespace mas::env;

namespace {

// Actions in [-1.25, 1.25], so that clipping is exercised too.
void random_actions(simd::MatView actions, uint32_t step) {
  simd::fill_uniform(simd::Rng{7}, {1, step}, actions);
  for (std::size_t r = 0; r < actions.rows; ++r)
    for (std::size_t i = 0; i < actions.ld; ++i)
      actions(r, i) = 2.5f * actions(r, i) - 1.25f;
}

std::unique_ptr<HalfCheetah> cheetah(std::size_t n) {
  HalfCheetahConfig c;
  c.num_agents = n;
  return make_halfcheetah(c);
}

std::unique_ptr<Reach> reach(std::size_t n, ReachReward reward = ReachReward::kDense) {
  ReachConfig c;
  c.num_agents = n;
  c.reward = reward;
  return make_reach(c);
}

struct DataDelete {
  void operator()(mjData* d) const { mj_deleteData(d); }
};
using DataPtr = std::unique_ptr<mjData, DataDelete>;

bool same_doubles(const mjtNum* a, const mjtNum* b, int n) {
  return std::memcmp(a, b, sizeof(mjtNum) * static_cast<std::size_t>(n)) == 0;
}

}  // namespace

TEST_CASE("batched HalfCheetah is bitwise a serial loop of mj_step, on 1 and 2 threads") {
  constexpr std::size_t n = 17;
  constexpr uint32_t steps = 30;
  for (int threads : {1, 2}) {
    CAPTURE(threads);
    auto env = cheetah(n);
    const mjModel* m = env->batch().model();
    StepOutput out(env->spec(), n);
    simd::Arena arena;
    simd::MatView actions = arena.alloc<float>(6, n);
    test::with_threads(threads, [&] { env->reset(3, out); });

    std::vector<DataPtr> serial;
    for (std::size_t i = 0; i < n; ++i)
      serial.emplace_back(mj_copyData(nullptr, m, env->batch().data(i)));

    for (uint32_t t = 0; t < steps; ++t) {
      random_actions(actions, t);
      std::vector<double> x_before(n);
      for (std::size_t i = 0; i < n; ++i) {
        mjData* d = serial[i].get();
        x_before[i] = d->qpos[0];
        for (int j = 0; j < 6; ++j)
          d->ctrl[j] = std::clamp(actions(static_cast<std::size_t>(j), i), -1.0f, 1.0f);
        for (int s = 0; s < 5; ++s)
          mj_step(m, d);
      }
      test::with_threads(threads, [&] { env->step(actions, out); });
      for (std::size_t i = 0; i < n; ++i) {
        const mjData* d = serial[i].get();
        const mjData* b = env->batch().data(i);
        REQUIRE(same_doubles(d->qpos, b->qpos, m->nq));
        REQUIRE(same_doubles(d->qvel, b->qvel, m->nv));
        for (int r = 1; r < 9; ++r)
          REQUIRE(out.obs(static_cast<std::size_t>(r - 1), i) == static_cast<float>(d->qpos[r]));
        for (int r = 0; r < 9; ++r)
          REQUIRE(out.obs(static_cast<std::size_t>(8 + r), i) == static_cast<float>(d->qvel[r]));
        // reward = forward velocity - 0.1 |a|^2, from qpos before and after
        double ctrl_cost = 0;
        for (int j = 0; j < 6; ++j)
          ctrl_cost += d->ctrl[j] * d->ctrl[j];
        const double expect = (d->qpos[0] - x_before[i]) / 0.05 - 0.1 * ctrl_cost;
        REQUIRE(out.reward(0, i) == doctest::Approx(expect).epsilon(1e-6));
        REQUIRE(out.truncated(0, i) == 0.0f);
        REQUIRE(out.terminated(0, i) == 0.0f);
        REQUIRE(out.episode_length(0, i) == static_cast<float>(t + 1));
      }
    }
    CHECK(env->fault_count() == 0);
    // The <size> element leaves room: stack, constraint rows and contacts stay well inside.
    for (std::size_t i = 0; i < n; ++i) {
      const mjData* d = env->batch().data(i);
      CHECK(d->maxuse_stack < d->nstack / 4);
      CHECK(d->maxuse_efc < m->njmax);
      CHECK(d->maxuse_con < m->nconmax);
    }
  }
}

TEST_CASE(
    "HalfCheetah episodes are truncated at episode_steps and restart from fresh reset noise") {
  HalfCheetahConfig c;
  c.num_agents = 3;
  c.episode_steps = 7;  // the same rule as 1000, checked quickly
  auto env = make_halfcheetah(c);
  StepOutput out(env->spec(), 3);
  simd::Arena arena;
  simd::MatView actions = arena.alloc<float>(6, 3);
  env->reset(5, out);
  CHECK(env->spec().obs_dim == 17);
  CHECK(env->spec().act_dim == 6);
  const float first_obs = out.obs(0, 0);
  for (uint32_t t = 0; t < 7; ++t) {
    random_actions(actions, t);
    env->step(actions, out);
    CHECK(out.truncated(0, 0) == (t == 6 ? 1.0f : 0.0f));
  }
  CHECK(out.episode_length(0, 0) == 7.0f);
  CHECK(out.final_obs(0, 0) != out.obs(0, 0));
  CHECK(out.obs(0, 0) != first_obs);  // episode 1 draws other noise than episode 0
}

TEST_CASE("a default HalfCheetah episode is truncated after exactly 1000 steps, as Gym's") {
  auto env = cheetah(1);
  StepOutput out(env->spec(), 1);
  simd::Arena arena;
  simd::MatView actions = arena.alloc<float>(6, 1);
  env->reset(9, out);
  for (uint32_t t = 0; t < 1000; ++t) {
    random_actions(actions, t);
    env->step(actions, out);
    REQUIRE(out.truncated(0, 0) == (t == 999 ? 1.0f : 0.0f));
    REQUIRE(out.terminated(0, 0) == 0.0f);
  }
  CHECK(out.episode_length(0, 0) == 1000.0f);
  CHECK(env->fault_count() == 0);
}

TEST_CASE("HalfCheetah reset noise follows U(-0.1, 0.1) on qpos and 0.1 N(0, 1) on qvel") {
  constexpr std::size_t n = 500;
  auto env = cheetah(n);
  StepOutput out(env->spec(), n);
  env->reset(11, out);
  double qpos_max = 0, qvel_sum = 0, qvel_sq = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const mjData* d = env->batch().data(i);
    for (int r = 0; r < 9; ++r)
      qpos_max = std::max(qpos_max, std::abs(d->qpos[r] - env->batch().model()->qpos0[r]));
    for (int r = 0; r < 9; ++r) {
      qvel_sum += d->qvel[r];
      qvel_sq += d->qvel[r] * d->qvel[r];
    }
  }
  CHECK(qpos_max <= 0.1);
  CHECK(qpos_max > 0.099);
  const double draws = 9.0 * n;
  const double mean = qvel_sum / draws, sd = std::sqrt(qvel_sq / draws - mean * mean);
  CHECK(std::abs(mean) < 4 * 0.1 / std::sqrt(draws));
  CHECK(sd == doctest::Approx(0.1).epsilon(0.05));
}

TEST_CASE("a malformed MJCF raises with MuJoCo's message") {
  CHECK_THROWS_WITH_AS(MujocoModel::from_string("<mujoco><worldbody><body>"),
                       doctest::Contains("XML"), MujocoError);
  CHECK_THROWS_WITH_AS(
      MujocoModel::from_string("<mujoco><worldbody><geom typo=\"1\"/></worldbody></mujoco>"),
      doctest::Contains("typo"), MujocoError);
  CHECK_THROWS_WITH_AS(MujocoModel::from_file("/nonexistent/model.xml"),
                       doctest::Contains("/nonexistent/model.xml"), MujocoError);
  // MuJoCo's own error handler exits the process on an empty file (found by fuzz_mjcf).
  CHECK_THROWS_WITH_AS(MujocoModel::from_string(""), doctest::Contains("is empty"), MujocoError);
  const MujocoModel ok =
      MujocoModel::from_string("<mujoco><worldbody><geom size=\"1\"/></worldbody></mujoco>");
  CHECK(ok.get()->ngeom == 1);
  // A model with the wrong shape for the task is refused by the task, naming what it needs.
  CHECK_THROWS_WITH_AS(HalfCheetahTask(HalfCheetahConfig{}, ok.get()), doctest::Contains("nq = 9"),
                       std::invalid_argument);
}

TEST_CASE("MuJoCo errors throw instead of exiting, also from inside mj_step") {
  install_mujoco_handlers();
  CHECK_THROWS_WITH_AS(mju_error("deliberate"), doctest::Contains("deliberate"), MujocoError);
  // An error raised inside mj_step (here by a control callback, as a stack overflow would
  // be) unwinds out of it: advance() reports a fault, and the reset data steps again.
  auto env = cheetah(1);
  MujocoBatch& batch = env->batch();
  mjcb_control = [](const mjModel*, mjData*) { mju_error("raised inside mj_step"); };
  const bool stepped = batch.advance(batch.data(0), 1);
  mjcb_control = nullptr;
  CHECK_FALSE(stepped);
  mj_resetData(batch.model(), batch.data(0));
  CHECK(batch.data(0)->pstack == 0);
  CHECK(batch.advance(batch.data(0), 5));
}

TEST_CASE("a NaN action or a diverging state resets only that agent and is counted") {
  constexpr std::size_t n = 5;
  auto env = cheetah(n), reference = cheetah(n);
  StepOutput out(env->spec(), n), ref_out(reference->spec(), n);
  simd::Arena arena;
  simd::MatView actions = arena.alloc<float>(6, n);
  env->reset(2, out);
  reference->reset(2, ref_out);
  for (uint32_t t = 0; t < 10; ++t) {
    random_actions(actions, t);
    env->step(actions, out);
    reference->step(actions, ref_out);
  }
  std::vector<float> obs_before(17);
  for (std::size_t r = 0; r < 17; ++r)
    obs_before[r] = out.obs(r, 2);

  random_actions(actions, 10);
  reference->step(actions, ref_out);
  actions(3, 2) = NAN;
  env->step(actions, out);
  CHECK(env->fault_count() == 1);
  CHECK(out.truncated(0, 2) == 1.0f);
  for (std::size_t i = 0; i < n; ++i)
    CHECK(out.faulted(0, i) == (i == 2 ? 1.0f : 0.0f));
  CHECK(out.reward(0, 2) == 0.0f);
  CHECK(out.episode_length(0, 2) == 11.0f);
  for (std::size_t r = 0; r < 17; ++r)
    CHECK(out.final_obs(r, 2) == obs_before[r]);
  for (std::size_t i : {0u, 1u, 3u, 4u})
    for (std::size_t r = 0; r < 17; ++r)
      REQUIRE(out.obs(r, i) == ref_out.obs(r, i));

  // A huge velocity makes MuJoCo warn (and reset the data itself): a fault of agent 4 only.
  env->batch().data(4)->qvel[0] = 1e300;
  random_actions(actions, 11);
  env->step(actions, out);
  CHECK(env->fault_count() == 2);
  CHECK(out.truncated(0, 4) == 1.0f);
  CHECK(out.reward(0, 4) == 0.0f);
  CHECK(out.truncated(0, 2) == 0.0f);
  CHECK(out.episode_length(0, 2) == 1.0f);  // agent 2 is one step into its new episode
  for (std::size_t r = 0; r < 17; ++r)
    CHECK(std::isfinite(out.obs(r, 4)));
  for (std::size_t r = 0; r < 17; ++r)
    CHECK(std::isfinite(out.final_obs(r, 4)));
}

TEST_CASE("each agent's mjData stays under 1 MB") {
  CHECK(cheetah(1)->batch().bytes_per_agent() < (std::size_t{1} << 20));
  CHECK(reach(1)->batch().bytes_per_agent() < (std::size_t{1} << 20));
}

TEST_CASE("Reach goals are uniform in [-0.15, 0.15]^2 x [0, 0.3], fresh every episode") {
  constexpr std::size_t n = 3000;
  auto env = reach(n);
  StepOutput out(env->spec(), n);
  env->reset(4, out);
  CHECK(env->spec().obs_dim == 9);
  CHECK(env->spec().act_dim == 3);
  CHECK(env->spec().max_episode_steps == 50);
  const double lo[3] = {-0.15, -0.15, 0.0}, hi[3] = {0.15, 0.15, 0.3};
  for (std::size_t k = 0; k < 3; ++k) {
    double sum = 0, sq = 0, g_min = 1, g_max = -1;
    for (std::size_t i = 0; i < n; ++i) {
      const double g = out.obs(6 + k, i);
      g_min = std::min(g_min, g);
      g_max = std::max(g_max, g);
      sum += g;
      sq += g * g;
    }
    CHECK(g_min >= lo[k]);
    CHECK(g_max < hi[k]);
    const double mean = sum / n, var = sq / n - mean * mean, width = hi[k] - lo[k];
    CHECK(std::abs(mean - 0.5 * (lo[k] + hi[k])) < 4 * width / std::sqrt(12.0 * n));
    CHECK(var == doctest::Approx(width * width / 12).epsilon(0.08));
  }
  // Same seed, same goals; the next episode draws new ones (2-step episodes, to be quick).
  ReachConfig short_episodes;
  short_episodes.num_agents = 64;
  short_episodes.episode_steps = 2;
  auto again = make_reach(short_episodes);
  StepOutput out2(again->spec(), 64);
  again->reset(4, out2);
  for (std::size_t i = 0; i < 64; ++i)
    REQUIRE(out2.obs(6, i) == out.obs(6, i));
  simd::Arena arena;
  simd::MatView actions = arena.alloc<float>(3, 64);
  std::fill(actions.data, actions.data + 3 * actions.ld, 0.0f);
  for (int t = 0; t < 2; ++t)
    again->step(actions, out2);
  CHECK(out2.truncated(0, 0) == 1.0f);
  for (std::size_t i = 0; i < 64; ++i)
    REQUIRE(out2.obs(6, i) != out.obs(6, i));
}

TEST_CASE("Reach success is d < 0.05 and the reward is -d (dense) or -(d > 0.05) (sparse)") {
  constexpr std::size_t n = 1000;
  for (ReachReward kind : {ReachReward::kDense, ReachReward::kSparse}) {
    auto env = reach(n, kind);
    StepOutput out(env->spec(), n);
    simd::Arena arena;
    simd::MatView actions = arena.alloc<float>(3, n);
    env->reset(6, out);
    std::size_t successes = 0;
    for (uint32_t t = 0; t < 3; ++t) {
      random_actions(actions, t);
      for (std::size_t i = 0; i < actions.ld; ++i)
        actions(0, i) *= 0.2f;  // stay near the start
      env->step(actions, out);
      for (std::size_t i = 0; i < n; ++i) {
        double d2 = 0;
        for (std::size_t k = 0; k < 3; ++k)
          d2 += std::pow(out.final_obs(k, i) - out.final_obs(6 + k, i), 2);
        const double d = std::sqrt(d2);
        if (std::abs(d - 0.05) < 1e-5)
          continue;  // too close to the boundary for float observations
        REQUIRE(out.success(0, i) == (d < 0.05 ? 1.0f : 0.0f));
        if (kind == ReachReward::kDense)
          REQUIRE(out.reward(0, i) == doctest::Approx(-d).epsilon(1e-5));
        else
          REQUIRE(out.reward(0, i) == (d < 0.05 ? 0.0f : -1.0f));
        successes += out.success(0, i) != 0.0f;
      }
    }
    CHECK(successes > 0);  // both branches were exercised
    CHECK(successes < 3 * n / 2);
  }
}

TEST_CASE("a Reach action moves the end effector about 0.05 m per unit, z never below the table") {
  auto env = reach(1);
  StepOutput out(env->spec(), 1);
  simd::Arena arena;
  simd::MatView actions = arena.alloc<float>(3, 1);
  env->reset(1, out);
  for (std::size_t k = 0; k < 3; ++k) {
    std::fill(actions.data, actions.data + 3 * actions.ld, 0.0f);
    const float before[3] = {out.obs(0, 0), out.obs(1, 0), out.obs(2, 0)};
    actions(k, 0) = 1.0f;
    env->step(actions, out);
    CAPTURE(k);
    for (std::size_t j = 0; j < 3; ++j) {
      const double moved = out.obs(j, 0) - before[j];
      if (j == k) {
        CHECK(moved > 0.03);
        CHECK(moved < 0.06);
      } else {
        CHECK(std::abs(moved) < 0.02);
      }
    }
  }
  std::fill(actions.data, actions.data + 3 * actions.ld, 0.0f);
  actions(2, 0) = -1.0f;
  double lowest = 1;
  for (int t = 0; t < 15; ++t) {
    env->step(actions, out);
    lowest = std::min(lowest, double(out.obs(2, 0)));
  }
  // The target is clipped at z = 0; the servos may overshoot it by about a centimetre, and
  // with the action released the end effector comes back up to the table top.
  CHECK(lowest > -0.02);
  CHECK(lowest < 0.02);
  std::fill(actions.data, actions.data + 3 * actions.ld, 0.0f);
  for (int t = 0; t < 10; ++t)
    env->step(actions, out);
  CHECK(out.obs(2, 0) > -0.005);
  CHECK(out.obs(2, 0) < 0.01);
}

TEST_CASE_TEMPLATE("a MuJoCo environment restored from its state() steps on bitwise", Env,
                   HalfCheetah, Reach) {
  constexpr std::size_t n = 6;
  auto make = [] {
    if constexpr (std::is_same_v<Env, HalfCheetah>)
      return cheetah(n);
    else
      return reach(n);
  };
  auto env = make();
  StepOutput out(env->spec(), n);
  simd::Arena arena;
  simd::MatView actions = arena.alloc<float>(env->spec().act_dim, n);
  env->reset(8, out);
  for (uint32_t t = 0; t < 48; ++t) {
    random_actions(actions, t);
    env->step(actions, out);
  }
  std::vector<std::vector<char>> saved;
  for (StateArray& a : env->state())
    std::visit(
        [&](auto span) {
          const char* p = reinterpret_cast<const char*>(span.data());
          saved.emplace_back(p, p + span.size_bytes());
        },
        a.data);

  auto restored = make();
  StepOutput out2(restored->spec(), n);
  restored->reset(123, out2);
  std::vector<StateArray> arrays = restored->state();
  REQUIRE(arrays.size() == saved.size());
  for (std::size_t k = 0; k < arrays.size(); ++k)
    std::visit(
        [&](auto span) {
          REQUIRE(span.size_bytes() == saved[k].size());
          std::memcpy(reinterpret_cast<char*>(span.data()), saved[k].data(), saved[k].size());
        },
        arrays[k].data);
  restored->state_loaded();

  const mjModel* m = env->batch().model();
  for (uint32_t t = 48; t < 120; ++t) {  // crosses Reach's episode ends at 50 and 100
    random_actions(actions, t);
    env->step(actions, out);
    restored->step(actions, out2);
    for (std::size_t i = 0; i < n; ++i) {
      const mjData* a = env->batch().data(i);
      const mjData* b = restored->batch().data(i);
      REQUIRE(same_doubles(a->qpos, b->qpos, m->nq));
      REQUIRE(same_doubles(a->qvel, b->qvel, m->nv));
      REQUIRE(same_doubles(a->qacc_warmstart, b->qacc_warmstart, m->nv));
      REQUIRE(out.reward(0, i) == out2.reward(0, i));
      for (std::size_t r = 0; r < env->spec().obs_dim; ++r)
        REQUIRE(out.obs(r, i) == out2.obs(r, i));
    }
  }
}
