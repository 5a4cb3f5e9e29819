#include "nn/adam.hpp"

#include <stdexcept>
#include <string>

namespace mas::nn {

Adam::Adam(const Mlp& mlp, AdamConfig config) : config_(config), size_(mlp.size()) {
  if (!(config.lr > 0.0f) || !(config.beta1 >= 0.0f && config.beta1 < 1.0f) ||
      !(config.beta2 >= 0.0f && config.beta2 < 1.0f) || !(config.eps > 0.0f))
    throw std::invalid_argument("Adam: need lr > 0, 0 <= beta1, beta2 < 1 and eps > 0; got lr " +
                                std::to_string(config.lr) + ", betas " +
                                std::to_string(config.beta1) + ", " + std::to_string(config.beta2) +
                                ", eps " + std::to_string(config.eps));
  m_ = arena_.alloc<float>(1, size_).data;
  v_ = arena_.alloc<float>(1, size_).data;
}

namespace {
// What a pass over mlp's parameters calls per chunk to write packed's rows of W, and the rows
// of W^T after it.
AfterChunk rows_of(const Mlp& mlp, PackedWeights* packed) {
  if (!packed) return nullptr;
  return [&mlp, packed](std::size_t i0, std::size_t i1) { packed->pack_rows_between(mlp, i0, i1); };
}
void pack_transposed(const Mlp& mlp, PackedWeights* packed) {
  if (packed) packed->pack_transposed(mlp, packed->first_transposed(), parallel_pass(mlp.size()));
}
}  // namespace

void Adam::step(Mlp& mlp, PackedWeights* packed) {
  assert(mlp.size() == size_);
  adam_step(config_, ++steps_, size_, mlp.params().data(), mlp.grads().data(), m_, v_,
            rows_of(mlp, packed));
  pack_transposed(mlp, packed);
}

void polyak_update(float tau, const Mlp& source, Mlp& target, PackedWeights* packed) {
  assert(source.size() == target.size());
  polyak_update(tau, target.size(), source.params().data(), target.params().data(),
                rows_of(target, packed));
  pack_transposed(target, packed);
}

}  // namespace mas::nn
