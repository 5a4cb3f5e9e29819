#pragma once
// A run's progress on stderr: a bar with steps/s and ETA on a terminal, a plain line every
// 10 % otherwise (a log file, a sweep's captured output).

#include <chrono>
#include <cstdint>

namespace mas {

class Progress {
 public:
  // start: the steps done before this process (a resumed run's), not counted in steps/s.
  explicit Progress(uint64_t start);
  // Shows steps of total: on a terminal at most every 0.2 s (and at the end), else once per
  // new tenth of total.
  void update(uint64_t steps, uint64_t total);

 private:
  using Clock = std::chrono::steady_clock;
  bool tty_;
  uint64_t start_steps_;
  Clock::time_point start_ = Clock::now();
  double last_ = -1;
  int last_decile_ = -1;
};

}  // namespace mas
