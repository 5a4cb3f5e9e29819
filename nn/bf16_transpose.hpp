#pragma once
// The bf16 packers that live in nn/bf16_transpose.cpp, apart from nn/bf16.cpp's kernels
// (internal to nn/; nn/bf16.hpp has the public ones).

#include "nn/bf16.hpp"

#include <cstddef>

namespace mas::nn {

// pack_rows of a(i, p) = data[i + p cs], a matrix stored column by column (W^T read from W):
// out[i * ldo + p] = bf16(a(i, p)) for i < m, p < k, 0 for p in [k, packed_k(k)). Only where
// the build targets AVX512_BF16.
void pack_rows_of_columns(std::size_t m, std::size_t k, const float* data, std::size_t cs,
                          bf16* out, std::size_t ldo);

}  // namespace mas::nn
