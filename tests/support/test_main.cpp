// doctest main that honours MAS_THREADS (the thread count ctest runs each suite under).
#define DOCTEST_CONFIG_IMPLEMENT
#include <doctest/doctest.h>
#include <tbb/global_control.h>

#include <cstdio>
#include <cstdlib>
#include <memory>
#include <string>

int main(int argc, char** argv) {
  std::unique_ptr<tbb::global_control> threads;
  if (const char* env = std::getenv("MAS_THREADS")) {
    const int n = std::atoi(env);
    if (n < 1) {
      std::fprintf(stderr, "MAS_THREADS must be a positive integer, got '%s'\n", env);
      return 2;
    }
    threads = std::make_unique<tbb::global_control>(tbb::global_control::max_allowed_parallelism,
                                                    static_cast<std::size_t>(n));
    std::printf("[test] TBB threads: %d\n", n);
  }
  doctest::Context context(argc, argv);
  return context.run();
}
