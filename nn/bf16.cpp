#include "nn/bf16.hpp"

#include "nn/avx512_blocks.hpp"
#include "nn/bf16_narrow.hpp"
#include "nn/bf16_thin.hpp"
#include "nn/bf16_transpose.hpp"
#include "nn/blocking.hpp"

#include <cpuid.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cassert>
#include <cmath>
#include <cstdio>

namespace mas::nn {

const char* precision_name(Precision p) {
  return p == Precision::kBf16 ? "bf16" : "fp32";
}
const char* unit_name(Bf16Unit unit) {
  return unit == Bf16Unit::kAmx ? "amx" : "avx512_bf16";
}

namespace {
// The kernels exist in builds that target the instructions (the release preset's
// -march=native on such a CPU); elsewhere (the portable preset, older CPUs) bf16 requests
// run the fp32 kernels.
#if defined(__AVX512BF16__)
constexpr bool kBf16Compiled = true;
#else
constexpr bool kBf16Compiled = false;
#endif
#if defined(__AVX512BF16__) && defined(__AMX_BF16__) && defined(__AMX_TILE__)
#define MAS_NN_AMX 1
constexpr bool kAmxCompiled = true;
#else
constexpr bool kAmxCompiled = false;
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

bool amx_available() {
  static const bool available = [] {
    if constexpr (!kAmxCompiled) return false;
    __builtin_cpu_init();
    // CPUID.(EAX=7, ECX=0):EDX bit 22 is AMX-BF16 (asked directly: clang 14's
    // __builtin_cpu_supports does not know the feature).
    unsigned eax = 0, ebx = 0, ecx = 0, edx = 0;
    const bool amx_bf16 =
        __get_cpuid_count(7, 0, &eax, &ebx, &ecx, &edx) != 0 && ((edx >> 22) & 1u) != 0;
    if (!bf16_available() || !amx_bf16) return false;
    // Linux keeps AMX's 8 KB of tile data out of a process's state until it asks for it
    // (arch_prctl ARCH_REQ_XCOMP_PERM for XFEATURE_XTILEDATA); the grant is process-wide.
    constexpr int kReqXcompPerm = 0x1023, kXfeatureXtiledata = 18;
    return syscall(SYS_arch_prctl, kReqXcompPerm, kXfeatureXtiledata) == 0;
  }();
  return available;
}

Bf16Unit best_bf16_unit() {
  return amx_available() ? Bf16Unit::kAmx : Bf16Unit::kAvx512;
}

Precision effective_precision(Precision requested) {
  if (requested == Precision::kFp32 || bf16_available()) return requested;
  static std::atomic<bool> told{false};
  if (!told.exchange(true))
    std::fprintf(
        stderr, "nn: bf16 requested, but %s; using fp32\n",
        kBf16Compiled ? "this CPU lacks AVX512_BF16" : "this build does not target AVX512_BF16");
  return Precision::kFp32;
}

namespace ref {

void pack_rows(std::size_t m, std::size_t k, StridedMatrix a, bf16* out, std::size_t ldo) {
  assert(ldo >= packed_k(k));
  for (std::size_t i = 0; i < m; ++i) {
    const float* row = a.data + i * a.row_stride;
    bf16* o = out + i * ldo;
    for (std::size_t p = 0; p < k; ++p)
      o[p] = to_bf16(row[p * a.col_stride]);
    for (std::size_t p = k; p < packed_k(k); ++p)
      o[p] = 0;
  }
}

void pack_pairs(std::size_t k, std::size_t n, StridedMatrix x, std::size_t cols_valid, bf16* out,
                std::size_t ldo) {
  const std::size_t cols = simd::padded(n);
  assert(ldo >= 2 * cols && cols_valid <= cols);
  for (std::size_t q = 0; q < packed_k(k) / 2; ++q)
    for (std::size_t s = 0; s < 2; ++s) {
      const std::size_t p = 2 * q + s;
      for (std::size_t j = 0; j < cols; ++j)
        out[q * ldo + 2 * j + s] =
            p < k && j < cols_valid ? to_bf16(x.data[p * x.row_stride + j * x.col_stride]) : 0;
    }
}

void convert_to_bf16(std::size_t n, const float* x, bf16* out) {
  for (std::size_t i = 0; i < n; ++i)
    out[i] = to_bf16(x[i]);
}

void activation_backward_packed(std::size_t m, std::size_t n, const float* dy, std::size_t ld,
                                const DeltaOut& out) {
  assert(!out.y_pairs || out.act == Act::kRelu);
  const Act act = out.act;
  float* const db = out.db;
  bf16* const rows = out.rows;
  bf16* const pairs = out.pairs;
  const std::size_t ldr = out.ldr, ldp = out.ldp;
  auto output = [&](std::size_t i, std::size_t j) {
    return out.y_pairs ? from_bf16(out.y_pairs[i / 2 * out.ldyp + 2 * j + i % 2])
                       : out.y[i * ld + j];
  };
  auto dz = [&](std::size_t i, std::size_t j) -> float {
    if (i >= m || j >= n) return 0.0f;
    const float dyv = dy[i * ld + j];
    if (act == Act::kRelu) return output(i, j) > 0.0f ? dyv : 0.0f;
    if (act == Act::kTanh) {
      const float yv = output(i, j);
      return dyv * (1.0f - yv * yv);
    }
    return dyv;
  };
  for (std::size_t i = 0; i < m; ++i) {
    double sum = 0.0;
    for (std::size_t j = 0; j < n; ++j)
      sum += dz(i, j);
    if (db)
      db[i] = out.db_store == Store::kAccumulate ? db[i] + static_cast<float>(sum)
                                                 : static_cast<float>(sum);
    if (rows)
      for (std::size_t p = 0; p < packed_k(n); ++p)
        rows[i * ldr + p] = to_bf16(dz(i, p));
  }
  if (pairs)
    for (std::size_t q = 0; q < packed_k(m) / 2; ++q)
      for (std::size_t j = 0; j < simd::padded(n); ++j)
        for (std::size_t s = 0; s < 2; ++s)
          pairs[q * ldp + 2 * j + s] = to_bf16(dz(2 * q + s, j));
}

void gemm_bf16(std::size_t m, std::size_t n, std::size_t k, const bf16* a, std::size_t lda,
               const bf16* x, std::size_t ldx, const float* bias, Act act, float* y,
               std::size_t ldy, Store store) {
  for (std::size_t i = 0; i < m; ++i)
    for (std::size_t j = 0; j < n; ++j) {
      double z = store == Store::kAccumulate ? y[i * ldy + j] : (bias ? bias[i] : 0.0);
      for (std::size_t p = 0; p < k; ++p)
        z += double{from_bf16(a[i * lda + p])} * from_bf16(x[p / 2 * ldx + 2 * j + p % 2]);
      if (act == Act::kRelu) z = std::max(z, 0.0);
      if (act == Act::kTanh) z = std::tanh(z);
      y[i * ldy + j] = static_cast<float>(z);
    }
}

}  // namespace ref

#if defined(__AVX512BF16__)
namespace {

using avx512::broadcast_pair;
using avx512::first_lanes;
using avx512::to_bf16x16;
using avx512::to_pairs;
using avx512::YFrom;
using blocking::Columns;
using simd::Batch;
using simd::kLanes;
static_assert(kLanes == 16, "AVX512_BF16 builds use 16-float registers");

// acc[r][c] += a[r, 0:k] x[0:k, 16 c .. 16 c + 15] for r < R, c < C. Per step q, each
// accumulator lane j gains a(r, 2q) x(2q, j) + a(r, 2q + 1) x(2q + 1, j): one pair of a
// broadcast to every lane as a 32-bit word, 16 pairs of x from one packed row.
//
// Every loop over a block's rows or registers, here and in the kernels that hold acc, carries
// MAS_NN_UNROLL_BLOCK (nn/blocking.hpp): GCC 12 leaves some of them rolled unless told (the
// epilogues' loops of three row pairs, the prologues of blocks it does not inline), and a
// rolled one put the whole array on the stack: measured on Zen 5, 64-wide delta steps took
// 13-15 % longer and dW products 7-10 %.
template <int R, int C>
[[gnu::always_inline]] inline void dot_products(std::size_t k, const bf16* a, std::size_t lda,
                                                const bf16* x, std::size_t ldx,
                                                __m512 (&acc)[R][C]) {
  for (std::size_t q = 0; q < (k + 1) / 2; ++q, x += ldx) {
    __m512bh xv[C];
    MAS_NN_UNROLL_BLOCK
    for (int c = 0; c < C; ++c)
      xv[c] = reinterpret_cast<__m512bh>(_mm512_load_si512(x + 2 * c * kLanes));
    MAS_NN_UNROLL_BLOCK
    for (int r = 0; r < R; ++r) {
      const __m512bh w = broadcast_pair(a + r * lda + 2 * q);
      MAS_NN_UNROLL_BLOCK
      for (int c = 0; c < C; ++c)
        acc[r][c] = _mm512_dpbf16_ps(acc[r][c], w, xv[c]);
    }
  }
}

// y[0:R, 0:16 C] = act(a[0:R, :] x[:, 0:16 C] + bias), or += with Store::kAccumulate. With
// pairs, the block's rows of y also go out as R/2 (rounded up) packed rows of pairs (r, r + 1),
// the last one's second row 0 for odd R, as pack_pairs would write them. The store is a
// template argument: as a run-time choice, GCC 12 computes the block's 24 row addresses before
// the k loop for the loads, and keeps them for the stores (64-wide forward blocks 6 % slower).
template <int R, int C, Act A, Store S>
inline void micro_kernel(std::size_t k, const bf16* a, std::size_t lda, const bf16* x,
                         std::size_t ldx, const float* bias, float* y, std::size_t ldy, bf16* pairs,
                         std::size_t ldp) {
  __m512 acc[R][C];
  MAS_NN_UNROLL_BLOCK
  for (int r = 0; r < R; ++r) {
    MAS_NN_UNROLL_BLOCK
    for (int c = 0; c < C; ++c)
      acc[r][c] = S == Store::kAccumulate ? _mm512_load_ps(y + r * ldy + c * kLanes)
                                          : _mm512_set1_ps(bias ? bias[r] : 0.0f);
  }
  dot_products<R, C>(k, a, lda, x, ldx, acc);
  MAS_NN_UNROLL_BLOCK
  for (int r = 0; r < R; ++r) {
    MAS_NN_UNROLL_BLOCK
    for (int c = 0; c < C; ++c) {
      acc[r][c] = blocking::activate<A>(Batch(acc[r][c]));
      _mm512_store_ps(y + r * ldy + c * kLanes, acc[r][c]);
    }
  }
  if (!pairs) return;
  MAS_NN_UNROLL_BLOCK
  for (int r = 0; r < R; r += 2) {
    MAS_NN_UNROLL_BLOCK
    for (int c = 0; c < C; ++c)
      _mm512_storeu_si512(pairs + r / 2 * ldp + 2 * c * kLanes,
                          to_pairs(acc[r][c], r + 1 < R ? acc[r + 1][c] : _mm512_setzero_ps()));
  }
}

// Rows [i0, i0 + R) and columns [j0, j0 + 16 C) of gemm_bf16_delta: the product is dY, held
// in registers; dZ = dY * act'(Y) (Y read as Y names) goes out as the delta's rows and pairs,
// and each row's dZ is summed toward db as packed_deltas sums it (from 0, register after
// register in column order). The sums wait between column panels in lanes (row r's 16 at
// lanes + r * ld); the last panel (its columns end at padded(n)) reduces them into db and
// writes rows' zero columns up to packed_k(n).
template <int R, int C, Act A, Columns Cols, YFrom Y>
inline void delta_kernel(std::size_t k, const bf16* a, std::size_t lda, const bf16* x,
                         std::size_t ldx, std::size_t n, std::size_t i0, std::size_t j0,
                         const DeltaOut& out, std::size_t ld, float* lanes) {
  __m512 acc[R][C];
  MAS_NN_UNROLL_BLOCK
  for (int r = 0; r < R; ++r) {
    MAS_NN_UNROLL_BLOCK
    for (int c = 0; c < C; ++c)
      acc[r][c] = _mm512_setzero_ps();
  }
  dot_products<R, C>(k, a, lda, x, ldx, acc);
  const Batch iota = blocking::lane_index();
  const bool last_panel = j0 + C * kLanes >= simd::padded(n);
  // Two rows at a time (one row of pairs), so that only their dZ is live beside the
  // accumulators. out's fields are read once: the packed stores may alias anything, which
  // would reload them after each one. With Y from pairs they are read from out where used:
  // with a copy, two fields longer, GCC 12 spilled an accumulator in the k loop above (a
  // spill that had made these blocks 30 % slower in Reach's update); the reloads cost less.
  const DeltaOut copy = out;
  const DeltaOut& o = Y == YFrom::kPairs ? out : copy;
  MAS_NN_UNROLL_BLOCK
  for (int r = 0; r < R; r += 2) {
    constexpr int kRows = 2;
    Batch dz[kRows][C];
    MAS_NN_UNROLL_BLOCK
    for (int h = 0; h < kRows; ++h) {
      MAS_NN_UNROLL_BLOCK
      for (int c = 0; c < C; ++c) {
        const std::size_t j = j0 + c * kLanes;
        if (r + h >= R) {
          dz[h][c] = Batch(0.0f);
          continue;
        }
        const Batch yv(avx512::output_row<Y>(o, ld, i0 + r, h, j)), dy(acc[r + h][c]);
        if constexpr (Cols == Columns::kTail)
          dz[h][c] = blocking::activation_delta<A>(yv, dy, j, n, iota);
        else
          dz[h][c] = blocking::activation_delta<A>(yv, dy);
      }
    }
    if (o.rows) {
      MAS_NN_UNROLL_BLOCK
      for (int h = 0; h < kRows; ++h) {
        if (r + h >= R) break;
        bf16* row = o.rows + (i0 + r + h) * o.ldr;
        // Two registers a conversion: 32 bf16 of the row in order (the low half from the
        // second operand).
        MAS_NN_UNROLL_BLOCK
        for (int c = 0; c + 1 < C; c += 2)
          _mm512_storeu_si512(row + j0 + c * kLanes, reinterpret_cast<__m512i>(_mm512_cvtne2ps_pbh(
                                                         dz[h][c + 1], dz[h][c])));
        if constexpr (C % 2 == 1)
          _mm256_storeu_si256(reinterpret_cast<__m256i*>(row + j0 + (C - 1) * kLanes),
                              to_bf16x16(dz[h][C - 1]));
        if (last_panel)
          for (std::size_t j = simd::padded(n); j < packed_k(n); j += kLanes)
            _mm256_storeu_si256(reinterpret_cast<__m256i*>(row + j), _mm256_setzero_si256());
      }
    }
    if (o.pairs) {
      MAS_NN_UNROLL_BLOCK
      for (int c = 0; c < C; ++c)
        _mm512_storeu_si512(o.pairs + (i0 + r) / 2 * o.ldp + 2 * (j0 + c * kLanes),
                            to_pairs(dz[0][c], dz[1][c]));
    }
    if (o.db) {
      MAS_NN_UNROLL_BLOCK
      for (int h = 0; h < kRows; ++h) {
        if (r + h >= R) break;
        float* row_lanes = lanes + (r + h) * ld;
        Batch sum = j0 == 0 ? Batch(0.0f) : simd::load(row_lanes);
        MAS_NN_UNROLL_BLOCK
        for (int c = 0; c < C; ++c)
          sum += dz[h][c];
        if (!last_panel) {
          simd::store(row_lanes, sum);
        } else {
          float& db = o.db[i0 + r + h];
          db = o.db_store == Store::kAccumulate ? db + xsimd::hadd(sum) : xsimd::hadd(sum);
        }
      }
    }
  }
}

using blocking::kBf16Regs, blocking::kBf16Rows;
static_assert(kBf16Rows % 2 == 0, "row blocks start on even rows: whole pairs");

template <Act A, Store S>
void avx512_blocks(std::size_t m, std::size_t n, std::size_t k, const bf16* a, std::size_t lda,
                   const bf16* x, std::size_t ldx, const float* bias, float* y, std::size_t ldy,
                   PairsOut pairs) {
  blocking::for_each_block<kBf16Rows, kBf16Regs>(
      m, n, [&](int rows, int regs, std::size_t i0, std::size_t j0) {
        const float* b_block = bias ? bias + i0 : nullptr;
        bf16* p_block = pairs.data ? pairs.data + i0 / 2 * pairs.ld + 2 * j0 : nullptr;
        blocking::dispatch<kBf16Rows, kBf16Regs>(rows, regs, [&](auto r, auto c) {
          micro_kernel<decltype(r)::value, decltype(c)::value, A, S>(
              k, a + i0 * lda, lda, x + 2 * j0, ldx, b_block, y + i0 * ldy + j0, ldy, p_block,
              pairs.ld);
        });
      });
}

// gemm_bf16_delta's rows on the AVX512_BF16 unit: lane sums in dy's first 16 columns.
template <Act A, YFrom Y>
void avx512_delta_blocks(std::size_t m, std::size_t n, std::size_t k, const bf16* a,
                         std::size_t lda, const bf16* x, std::size_t ldx, float* dy, std::size_t ld,
                         const DeltaOut& out) {
  blocking::for_each_block<kBf16Rows, kBf16Regs>(
      m, n, [&](int rows, int regs, std::size_t i0, std::size_t j0) {
        blocking::dispatch<kBf16Rows, kBf16Regs>(rows, regs, [&](auto r, auto c) {
          constexpr int R = decltype(r)::value, C = decltype(c)::value;
          if (j0 + C * kLanes <= n)
            delta_kernel<R, C, A, Columns::kBelowN, Y>(k, a + i0 * lda, lda, x + 2 * j0, ldx, n, i0,
                                                       j0, out, ld, dy + i0 * ld);
          else
            delta_kernel<R, C, A, Columns::kTail, Y>(k, a + i0 * lda, lda, x + 2 * j0, ldx, n, i0,
                                                     j0, out, ld, dy + i0 * ld);
        });
      });
}

void avx512_gemm(std::size_t m, std::size_t n, std::size_t k, const bf16* a, std::size_t lda,
                 const bf16* x, std::size_t ldx, const float* bias, Act act, float* y,
                 std::size_t ldy, bool accumulate, PairsOut pairs) {
  if (accumulate) {  // no bias, activation or pairs (gemm_bf16's contract)
    avx512_blocks<Act::kIdentity, Store::kAccumulate>(m, n, k, a, lda, x, ldx, nullptr, y, ldy, {});
    return;
  }
  blocking::with_act(act, [&](auto a_) {
    avx512_blocks<decltype(a_)::value, Store::kAssign>(m, n, k, a, lda, x, ldx, bias, y, ldy,
                                                       pairs);
  });
}

#if defined(MAS_NN_AMX)
// AMX: 8 tile registers of 16 rows x 64 bytes. A block of up to 2 x 2 output tiles
// (32 rows x 32 columns of fp32) keeps its accumulators in tiles 0-3 (C(r, c) = 2 r + c)
// for the whole k loop; tiles 4-5 hold A's 16-row x 32-k slices, 6-7 X's 16-pair x 16-column
// slices. The tile shape is per-thread state that other code may release (oneDNN does after
// each of its AMX kernels), so each product loads it and releases the tiles when done.
struct TileConfig {
  uint8_t palette = 1;
  uint8_t start_row = 0;
  uint8_t reserved[14] = {};
  uint16_t colsb[16] = {};
  uint8_t rows[16] = {};
};

void configure_tiles() {
  alignas(64) TileConfig config;
  for (int t = 0; t < 8; ++t) {
    config.colsb[t] = 64;
    config.rows[t] = 16;
  }
  _tile_loadconfig(&config);
}

template <int TR, int TC>
void amx_block(std::size_t k_tiles, const bf16* a, std::size_t lda, const bf16* x, std::size_t ldx,
               float* y, std::size_t ldy, bool accumulate) {
  const std::size_t a_stride = lda * sizeof(bf16), x_stride = ldx * sizeof(bf16);
  const std::size_t y_stride = ldy * sizeof(float);
  float* y1 = y + 16 * ldy;
  if (accumulate) {
    _tile_loadd(0, y, y_stride);
    if constexpr (TC == 2) _tile_loadd(1, y + 16, y_stride);
    if constexpr (TR == 2) _tile_loadd(2, y1, y_stride);
    if constexpr (TR == 2 && TC == 2) _tile_loadd(3, y1 + 16, y_stride);
  } else {
    _tile_zero(0);
    if constexpr (TC == 2) _tile_zero(1);
    if constexpr (TR == 2) _tile_zero(2);
    if constexpr (TR == 2 && TC == 2) _tile_zero(3);
  }
  for (std::size_t t = 0; t < k_tiles; ++t) {
    const bf16* at = a + t * kTileK;
    const bf16* xt = x + t * (kTileK / 2) * ldx;
    _tile_loadd(4, at, a_stride);
    if constexpr (TR == 2) _tile_loadd(5, at + 16 * lda, a_stride);
    _tile_loadd(6, xt, x_stride);
    if constexpr (TC == 2) _tile_loadd(7, xt + 32, x_stride);
    _tile_dpbf16ps(0, 4, 6);
    if constexpr (TC == 2) _tile_dpbf16ps(1, 4, 7);
    if constexpr (TR == 2) _tile_dpbf16ps(2, 5, 6);
    if constexpr (TR == 2 && TC == 2) _tile_dpbf16ps(3, 5, 7);
  }
  _tile_stored(0, y, y_stride);
  if constexpr (TC == 2) _tile_stored(1, y + 16, y_stride);
  if constexpr (TR == 2) _tile_stored(2, y1, y_stride);
  if constexpr (TR == 2 && TC == 2) _tile_stored(3, y1 + 16, y_stride);
}

template <Act A>
void bias_act(std::size_t rows, std::size_t cols, const float* bias, float* y, std::size_t ldy) {
  for (std::size_t r = 0; r < rows; ++r) {
    const Batch b(bias ? bias[r] : 0.0f);
    for (std::size_t c = 0; c < cols; c += kLanes)
      blocking::activate<A>(simd::load(y + r * ldy + c) + b).store_aligned(y + r * ldy + c);
  }
}

// Rows [0, m) with m a multiple of 16.
void amx_gemm(std::size_t m, std::size_t n, std::size_t k, const bf16* a, std::size_t lda,
              const bf16* x, std::size_t ldx, const float* bias, Act act, float* y, std::size_t ldy,
              bool accumulate) {
  assert(m % 16 == 0 && lda % kTileK == 0 && ldx % kTileK == 0);
  configure_tiles();
  const std::size_t col_tiles = simd::padded(n) / 16, k_tiles = packed_k(k) / kTileK;
  for (std::size_t t0 = 0; t0 < col_tiles; t0 += 2) {
    const bool two_cols = t0 + 2 <= col_tiles;
    for (std::size_t i0 = 0; i0 < m; i0 += 32) {
      const bool two_rows = i0 + 32 <= m;
      const bf16* ab = a + i0 * lda;
      const bf16* xb = x + 2 * 16 * t0;
      float* yb = y + i0 * ldy + 16 * t0;
      if (two_rows && two_cols)
        amx_block<2, 2>(k_tiles, ab, lda, xb, ldx, yb, ldy, accumulate);
      else if (two_rows)
        amx_block<2, 1>(k_tiles, ab, lda, xb, ldx, yb, ldy, accumulate);
      else if (two_cols)
        amx_block<1, 2>(k_tiles, ab, lda, xb, ldx, yb, ldy, accumulate);
      else
        amx_block<1, 1>(k_tiles, ab, lda, xb, ldx, yb, ldy, accumulate);
      if (bias || act != Act::kIdentity) {
        const std::size_t rows = two_rows ? 32 : 16, cols = two_cols ? 32 : 16;
        const float* bb = bias ? bias + i0 : nullptr;
        blocking::with_act(
            act, [&](auto a_) { bias_act<decltype(a_)::value>(rows, cols, bb, yb, ldy); });
      }
    }
  }
  _tile_release();
}
#endif

}  // namespace

void convert_to_bf16(std::size_t n, const float* x, bf16* out) {
  std::size_t i = 0;
  for (; i + 32 <= n; i += 32) {
    const __m512bh both = _mm512_cvtne2ps_pbh(_mm512_loadu_ps(x + i + 16), _mm512_loadu_ps(x + i));
    _mm512_storeu_si512(out + i, reinterpret_cast<__m512i>(both));  // x[i .. i + 31] in order
  }
  for (; i < n; i += 16) {
    const __mmask16 lanes = first_lanes(n - i);
    _mm256_mask_storeu_epi16(out + i, lanes, to_bf16x16(_mm512_maskz_loadu_ps(lanes, x + i)));
  }
}

void pack_rows(std::size_t m, std::size_t k, StridedMatrix a, bf16* out, std::size_t ldo) {
  assert(ldo >= packed_k(k));
  const std::size_t kp = packed_k(k);
  if (a.col_stride == 1) {
    for (std::size_t i = 0; i < m; ++i) {
      bf16* o = out + i * ldo;
      convert_to_bf16(k, a.data + i * a.row_stride, o);
      std::fill(o + k, o + kp, bf16{0});
    }
  } else if (a.row_stride == 1) {
    pack_rows_of_columns(m, k, a.data, a.col_stride, out, ldo);
  } else {
    ref::pack_rows(m, k, a, out, ldo);
  }
}

void pack_pairs(std::size_t k, std::size_t n, StridedMatrix x, std::size_t cols_valid, bf16* out,
                std::size_t ldo) {
  const std::size_t cols = simd::padded(n);
  assert(ldo >= 2 * cols && cols_valid <= cols);
  if (x.col_stride == 1) {
    // Rows 2q and 2q + 1 interleaved, 16 columns at a time.
    for (std::size_t q = 0; q < packed_k(k) / 2; ++q) {
      const float* lo = x.data + 2 * q * x.row_stride;
      const float* hi = lo + x.row_stride;
      for (std::size_t j = 0; j < cols; j += 16) {
        const __mmask16 valid = j < cols_valid ? first_lanes(cols_valid - j) : 0;
        const __m512 l = 2 * q < k ? _mm512_maskz_loadu_ps(valid, lo + j) : _mm512_setzero_ps();
        const __m512 h = 2 * q + 1 < k ? _mm512_maskz_loadu_ps(valid, hi + j) : _mm512_setzero_ps();
        _mm512_storeu_si512(out + q * ldo + 2 * j, to_pairs(l, h));
      }
    }
  } else if (x.row_stride == 1) {
    // x(p, j) = data[p + j cs]: terms 2q and 2q + 1 of column j are adjacent floats, so one
    // conversion of 32 of them gives 16 finished (x(2q, j), x(2q + 1, j)) pairs, each a 32-bit
    // word. 16 columns x 16 words are then transposed as words in registers: out's row q
    // holds word q of every column.
    const std::size_t kp = packed_k(k);
    for (std::size_t j0 = 0; j0 < cols; j0 += 16) {
      const std::size_t lanes = j0 < cols_valid ? std::min<std::size_t>(16, cols_valid - j0) : 0;
      for (std::size_t p0 = 0; p0 < kp; p0 += 32) {
        const __mmask16 lo_terms = p0 < k ? first_lanes(k - p0) : 0;
        const __mmask16 hi_terms = p0 + 16 < k ? first_lanes(k - p0 - 16) : 0;
        __m512 words[16];  // words[t] = pairs q = p0/2 .. p0/2 + 15 of column j0 + t
#pragma GCC unroll 16
        for (std::size_t t = 0; t < 16; ++t) {
          const float* column = x.data + p0 + (j0 + t) * x.col_stride;
          words[t] = t < lanes ? reinterpret_cast<__m512>(_mm512_cvtne2ps_pbh(
                                     _mm512_maskz_loadu_ps(hi_terms, column + 16),
                                     _mm512_maskz_loadu_ps(lo_terms, column)))
                               : _mm512_setzero_ps();
        }
        avx512::transpose_stage<0>(words);
        avx512::transpose_stage<1>(words);
        avx512::transpose_stage<2>(words);
        avx512::transpose_stage<3>(words);
#pragma GCC unroll 16
        for (std::size_t w = 0; w < 16; ++w)
          _mm512_storeu_ps(out + (p0 / 2 + w) * ldo + 2 * j0, words[w]);
      }
    }
  } else {
    ref::pack_pairs(k, n, x, cols_valid, out, ldo);
  }
}

namespace {

// activation_backward_packed for one activation, one source of Y and one choice of outputs.
// Rows 2q and 2q + 1 go together, for every pair row q < packed_k(m) / 2: each register of dZ is
// converted for rows while the pair it belongs to is formed for pairs.
template <Act A, YFrom Y, bool Rows, bool Pairs>
void packed_deltas(std::size_t m, std::size_t n, const float* dy, std::size_t ld,
                   const DeltaOut& out) {
  const Batch iota = blocking::lane_index();
  const std::size_t width = simd::padded(n), row_width = packed_k(n);
  float* const db = out.db;
  bf16* const rows = out.rows;
  bf16* const pairs = out.pairs;
  const std::size_t ldr = out.ldr, ldp = out.ldp;
  const bool accumulate = out.db_store == Store::kAccumulate;
  auto store_row = [&](std::size_t i, std::size_t j, __m256i v) {
    if (i < m) _mm256_storeu_si256(reinterpret_cast<__m256i*>(rows + i * ldr + j), v);
  };
  for (std::size_t q = 0; q < packed_k(m) / 2; ++q) {
    const std::size_t i0 = 2 * q, i1 = 2 * q + 1;
    Batch sum0(0.0f), sum1(0.0f);
    for (std::size_t j = 0; j < width; j += kLanes) {
      Batch d0(0.0f), d1(0.0f);
      if (i0 < m)
        d0 = blocking::activation_delta<A>(Batch(avx512::output_row<Y>(out, ld, i0, 0, j)),
                                           simd::load(dy + i0 * ld + j), j, n, iota);
      if (i1 < m)
        d1 = blocking::activation_delta<A>(Batch(avx512::output_row<Y>(out, ld, i0, 1, j)),
                                           simd::load(dy + i1 * ld + j), j, n, iota);
      sum0 += d0;
      sum1 += d1;
      if constexpr (Rows) {
        store_row(i0, j, to_bf16x16(d0));
        store_row(i1, j, to_bf16x16(d1));
      }
      if constexpr (Pairs) _mm512_storeu_si512(pairs + q * ldp + 2 * j, to_pairs(d0, d1));
    }
    if constexpr (Rows)
      for (std::size_t j = width; j < row_width; j += kLanes) {
        store_row(i0, j, _mm256_setzero_si256());
        store_row(i1, j, _mm256_setzero_si256());
      }
    if (db && i0 < m) db[i0] = accumulate ? db[i0] + xsimd::hadd(sum0) : xsimd::hadd(sum0);
    if (db && i1 < m) db[i1] = accumulate ? db[i1] + xsimd::hadd(sum1) : xsimd::hadd(sum1);
  }
}

template <Act A, YFrom Y>
void packed_deltas_to(std::size_t m, std::size_t n, const float* dy, std::size_t ld,
                      const DeltaOut& out) {
  if (out.rows && out.pairs)
    packed_deltas<A, Y, true, true>(m, n, dy, ld, out);
  else if (out.rows)
    packed_deltas<A, Y, true, false>(m, n, dy, ld, out);
  else if (out.pairs)
    packed_deltas<A, Y, false, true>(m, n, dy, ld, out);
  else
    packed_deltas<A, Y, false, false>(m, n, dy, ld, out);
}

}  // namespace

void activation_backward_packed(std::size_t m, std::size_t n, const float* dy, std::size_t ld,
                                const DeltaOut& out) {
  assert(simd::padded(n) <= ld && (!out.rows || out.ldr >= packed_k(n)) &&
         (!out.pairs || out.ldp >= pair_row_elems(n)));
  assert(!out.y_pairs || out.act == Act::kRelu);
  blocking::with_act(out.act, [&](auto a_) {
    constexpr Act A = decltype(a_)::value;
    avx512::with_y_source<A>(
        out, [&](auto y) { packed_deltas_to<A, decltype(y)::value>(m, n, dy, ld, out); });
  });
}

#else

void pack_rows(std::size_t m, std::size_t k, StridedMatrix a, bf16* out, std::size_t ldo) {
  ref::pack_rows(m, k, a, out, ldo);
}

void pack_pairs(std::size_t k, std::size_t n, StridedMatrix x, std::size_t cols_valid, bf16* out,
                std::size_t ldo) {
  ref::pack_pairs(k, n, x, cols_valid, out, ldo);
}

void convert_to_bf16(std::size_t n, const float* x, bf16* out) {
  ref::convert_to_bf16(n, x, out);
}

void activation_backward_packed(std::size_t m, std::size_t n, const float* dy, std::size_t ld,
                                const DeltaOut& out) {
  ref::activation_backward_packed(m, n, dy, ld, out);
}

#endif

void gemm_bf16(std::size_t m, std::size_t n, std::size_t k, const bf16* a, std::size_t lda,
               const bf16* x, std::size_t ldx, const float* bias, Act act, float* y,
               std::size_t ldy, Store store, [[maybe_unused]] Bf16Unit unit, PairsOut pairs) {
  assert(bf16_available());
  const bool accumulate = store == Store::kAccumulate;
  assert(!accumulate || (bias == nullptr && act == Act::kIdentity));
  assert(!pairs.data || (!accumulate && pairs.ld >= pair_row_elems(n)));
  assert(pairs.float_y == FloatY::kKept || (pairs.data && act == Act::kRelu && k >= 1));
  if (m == 0 || n == 0) return;
#if defined(__AVX512BF16__)
  std::size_t done = 0;
#if defined(MAS_NN_AMX)
  if (unit == Bf16Unit::kAmx && amx_available()) {
    done = m / 16 * 16;
    if (done > 0) amx_gemm(done, n, k, a, lda, x, ldx, bias, act, y, ldy, accumulate);
    // The tiles' rows are packed after them (before the rows below write their pairs).
    if (done > 0 && pairs.data)
      pack_pairs(done, n, {y, ldy, 1}, simd::padded(n), pairs.data, pairs.ld);
  }
#endif
  if (done < m) {
    PairsOut rest = pairs;
    if (pairs.data) rest.data = pairs.data + done / 2 * pairs.ld;
    if (k >= 1 && (k + 1) / 2 <= kThinForwardPairs)
      thin_gemm_bf16(m - done, n, k, a + done * lda, lda, x, ldx, bias ? bias + done : nullptr, act,
                     y + done * ldy, ldy, accumulate, rest);
    else if (n <= kLanes)
      narrow_gemm_bf16(m - done, n, k, a + done * lda, lda, x, ldx, bias ? bias + done : nullptr,
                       act, y + done * ldy, ldy, accumulate, rest);
    else
      avx512_gemm(m - done, n, k, a + done * lda, lda, x, ldx, bias ? bias + done : nullptr, act,
                  y + done * ldy, ldy, accumulate, rest);
  }
#else
  (void)k, (void)a, (void)lda, (void)x, (void)ldx, (void)bias, (void)act, (void)y, (void)ldy,
      (void)accumulate, (void)pairs;
#endif
}

void gemm_bf16_delta(std::size_t m, std::size_t n, std::size_t k, const bf16* a, std::size_t lda,
                     const bf16* x, std::size_t ldx, float* dy, std::size_t ld, const DeltaOut& out,
                     [[maybe_unused]] Bf16Unit unit) {
  assert(bf16_available());
  assert(simd::padded(n) <= ld && (!out.rows || out.ldr >= packed_k(n)) &&
         (!out.pairs || out.ldp >= pair_row_elems(n)));
  if (m == 0) return;
  assert(!out.y_pairs || out.act == Act::kRelu);
  if (n == 0) {  // no columns: db is 0, the packings have nothing to hold
    activation_backward_packed(m, 0, dy, ld, out);
    return;
  }
#if defined(__AVX512BF16__)
  std::size_t done = 0;
#if defined(MAS_NN_AMX)
  if (unit == Bf16Unit::kAmx && amx_available()) {
    // The tiles' dY goes through dy, then the unfused step (before the rows below write their
    // pairs).
    done = m / 16 * 16;
    if (done > 0) {
      amx_gemm(done, n, k, a, lda, x, ldx, nullptr, Act::kIdentity, dy, ld, false);
      activation_backward_packed(done, n, dy, ld, out);
    }
  }
#endif
  if (done < m) {
    DeltaOut rest = out;
    if (out.y) rest.y = out.y + done * ld;
    if (out.y_pairs) rest.y_pairs = out.y_pairs + done / 2 * out.ldyp;
    if (out.db) rest.db = out.db + done;
    if (out.rows) rest.rows = out.rows + done * out.ldr;
    if (out.pairs) rest.pairs = out.pairs + done / 2 * out.ldp;
    if ((k + 1) / 2 <= kThinDeltaPairs)
      thin_delta_bf16(m - done, n, k, a + done * lda, lda, x, ldx, ld, rest);
    else
      blocking::with_act(out.act, [&](auto a_) {
        constexpr Act A = decltype(a_)::value;
        avx512::with_y_source<A>(rest, [&](auto y) {
          avx512_delta_blocks<A, decltype(y)::value>(m - done, n, k, a + done * lda, lda, x, ldx,
                                                     dy + done * ld, ld, rest);
        });
      });
  }
#else
  (void)k, (void)a, (void)lda, (void)x, (void)ldx, (void)dy;
#endif
}

}  // namespace mas::nn
