#include "mas/replay.hpp"

#include "mas/rng_purpose.hpp"

#include <fmt/core.h>

#include <algorithm>
#include <cstdint>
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
  return double(sizeof(float)) * double(record_floats(obs_dim, act_dim)) * double(capacity);
}

ReplayBuffer::ReplayBuffer(std::size_t obs_dim, std::size_t act_dim, std::size_t capacity)
    : capacity_(capacity), shape_{obs_dim, act_dim, record_floats(obs_dim, act_dim)} {
  if (obs_dim == 0 || act_dim == 0 || capacity == 0)
    throw std::invalid_argument(
        fmt::format("replay buffer needs positive sizes, got obs_dim {}, act_dim {}, capacity {}",
                    obs_dim, act_dim, capacity));
  records_ = arena_.alloc<float>(capacity, shape_[2]);
  assert(records_.ld == shape_[2]);
}

ReplayBuffer::Fields ReplayBuffer::fields() const {
  const std::size_t obs = obs_dim(), act = act_dim();
  return {0, obs, 2 * obs, 2 * obs + act, 2 * obs + act + 1};
}

void ReplayBuffer::add(simd::ConstMatView obs, simd::ConstMatView action, simd::ConstMatView reward,
                       simd::ConstMatView next_obs, simd::ConstMatView terminated, std::size_t n,
                       const float* drop) {
  if (n > capacity_)
    throw std::invalid_argument(fmt::format(
        "replay buffer of capacity {} cannot take {} transitions at once", capacity_, n));
  assert(obs.rows == obs_dim() && action.rows == act_dim() && next_obs.rows == obs_dim());
  const Fields f = fields();
  std::size_t slot = counters_[1], stored = 0;
  for (std::size_t i = 0; i < n; ++i) {
    if (drop && drop[i] != 0.0f) continue;
    float* record = records_.row(slot);
    for (std::size_t r = 0; r < obs.rows; ++r) {
      record[f.obs + r] = obs(r, i);
      record[f.next_obs + r] = next_obs(r, i);
    }
    for (std::size_t r = 0; r < action.rows; ++r)
      record[f.action + r] = action(r, i);
    record[f.reward] = reward(0, i);
    record[f.terminated] = terminated(0, i);
    slot = slot + 1 == capacity_ ? 0 : slot + 1;
    ++stored;
  }
  counters_[1] = slot;
  counters_[0] = std::min<uint64_t>(capacity_, counters_[0] + stored);
}

void ReplayBuffer::sample(const simd::Rng& rng, uint32_t update, Minibatch& out) const {
  assert(size() > 0);
  const std::size_t batch = out.batch;
  const uint64_t size = counters_[0];
  const std::size_t ld = records_.ld;
  const Fields f = fields();
  using Offsets = xsimd::batch<int32_t, simd::Arch>;
  // A whole register of slots gathers each float of its records with one instruction (int32
  // offsets: a ring of up to 2^31 floats); a partial one, or a larger ring, copies value by
  // value.
  const bool offsets_fit = capacity_ * ld <= std::size_t{INT32_MAX};
  auto slot_of = [size](uint32_t word) { return (uint64_t{word} * size) >> 32; };
  // Slots are drawn kAhead registers ahead of the gathers and their records prefetched, so
  // that the lines of several registers of slots are in flight at once, not one register's
  // (Zen 5, the car's ring of 10^6: 3.2 us a minibatch against 5.7 without).
  constexpr std::size_t kAhead = 2;
  std::size_t slots[kAhead + 1][simd::kLanes];
  auto draw = [&](std::size_t j0) {
    alignas(simd::kAlignBytes) uint32_t words[simd::kLanes];
    simd::draw_block(rng, static_cast<uint32_t>(j0), {purpose(Purpose::kReplaySlot), update}, 0)
        .w[0]
        .store_aligned(words);
    std::size_t* block = slots[j0 / simd::kLanes % (kAhead + 1)];
    for (std::size_t l = 0; l < simd::kLanes; ++l) {
      block[l] = static_cast<std::size_t>(slot_of(words[l]));
      for (std::size_t c = 0; c < ld; c += kLineFloats)
        __builtin_prefetch(records_.row(block[l]) + c);
    }
  };
  // The rows of `to` are the record's floats from `first` on: out(r, j) = record_j[first + r].
  struct Target {
    std::size_t first;
    const simd::MatView& to;
  };
  const Target targets[] = {{f.obs, out.obs},
                            {f.next_obs, out.next_obs},
                            {f.action, out.action},
                            {f.reward, out.reward},
                            {f.terminated, out.terminated}};
  for (std::size_t j0 = 0; j0 < batch && j0 < kAhead * simd::kLanes; j0 += simd::kLanes)
    draw(j0);
  for (std::size_t j0 = 0; j0 < batch; j0 += simd::kLanes) {
    if (j0 + kAhead * simd::kLanes < batch) draw(j0 + kAhead * simd::kLanes);
    const std::size_t* block = slots[j0 / simd::kLanes % (kAhead + 1)];
    if (offsets_fit && j0 + simd::kLanes <= batch) {
      alignas(simd::kAlignBytes) int32_t offsets[simd::kLanes];
      for (std::size_t l = 0; l < simd::kLanes; ++l)
        offsets[l] = static_cast<int32_t>(block[l] * ld);
      const Offsets index = Offsets::load_aligned(offsets);
      for (const Target& t : targets)
        for (std::size_t r = 0; r < t.to.rows; ++r)
          simd::gather(records_.data + t.first + r, index).store_aligned(t.to.row(r) + j0);
      continue;
    }
    for (std::size_t l = 0; l < simd::kLanes && j0 + l < batch; ++l) {
      const float* record = records_.row(block[l]);
      for (const Target& t : targets)
        for (std::size_t r = 0; r < t.to.rows; ++r)
          t.to(r, j0 + l) = record[t.first + r];
    }
  }
}

void ReplayBuffer::append_records(std::vector<nn::Record>& records, const std::string& prefix) {
  const std::size_t ld = records_.ld;
  const std::size_t limit = capacity_ * ld;
  loaded_floats_ = kNotLoaded;
  records.push_back({prefix + ".shape", std::span<uint64_t>(shape_), nn::OnLoad::kMustMatch});
  records.push_back({prefix + ".transitions", std::span<float>(records_.data, size() * ld),
                     nn::OnLoad::kLoad, [this, limit](uint64_t count) {
                       loaded_floats_ = count;
                       return count <= limit ? std::span<float>(records_.data, count)
                                             : std::span<float>();
                     }});
  records.push_back({prefix + ".counters", std::span<uint64_t>(counters_)});
}

void ReplayBuffer::check_loaded() const {
  const uint64_t size = counters_[0], head = counters_[1];
  if (!ring_counters_fit(size, head, capacity_))
    throw std::runtime_error(fmt::format(
        "replay buffer: size {} and head {} do not fit its capacity {}", size, head, capacity_));
  if (loaded_floats_ != kNotLoaded && loaded_floats_ != size * records_.ld)
    throw std::runtime_error(
        fmt::format("replay buffer: its records hold {} floats, its size says {} transitions of {}",
                    loaded_floats_, size, records_.ld));
}

}  // namespace mas
