#pragma once
// Test inputs and the rounding units the error bounds of the kernel tests are built from.

#include "simd/random.hpp"

#include <cstddef>
#include <cstdint>

namespace mas::test {

// Uniform values in [-1, 1) into every element of v, padding included, from
// (Rng{seed}, purpose).
inline void fill_signed(simd::MatView v, uint64_t seed, uint32_t purpose) {
  simd::fill_uniform(simd::Rng{seed}, {purpose, 0}, {v.data, v.rows, v.ld, v.ld});
  for (std::size_t i = 0; i < v.rows * v.ld; ++i)
    v.data[i] = 2.0f * v.data[i] - 1.0f;
}

// Unit roundoff of a conversion to bf16 (8 significant bits) and of an fp32 operation.
inline constexpr double kBf16U = 1.0 / 256;
inline constexpr double kFp32U = 1.0 / (1 << 24);

}  // namespace mas::test
