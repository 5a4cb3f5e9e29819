#pragma once
// The squashed-Gaussian policy head of SAC, on the actor MLP's output.
//
// The actor outputs (2 A x ld): rows [0, A) are the mean mu, rows [A, 2A) an unbounded
// raw log-std r. With bounds [lo, hi] (default [-5, 2], CleanRL's choice):
//   log_std = lo + (hi - lo) (tanh(r) + 1) / 2         smooth, never clamped
//   u = mu + exp(log_std) eps,   eps ~ N(0, 1)         the reparameterised sample
//   a = tanh(u)                                        the action, in (-1, 1)
//   log pi(a) = sum_j [ -eps_j^2 / 2 - log_std_j - log(2 pi) / 2 - log(1 - tanh(u_j)^2) ]
// with log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u)), which stays finite as |u| grows.
// The deterministic action is tanh(mu).
//
// backward() takes dL/da and dL/dlog_pi per sample and returns dL/d(actor output):
//   dL/dmu      = g_a (1 - a^2) + g_lp 2 a
//   dL/dlog_std = g_a (1 - a^2) sigma eps + g_lp (2 a sigma eps - 1)
//   dL/dr       = dL/dlog_std (hi - lo) (1 - tanh(r)^2) / 2

#include "simd/layout.hpp"

#include <cstddef>

namespace mas::nn {

struct LogStdBounds {
  float lo = -5.0f;
  float hi = 2.0f;
};

class SquashedGaussian {
 public:
  SquashedGaussian(std::size_t act_dim, std::size_t max_batch, LogStdBounds bounds = {});

  std::size_t act_dim() const { return act_dim_; }
  const LogStdBounds& bounds() const { return bounds_; }

  // head (2A x ld), eps (A x ld): writes action() and log_prob() for the first batch columns
  // and keeps what backward() needs.
  void sample(simd::ConstMatView head, simd::ConstMatView eps, std::size_t batch);
  // action() = tanh(mu); log_prob() is left as it was.
  void deterministic(simd::ConstMatView head, std::size_t batch);

  simd::ConstMatView action() const { return action_; }      // (A x ld)
  simd::ConstMatView log_prob() const { return log_prob_; }  // (1 x ld)

  // d_action (A x ld), d_log_prob (1 x ld) -> d_head (2A x ld), for the last sample().
  void backward(simd::ConstMatView d_action, simd::ConstMatView d_log_prob,
                simd::MatView d_head) const;

 private:
  std::size_t act_dim_, max_batch_, batch_ = 0;
  LogStdBounds bounds_;
  simd::Arena arena_;
  simd::MatView action_;     // (A x ld)
  simd::MatView log_prob_;   // (1 x ld)
  simd::MatView sigma_eps_;  // (A x ld) exp(log_std) * eps
  simd::MatView tanh_raw_;   // (A x ld) tanh(r)
};

}  // namespace mas::nn
