#pragma once
// Philox4x32-10 (Salmon et al., "Parallel random numbers: as easy as 1, 2, 3", SC'11), a
// counter-based RNG: a block of four 32-bit words is a pure function of a 128-bit counter
// and a 64-bit key, so any draw can be computed from its coordinates alone, in any order,
// on any thread.
//
// The vector form encrypts one counter per lane: one call yields one block for each of
// kLanes independent streams. mas::simd::ref::philox4x32_10 is the scalar reference, and
// the tests hold both against Random123's implementation and its known-answer vectors.

#include "simd/layout.hpp"

#include <array>
#include <cstdint>

namespace mas::simd {

inline constexpr uint32_t kPhiloxM0 = 0xD2511F53u;  // round multipliers
inline constexpr uint32_t kPhiloxM1 = 0xCD9E8D57u;
inline constexpr uint32_t kPhiloxW0 = 0x9E3779B9u;  // Weyl key increments (golden ratio, sqrt 3)
inline constexpr uint32_t kPhiloxW1 = 0xBB67AE85u;
inline constexpr int kPhiloxRounds = 10;

using PhiloxCounter = std::array<uint32_t, 4>;
using PhiloxKey = std::array<uint32_t, 2>;

namespace ref {

inline PhiloxCounter philox4x32_10(PhiloxCounter c, PhiloxKey k) {
  for (int round = 0; round < kPhiloxRounds; ++round) {
    if (round > 0) {
      k[0] += kPhiloxW0;
      k[1] += kPhiloxW1;
    }
    const uint64_t p0 = uint64_t{kPhiloxM0} * c[0];
    const uint64_t p1 = uint64_t{kPhiloxM1} * c[2];
    const auto hi0 = static_cast<uint32_t>(p0 >> 32), lo0 = static_cast<uint32_t>(p0);
    const auto hi1 = static_cast<uint32_t>(p1 >> 32), lo1 = static_cast<uint32_t>(p1);
    c = {hi1 ^ c[1] ^ k[0], lo1, hi0 ^ c[3] ^ k[1], lo0};
  }
  return c;
}

}  // namespace ref

// Four words per lane: w[j] holds word j of every lane's block.
template <class A = Arch>
struct PhiloxBlock {
  xsimd::batch<uint32_t, A> w[4];
};

namespace detail {

// (hi, lo) = 64-bit product m * a, lane-wise. Even and odd 32-bit lanes are multiplied as
// zero-extended 64-bit lanes and the halves are interleaved back.
template <class A>
inline void mulhilo(uint32_t m, xsimd::batch<uint32_t, A> a, xsimd::batch<uint32_t, A>& hi,
                    xsimd::batch<uint32_t, A>& lo) {
  using U32 = xsimd::batch<uint32_t, A>;
  using U64 = xsimd::batch<uint64_t, A>;
  const U64 low_half(0xFFFFFFFFull);
  const U64 m64(m);
  const U64 a64 = xsimd::bitwise_cast<U64>(a);
  const U64 even = (a64 & low_half) * m64;  // products of lanes 0, 2, 4, ...
  const U64 odd = (a64 >> 32) * m64;        // products of lanes 1, 3, 5, ...
  lo = xsimd::bitwise_cast<U32>((even & low_half) | (odd << 32));
  hi = xsimd::bitwise_cast<U32>((even >> 32) | (odd & ~low_half));
}

}  // namespace detail

// Lane i of the result is ref::philox4x32_10({c.w[0][i], .., c.w[3][i]}, k).
template <class A>
inline PhiloxBlock<A> philox4x32_10(PhiloxBlock<A> c, PhiloxKey k) {
  using U32 = xsimd::batch<uint32_t, A>;
  for (int round = 0; round < kPhiloxRounds; ++round) {
    if (round > 0) {
      k[0] += kPhiloxW0;
      k[1] += kPhiloxW1;
    }
    U32 hi0, lo0, hi1, lo1;
    detail::mulhilo(kPhiloxM0, c.w[0], hi0, lo0);
    detail::mulhilo(kPhiloxM1, c.w[2], hi1, lo1);
    c.w[0] = hi1 ^ c.w[1] ^ U32(k[0]);
    c.w[1] = lo1;
    c.w[2] = hi0 ^ c.w[3] ^ U32(k[1]);
    c.w[3] = lo0;
  }
  return c;
}

}  // namespace mas::simd
