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
std::span<const Bf16RowCopy> row_copies(const PackedWeights* packed) {
  return packed ? packed->row_copies() : std::span<const Bf16RowCopy>{};
}
// The rows of W^T, after a pass has written the parameters (and the rows of W).
void pack_transposed(const Mlp& mlp, PackedWeights* packed) {
  if (packed) packed->pack_transposed(mlp, packed->first_transposed(), parallel_pass(mlp.size()));
}
}  // namespace

void Adam::step(Mlp& mlp, PackedWeights* packed) {
  assert(mlp.size() == size_ && (!packed || packed->fits(mlp)));
  adam_step(config_, ++steps_, size_, mlp.params().data(), mlp.grads().data(), m_, v_,
            row_copies(packed));
  pack_transposed(mlp, packed);
}

void polyak_update(float tau, const Mlp& source, Mlp& target, PackedWeights* packed) {
  assert(source.size() == target.size() && (!packed || packed->fits(target)));
  polyak_update(tau, target.size(), source.params().data(), target.params().data(),
                row_copies(packed));
  pack_transposed(target, packed);
}

}  // namespace mas::nn
