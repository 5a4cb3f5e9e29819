#include "nn/gaussian.hpp"

#include "simd/parallel.hpp"
#include "simd/vmath.hpp"

#include <cmath>
#include <numbers>
#include <stdexcept>
#include <string>

namespace mas::nn {

namespace {
using simd::Batch;
using simd::kLanes;
using simd::load;
using simd::store;

constexpr float kHalfLog2Pi = 0.91893853320467274f;
constexpr float kLog2 = std::numbers::ln2_v<float>;
constexpr std::size_t kChunk = 256;
}  // namespace

SquashedGaussian::SquashedGaussian(std::size_t act_dim, std::size_t max_batch, LogStdBounds bounds)
    : act_dim_(act_dim), max_batch_(max_batch), bounds_(bounds) {
  if (act_dim == 0) throw std::invalid_argument("SquashedGaussian: act_dim must be >= 1, got 0");
  if (!(bounds.lo < bounds.hi))
    throw std::invalid_argument("SquashedGaussian: log-std bounds need lo < hi, got [" +
                                std::to_string(bounds.lo) + ", " + std::to_string(bounds.hi) + "]");
  action_ = arena_.alloc<float>(act_dim, max_batch);
  log_prob_ = arena_.alloc<float>(1, max_batch);
  sigma_eps_ = arena_.alloc<float>(act_dim, max_batch);
  tanh_raw_ = arena_.alloc<float>(act_dim, max_batch);
}

void SquashedGaussian::sample(simd::ConstMatView head, simd::ConstMatView eps, std::size_t batch) {
  assert(head.rows == 2 * act_dim_ && eps.rows >= act_dim_ && batch <= max_batch_);
  batch_ = batch;
  const Batch lo(bounds_.lo), half_range(0.5f * (bounds_.hi - bounds_.lo));
  simd::parallel_chunks(batch, kChunk, [&](std::size_t, std::size_t b, std::size_t e) {
    for (std::size_t i = b; i < e; i += kLanes) {
      Batch lp(0.0f);
      for (std::size_t j = 0; j < act_dim_; ++j) {
        const Batch mu = load(head.row(j) + i);
        const Batch t = xsimd::tanh(load(head.row(act_dim_ + j) + i));
        const Batch log_std = xsimd::fma(half_range, t + Batch(1.0f), lo);
        const Batch ep = load(eps.row(j) + i);
        const Batch se = xsimd::exp(log_std) * ep;
        const Batch u = mu + se;
        // log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u))
        const Batch log_jac = Batch(2.0f) * (Batch(kLog2) - u - simd::softplus(Batch(-2.0f) * u));
        lp += Batch(-0.5f) * ep * ep - log_std - Batch(kHalfLog2Pi) - log_jac;
        store(action_.row(j) + i, xsimd::tanh(u));
        store(sigma_eps_.row(j) + i, se);
        store(tanh_raw_.row(j) + i, t);
      }
      store(log_prob_.data + i, lp);
    }
  });
}

void SquashedGaussian::deterministic(simd::ConstMatView head, std::size_t batch) {
  assert(head.rows == 2 * act_dim_ && batch <= max_batch_);
  simd::parallel_chunks(batch, kChunk, [&](std::size_t, std::size_t b, std::size_t e) {
    for (std::size_t j = 0; j < act_dim_; ++j)
      for (std::size_t i = b; i < e; i += kLanes)
        store(action_.row(j) + i, xsimd::tanh(load(head.row(j) + i)));
  });
}

void SquashedGaussian::backward(simd::ConstMatView d_action, simd::ConstMatView d_log_prob,
                                simd::MatView d_head) const {
  assert(d_action.rows == act_dim_ && d_head.rows == 2 * act_dim_);
  const Batch half_range(0.5f * (bounds_.hi - bounds_.lo)), one(1.0f), two(2.0f);
  simd::parallel_chunks(batch_, kChunk, [&](std::size_t, std::size_t b, std::size_t e) {
    for (std::size_t i = b; i < e; i += kLanes) {
      const Batch g_lp = load(d_log_prob.data + i);
      for (std::size_t j = 0; j < act_dim_; ++j) {
        const Batch a = load(action_.row(j) + i);
        const Batch se = load(sigma_eps_.row(j) + i);
        const Batch t = load(tanh_raw_.row(j) + i);
        const Batch g_a = load(d_action.row(j) + i) * (one - a * a);
        const Batch two_a = two * a;
        store(d_head.row(j) + i, g_a + g_lp * two_a);
        const Batch d_log_std = g_a * se + g_lp * (two_a * se - one);
        store(d_head.row(act_dim_ + j) + i, d_log_std * half_range * (one - t * t));
      }
    }
  });
}

}  // namespace mas::nn
