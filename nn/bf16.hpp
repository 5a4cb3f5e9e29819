#pragma once
// Dense products with bf16 operands and fp32 accumulation, on one of two units:
//   kAvx512  AVX512_BF16's vdpbf16ps: 16 lanes x 2 products per instruction (Zen 4/5,
//            Cooper Lake and later Xeons; on Sapphire Rapids half the fp32 FMA rate);
//   kAmx     AMX-BF16's tdpbf16ps: a 16 x 16 fp32 tile += a 16 x 32 by 32 x 16 bf16
//            product per instruction (Sapphire Rapids and later), with kAvx512 for the
//            rows that do not fill a 16-row tile.
//
// bf16 keeps fp32's sign and 8-bit exponent and the top 7 bits of its mantissa: converting
// an fp32 value rounds it to 8 significant bits (relative error <= u = 2^-8, round to
// nearest even), and the product of two bf16 values is exact in fp32. vdpbf16ps adds such
// products one at a time into 16 fp32 accumulators (round to nearest even, denormals
// flushed), so a product over k terms carries the operands' rounding (<= 2u + u^2 relative
// per product) plus fp32 summation error (<= k 2^-24 relative, to first order):
//   |Y - Y_exact| <= (2^-7 + 2^-16 + k 2^-24) sum_p |a_ip| |x_pj|   per element.
//
// Operands are packed so that the two terms both units pair are adjacent in memory, with k
// rounded up to packed_k(k) by zeros (whole AMX tiles):
//   A (m x k) row-major:                                      a[i * lda + p]
//   X (k x n) as k/2 rows of (x(2q, j), x(2q + 1, j)) pairs:  x[q * ldx + 2 j + (p & 1)]
// which are also the layouts of AMX's A and B tiles. Lanes are columns, as in
// gemm_bias_act: columns [n, round_up(n, kLanes)) are computed too and must be packed
// (pack_pairs packs them).

#include "nn/kernels.hpp"

#include <cstddef>
#include <cstdint>
#include <cstring>

namespace mas::nn {

enum class Precision { kFp32, kBf16 };

// The name used in configs and reports: "fp32" or "bf16".
const char* precision_name(Precision p);

// Whether this build and this CPU run the bf16 kernels: the build targets AVX512_BF16
// (the release preset's -march=native on such a CPU) and the CPU reports it.
bool bf16_available();

// The precision a pass runs at: bf16 where requested and available, else fp32. The first
// fallback prints one line to stderr saying why.
Precision effective_precision(Precision requested);

using bf16 = uint16_t;

enum class Bf16Unit { kAvx512, kAmx };

// The fastest unit this CPU offers (kAmx needs the kernel's permission for AMX state, which
// this call asks for once); meaningful only where bf16_available().
Bf16Unit best_bf16_unit();
bool amx_available();
const char* unit_name(Bf16Unit unit);

// fp32 -> bf16, round to nearest even; NaN stays NaN.
inline bf16 to_bf16(float f) {
  uint32_t u;
  std::memcpy(&u, &f, sizeof u);
  if ((u & 0x7fffffffu) > 0x7f800000u) return static_cast<bf16>((u >> 16) | 0x40u);
  u += 0x7fffu + ((u >> 16) & 1u);
  return static_cast<bf16>(u >> 16);
}

inline float from_bf16(bf16 h) {
  const uint32_t u = uint32_t{h} << 16;
  float f;
  std::memcpy(&f, &u, sizeof f);
  return f;
}

// The packed extent of a k-long dimension: whole AMX tiles of 32 bf16 (64 bytes).
inline constexpr std::size_t kTileK = 32;
inline std::size_t packed_k(std::size_t k) {
  return (k + kTileK - 1) / kTileK * kTileK;
}
// bf16 per row of a pack_pairs result: 2 x padded(n) columns.
inline std::size_t pair_row_elems(std::size_t n) {
  return 2 * simd::padded(n);
}

// out[i * ldo + p] = bf16(a(i, p)) for i < m, p < k, and 0 for p in [k, packed_k(k)).
// a(i, p) = a.data[i * a.row_stride + p * a.col_stride]. ldo >= packed_k(k).
void pack_rows(std::size_t m, std::size_t k, StridedMatrix a, bf16* out, std::size_t ldo);

// out[i] = bf16(x[i]) for i < n, and nothing else: for a range of a row that other threads
// write the rest of.
void convert_to_bf16(std::size_t n, const float* x, bf16* out);

// out[q * ldo + 2 j + s] = bf16(x(2q + s, j)) for q < packed_k(k) / 2, j < padded(n), with
// 0 for rows 2q + s >= k and for columns j >= cols_valid (cols_valid <= padded(n); pass n
// where x's padding columns may hold garbage, padded(n) where they are computed lanes).
// x(p, j) = x.data[p * x.row_stride + j * x.col_stride]. ldo >= pair_row_elems(n).
void pack_pairs(std::size_t k, std::size_t n, StridedMatrix x, std::size_t cols_valid, bf16* out,
                std::size_t ldo);

// out[p * ldo + 2 i + s] = x(i, 2p + s) for p < packed_k(n) / 2, i < padded(m), 0 for samples
// 2p + s >= n: a layer's X^T as its dW product takes it (what pack_pairs(n, m, X^T, m) writes),
// from the pairs of X's rows its forward pass packed (x_pairs, ldx: pack_pairs(m, n, X)'s
// layout, pair rows to padded(m) / 2 with 0 for rows >= m; only samples < n are read) without
// going back to fp32 (the same bits). ldo >= pair_row_elems(m): each output pair row's first
// pair_row_elems(m) bf16 are written, nothing after them.
void pairs_transposed(std::size_t m, std::size_t n, const bf16* x_pairs, std::size_t ldx, bf16* out,
                      std::size_t ldo);

// What a layer's backward step in bf16 writes, and what it reads of the layer: its output Y,
// for act'(Y), as fp32 rows or, where the forward product kept only Y's pairs (FloatY::kPairsOnly),
// as those pairs; dZ = dY * act'(Y) goes out only as the two packed operands its products take
// (fp32 dZ is not stored):
//   rows   (m x packed_k(n), ldr): pack_rows(m, n, dZ): dW = dZ X^T's A;
//   pairs  (packed_k(m)/2 x 2 padded(n), ldp): pack_pairs(m, n, dZ, padded(n)): dX = W^T dZ's X;
// and db = rowsum(dZ) (db += with Store::kAccumulate).
struct DeltaOut {
  const float* y = nullptr;  // (m x ld) the layer's output; null where y_pairs holds it
  Act act = Act::kIdentity;  // its activation
  float* db = nullptr;       // null: not wanted
  Store db_store = Store::kAssign;
  bf16* rows = nullptr;  // null: not wanted
  std::size_t ldr = 0;
  bf16* pairs = nullptr;  // null: not wanted
  std::size_t ldp = 0;
  // (ceil(m / 2) x 2 padded(n), ldyp) Y as its product packed it (PairsOut), for act kRelu
  // only: relu'(Y) = bf16(Y) > 0. That is Y > 0 for every Y the AVX512_BF16 unit's products
  // write: vdpbf16ps flushes denormal results to 0, so a positive Y is a normal number and
  // rounds to a positive bf16. (Not so for the AMX unit's, whose bias is an fp32 add after
  // the tiles.) Null: Y from y.
  const bf16* y_pairs = nullptr;
  std::size_t ldyp = 0;
};

// A layer's backward step in bf16, as a pass of its own: activation_backward's dZ = dY * act'(Y)
// and db (bitwise the same), written as `out` names. dy is (m x ld), and so is out.y; ld >=
// padded(n); out's db, rows or pairs may be null (not wanted).
void activation_backward_packed(std::size_t m, std::size_t n, const float* dy, std::size_t ld,
                                const DeltaOut& out);

// Whether a product that packs its Y as pairs (PairsOut) must also leave Y in fp32 (kKept), or
// only the pairs are read after it (kPairsOnly, with Act::kRelu and k >= 1 only; a backward step
// then reads the pairs, DeltaOut::y_pairs): y then holds unspecified values on return. The thin
// first layers' products, whose epilogue the fp32 stores bounded, skip them; the others store
// them all the same (measured on Zen 5: the 6 x 4 blocks were no faster without, at 64-256
// terms). The pairs give relu'(Y) bit for bit only from the AVX512_BF16 unit (DeltaOut::y_pairs
// says why), which is where the learner asks for kPairsOnly.
enum class FloatY { kKept, kPairsOnly };

// Where gemm_bf16 also writes its result Y as the next product's X: the rows of Y packed as
// pack_pairs(m, n, Y, padded(n)) packs them, pair rows [0, ceil(m / 2)) of data (ld >=
// pair_row_elems(n)), the last one's second row 0 for odd m. The pair rows after them, up to
// packed_k(m) / 2, are left as they are, or set to 0 (the AMX unit packs whole 32-row tiles):
// a layer's input keeps them 0. Null data: none.
struct PairsOut {
  bf16* data = nullptr;
  std::size_t ld = 0;
  FloatY float_y = FloatY::kKept;
};

// Y = act(A X + b), or Y += A X, as gemm_bias_act but from packed bf16 operands: A from
// pack_rows with lda, X from pack_pairs with ldx (64-byte aligned rows: lda and ldx
// multiples of 32); with pairs (Store::kAssign only), Y packed as above too. Only where
// bf16_available().
void gemm_bf16(std::size_t m, std::size_t n, std::size_t k, const bf16* a, std::size_t lda,
               const bf16* x, std::size_t ldx, const float* bias, Act act, float* y,
               std::size_t ldy, Store store = Store::kAssign, Bf16Unit unit = best_bf16_unit(),
               PairsOut pairs = {});

// A hidden layer's backward step fused into the product that yields its dL/dY: dY = A X (A
// from pack_rows, X from pack_pairs, as gemm_bf16 takes them), then dZ and db written exactly
// as activation_backward_packed(m, n, dY, ld, out) writes them, bit for bit, without dY going
// through memory. dy (m x ld, ld >= padded(n), Y's ld) is scratch: on return it holds nothing of
// use (the AVX512_BF16 unit keeps db's lane sums there between column panels, the AMX unit its
// tiles' dY). Pair rows after ceil(m / 2) are left as they are, or set to 0 (the AMX unit's whole
// tiles): the backward pass keeps them 0. Only where bf16_available().
void gemm_bf16_delta(std::size_t m, std::size_t n, std::size_t k, const bf16* a, std::size_t lda,
                     const bf16* x, std::size_t ldx, float* dy, std::size_t ld, const DeltaOut& out,
                     Bf16Unit unit = best_bf16_unit());

namespace ref {
// The plain loops over the same packed operands as gemm_bf16, accumulated in double.
void gemm_bf16(std::size_t m, std::size_t n, std::size_t k, const bf16* a, std::size_t lda,
               const bf16* x, std::size_t ldx, const float* bias, Act act, float* y,
               std::size_t ldy, Store store = Store::kAssign);
// activation_backward_packed element by element (db summed in double).
void activation_backward_packed(std::size_t m, std::size_t n, const float* dy, std::size_t ld,
                                const DeltaOut& out);
// pack_rows, pack_pairs and convert_to_bf16 element by element with to_bf16 (the vector versions
// agree except that they flush denormal inputs to zero, as both units do when multiplying).
void pack_rows(std::size_t m, std::size_t k, StridedMatrix a, bf16* out, std::size_t ldo);
void pack_pairs(std::size_t k, std::size_t n, StridedMatrix x, std::size_t cols_valid, bf16* out,
                std::size_t ldo);
void convert_to_bf16(std::size_t n, const float* x, bf16* out);
void pairs_transposed(std::size_t m, std::size_t n, const bf16* x_pairs, std::size_t ldx, bf16* out,
                      std::size_t ldo);
}  // namespace ref

}  // namespace mas::nn
