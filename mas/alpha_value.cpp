#include "mas/alpha_value.hpp"

#include "mas/replay.hpp"
#include "mas/rng_purpose.hpp"

#include <fmt/core.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace mas {

AlphaValueModel::AlphaValueModel(nn::AlphaConditioning conditioning,
                                 std::vector<std::size_t> hidden, std::size_t capacity,
                                 std::size_t batch, uint64_t seed)
    : conditioning_(conditioning),
      capacity_(capacity),
      batch_(batch),
      net_({1, std::move(hidden), 1}),
      opt_(net_),
      ctx_(net_, std::max(batch, std::size_t{4096})) {
  if (conditioning_.input == nn::AlphaInput::kNone) conditioning_.input = nn::AlphaInput::kLog;
  net_.init(seed);
  pair_alpha_ = arena_.alloc<float>(1, capacity);
  pair_return_ = arena_.alloc<float>(1, capacity);
  x_ = arena_.alloc<float>(1, ctx_.max_batch());
  alpha_ = arena_.alloc<float>(1, ctx_.max_batch());
  d_ = arena_.alloc<float>(1, ctx_.max_batch());  // backward() takes the context's ld
}

void AlphaValueModel::add(float alpha, float discounted_return) {
  pair_alpha_(0, counters_[1]) = alpha;
  pair_return_(0, counters_[1]) = discounted_return;
  counters_[1] = (counters_[1] + 1) % capacity_;
  counters_[0] = std::min<uint64_t>(capacity_, counters_[0] + 1);
}

void AlphaValueModel::fit(const simd::Rng& rng, uint32_t refresh, std::size_t steps) {
  const std::size_t n = size();
  if (n == 0) return;
  double mean = 0, sq = 0;
  for (std::size_t i = 0; i < n; ++i)
    mean += pair_return_(0, i);
  mean /= double(n);
  for (std::size_t i = 0; i < n; ++i)
    sq += (pair_return_(0, i) - mean) * (pair_return_(0, i) - mean);
  const double inv_std = 1.0 / std::max(1e-6, std::sqrt(sq / double(n)));
  alignas(simd::kAlignBytes) uint32_t words[simd::kLanes];
  std::vector<float> target(batch_);
  for (std::size_t s = 0; s < steps; ++s) {
    // Minibatch slot j holds pair (w_j n) >> 32, w_j from (j, kAlphaValueSlot, refresh, s).
    for (std::size_t j0 = 0; j0 < batch_; j0 += simd::kLanes) {
      simd::draw_block(rng, static_cast<uint32_t>(j0), {purpose(Purpose::kAlphaValueSlot), refresh},
                       static_cast<uint32_t>(s))
          .w[0]
          .store_aligned(words);
      for (std::size_t l = 0; l < simd::kLanes && j0 + l < batch_; ++l) {
        const auto src = static_cast<std::size_t>((uint64_t{words[l]} * n) >> 32);
        alpha_(0, j0 + l) = pair_alpha_(0, src);
        target[j0 + l] = static_cast<float>((pair_return_(0, src) - mean) * inv_std);
      }
    }
    conditioning_.write(alpha_.data, x_.data, batch_);
    nn::forward(net_, x_, batch_, ctx_);
    for (std::size_t j = 0; j < batch_; ++j)
      d_(0, j) = (ctx_.output()(0, j) - target[j]) / static_cast<float>(batch_);
    nn::backward(net_, ctx_, d_, nn::Gradients::kParams);
    opt_.step(net_);
  }
}

std::vector<double> AlphaValueModel::values(const std::vector<float>& alphas) {
  std::vector<double> v(alphas.size());
  // In chunks of the context's batch: a Proj grid may hold up to 100001 points.
  for (std::size_t first = 0; first < alphas.size(); first += ctx_.max_batch()) {
    const std::size_t n = std::min(ctx_.max_batch(), alphas.size() - first);
    std::copy_n(alphas.begin() + static_cast<std::ptrdiff_t>(first), n, alpha_.data);
    conditioning_.write(alpha_.data, x_.data, n);
    nn::forward(net_, x_, n, ctx_);
    for (std::size_t i = 0; i < n; ++i)
      v[first + i] = ctx_.output()(0, i);
  }
  return v;
}

void AlphaValueModel::append_records(std::vector<nn::Record>& records, const std::string& prefix) {
  nn::append_records(records, prefix + ".net", net_, shape_, &opt_);
  records.push_back({prefix + ".pair_alpha", std::span<float>(pair_alpha_.data, pair_alpha_.ld)});
  records.push_back(
      {prefix + ".pair_return", std::span<float>(pair_return_.data, pair_return_.ld)});
  records.push_back({prefix + ".counters", std::span<uint64_t>(counters_)});
}

void AlphaValueModel::check_loaded() const {
  if (!ring_counters_fit(counters_[0], counters_[1], capacity_))
    throw std::runtime_error(
        fmt::format("V(alpha) pairs: size {} and head {} do not fit the capacity {}", counters_[0],
                    counters_[1], capacity_));
}

}  // namespace mas
