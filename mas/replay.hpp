#pragma once
// The replay buffer: a feature-major ring of transitions (s, a, r, s', terminated), one
// column per transition, so a minibatch gathers straight into the networks' layout.
//
// s' is the observation the step reached (StepOutput::final_obs), so truncated episodes
// bootstrap from their real last state; terminated marks the transitions that do not.

#include "nn/serialize.hpp"
#include "simd/layout.hpp"
#include "simd/random.hpp"

#include <array>
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace mas {

// A sampled minibatch: (rows x ld), ld = padded(batch).
struct Minibatch {
  Minibatch(std::size_t obs_dim, std::size_t act_dim, std::size_t batch);
  std::size_t batch;
  simd::MatView obs;         // (obs_dim x ld)
  simd::MatView action;      // (act_dim x ld)
  simd::MatView reward;      // (1 x ld)
  simd::MatView next_obs;    // (obs_dim x ld)
  simd::MatView terminated;  // (1 x ld) 1 or 0

 private:
  simd::Arena arena_;
};

// Whether (size, head) can be the counters of a ring of `capacity` slots filled from slot 0:
// until it is full the head is the size; then any slot. Checked after a checkpoint load.
inline bool ring_counters_fit(uint64_t size, uint64_t head, uint64_t capacity) {
  return size <= capacity && head < capacity && (size == capacity || head == size);
}

class ReplayBuffer {
 public:
  // Throws std::invalid_argument for a zero dimension or capacity.
  ReplayBuffer(std::size_t obs_dim, std::size_t act_dim, std::size_t capacity);
  // The bytes such a buffer holds, without building it.
  static double bytes_for(std::size_t obs_dim, std::size_t act_dim, std::size_t capacity);
  // One transition's floats: obs, next_obs, action, reward and terminated.
  static constexpr std::size_t floats_per_transition(std::size_t obs_dim, std::size_t act_dim) {
    return 2 * obs_dim + act_dim + 2;
  }

  std::size_t size() const { return counters_[0]; }
  std::size_t capacity() const { return capacity_; }
  std::size_t obs_dim() const { return obs_.rows; }
  std::size_t act_dim() const { return action_.rows; }

  // Appends the first n columns as n transitions (n <= capacity), overwriting the oldest.
  // drop (n floats) or null: columns i with drop[i] != 0 are left out (a faulted step,
  // StepOutput::faulted, is no transition of the MDP).
  void add(simd::ConstMatView obs, simd::ConstMatView action, simd::ConstMatView reward,
           simd::ConstMatView next_obs, simd::ConstMatView terminated, std::size_t n,
           const float* drop = nullptr);

  // Slot j of the minibatch holds transition (w_j size) >> 32, where w_j is the first Philox
  // word of (stream j, Purpose::kReplaySlot, update): uniform, with replacement.
  void sample(const simd::Rng& rng, uint32_t update, Minibatch& out) const;

  // Checkpoint records <prefix>.{obs,action,next_obs}.<row>, <prefix>.{reward,terminated}
  // and <prefix>.counters. Each row record holds the filled columns only (size(), at most
  // capacity()), so an early checkpoint of a large buffer stays small; loading takes its
  // length from the file.
  void append_records(std::vector<nn::Record>& records, const std::string& prefix);
  // After a load into those records: throws std::runtime_error unless the counters fit the
  // capacity and every row record held size() columns (a hostile or mismatched file).
  void check_loaded() const;

 private:
  std::size_t capacity_;
  simd::Arena arena_;
  simd::MatView obs_;                          // (obs_dim x capacity)
  simd::MatView action_;                       // (act_dim x capacity)
  simd::MatView reward_;                       // (1 x capacity)
  simd::MatView next_obs_;                     // (obs_dim x capacity)
  simd::MatView terminated_;                   // (1 x capacity)
  std::array<uint64_t, 2> counters_ = {0, 0};  // size, head (next column written)
  // Fewest and most columns of a row loaded since append_records (kNotLoaded: none yet).
  static constexpr uint64_t kNotLoaded = ~uint64_t{0};
  std::array<uint64_t, 2> loaded_columns_ = {kNotLoaded, kNotLoaded};
};

}  // namespace mas
