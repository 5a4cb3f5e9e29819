#include "mas/replay.hpp"

#include "mas/rng_purpose.hpp"

#include <fmt/core.h>

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <stdexcept>

namespace mas {

Minibatch::Minibatch(std::size_t obs_dim, std::size_t act_dim, std::size_t n) : batch(n) {
  obs = arena_.alloc<float>(obs_dim, n);
  action = arena_.alloc<float>(act_dim, n);
  reward = arena_.alloc<float>(1, n);
  next_obs = arena_.alloc<float>(obs_dim, n);
  terminated = arena_.alloc<float>(1, n);
}

double ReplayBuffer::bytes_for(std::size_t obs_dim, std::size_t act_dim, std::size_t capacity) {
  // each a row per dimension of padded(capacity) floats (see below)
  return double(sizeof(float)) * double(floats_per_transition(obs_dim, act_dim)) *
         double(simd::padded(capacity));
}

ReplayBuffer::ReplayBuffer(std::size_t obs_dim, std::size_t act_dim, std::size_t capacity)
    : capacity_(capacity) {
  if (obs_dim == 0 || act_dim == 0 || capacity == 0)
    throw std::invalid_argument(
        fmt::format("replay buffer needs positive sizes, got obs_dim {}, act_dim {}, capacity {}",
                    obs_dim, act_dim, capacity));
  obs_ = arena_.alloc<float>(obs_dim, capacity);
  action_ = arena_.alloc<float>(act_dim, capacity);
  reward_ = arena_.alloc<float>(1, capacity);
  next_obs_ = arena_.alloc<float>(obs_dim, capacity);
  terminated_ = arena_.alloc<float>(1, capacity);
}

void ReplayBuffer::add(simd::ConstMatView obs, simd::ConstMatView action, simd::ConstMatView reward,
                       simd::ConstMatView next_obs, simd::ConstMatView terminated, std::size_t n,
                       const float* drop) {
  if (n > capacity_)
    throw std::invalid_argument(fmt::format(
        "replay buffer of capacity {} cannot take {} transitions at once", capacity_, n));
  assert(obs.rows == obs_.rows && action.rows == action_.rows && next_obs.rows == obs_.rows);
  if (drop && std::any_of(drop, drop + n, [](float d) { return d != 0.0f; })) {
    // Column by column, leaving the dropped ones out.
    for (std::size_t i = 0; i < n; ++i) {
      if (drop[i] != 0.0f) continue;
      const std::size_t slot = counters_[1];
      for (auto [src, dst] :
           {std::pair{obs, obs_}, std::pair{action, action_}, std::pair{reward, reward_},
            std::pair{next_obs, next_obs_}, std::pair{terminated, terminated_}})
        for (std::size_t r = 0; r < dst.rows; ++r)
          dst(r, slot) = src(r, i);
      counters_[1] = (slot + 1) % capacity_;
      counters_[0] = std::min<uint64_t>(capacity_, counters_[0] + 1);
    }
    return;
  }
  const std::size_t head = counters_[1];
  const std::size_t first = std::min(n, capacity_ - head);  // columns before the wrap
  auto copy = [&](simd::ConstMatView src, simd::MatView dst) {
    for (std::size_t r = 0; r < dst.rows; ++r) {
      std::memcpy(dst.row(r) + head, src.row(r), first * sizeof(float));
      std::memcpy(dst.row(r), src.row(r) + first, (n - first) * sizeof(float));
    }
  };
  copy(obs, obs_);
  copy(action, action_);
  copy(reward, reward_);
  copy(next_obs, next_obs_);
  copy(terminated, terminated_);
  counters_[1] = (head + n) % capacity_;
  counters_[0] = std::min<uint64_t>(capacity_, counters_[0] + n);
}

void ReplayBuffer::sample(const simd::Rng& rng, uint32_t update, Minibatch& out) const {
  assert(size() > 0);
  const std::size_t batch = out.batch;
  const uint64_t size = counters_[0];
  using Slots = xsimd::batch<int32_t, simd::Arch>;
  // A whole register of slots gathers each row's 16 values with one instruction (slots are
  // int32 lanes); a partial one, or a ring past 2^31 slots, copies value by value.
  const bool gather = capacity_ <= std::size_t{INT32_MAX};
  auto slot_of = [size](uint32_t word) { return (uint64_t{word} * size) >> 32; };
  alignas(simd::kAlignBytes) uint32_t words[simd::kLanes];
  alignas(simd::kAlignBytes) int32_t slots[simd::kLanes];
  for (std::size_t j0 = 0; j0 < batch; j0 += simd::kLanes) {
    simd::draw_block(rng, static_cast<uint32_t>(j0), {purpose(Purpose::kReplaySlot), update}, 0)
        .w[0]
        .store_aligned(words);
    if (gather && j0 + simd::kLanes <= batch) {
      for (std::size_t l = 0; l < simd::kLanes; ++l)
        slots[l] = static_cast<int32_t>(slot_of(words[l]));
      const Slots index = Slots::load_aligned(slots);
      auto gather_rows = [&](const simd::MatView& from, const simd::MatView& to) {
        for (std::size_t r = 0; r < from.rows; ++r)
          simd::Batch::gather(from.row(r), index).store_aligned(to.row(r) + j0);
      };
      gather_rows(obs_, out.obs);
      gather_rows(next_obs_, out.next_obs);
      gather_rows(action_, out.action);
      gather_rows(reward_, out.reward);
      gather_rows(terminated_, out.terminated);
      continue;
    }
    for (std::size_t l = 0; l < simd::kLanes && j0 + l < batch; ++l) {
      const auto src = static_cast<std::size_t>(slot_of(words[l]));
      const std::size_t j = j0 + l;
      for (std::size_t r = 0; r < obs_.rows; ++r) {
        out.obs(r, j) = obs_(r, src);
        out.next_obs(r, j) = next_obs_(r, src);
      }
      for (std::size_t r = 0; r < action_.rows; ++r)
        out.action(r, j) = action_(r, src);
      out.reward(0, j) = reward_(0, src);
      out.terminated(0, j) = terminated_(0, src);
    }
  }
}

void ReplayBuffer::append_records(std::vector<nn::Record>& records, const std::string& prefix) {
  const std::size_t filled = size();
  const std::size_t capacity = capacity_;
  loaded_columns_ = {kNotLoaded, kNotLoaded};
  // A record per row of v, named name.<row> (RowNames::kNumbered) or name (a single row).
  enum class RowNames { kNumbered, kSingle };
  auto add_rows = [&](const std::string& name, simd::MatView v, RowNames names) {
    for (std::size_t r = 0; r < v.rows; ++r) {
      float* row = v.row(r);
      records.push_back(
          {names == RowNames::kNumbered ? name + "." + std::to_string(r) : name,
           std::span<float>(row, filled), nn::OnLoad::kLoad, [this, row, capacity](uint64_t count) {
             const bool first = loaded_columns_[0] == kNotLoaded;
             loaded_columns_ = {first ? count : std::min(loaded_columns_[0], count),
                                first ? count : std::max(loaded_columns_[1], count)};
             return count <= capacity ? std::span<float>(row, count) : std::span<float>();
           }});
    }
  };
  add_rows(prefix + ".obs", obs_, RowNames::kNumbered);
  add_rows(prefix + ".action", action_, RowNames::kNumbered);
  add_rows(prefix + ".reward", reward_, RowNames::kSingle);
  add_rows(prefix + ".next_obs", next_obs_, RowNames::kNumbered);
  add_rows(prefix + ".terminated", terminated_, RowNames::kSingle);
  records.push_back({prefix + ".counters", std::span<uint64_t>(counters_)});
}

void ReplayBuffer::check_loaded() const {
  const uint64_t size = counters_[0], head = counters_[1];
  if (!ring_counters_fit(size, head, capacity_))
    throw std::runtime_error(fmt::format(
        "replay buffer: size {} and head {} do not fit its capacity {}", size, head, capacity_));
  if (loaded_columns_[0] != kNotLoaded &&
      (loaded_columns_[0] != size || loaded_columns_[1] != size))
    throw std::runtime_error(
        fmt::format("replay buffer: its rows hold {} to {} transitions, its size says {}",
                    loaded_columns_[0], loaded_columns_[1], size));
}

}  // namespace mas
