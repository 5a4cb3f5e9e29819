#pragma once
// Whether the learner's next update runs on all of its arena's threads or on one: whichever
// this machine runs faster, as timed here. Results do not depend on it (every pass is bitwise
// the same on any number of threads); speed does, and on a VM which is faster depends on how
// far apart the host placed the vCPUs, which can change within minutes (docs/perf.md: the
// car's update on two threads 1.4x one thread on one placement, 0.87x on another).
//
// Every kPeriod updates a probe runs kProbe updates on all threads, then kProbe on one, and
// times all but the first kSettle of each (an update right after a change of way pays for
// the data the other way left in the other core's cache); the way with the smaller median
// runs until the next probe.

#include <algorithm>
#include <array>
#include <cstddef>
#include <cstdint>

namespace mas {

class ThreadChoice {
 public:
  enum class Way { kAllThreads, kOneThread };
  static constexpr uint32_t kPeriod = 4096;
  static constexpr uint32_t kProbe = 16;
  static constexpr uint32_t kSettle = 4;

  // The way the next update runs.
  Way next() const {
    if (count_ < kProbe) return Way::kAllThreads;
    if (count_ < 2 * kProbe) return Way::kOneThread;
    return chosen_;
  }
  // That update took `seconds`, run `way` (the way next() gave).
  void record(Way way, double seconds) {
    if (count_ < 2 * kProbe) {
      const uint32_t position = count_ % kProbe;
      if (position >= kSettle) times_[index(way)][position - kSettle] = seconds;
      if (++count_ == 2 * kProbe)
        chosen_ =
            median(Way::kOneThread) < median(Way::kAllThreads) ? Way::kOneThread : Way::kAllThreads;
      return;
    }
    if (++count_ == kPeriod) count_ = 0;
  }
  // The way chosen by the last probe (kAllThreads before the first one ends).
  Way chosen() const { return chosen_; }

 private:
  static constexpr uint32_t kTimed = kProbe - kSettle;
  static std::size_t index(Way way) { return way == Way::kOneThread ? 1 : 0; }
  double median(Way way) const {
    std::array<double, kTimed> t = times_[index(way)];
    std::nth_element(t.begin(), t.begin() + kTimed / 2, t.end());
    return t[kTimed / 2];
  }

  uint32_t count_ = 0;  // updates since the last probe began
  Way chosen_ = Way::kAllThreads;
  std::array<std::array<double, kTimed>, 2> times_{};
};

}  // namespace mas
