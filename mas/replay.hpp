#pragma once
// The replay buffer: a ring of transitions (s, a, r, s', terminated), each one record of
// floats in a row of its own (sample-major), whole cache lines long. A minibatch reads
// transitions at random, so a transition is kept in as few cache lines as it fits (one for
// ToyHop's and the car's, three for HalfCheetah's) rather than one line per feature;
// sample() gathers the records into the networks' feature-major layout.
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
  // The floats of a transition's record: floats_per_transition rounded up to whole 64-byte
  // cache lines (the same in every build, whatever its SIMD width), the rest zeros.
  static constexpr std::size_t kLineFloats = 16;
  static constexpr std::size_t record_floats(std::size_t obs_dim, std::size_t act_dim) {
    return (floats_per_transition(obs_dim, act_dim) + kLineFloats - 1) / kLineFloats * kLineFloats;
  }

  std::size_t size() const { return counters_[0]; }
  std::size_t capacity() const { return capacity_; }
  std::size_t obs_dim() const { return shape_[0]; }
  std::size_t act_dim() const { return shape_[1]; }
  // The bytes it holds (bytes_for's estimate of it).
  std::size_t bytes() const { return arena_.bytes(); }

  // Appends the first n columns as n transitions (n <= capacity), overwriting the oldest.
  // drop (n floats) or null: columns i with drop[i] != 0 are left out (a faulted step,
  // StepOutput::faulted, is no transition of the MDP).
  void add(simd::ConstMatView obs, simd::ConstMatView action, simd::ConstMatView reward,
           simd::ConstMatView next_obs, simd::ConstMatView terminated, std::size_t n,
           const float* drop = nullptr);

  // Slot j of the minibatch holds transition (w_j size) >> 32, where w_j is the first Philox
  // word of (stream j, Purpose::kReplaySlot, update): uniform, with replacement.
  void sample(const simd::Rng& rng, uint32_t update, Minibatch& out) const;

  // Checkpoint records <prefix>.shape (obs_dim, act_dim, record_floats; OnLoad::kMustMatch),
  // <prefix>.transitions (the filled records only, size() x record_floats floats in slot
  // order, so an early checkpoint of a large buffer stays small; loading takes its length
  // from the file) and <prefix>.counters.
  void append_records(std::vector<nn::Record>& records, const std::string& prefix);
  // After a load into those records: throws std::runtime_error unless the counters fit the
  // capacity and the file held size() records (a hostile or mismatched file).
  void check_loaded() const;

 private:
  // Where each field of a transition starts in its record.
  struct Fields {
    std::size_t obs, next_obs, action, reward, terminated;
  };
  Fields fields() const;

  std::size_t capacity_;
  std::array<uint64_t, 3> shape_;  // obs_dim, act_dim, record_floats
  simd::Arena arena_;
  // (capacity x record_floats): row t is slot t's transition, obs | next_obs | action |
  // reward | terminated | zeros.
  simd::MatView records_;
  std::array<uint64_t, 2> counters_ = {0, 0};  // size, head (next slot written)
  // The floats <prefix>.transitions loaded since append_records (kNotLoaded: none yet).
  static constexpr uint64_t kNotLoaded = ~uint64_t{0};
  uint64_t loaded_floats_ = kNotLoaded;
};

}  // namespace mas
