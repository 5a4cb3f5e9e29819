#include "nn/kernels.hpp"

#include "nn/avx512_blocks.hpp"
#include "nn/blocking.hpp"

#include <algorithm>
#include <cmath>

namespace mas::nn {

namespace {

using simd::Batch;
using simd::kLanes;
using simd::load;
using simd::store;

using blocking::activate;

// y[0:R, 0:C*kLanes] = act(a[0:R, :] x[:, 0:C*kLanes] + bias), or += with Store::kAccumulate.
// Always inlined into the block loop: left to itself, GCC's choice moved with what else this
// file held (with Adam's passes moved out, it called the 8 x 3 ReLU kernel instead of inlining
// it, and fp32 updates ran 1-3 % slower). Its loops over rows and registers are unrolled
// whole, for the reason dot_products in bf16.cpp gives.
template <int R, int C, Act A, Store S>
[[gnu::always_inline]] inline void micro_kernel(std::size_t k, StridedMatrix a, const float* x,
                                                std::size_t ldx, const float* bias, float* y,
                                                std::size_t ldy) {
  Batch acc[R][C];
  MAS_NN_UNROLL_BLOCK
  for (int r = 0; r < R; ++r) {
    MAS_NN_UNROLL_BLOCK
    for (int c = 0; c < C; ++c)
      acc[r][c] =
          S == Store::kAccumulate ? load(y + r * ldy + c * kLanes) : Batch(bias ? bias[r] : 0.0f);
  }
  const float* ap = a.data;
  for (std::size_t p = 0; p < k; ++p, ap += a.col_stride, x += ldx) {
    Batch xv[C];
    MAS_NN_UNROLL_BLOCK
    for (int c = 0; c < C; ++c)
      xv[c] = load(x + c * kLanes);
    MAS_NN_UNROLL_BLOCK
    for (int r = 0; r < R; ++r) {
      const Batch w(ap[r * a.row_stride]);
      MAS_NN_UNROLL_BLOCK
      for (int c = 0; c < C; ++c)
        acc[r][c] = simd::fma(w, xv[c], acc[r][c]);
    }
  }
  MAS_NN_UNROLL_BLOCK
  for (int r = 0; r < R; ++r) {
    MAS_NN_UNROLL_BLOCK
    for (int c = 0; c < C; ++c)
      store(y + r * ldy + c * kLanes, activate<A>(acc[r][c]));
  }
}

template <Act A, Store S>
void gemm_blocks(std::size_t m, std::size_t n, std::size_t k, StridedMatrix a, const float* x,
                 std::size_t ldx, const float* bias, float* y, std::size_t ldy) {
  using blocking::kFp32Regs, blocking::kFp32Rows;
  blocking::for_each_block<kFp32Rows, kFp32Regs>(
      m, n, [&](int rows, int regs, std::size_t i0, std::size_t j0) {
        const StridedMatrix a_block{a.data + i0 * a.row_stride, a.row_stride, a.col_stride};
        const float* b_block = bias ? bias + i0 : nullptr;
        blocking::dispatch<kFp32Rows, kFp32Regs>(rows, regs, [&](auto r, auto c) {
          micro_kernel<decltype(r)::value, decltype(c)::value, A, S>(
              k, a_block, x + j0, ldx, b_block, y + i0 * ldy + j0, ldy);
        });
      });
}

}  // namespace

void gemm_bias_act(std::size_t m, std::size_t n, std::size_t k, StridedMatrix a, const float* x,
                   std::size_t ldx, const float* bias, Act act, float* y, std::size_t ldy,
                   Store store) {
  const bool accumulate = store == Store::kAccumulate;
  assert(!accumulate || (bias == nullptr && act == Act::kIdentity));
  if (m == 0 || n == 0) return;
  if (accumulate) {  // no bias, no activation (the contract)
    gemm_blocks<Act::kIdentity, Store::kAccumulate>(m, n, k, a, x, ldx, nullptr, y, ldy);
    return;
  }
  blocking::with_act(act, [&](auto a_) {
    gemm_blocks<decltype(a_)::value, Store::kAssign>(m, n, k, a, x, ldx, bias, y, ldy);
  });
}

void activation_backward(std::size_t m, std::size_t n, Act act, const float* y, const float* dy,
                         float* dz, std::size_t ld, float* db, Store db_store) {
  const bool accumulate = db_store == Store::kAccumulate;
  const Batch iota = blocking::lane_index();
  const std::size_t width = simd::padded(n);  // every padding column up to the next line
  assert(width <= ld);
  blocking::with_act(act, [&](auto a_) {
    constexpr Act A = decltype(a_)::value;
    for (std::size_t i = 0; i < m; ++i) {
      Batch sum(0.0f);
      for (std::size_t j = 0; j < width; j += kLanes) {
        const Batch d =
            blocking::activation_delta<A>(load(y + i * ld + j), load(dy + i * ld + j), j, n, iota);
        store(dz + i * ld + j, d);
        sum += d;
      }
      if (db) db[i] = accumulate ? db[i] + xsimd::hadd(sum) : xsimd::hadd(sum);
    }
  });
}

void transpose(std::size_t m, std::size_t n, const float* x, std::size_t ldx, float* xt,
               std::size_t ldxt) {
#if defined(__AVX512F__)
  // 16 x 16 blocks through registers; the blocks past row m of X are zeros, so the same
  // loop writes XT's padding columns.
  for (std::size_t j0 = 0; j0 < n; j0 += 16) {
    const std::size_t cols = std::min<std::size_t>(16, n - j0);
    for (std::size_t i0 = 0; i0 < ldxt; i0 += 16) {
      const std::size_t rows = i0 < m ? std::min<std::size_t>(16, m - i0) : 0;
      const __mmask16 columns = avx512::first_lanes(ldxt - i0);
      __m512 block[16];  // block[l] = X(i0 .. i0 + 15, j0 + l), zero past row m
      avx512::load_transposed(x + i0 * ldx + j0, ldx, rows, cols, block);
      for (std::size_t l = 0; l < cols; ++l)
        _mm512_mask_storeu_ps(xt + (j0 + l) * ldxt + i0, columns, block[l]);
    }
  }
#else
  ref::transpose(m, n, x, ldx, xt, ldxt);
#endif
}

namespace ref {

void gemm_bias_act(std::size_t m, std::size_t n, std::size_t k, StridedMatrix a, const float* x,
                   std::size_t ldx, const float* bias, Act act, float* y, std::size_t ldy,
                   Store store) {
  for (std::size_t i = 0; i < m; ++i)
    for (std::size_t j = 0; j < n; ++j) {
      double z = store == Store::kAccumulate ? y[i * ldy + j] : (bias ? bias[i] : 0.0);
      for (std::size_t p = 0; p < k; ++p)
        z += double{a.data[i * a.row_stride + p * a.col_stride]} * x[p * ldx + j];
      if (act == Act::kRelu) z = std::max(z, 0.0);
      if (act == Act::kTanh) z = std::tanh(z);
      y[i * ldy + j] = static_cast<float>(z);
    }
}

void transpose(std::size_t m, std::size_t n, const float* x, std::size_t ldx, float* xt,
               std::size_t ldxt) {
  for (std::size_t j = 0; j < n; ++j) {
    for (std::size_t i = 0; i < m; ++i)
      xt[j * ldxt + i] = x[i * ldx + j];
    for (std::size_t i = m; i < ldxt; ++i)
      xt[j * ldxt + i] = 0.0f;
  }
}

}  // namespace ref

}  // namespace mas::nn
