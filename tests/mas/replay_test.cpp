#include "mas/replay.hpp"

#include "nn/serialize.hpp"
#include "tests/support/files.hpp"

#include <doctest/doctest.h>
#include <unistd.h>

#include <array>
#include <filesystem>
#include <memory>
#include <set>
#include <stdexcept>
#include <vector>

using namespace mas;

namespace {
// n transitions whose every field encodes its id: obs = (id, -id), action = id / 10, ...
struct Transitions {
  simd::Arena arena;
  simd::MatView obs, action, reward, next_obs, terminated;
  Transitions(std::size_t n, float first_id) {
    obs = arena.alloc<float>(2, n);
    action = arena.alloc<float>(1, n);
    reward = arena.alloc<float>(1, n);
    next_obs = arena.alloc<float>(2, n);
    terminated = arena.alloc<float>(1, n);
    for (std::size_t i = 0; i < n; ++i) {
      const float id = first_id + float(i);
      obs(0, i) = id;
      obs(1, i) = -id;
      action(0, i) = id / 10;
      reward(0, i) = 2 * id;
      next_obs(0, i) = id + 0.5f;
      next_obs(1, i) = -id - 0.5f;
      terminated(0, i) = float(int(id) % 3 == 0);
    }
  }
};
}  // namespace

TEST_CASE("the replay ring keeps the newest transitions and samples them whole") {
  ReplayBuffer buffer(2, 1, 50);
  for (int step = 0; step < 4; ++step) {
    Transitions t(17, float(17 * step));
    buffer.add(t.obs, t.action, t.reward, t.next_obs, t.terminated, 17);
  }
  CHECK(buffer.size() == 50);  // 68 added, the oldest 18 overwritten
  Minibatch mb(2, 1, 1000);
  buffer.sample(simd::Rng{1}, 0, mb);
  std::set<int> seen;
  for (std::size_t j = 0; j < mb.batch; ++j) {
    const float id = mb.obs(0, j);
    REQUIRE(id >= 18.0f);
    REQUIRE(id < 68.0f);
    REQUIRE(mb.obs(1, j) == -id);
    REQUIRE(mb.action(0, j) == id / 10);
    REQUIRE(mb.reward(0, j) == 2 * id);
    REQUIRE(mb.next_obs(0, j) == id + 0.5f);
    REQUIRE(mb.terminated(0, j) == float(int(id) % 3 == 0));
    seen.insert(int(id));
  }
  CHECK(seen.size() == 50);  // 1000 uniform draws over 50 slots reach all of them
}

TEST_CASE("slot j holds the same transition at every batch size, gathered or copied") {
  // Whole registers of slots are gathered and a partial one copied value by value: slot j's
  // draw does not depend on the batch, so every size must agree with the largest column by
  // column (1 and 15: copies only; 16: one gather; 17 and 1000: both).
  ReplayBuffer buffer(2, 1, 300);
  Transitions t(300, 1.0f);
  buffer.add(t.obs, t.action, t.reward, t.next_obs, t.terminated, 300);
  Minibatch all(2, 1, 1000);
  buffer.sample(simd::Rng{4}, 9, all);
  for (std::size_t batch : {1u, 15u, 16u, 17u, 999u}) {
    CAPTURE(batch);
    Minibatch mb(2, 1, batch);
    buffer.sample(simd::Rng{4}, 9, mb);
    std::size_t differ = 0;
    for (std::size_t j = 0; j < batch; ++j) {
      for (std::size_t r = 0; r < 2; ++r)
        differ += mb.obs(r, j) != all.obs(r, j) || mb.next_obs(r, j) != all.next_obs(r, j);
      differ += mb.action(0, j) != all.action(0, j) || mb.reward(0, j) != all.reward(0, j) ||
                mb.terminated(0, j) != all.terminated(0, j);
    }
    CHECK(differ == 0);
  }
}

TEST_CASE("faulted steps are left out of the replay ring, across its wrap") {
  ReplayBuffer buffer(2, 1, 20);
  std::vector<float> drop(17, 0.0f);
  drop[3] = drop[16] = 1.0f;  // ids 3 and 16, then 20 and 33
  std::set<int> kept;
  for (int step = 0; step < 2; ++step) {
    Transitions t(17, float(17 * step));
    buffer.add(t.obs, t.action, t.reward, t.next_obs, t.terminated, 17, drop.data());
    CHECK(buffer.size() == std::min<std::size_t>(20, 15 * (step + 1)));
  }
  // 30 kept (ids 0-33 without 3, 16, 20, 33), the newest 20 of them in the ring: 11..32.
  Minibatch mb(2, 1, 2000);
  buffer.sample(simd::Rng{1}, 0, mb);
  for (std::size_t j = 0; j < mb.batch; ++j) {
    const int id = int(mb.obs(0, j));
    REQUIRE(id != 16);
    REQUIRE(id != 20);
    REQUIRE(id >= 11);
    REQUIRE(id <= 32);
    REQUIRE(mb.reward(0, j) == 2.0f * float(id));
    REQUIRE(mb.next_obs(1, j) == -float(id) - 0.5f);
    kept.insert(id);
  }
  CHECK(kept.size() == 20);
  // A drop mask of zeros stores everything, as without one.
  ReplayBuffer plain(2, 1, 20);
  std::vector<float> none(17, 0.0f);
  Transitions t(17, 0.0f);
  plain.add(t.obs, t.action, t.reward, t.next_obs, t.terminated, 17, none.data());
  CHECK(plain.size() == 17);
}

TEST_CASE("the same update index samples the same minibatch, another index another") {
  ReplayBuffer buffer(2, 1, 100);
  Transitions t(100, 0.0f);
  buffer.add(t.obs, t.action, t.reward, t.next_obs, t.terminated, 100);
  Minibatch a(2, 1, 33), b(2, 1, 33), c(2, 1, 33);
  buffer.sample(simd::Rng{7}, 5, a);
  buffer.sample(simd::Rng{7}, 5, b);
  buffer.sample(simd::Rng{7}, 6, c);
  CHECK(std::equal(a.obs.data, a.obs.data + 33, b.obs.data));
  CHECK(!std::equal(a.obs.data, a.obs.data + 33, c.obs.data));
}

TEST_CASE("a replay buffer refuses zero sizes and batches larger than itself") {
  CHECK_THROWS_WITH_AS(ReplayBuffer(0, 1, 10), doctest::Contains("obs_dim 0"),
                       std::invalid_argument);
  ReplayBuffer small(2, 1, 10);
  Transitions t(17, 0.0f);
  CHECK_THROWS_WITH_AS(small.add(t.obs, t.action, t.reward, t.next_obs, t.terminated, 17),
                       doctest::Contains("17"), std::invalid_argument);
}

TEST_CASE("a replay checkpoint holds the filled records only and restores them whole") {
  // One file per process: ctest runs this suite on 1 and 2 threads at the same time.
  const auto path = std::filesystem::temp_directory_path() /
                    ("mas_replay_checkpoint_test_" + std::to_string(::getpid()) + ".bin");
  ReplayBuffer buffer(2, 1, 100000);
  Transitions t(17, 0.0f);
  buffer.add(t.obs, t.action, t.reward, t.next_obs, t.terminated, 17);
  std::vector<nn::Record> records;
  buffer.append_records(records, "replay");
  nn::save_records(path, records);
  // 17 records of 16 floats plus the names: far below the 100000-record capacity.
  CHECK(std::filesystem::file_size(path) < 4096);

  ReplayBuffer restored(2, 1, 100000);
  std::vector<nn::Record> into;
  restored.append_records(into, "replay");
  nn::load_records(path, into);
  CHECK(restored.size() == 17);
  Minibatch a(2, 1, 64), b(2, 1, 64);
  buffer.sample(simd::Rng{3}, 1, a);
  restored.sample(simd::Rng{3}, 1, b);
  for (std::size_t j = 0; j < 64; ++j) {
    REQUIRE(a.obs(0, j) == b.obs(0, j));
    REQUIRE(a.obs(1, j) == b.obs(1, j));
    REQUIRE(a.action(0, j) == b.action(0, j));
    REQUIRE(a.reward(0, j) == b.reward(0, j));
    REQUIRE(a.next_obs(1, j) == b.next_obs(1, j));
    REQUIRE(a.terminated(0, j) == b.terminated(0, j));
  }

  // A buffer too small for the checkpoint refuses it and keeps what it had; so does one of
  // other dimensions, though its records are as long.
  struct Refusing {
    std::size_t obs_dim, capacity;
    const char* reason;
  };
  for (const Refusing& r : {Refusing{2, 10, "room"}, Refusing{3, 100000, "replay.shape"}}) {
    CAPTURE(r.reason);
    ReplayBuffer refusing(r.obs_dim, 1, r.capacity);
    std::vector<nn::Record> refusing_records;
    refusing.append_records(refusing_records, "replay");
    CHECK_THROWS_WITH_AS(nn::load_records(path, refusing_records), doctest::Contains(r.reason),
                         std::runtime_error);
    CHECK(refusing.size() == 0);
  }
  std::filesystem::remove(path);
}

TEST_CASE("a replay checkpoint whose counters do not fit its records or capacity is refused") {
  test::TempDir dir("mas_replay_counters");
  const auto path = dir.path / "replay.bin";
  ReplayBuffer buffer(2, 1, 64);
  Transitions t(17, 0.0f);
  buffer.add(t.obs, t.action, t.reward, t.next_obs, t.terminated, 17);
  std::vector<nn::Record> records;
  buffer.append_records(records, "replay");
  // Saves the buffer with these counters (size, head), as a hostile file with a valid
  // checksum could hold them, and loads it into a new buffer.
  auto reload = [&](std::array<uint64_t, 2> counters) {
    records.back() = {"replay.counters", std::span<uint64_t>(counters)};
    nn::save_records(path, records);
    auto restored = std::make_unique<ReplayBuffer>(2, 1, 64);
    std::vector<nn::Record> into;
    restored->append_records(into, "replay");
    nn::load_records(path, into);
    return restored;
  };
  for (std::array<uint64_t, 2> counters :
       {std::array<uint64_t, 2>{17, 99}, {17, 16}, {65, 1}, {16, 16}}) {
    CAPTURE(counters[0]);
    CAPTURE(counters[1]);
    CHECK_THROWS_WITH_AS(reload(counters)->check_loaded(), doctest::Contains("replay buffer"),
                         std::runtime_error);
  }
  CHECK_NOTHROW(reload({17, 17})->check_loaded());
  // Transitions that are no whole number of records, with counters that fit them otherwise.
  const std::size_t floats = ReplayBuffer::record_floats(2, 1);
  std::vector<float> ragged(17 * floats - 3, 1.0f);
  records[1] = {"replay.transitions", std::span<float>(ragged)};
  CHECK_THROWS_WITH_AS(reload({17, 17})->check_loaded(), doctest::Contains("records hold 269"),
                       std::runtime_error);
}
