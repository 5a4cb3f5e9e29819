#include "simd/parallel.hpp"

#include "tests/support/thread_counts.hpp"

#include <doctest/doctest.h>

#include <atomic>
#include <vector>

using namespace mas::simd;

TEST_CASE("parallel_chunks visits every agent exactly once in fixed chunks") {
  for (std::size_t n : {0u, 1u, 15u, 16u, 17u, 4097u, 100000u}) {
    CAPTURE(n);
    const std::size_t chunk = 64;
    std::vector<std::atomic<int>> seen(n);
    std::vector<std::pair<std::size_t, std::size_t>> bounds(chunk_count(n, chunk));
    parallel_chunks(n, chunk, [&](std::size_t c, std::size_t b, std::size_t e) {
      bounds[c] = {b, e};
      for (std::size_t i = b; i < e; ++i)
        seen[i]++;
    });
    for (std::size_t i = 0; i < n; ++i)
      REQUIRE(seen[i] == 1);
    for (std::size_t c = 0; c < bounds.size(); ++c) {
      CHECK(bounds[c].first == c * chunk);
      CHECK(bounds[c].second == std::min(n, (c + 1) * chunk));
    }
  }
}

TEST_CASE("a chunked float reduction is bitwise the same on 1 and 2 threads") {
  const std::size_t n = 1 << 20, chunk = 4096;
  std::vector<float> x(n);
  for (std::size_t i = 0; i < n; ++i)
    x[i] = 1.0f / static_cast<float>(i + 1);
  auto reduce = [&] {
    std::vector<float> partial(chunk_count(n, chunk));
    parallel_chunks(n, chunk, [&](std::size_t c, std::size_t b, std::size_t e) {
      float s = 0;
      for (std::size_t i = b; i < e; ++i)
        s += x[i];
      partial[c] = s;
    });
    float total = 0;
    for (float p : partial)
      total += p;
    return total;
  };
  const float one = mas::test::with_threads(1, reduce);
  const float two = mas::test::with_threads(2, reduce);
  CHECK(one == two);
  CHECK(one == doctest::Approx(std::log(double(n)) + 0.5772).epsilon(1e-3));
}
