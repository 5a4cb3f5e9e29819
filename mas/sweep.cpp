#include "mas/sweep.hpp"

#include "io/files.hpp"
#include "mas/commands.hpp"
#include "mas/config.hpp"
#include "mas/stop_signal.hpp"

#include <fmt/core.h>
#include <fmt/ranges.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <exception>
#include <mutex>
#include <stdexcept>
#include <thread>

namespace mas {

namespace fs = std::filesystem;

std::vector<SweepRun> plan_sweep(const SweepArgs& a) {
  if (!fs::is_directory(a.config_dir))
    throw std::invalid_argument("sweep --config takes a folder of variant configs, got " +
                                a.config_dir.string());
  if (a.seeds < 1 || a.jobs < 1)
    throw std::invalid_argument(
        fmt::format("sweep: --seeds ({}) and --jobs ({}) must be >= 1", a.seeds, a.jobs));
  std::vector<std::string> variants = a.variants;
  if (variants.empty()) {
    for (const auto& e : fs::directory_iterator(a.config_dir))
      if (e.path().extension() == ".toml") variants.push_back(e.path().stem().string());
    std::sort(variants.begin(), variants.end());
    if (variants.empty())
      throw std::invalid_argument("sweep: " + a.config_dir.string() + " holds no .toml configs");
  }
  std::vector<SweepRun> runs;
  for (const std::string& v : variants) {
    const fs::path file = a.config_dir / (v + ".toml");
    if (!fs::exists(file)) throw std::invalid_argument("sweep: no variant config " + file.string());
    for (int seed = 1; seed <= a.seeds; ++seed) {
      std::vector<std::string> sets = a.sets;
      sets.push_back(fmt::format("run.seed={}", seed));
      runs.push_back({v, seed, file, a.out / v / fmt::format("seed{}", seed), sets});
    }
  }
  return runs;
}

int sweep(const SweepArgs& a) {
  const std::vector<SweepRun> runs = plan_sweep(a);
  fs::create_directories(a.out);
  const io::DirLock lock(a.out, io::command_line());
  // Everything is checked before the first run starts: every config, and that every run
  // already there was trained with what the configs and --set give now.
  for (const SweepRun& r : runs) {
    const TrainConfig wanted = load_config(r.config, r.sets);
    const fs::path existing = r.dir / "config.toml";
    if (!fs::exists(existing)) continue;
    const TrainConfig had = parse_config(io::read_file(existing), {}, existing.string());
    const std::vector<std::string> diff = config_differences(had, wanted);
    if (!diff.empty())
      throw std::invalid_argument(fmt::format(
          "sweep: {} was trained with another config ({}); rerun with the settings it had, or "
          "choose another --out",
          r.dir.string(), fmt::join(diff, "; ")));
  }
  const auto start = std::chrono::steady_clock::now();
  std::atomic<std::size_t> next{0};
  std::mutex print;
  std::exception_ptr failure;
  bool stopped = false;
  auto train_one = [&](const SweepRun& r, std::size_t k) {
    {
      std::lock_guard guard(print);
      fmt::print("[{}/{}] {} seed {}\n", k + 1, runs.size(), r.variant, r.seed);
    }
    TrainArgs args;
    if (fs::exists(r.dir / "config.toml")) {
      args.resume = r.dir;
    } else {
      args.config_file = r.config;
      args.sets = r.sets;
      args.out = r.dir;
    }
    const TrainEnd end = train_run(args, Verbosity::kQuiet);
    std::lock_guard guard(print);
    const double elapsed =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    if (end == TrainEnd::kStopped) {
      stopped = true;
      fmt::print("  {} seed {} stopped; checkpoint written\n", r.variant, r.seed);
    } else {
      fmt::print("  {} seed {} {}; sweep: {:.0f} s elapsed\n", r.variant, r.seed,
                 end == TrainEnd::kAlreadyComplete ? "already complete" : "done", elapsed);
    }
  };
  const std::size_t cores =
      a.threads > 0 ? a.threads : std::max(1u, std::thread::hardware_concurrency());
  const int per_job =
      static_cast<int>(std::max<std::size_t>(1, cores / static_cast<std::size_t>(a.jobs)));
  auto worker = [&] {
    tbb::task_arena arena(per_job);
    for (std::size_t k = next++; k < runs.size() && stop_requested() == 0; k = next++) {
      try {
        arena.execute([&] { train_one(runs[k], k); });
      } catch (...) {
        std::lock_guard guard(print);
        if (!failure) failure = std::current_exception();
        next = runs.size();  // hand out no more runs; the others finish theirs
      }
    }
  };
  std::vector<std::thread> workers;
  for (int j = 1; j < a.jobs; ++j)
    workers.emplace_back(worker);
  worker();
  for (std::thread& t : workers)
    t.join();
  if (failure) std::rethrow_exception(failure);
  if (stopped || stop_requested() != 0) {
    fmt::print(stderr, "sweep stopped by {}; rerun the same command to continue\n",
               signal_name(stop_requested()));
    return 128 + stop_requested();
  }
  return 0;
}

}  // namespace mas
