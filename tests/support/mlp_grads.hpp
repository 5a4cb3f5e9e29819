#pragma once
// Member k's gradients of layer l as double-precision Eigen objects, for comparisons with
// nn/reference.hpp.

#include "nn/mlp.hpp"
#include "nn/reference.hpp"

namespace mas::test {

inline nn::ref::Matrix<double> weight_grad(nn::Mlp& mlp, std::size_t l, std::size_t k = 0) {
  const nn::DenseLayer& layer = mlp.layers()[l];
  nn::ref::Matrix<double> g(layer.out, layer.in);
  for (std::size_t r = 0; r < layer.out; ++r)
    for (std::size_t c = 0; c < layer.in; ++c)
      g(r, c) = mlp.weight_grads(l, k)[r * layer.ldw + c];
  return g;
}

inline nn::ref::Vector<double> bias_grad(nn::Mlp& mlp, std::size_t l, std::size_t k = 0) {
  nn::ref::Vector<double> g(mlp.layers()[l].out);
  for (Eigen::Index r = 0; r < g.size(); ++r)
    g(r) = mlp.bias_grads(l, k)[r];
  return g;
}

}  // namespace mas::test
