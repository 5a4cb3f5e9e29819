#include "simd/layout.hpp"

#include <doctest/doctest.h>

#include <cstdint>

using namespace mas::simd;

TEST_CASE("padded rounds agent counts up to whole registers and cache lines") {
  CHECK(padded(0) == 0);
  CHECK(padded(1) == 16);
  CHECK(padded(15) == 16);
  CHECK(padded(16) == 16);
  CHECK(padded(17) == 32);
  CHECK(padded(4097) == 4112);
  CHECK(padded<double>(9) == (kLanes > 8 ? kLanes : 16));
  CHECK(padded(33) % kLanes == 0);
}

TEST_CASE("an arena hands out zeroed, aligned, padded arrays that live as long as it does") {
  Arena arena;
  for (std::size_t n : {1u, 15u, 16u, 17u, 1000u}) {
    MatView v = arena.alloc<float>(3, n);
    CHECK(v.rows == 3);
    CHECK(v.cols == n);
    CHECK(v.ld == padded(n));
    CHECK(reinterpret_cast<std::uintptr_t>(v.data) % kAlignBytes == 0);
    for (std::size_t r = 0; r < v.rows; ++r) {
      CHECK(reinterpret_cast<std::uintptr_t>(v.row(r)) % kAlignBytes == 0);
      for (std::size_t i = 0; i < v.ld; ++i) CHECK(v(r, i) == 0.0f);
    }
    v(2, n - 1) = 7.0f;
    CHECK(v.data[2 * v.ld + n - 1] == 7.0f);
  }
  CHECK(arena.bytes() == 3 * sizeof(float) * (16 + 16 + 16 + 32 + padded(1000)));
  CHECK(arena.alloc<float>(0, 5).data == nullptr);
}

TEST_CASE("a column range views a chunk of agents with the same leading dimension") {
  Arena arena;
  MatView v = arena.alloc<float>(2, 40);
  for (std::size_t r = 0; r < 2; ++r)
    for (std::size_t i = 0; i < 40; ++i) v(r, i) = static_cast<float>(100 * r + i);
  MatView chunk = v.cols_range(16, 40);
  CHECK(chunk.cols == 24);
  CHECK(chunk.ld == v.ld);
  CHECK(chunk(0, 0) == 16.0f);
  CHECK(chunk(1, 23) == 139.0f);
  ConstMatView as_const = chunk;
  CHECK(as_const(1, 0) == 116.0f);
}
