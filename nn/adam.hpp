#pragma once
// The optimiser steps on whole networks: Adam's state for one Mlp (all its members), first and
// second moments in flat buffers of the network's shape and the step count for bias
// correction; Polyak averaging of one network toward another.

#include "nn/kernels.hpp"
#include "nn/mlp.hpp"

#include <cstddef>
#include <cstdint>
#include <span>

namespace mas::nn {

class Adam {
 public:
  Adam(const Mlp& mlp, AdamConfig config = {});

  // mlp.params() -= the Adam step for mlp.grads(), one fused pass; with packed (mlp's bf16
  // copies), also repacks them: their rows of W from the same pass, their rows of W^T after it.
  void step(Mlp& mlp, PackedWeights* packed = nullptr);

  const AdamConfig& config() const { return config_; }
  void set_lr(float lr) { config_.lr = lr; }
  std::span<float> m() { return {m_, size_}; }
  std::span<float> v() { return {v_, size_}; }
  std::span<uint64_t> steps() { return {&steps_, 1}; }  // as a span, for checkpoints
  uint64_t step_count() const { return steps_; }

 private:
  AdamConfig config_;
  std::size_t size_;
  simd::Arena arena_;
  float* m_;
  float* v_;
  uint64_t steps_ = 0;
};

// target.params() = tau source.params() + (1 - tau) target.params() (networks of one shape);
// with packed (target's bf16 copies), also repacks them, as Adam::step does.
void polyak_update(float tau, const Mlp& source, Mlp& target, PackedWeights* packed = nullptr);

}  // namespace mas::nn
