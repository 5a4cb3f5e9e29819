#include "simd/layout.hpp"

#include <doctest/doctest.h>

#include <cstdint>
#include <utility>
#include <vector>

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
      for (std::size_t i = 0; i < v.ld; ++i)
        CHECK(v(r, i) == 0.0f);
    }
    v(2, n - 1) = 7.0f;
    CHECK(v.data[2 * v.ld + n - 1] == 7.0f);
  }
  CHECK(arena.bytes() == 3 * sizeof(float) * (16 + 16 + 16 + 32 + padded(1000)));
  CHECK(arena.alloc<float>(0, 5).data == nullptr);
}

TEST_CASE("an arena's blocks on either side of kMappedBytes are zeroed, aligned and kept") {
  // Blocks of kMappedBytes and more are mapped from the kernel, the rest come from new.
  const std::size_t line = Arena::kMappedBytes / (16 * sizeof(float));  // rows of 16 floats
  Arena arena;
  std::vector<MatView> views;
  for (const std::size_t rows : {line - 1, line, line + 1, 4 * line + 3})
    views.push_back(arena.alloc<float>(rows, 16));
  std::size_t bytes = 0;
  for (std::size_t k = 0; k < views.size(); ++k) {
    const MatView& v = views[k];
    CAPTURE(v.rows);
    CHECK(reinterpret_cast<std::uintptr_t>(v.data) % kAlignBytes == 0);
    bool zero = true;
    for (std::size_t i = 0; i < v.rows * v.ld; ++i)
      zero = zero && v.data[i] == 0.0f;
    CHECK(zero);
    for (std::size_t i = 0; i < v.rows * v.ld; i += 1021)
      v.data[i] = static_cast<float>(k + 1);
    v.data[v.rows * v.ld - 1] = -1.0f;
    bytes += v.rows * v.ld * sizeof(float);
  }
  // Each block keeps what was written to it, untouched by the others.
  for (std::size_t k = 0; k < views.size(); ++k) {
    const MatView& v = views[k];
    CHECK(v.data[0] == static_cast<float>(k + 1));
    CHECK(v.data[1] == 0.0f);
    CHECK(v.data[v.rows * v.ld - 1] == -1.0f);
  }
  CHECK(arena.bytes() == bytes);
  Arena moved = std::move(arena);
  CHECK(views[3].data[0] == 4.0f);
  CHECK(moved.bytes() == bytes);
}

TEST_CASE("a column range views a chunk of agents with the same leading dimension") {
  Arena arena;
  MatView v = arena.alloc<float>(2, 40);
  for (std::size_t r = 0; r < 2; ++r)
    for (std::size_t i = 0; i < 40; ++i)
      v(r, i) = static_cast<float>(100 * r + i);
  MatView chunk = v.cols_range(16, 40);
  CHECK(chunk.cols == 24);
  CHECK(chunk.ld == v.ld);
  CHECK(chunk(0, 0) == 16.0f);
  CHECK(chunk(1, 23) == 139.0f);
  ConstMatView as_const = chunk;
  CHECK(as_const(1, 0) == 116.0f);
}

TEST_CASE("gather reads table[index] in every lane, for floats and 32-bit words") {
  std::vector<float> floats(1000);
  std::vector<uint32_t> words(1000);
  for (std::size_t i = 0; i < floats.size(); ++i) {
    floats[i] = 0.5f * static_cast<float>(i) - 7.0f;
    words[i] = static_cast<uint32_t>(i * 2654435761u);
  }
  alignas(mas::simd::kAlignBytes) int32_t index[mas::simd::kLanes];
  for (int32_t start : {0, 1, 15, 16, 17, 500, 999}) {
    for (std::size_t l = 0; l < mas::simd::kLanes; ++l)
      index[l] = static_cast<int32_t>((static_cast<std::size_t>(start) + 37 * l) % floats.size());
    const auto idx = mas::simd::BatchI32::load_aligned(index);
    const auto f = mas::simd::gather(floats.data(), idx);
    const auto w = mas::simd::gather(words.data(), idx);
    for (std::size_t l = 0; l < mas::simd::kLanes; ++l) {
      CHECK(f.get(l) == floats[static_cast<std::size_t>(index[l])]);
      CHECK(w.get(l) == words[static_cast<std::size_t>(index[l])]);
    }
  }
}
