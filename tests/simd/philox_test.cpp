#include "simd/philox.hpp"

#include <Random123/philox.h>
#include <doctest/doctest.h>

#include <vector>

using namespace mas::simd;

namespace {

PhiloxCounter random123_philox(PhiloxCounter c, PhiloxKey k) {
  r123::Philox4x32_R<10> g;
  r123::Philox4x32_R<10>::ctr_type ctr = {{c[0], c[1], c[2], c[3]}};
  r123::Philox4x32_R<10>::key_type key = {{k[0], k[1]}};
  const auto out = g(ctr, key);
  return {out[0], out[1], out[2], out[3]};
}

// A tiny deterministic generator for test inputs (splitmix-style, not the RNG under test).
uint32_t test_word(uint64_t i) {
  uint64_t z = (i + 1) * 0x9E3779B97F4A7C15ull;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return static_cast<uint32_t>(z ^ (z >> 31));
}

}  // namespace

TEST_CASE("the scalar Philox4x32-10 reproduces Random123's known-answer vectors") {
  // Random123's kat_vectors for philox4x32 with 10 rounds: counter, key -> output.
  CHECK(ref::philox4x32_10({0, 0, 0, 0}, {0, 0}) ==
        PhiloxCounter{0x6627e8d5u, 0xe169c58du, 0xbc57ac4cu, 0x9b00dbd8u});
  CHECK(ref::philox4x32_10({~0u, ~0u, ~0u, ~0u}, {~0u, ~0u}) ==
        PhiloxCounter{0x408f276du, 0x41c83b0eu, 0xa20bc7c6u, 0x6d5451fdu});
  CHECK(ref::philox4x32_10({0x243f6a88u, 0x85a308d3u, 0x13198a2eu, 0x03707344u},
                           {0xa4093822u, 0x299f31d0u}) ==
        PhiloxCounter{0xd16cfe09u, 0x94fdccebu, 0x5001e420u, 0x24126ea1u});
}

TEST_CASE("the scalar Philox4x32-10 equals Random123's on random counters and keys") {
  for (uint64_t i = 0; i < 10000; ++i) {
    const PhiloxCounter c = {test_word(6 * i), test_word(6 * i + 1), test_word(6 * i + 2),
                             test_word(6 * i + 3)};
    const PhiloxKey k = {test_word(6 * i + 4), test_word(6 * i + 5)};
    REQUIRE(ref::philox4x32_10(c, k) == random123_philox(c, k));
  }
}

TEST_CASE("the vector Philox4x32-10 is bitwise the scalar one in every lane") {
  constexpr std::size_t L = BatchU32::size;
  for (uint64_t trial = 0; trial < 2000; ++trial) {
    alignas(64) uint32_t words[4][L];
    for (std::size_t j = 0; j < 4; ++j)
      for (std::size_t l = 0; l < L; ++l)
        words[j][l] = test_word(trial * 4 * L + j * L + l);
    const PhiloxKey key = {test_word(~trial), test_word(trial ^ 0xABCDEFull)};
    PhiloxBlock<Arch> block;
    for (std::size_t j = 0; j < 4; ++j)
      block.w[j] = BatchU32::load_aligned(words[j]);
    const PhiloxBlock<Arch> out = philox4x32_10(block, key);
    alignas(64) uint32_t got[4][L];
    for (std::size_t j = 0; j < 4; ++j)
      out.w[j].store_aligned(got[j]);
    for (std::size_t l = 0; l < L; ++l) {
      const PhiloxCounter expect =
          ref::philox4x32_10({words[0][l], words[1][l], words[2][l], words[3][l]}, key);
      for (std::size_t j = 0; j < 4; ++j)
        REQUIRE(got[j][l] == expect[j]);
    }
  }
}
