#pragma once
// Lanes are agents: the feature-major layout every batched array in the project uses.
//
// Element (feature f, agent i) of a (rows x cols) array lives at data[f * ld + i], where
// ld = padded(cols) rounds the agent count up to whole SIMD registers and 64-byte lines.
// Padding lanes are allocated, zero-initialised and computed like the others; they are
// masked out of every reduction and every output a user sees.

// GCC 12.2's AVX-512 intrinsics start from _mm512_undefined_*() and are then reported as
// (maybe-)uninitialized wherever they are inlined (GCC PR 105593, fixed in 12.3). The
// diagnostic state is attached to the header's lines, so it is silenced for them alone.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wuninitialized"
#ifndef __clang__  // clang has no such warning (the fuzz preset builds with clang)
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif
#include <immintrin.h>
#include <xsimd/xsimd.hpp>
#pragma GCC diagnostic pop

#include "simd/memory.hpp"

#include <cassert>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <memory>
#include <new>
#include <type_traits>
#include <vector>

namespace mas::simd {

using Arch = xsimd::default_arch;
using Batch = xsimd::batch<float, Arch>;
using BatchU32 = xsimd::batch<uint32_t, Arch>;
using BatchU64 = xsimd::batch<uint64_t, Arch>;
using Mask = xsimd::batch_bool<float, Arch>;

inline constexpr std::size_t kLanes = Batch::size;  // floats per register
inline constexpr std::size_t kAlignBytes = 64;      // cache line, and an AVX-512 register

// Rows of T are padded to a multiple of this many elements: whole registers and whole lines.
template <class T>
inline constexpr std::size_t kPadElems = (kAlignBytes / sizeof(T)) > Batch::size
                                             ? (kAlignBytes / sizeof(T))
                                             : Batch::size;

template <class T = float>
constexpr std::size_t padded(std::size_t n) {
  return (n + kPadElems<T> - 1) / kPadElems<T> * kPadElems<T>;
}

// A non-owning (rows x cols) view with leading dimension ld >= cols; row r starts at
// data + r * ld. A 1-D per-agent array is a view with rows = 1.
template <class T>
struct View2D {
  T* data = nullptr;
  std::size_t rows = 0;
  std::size_t cols = 0;
  std::size_t ld = 0;

  T* row(std::size_t r) const {
    assert(r < rows);
    return data + r * ld;
  }
  T& operator()(std::size_t r, std::size_t c) const {
    assert(r < rows && c < ld);
    return data[r * ld + c];
  }
  bool empty() const { return rows == 0 || cols == 0; }
  // Columns [begin, end) of every row, same ld: a chunk of agents.
  View2D cols_range(std::size_t begin, std::size_t end) const {
    assert(begin <= end && end <= ld);
    return {data + begin, rows, end - begin, ld};
  }
  operator View2D<const T>() const { return {data, rows, cols, ld}; }
};

using MatView = View2D<float>;
using ConstMatView = View2D<const float>;

// Rows [dst_row, dst_row + src.rows) of dst = the rows of src, first n columns of each.
inline void copy_rows(ConstMatView src, MatView dst, std::size_t dst_row, std::size_t n) {
  assert(dst_row + src.rows <= dst.rows && n <= src.ld && n <= dst.ld);
  for (std::size_t r = 0; r < src.rows; ++r)
    std::memcpy(dst.data + (dst_row + r) * dst.ld, src.data + r * src.ld, n * sizeof(float));
}

// Whether this build runs under AddressSanitizer (GCC's macro, or clang's feature test).
#if defined(__SANITIZE_ADDRESS__)
inline constexpr bool kAddressSanitizer = true;
#elif defined(__has_feature)
inline constexpr bool kAddressSanitizer = __has_feature(address_sanitizer);
#else
inline constexpr bool kAddressSanitizer = false;
#endif

// An arena's block: from the aligned operator new, or (mapped_bytes > 0) from map_zeroed.
struct BlockFree {
  std::size_t mapped_bytes = 0;
  void operator()(void* p) const {
    if (mapped_bytes > 0)
      unmap(p, mapped_bytes);
    else
      ::operator delete (p, std::align_val_t{kAlignBytes});
  }
};

// Owns the memory of one object (an environment, a network, a buffer). Every allocation is
// zeroed, 64-byte aligned, padded per row, and lives as long as the arena; nothing is freed
// or allocated again while the owner runs, so hot loops never allocate. Blocks of
// kMappedBytes and more come zeroed from the kernel (map_zeroed), so that the pages an
// owner never writes are never touched (not under AddressSanitizer, where every block comes
// from new, inside its redzones and leak checks).
class Arena {
 public:
  Arena() = default;
  Arena(Arena&&) noexcept = default;
  Arena& operator=(Arena&&) noexcept = default;
  Arena(const Arena&) = delete;
  Arena& operator=(const Arena&) = delete;

  static constexpr std::size_t kMappedBytes = std::size_t{2} << 20;

  // A zeroed (rows x cols) array with ld = padded<T>(cols).
  template <class T>
  View2D<T> alloc(std::size_t rows, std::size_t cols) {
    static_assert(std::is_trivially_copyable_v<T>);
    const std::size_t ld = padded<T>(cols);
    const std::size_t bytes = rows * ld * sizeof(T);
    if (bytes == 0) return {nullptr, rows, cols, ld};
    blocks_.reserve(blocks_.size() + 1);  // so that no block is lost to a throwing emplace
    void* p = nullptr;
    if (bytes >= kMappedBytes && !kAddressSanitizer) {
      p = map_zeroed(bytes);
      blocks_.emplace_back(p, BlockFree{bytes});
    } else {
      p = ::operator new (bytes, std::align_val_t{kAlignBytes});
      std::memset(p, 0, bytes);
      blocks_.emplace_back(p, BlockFree{});
    }
    bytes_ += bytes;
    return {static_cast<T*>(p), rows, cols, ld};
  }

  std::size_t bytes() const { return bytes_; }

 private:
  std::vector<std::unique_ptr<void, BlockFree>> blocks_;
  std::size_t bytes_ = 0;
};

inline Batch load(const float* p) {
  return Batch::load_aligned(p);
}
inline void store(float* p, Batch v) {
  v.store_aligned(p);
}

using BatchI32 = xsimd::batch<int32_t, Arch>;

// x * y + z rounded once. xsimd 8.1 has no AVX-512 fma: its generic fallback writes
// x * y + z, which -ffp-contract=off keeps as a multiply and an add, rounded twice and, on
// cores whose adds share the FMA ports, at half the FMA rate (107 against 213 GFLOP/s on one
// Intel core here). Without an FMA unit (x86-64-v2) it is xsimd's multiply and add.
template <class A = Arch>
xsimd::batch<float, A> fma(xsimd::batch<float, A> x, xsimd::batch<float, A> y,
                           xsimd::batch<float, A> z) {
  if constexpr (std::is_base_of_v<xsimd::avx512f, A>)
    return _mm512_fmadd_ps(x, y, z);
  else
    return xsimd::fma(x, y, z);
}

// Lane i = table[index[i]]. xsimd 8.1 gathers element by element on every architecture;
// AVX-512 and AVX2 have a gather instruction, used here.
template <class T, class A = Arch>
xsimd::batch<T, A> gather(const T* table, xsimd::batch<int32_t, A> index) {
  static_assert(sizeof(T) == 4, "32-bit elements");
  using R = xsimd::batch<T, A>;
  if constexpr (std::is_base_of_v<xsimd::avx512f, A>) {
    if constexpr (std::is_same_v<T, float>)
      return R(_mm512_i32gather_ps(index, table, 4));
    else
      return R(_mm512_i32gather_epi32(index, table, 4));
  } else if constexpr (std::is_base_of_v<xsimd::avx2, A>) {
    if constexpr (std::is_same_v<T, float>)
      return R(_mm256_i32gather_ps(table, index, 4));
    else
      return R(_mm256_i32gather_epi32(reinterpret_cast<const int*>(table), index, 4));
  } else {
    return R::gather(table, index);
  }
}

}  // namespace mas::simd
