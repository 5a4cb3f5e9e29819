#include "app/progress.hpp"

#include <fmt/core.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <string>

namespace mas {

Progress::Progress(uint64_t start) : tty_(::isatty(STDERR_FILENO)), start_steps_(start) {}

void Progress::update(uint64_t steps, uint64_t total) {
  const double elapsed = std::chrono::duration<double>(Clock::now() - start_).count();
  const double rate = double(steps - start_steps_) / std::max(elapsed, 1e-9);
  // The last batched step may overshoot total by up to num_agents - 1 transitions.
  const double eta = double(total - std::min(steps, total)) / std::max(rate, 1e-9);
  const double frac = std::min(1.0, double(steps) / double(total));
  if (tty_) {
    if (elapsed - last_ < 0.2 && steps < total) return;
    last_ = elapsed;
    const int width = 30, fill = static_cast<int>(frac * width);
    fmt::print(stderr, "\r[{}{}] {:5.1f}%  {}/{} steps  {:.0f} steps/s  ETA {:.0f} s ",
               std::string(fill, '#'), std::string(width - fill, ' '), 100 * frac, steps, total,
               rate, eta);
    if (steps >= total) fmt::print(stderr, "\n");
  } else {
    const int decile = static_cast<int>(frac * 10);
    if (decile <= last_decile_) return;
    last_decile_ = decile;
    fmt::print(stderr, "progress: {}/{} steps ({:.0f}%), {:.0f} steps/s, ETA {:.0f} s\n", steps,
               total, 100 * frac, rate, eta);
  }
}

}  // namespace mas
