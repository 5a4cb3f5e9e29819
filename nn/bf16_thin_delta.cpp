#include "nn/bf16_thin.hpp"

#include "nn/avx512_blocks.hpp"
#include "nn/blocking.hpp"

#include <cassert>

namespace mas::nn {

#if defined(__AVX512BF16__)
namespace {

using avx512::broadcast_pair;
using avx512::to_bf16x16;
using avx512::to_pairs;
using avx512::YFrom;
using blocking::Columns;
using simd::Batch;
using simd::kLanes;

// One register of dY for rows i0 and i0 + 1 (w0, w1: their Steps pairs of A, broadcast) at the
// 16 columns from x: each from zero through the Steps vdpbf16ps steps in order, as the 6 x 4
// delta blocks take them, so the bits are the same. X's register of each step serves both rows.
template <int Steps>
[[gnu::always_inline]] inline void thin_dy(const __m512bh (&w0)[Steps], const __m512bh (&w1)[Steps],
                                           const bf16* x, std::size_t ldx, __m512& dy0,
                                           __m512& dy1) {
  dy0 = _mm512_setzero_ps();
  dy1 = _mm512_setzero_ps();
  MAS_NN_UNROLL_BLOCK
  for (int q = 0; q < Steps; ++q) {
    const __m512bh xv = reinterpret_cast<__m512bh>(_mm512_load_si512(x + q * ldx));
    dy0 = _mm512_dpbf16_ps(dy0, w0[q], xv);
    dy1 = _mm512_dpbf16_ps(dy1, w1[q], xv);
  }
}

// Pair rows [0, ceil(m / 2)) of gemm_bf16_delta for a k loop of Steps pair steps, two rows at a
// time: dY, dZ = dY * act'(Y) (Y read as Y names; 0 in rows >= m and in columns >= n), dZ's bf16
// rows (Rows) and pairs (Pairs), and db, each as activation_backward_packed writes them (db
// summed register after register in column order, from 0). A's pairs are broadcast once per pair of
// rows, and only the registers that reach column n take the column mask. `second` (the pair's
// second row is < m) is false only in the last pair row of an odd m.
template <Act A, YFrom Y, int Steps, bool Rows, bool Pairs>
void thin_delta_rows(std::size_t m, std::size_t n, const bf16* a, std::size_t lda, const bf16* x,
                     std::size_t ldx, std::size_t ld, const DeltaOut& out) {
  const Batch iota = blocking::lane_index();
  const std::size_t width = simd::padded(n), row_width = packed_k(n);
  const std::size_t full_width = n / kLanes * kLanes;  // registers whose columns are all < n
  float* const db = out.db;
  const bool accumulate = out.db_store == Store::kAccumulate;
  bf16* const rows = out.rows;
  bf16* const pairs = out.pairs;
  const std::size_t ldr = out.ldr, ldp = out.ldp;
  for (std::size_t i0 = 0; i0 < m; i0 += 2) {
    const std::size_t i1 = i0 + 1;
    const bool second = i1 < m;
    __m512bh w0[Steps > 0 ? Steps : 1], w1[Steps > 0 ? Steps : 1];
    MAS_NN_UNROLL_BLOCK
    for (int q = 0; q < Steps; ++q) {
      w0[q] = broadcast_pair(a + i0 * lda + 2 * q);
      w1[q] = second ? broadcast_pair(a + i1 * lda + 2 * q) : w0[q];
    }
    Batch sum0(0.0f), sum1(0.0f);
    auto column = [&](std::size_t j, auto cols) {
      __m512 dy0, dy1;
      if constexpr (Steps > 0) {
        thin_dy<Steps>(w0, w1, x + 2 * j, ldx, dy0, dy1);
      } else {
        dy0 = dy1 = _mm512_setzero_ps();
      }
      auto y_row = [&](int h) { return Batch(avx512::output_row<Y>(out, ld, i0, h, j)); };
      Batch d0, d1;
      if constexpr (decltype(cols)::value == Columns::kTail) {
        d0 = blocking::activation_delta<A>(y_row(0), Batch(dy0), j, n, iota);
        d1 = second ? blocking::activation_delta<A>(y_row(1), Batch(dy1), j, n, iota) : Batch(0.0f);
      } else {
        d0 = blocking::activation_delta<A>(y_row(0), Batch(dy0));
        d1 = second ? blocking::activation_delta<A>(y_row(1), Batch(dy1)) : Batch(0.0f);
      }
      sum0 += d0;
      sum1 += d1;
      if constexpr (Rows) {
        _mm256_storeu_si256(reinterpret_cast<__m256i*>(rows + i0 * ldr + j), to_bf16x16(d0));
        if (second)
          _mm256_storeu_si256(reinterpret_cast<__m256i*>(rows + i1 * ldr + j), to_bf16x16(d1));
      }
      if constexpr (Pairs) _mm512_storeu_si512(pairs + i0 / 2 * ldp + 2 * j, to_pairs(d0, d1));
    };
    std::size_t j = 0;
    for (; j < full_width; j += kLanes)
      column(j, std::integral_constant<Columns, Columns::kBelowN>{});
    for (; j < width; j += kLanes)
      column(j, std::integral_constant<Columns, Columns::kTail>{});
    if constexpr (Rows)
      for (j = width; j < row_width; j += kLanes) {
        _mm256_storeu_si256(reinterpret_cast<__m256i*>(rows + i0 * ldr + j),
                            _mm256_setzero_si256());
        if (second)
          _mm256_storeu_si256(reinterpret_cast<__m256i*>(rows + i1 * ldr + j),
                              _mm256_setzero_si256());
      }
    if (db) {
      db[i0] = accumulate ? db[i0] + xsimd::hadd(sum0) : xsimd::hadd(sum0);
      if (second) db[i1] = accumulate ? db[i1] + xsimd::hadd(sum1) : xsimd::hadd(sum1);
    }
  }
}

template <Act A, YFrom Y, int Steps>
void thin_delta_outputs(std::size_t m, std::size_t n, const bf16* a, std::size_t lda, const bf16* x,
                        std::size_t ldx, std::size_t ld, const DeltaOut& out) {
  if (out.rows && out.pairs)
    thin_delta_rows<A, Y, Steps, true, true>(m, n, a, lda, x, ldx, ld, out);
  else if (out.rows)
    thin_delta_rows<A, Y, Steps, true, false>(m, n, a, lda, x, ldx, ld, out);
  else if (out.pairs)
    thin_delta_rows<A, Y, Steps, false, true>(m, n, a, lda, x, ldx, ld, out);
  else
    thin_delta_rows<A, Y, Steps, false, false>(m, n, a, lda, x, ldx, ld, out);
}

template <Act A, YFrom Y>
void thin_delta_steps(std::size_t m, std::size_t n, std::size_t steps, const bf16* a,
                      std::size_t lda, const bf16* x, std::size_t ldx, std::size_t ld,
                      const DeltaOut& out) {
  if (steps == 0) return thin_delta_outputs<A, Y, 0>(m, n, a, lda, x, ldx, ld, out);
  blocking::dispatch<kThinDeltaPairs, 1>(static_cast<int>(steps), 1, [&](auto s, auto) {
    thin_delta_outputs<A, Y, decltype(s)::value>(m, n, a, lda, x, ldx, ld, out);
  });
}

}  // namespace

void thin_delta_bf16(std::size_t m, std::size_t n, std::size_t k, const bf16* a, std::size_t lda,
                     const bf16* x, std::size_t ldx, std::size_t ld, const DeltaOut& out) {
  const std::size_t steps = (k + 1) / 2;
  assert(steps <= kThinDeltaPairs);
  blocking::with_act(out.act, [&](auto a_) {
    constexpr Act A = decltype(a_)::value;
    avx512::with_y_source<A>(out, [&](auto y) {
      thin_delta_steps<A, decltype(y)::value>(m, n, steps, a, lda, x, ldx, ld, out);
    });
  });
}

#else

// Builds without the instructions: bf16_available() is false, and nothing calls it.
void thin_delta_bf16(std::size_t, std::size_t, std::size_t, const bf16*, std::size_t, const bf16*,
                     std::size_t, std::size_t, const DeltaOut&) {
  assert(bf16_available());
}

#endif

}  // namespace mas::nn
