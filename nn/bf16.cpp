#include "nn/bf16.hpp"

#include "nn/blocking.hpp"

#include <atomic>
#include <cassert>
#include <cmath>
#include <cstdio>

namespace mas::nn {

const char* precision_name(Precision p) { return p == Precision::kBf16 ? "bf16" : "fp32"; }

namespace {
// The bf16 kernel exists in builds that target AVX512_BF16; elsewhere (the portable preset,
// older CPUs) bf16 requests run the fp32 kernels.
#if defined(__AVX512BF16__)
constexpr bool kBf16Compiled = true;
#else
constexpr bool kBf16Compiled = false;
#endif
}  // namespace

bool bf16_available() {
  static const bool available = [] {
    if constexpr (!kBf16Compiled) return false;
    __builtin_cpu_init();
    return __builtin_cpu_supports("avx512bf16") != 0;
  }();
  return available;
}

Precision effective_precision(Precision requested) {
  if (requested == Precision::kFp32 || bf16_available()) return requested;
  static std::atomic<bool> told{false};
  if (!told.exchange(true))
    std::fprintf(stderr, "nn: bf16 requested, but %s; using fp32\n",
                 kBf16Compiled ? "this CPU lacks AVX512_BF16"
                               : "this build does not target AVX512_BF16");
  return Precision::kFp32;
}

void pack_rows(std::size_t m, std::size_t k, StridedMatrix a, bf16* out, std::size_t ldo) {
  assert(ldo >= even(k));
  for (std::size_t i = 0; i < m; ++i) {
    const float* row = a.data + i * a.row_stride;
    bf16* o = out + i * ldo;
    for (std::size_t p = 0; p < k; ++p) o[p] = to_bf16(row[p * a.col_stride]);
    if (k % 2) o[k] = 0;
  }
}

void pack_pairs(std::size_t k, std::size_t n, StridedMatrix x, std::size_t cols_valid, bf16* out,
                std::size_t ldo) {
  const std::size_t cols = simd::padded(n);
  assert(ldo >= 2 * cols && cols_valid <= cols);
  for (std::size_t q = 0; q < even(k) / 2; ++q) {
    bf16* o = out + q * ldo;
    for (std::size_t s = 0; s < 2; ++s) {
      const std::size_t p = 2 * q + s;
      if (p >= k) {
        for (std::size_t j = 0; j < cols; ++j) o[2 * j + s] = 0;
        continue;
      }
      const float* row = x.data + p * x.row_stride;
      for (std::size_t j = 0; j < cols_valid; ++j) o[2 * j + s] = to_bf16(row[j * x.col_stride]);
      for (std::size_t j = cols_valid; j < cols; ++j) o[2 * j + s] = 0;
    }
  }
}

#if defined(__AVX512BF16__)
namespace {

using simd::Batch;
using simd::kLanes;
static_assert(kLanes == 16, "AVX512_BF16 builds use 16-float registers");

// y[0:R, 0:16 C] = act(a[0:R, :] x[:, 0:16 C] + bias), or += when accumulating. Per step q,
// each accumulator lane j gains a(r, 2q) x(2q, j) + a(r, 2q + 1) x(2q + 1, j): one pair of
// a broadcast to every lane as a 32-bit word, 16 pairs of x from one packed row.
template <int R, int C, Act A>
inline void micro_kernel(std::size_t k, PairedMatrix a, const bf16* x,
                         std::size_t ldx, const float* bias, float* y, std::size_t ldy,
                         bool accumulate) {
  __m512 acc[R][C];
  for (int r = 0; r < R; ++r)
    for (int c = 0; c < C; ++c)
      acc[r][c] = accumulate ? _mm512_load_ps(y + r * ldy + c * kLanes)
                             : _mm512_set1_ps(bias ? bias[r] : 0.0f);
  for (std::size_t q = 0; q < even(k) / 2; ++q, x += ldx) {
    __m512bh xv[C];
    for (int c = 0; c < C; ++c)
      xv[c] = reinterpret_cast<__m512bh>(_mm512_load_si512(x + 2 * c * kLanes));
    for (int r = 0; r < R; ++r) {
      uint32_t pair;
      std::memcpy(&pair, a.data + r * a.row_stride + q * a.pair_stride, sizeof pair);
      const __m512bh w = reinterpret_cast<__m512bh>(_mm512_set1_epi32(static_cast<int>(pair)));
      for (int c = 0; c < C; ++c)
        acc[r][c] = _mm512_dpbf16_ps(acc[r][c], w, xv[c]);
    }
  }
  for (int r = 0; r < R; ++r)
    for (int c = 0; c < C; ++c)
      blocking::activate<A>(Batch(acc[r][c])).store_aligned(y + r * ldy + c * kLanes);
}

template <Act A>
void gemm_blocks(std::size_t m, std::size_t n, std::size_t k, PairedMatrix a, const bf16* x, std::size_t ldx, const float* bias, float* y, std::size_t ldy,
                 bool accumulate) {
  blocking::for_each_block(m, n, [&](int rows, int regs, std::size_t i0, std::size_t j0) {
    const PairedMatrix a_block{a.data + i0 * a.row_stride, a.row_stride, a.pair_stride};
    const float* b_block = bias ? bias + i0 : nullptr;
    blocking::dispatch<blocking::kRows, blocking::kRegs>(rows, regs, [&](auto r, auto c) {
      micro_kernel<decltype(r)::value, decltype(c)::value, A>(
          k, a_block, x + 2 * j0, ldx, b_block, y + i0 * ldy + j0, ldy, accumulate);
    });
  });
}

}  // namespace
#endif

void gemm_bf16(std::size_t m, std::size_t n, std::size_t k, PairedMatrix a, const bf16* x, std::size_t ldx, const float* bias, Act act, float* y,
               std::size_t ldy, bool accumulate) {
  assert(bf16_available());
  assert(!accumulate || (bias == nullptr && act == Act::kIdentity));
  if (m == 0 || n == 0) return;
#if defined(__AVX512BF16__)
  switch (act) {
    case Act::kIdentity:
      gemm_blocks<Act::kIdentity>(m, n, k, a, x, ldx, bias, y, ldy, accumulate);
      break;
    case Act::kRelu:
      gemm_blocks<Act::kRelu>(m, n, k, a, x, ldx, bias, y, ldy, accumulate);
      break;
    case Act::kTanh:
      gemm_blocks<Act::kTanh>(m, n, k, a, x, ldx, bias, y, ldy, accumulate);
      break;
  }
#else
  (void)a, (void)x, (void)ldx, (void)bias, (void)act, (void)y, (void)ldy, (void)accumulate;
#endif
}

namespace ref {

void gemm_bf16(std::size_t m, std::size_t n, std::size_t k, PairedMatrix a, const bf16* x, std::size_t ldx, const float* bias, Act act, float* y,
               std::size_t ldy, bool accumulate) {
  for (std::size_t i = 0; i < m; ++i)
    for (std::size_t j = 0; j < n; ++j) {
      double z = accumulate ? y[i * ldy + j] : (bias ? bias[i] : 0.0);
      for (std::size_t p = 0; p < k; ++p)
        z += double{from_bf16(a.data[i * a.row_stride + p / 2 * a.pair_stride + p % 2])} *
             from_bf16(x[p / 2 * ldx + 2 * j + p % 2]);
      if (act == Act::kRelu) z = std::max(z, 0.0);
      if (act == Act::kTanh) z = std::tanh(z);
      y[i * ldy + j] = static_cast<float>(z);
    }
}

}  // namespace ref

}  // namespace mas::nn
