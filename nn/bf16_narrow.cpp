#include "nn/bf16_narrow.hpp"

#include "nn/avx512_blocks.hpp"
#include "nn/blocking.hpp"

#include <algorithm>
#include <cassert>

namespace mas::nn {

#if defined(__AVX512BF16__)
namespace {

using avx512::broadcast_pair;
using avx512::to_pairs;
using simd::Batch;
using simd::kLanes;

// Rows [0, R) of the block, the 16 columns from x: each accumulator starts from the bias (or Y)
// and takes the (k + 1) / 2 vdpbf16ps steps in order, as micro_kernel takes them, so the bits
// are the same. With pairs, the rows also go out as R / 2 (rounded up) pair rows, the last
// one's second row 0 for odd R. Its loops over rows are unrolled whole, for the reason
// dot_products in bf16.cpp gives.
template <int R, Act A>
void narrow_block(std::size_t k, const bf16* a, std::size_t lda, const bf16* x, std::size_t ldx,
                  const float* bias, float* y, std::size_t ldy, bool accumulate, bf16* pairs,
                  std::size_t ldp) {
  __m512 acc[R];
  MAS_NN_UNROLL_BLOCK
  for (int r = 0; r < R; ++r)
    acc[r] = accumulate ? _mm512_load_ps(y + r * ldy) : _mm512_set1_ps(bias ? bias[r] : 0.0f);
  for (std::size_t q = 0; q < (k + 1) / 2; ++q, x += ldx) {
    const __m512bh xv = reinterpret_cast<__m512bh>(_mm512_load_si512(x));
    MAS_NN_UNROLL_BLOCK
    for (int r = 0; r < R; ++r)
      acc[r] = _mm512_dpbf16_ps(acc[r], broadcast_pair(a + r * lda + 2 * q), xv);
  }
  MAS_NN_UNROLL_BLOCK
  for (int r = 0; r < R; ++r) {
    acc[r] = blocking::activate<A>(Batch(acc[r]));
    _mm512_store_ps(y + r * ldy, acc[r]);
  }
  if (!pairs) return;
  MAS_NN_UNROLL_BLOCK
  for (int r = 0; r < R; r += 2)
    _mm512_storeu_si512(pairs + r / 2 * ldp,
                        to_pairs(acc[r], r + 1 < R ? acc[r + 1] : _mm512_setzero_ps()));
}

template <Act A>
void narrow_gemm(std::size_t m, std::size_t k, const bf16* a, std::size_t lda, const bf16* x,
                 std::size_t ldx, const float* bias, float* y, std::size_t ldy, bool accumulate,
                 PairsOut pairs) {
  for (std::size_t i0 = 0; i0 < m; i0 += kNarrowRows) {
    const int rows = static_cast<int>(std::min<std::size_t>(kNarrowRows, m - i0));
    const float* b = bias ? bias + i0 : nullptr;
    bf16* p = pairs.data ? pairs.data + i0 / 2 * pairs.ld : nullptr;
    blocking::dispatch<kNarrowRows, 1>(rows, 1, [&](auto r, auto) {
      narrow_block<decltype(r)::value, A>(k, a + i0 * lda, lda, x, ldx, b, y + i0 * ldy, ldy,
                                          accumulate, p, pairs.ld);
    });
  }
}

}  // namespace

void narrow_gemm_bf16(std::size_t m, [[maybe_unused]] std::size_t n, std::size_t k, const bf16* a,
                      std::size_t lda, const bf16* x, std::size_t ldx, const float* bias, Act act,
                      float* y, std::size_t ldy, bool accumulate, PairsOut pairs) {
  static_assert(kNarrowRows % 2 == 0, "blocks start on even rows: whole pairs");
  assert(n >= 1 && n <= kLanes);
  blocking::with_act(act, [&](auto a_) {
    narrow_gemm<decltype(a_)::value>(m, k, a, lda, x, ldx, bias, y, ldy, accumulate, pairs);
  });
}

#else

// Builds without the instructions: bf16_available() is false, and nothing calls it.
void narrow_gemm_bf16(std::size_t, std::size_t, std::size_t, const bf16*, std::size_t, const bf16*,
                      std::size_t, const float*, Act, float*, std::size_t, bool, PairsOut) {
  assert(bf16_available());
}

#endif

}  // namespace mas::nn
