#pragma once
// A plain Eigen implementation of the MLP, its gradients and Adam: the reference the fused
// kernels are tested against (in double precision for gradient checks) and the peer they
// are benchmarked against (in float). Column j of every matrix is sample j.

#include "nn/gaussian.hpp"
#include "nn/mlp.hpp"

#include <Eigen/Dense>

#include <cmath>
#include <vector>

namespace mas::nn::ref {

template <class S>
using Matrix = Eigen::Matrix<S, Eigen::Dynamic, Eigen::Dynamic>;
template <class S>
using Vector = Eigen::Matrix<S, Eigen::Dynamic, 1>;

// The first `cols` columns of a feature-major view as a matrix.
template <class S>
Matrix<S> to_matrix(simd::ConstMatView v, std::size_t cols) {
  Matrix<S> m(v.rows, cols);
  for (std::size_t r = 0; r < v.rows; ++r)
    for (std::size_t c = 0; c < cols; ++c)
      m(r, c) = static_cast<S>(v(r, c));
  return m;
}

template <class S>
Matrix<S> activate(const Matrix<S>& z, Act act) {
  if (act == Act::kRelu) return z.cwiseMax(S(0));
  if (act == Act::kTanh) return z.array().tanh().matrix();
  return z;
}

// act'(z) expressed through y = act(z), as the fused kernels take it.
template <class S>
Matrix<S> activation_derivative(const Matrix<S>& y, Act act) {
  if (act == Act::kRelu) return (y.array() > S(0)).template cast<S>().matrix();
  if (act == Act::kTanh) return (S(1) - y.array().square()).matrix();
  return Matrix<S>::Ones(y.rows(), y.cols());
}

template <class S>
struct EigenMlp {
  std::vector<Matrix<S>> w;  // (out_l x in_l)
  std::vector<Vector<S>> b;  // (out_l)
  std::vector<Act> act;
  std::vector<Matrix<S>> dw;
  std::vector<Vector<S>> db;
  Matrix<S> x;               // the last forward's input
  std::vector<Matrix<S>> y;  // the last forward's layer outputs

  // Member k of mlp.
  explicit EigenMlp(const Mlp& mlp, std::size_t k = 0) {
    for (std::size_t l = 0; l < mlp.layers().size(); ++l) {
      const DenseLayer& layer = mlp.layers()[l];
      Matrix<S> wl(layer.out, layer.in);
      Vector<S> bl(layer.out);
      for (std::size_t r = 0; r < layer.out; ++r) {
        for (std::size_t c = 0; c < layer.in; ++c)
          wl(r, c) = static_cast<S>(mlp.weights(l, k)[r * layer.ldw + c]);
        bl(r) = static_cast<S>(mlp.bias(l, k)[r]);
      }
      w.push_back(wl);
      b.push_back(bl);
      act.push_back(layer.act);
    }
    dw.resize(w.size());
    db.resize(w.size());
    y.resize(w.size());
  }

  const Matrix<S>& forward(const Matrix<S>& input) {
    x = input;
    const Matrix<S>* in = &x;
    for (std::size_t l = 0; l < w.size(); ++l) {
      y[l] = activate<S>((w[l] * *in).colwise() + b[l], act[l]);
      in = &y[l];
    }
    return y.back();
  }

  // Fills dw, db; returns dL/dX.
  Matrix<S> backward(const Matrix<S>& d_out) {
    Matrix<S> dy = d_out;
    for (std::size_t l = w.size(); l-- > 0;) {
      const Matrix<S> dz = dy.cwiseProduct(activation_derivative<S>(y[l], act[l]));
      const Matrix<S>& in = l == 0 ? x : y[l - 1];
      dw[l] = dz * in.transpose();
      db[l] = dz.rowwise().sum();
      dy = w[l].transpose() * dz;
    }
    return dy;
  }
};

// Adam with bias correction over Eigen arrays, the same formula as nn::adam_step.
template <class S>
void adam_step(const AdamConfig& cfg, std::size_t t, Eigen::Ref<Vector<S>> p,
               const Eigen::Ref<const Vector<S>>& g, Eigen::Ref<Vector<S>> m,
               Eigen::Ref<Vector<S>> v) {
  const S step = S(cfg.lr) / (S(1) - std::pow(S(cfg.beta1), S(t)));
  const S inv_sqrt_bc2 = S(1) / std::sqrt(S(1) - std::pow(S(cfg.beta2), S(t)));
  m = S(cfg.beta1) * m + S(1 - cfg.beta1) * g;
  v = S(cfg.beta2) * v + S(1 - cfg.beta2) * g.cwiseProduct(g);
  p.array() -= step * m.array() / (v.array().sqrt() * inv_sqrt_bc2 + S(cfg.eps));
}

// The squashed-Gaussian head for one sample, written from its definition: log N(u; mu,
// sigma) minus the log-determinant of tanh, with no stabilising rewrite (exact in double
// for |u| < 350). head: (2A) = (mu, raw log-std); eps: (A).
template <class S>
struct HeadSample {
  Vector<S> action;
  S log_prob = 0;
};
template <class S>
HeadSample<S> squashed_gaussian(const Vector<S>& head, const Vector<S>& eps, LogStdBounds b) {
  const Eigen::Index a = eps.size();
  HeadSample<S> h;
  h.action.resize(a);
  for (Eigen::Index j = 0; j < a; ++j) {
    const S log_std = S(b.lo) + S(b.hi - b.lo) * (std::tanh(head(a + j)) + S(1)) / S(2);
    const S sigma = std::exp(log_std);
    const S u = head(j) + sigma * eps(j);
    const S z = (u - head(j)) / sigma;
    const S log_normal = -S(0.5) * z * z - std::log(sigma) - S(0.5) * std::log(S(2) * S(M_PI));
    // log(1 - tanh(u)^2) = -2 log cosh(u)
    h.log_prob += log_normal + S(2) * std::log(std::cosh(u));
    h.action(j) = std::tanh(u);
  }
  return h;
}

}  // namespace mas::nn::ref
