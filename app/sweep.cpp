#include "app/sweep.hpp"

#include "app/commands.hpp"
#include "app/config.hpp"
#include "app/run_dir.hpp"
#include "app/stop_signal.hpp"
#include "app/sweep_team.hpp"
#include "io/files.hpp"
#include "mas/core_loan.hpp"

#include <fmt/core.h>
#include <fmt/ranges.h>
#include <tbb/info.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <csignal>
#include <cstdio>
#include <exception>
#include <memory>
#include <mutex>
#include <optional>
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
  for (const std::string& set : a.sets)
    if (set.substr(0, set.find('=')) == "run.seed")
      throw std::invalid_argument(fmt::format(
          "sweep: --set {} would be overridden: a sweep trains seeds 1 to --seeds ({}) of every "
          "variant",
          set, a.seeds));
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

namespace {

// Run k's claim: "<out>/.claims/<variant>.seed<N>.lock", flocked by whichever thread of
// whichever member trains it, for as long as it does.
fs::path claim_file(const fs::path& out, const SweepRun& r) {
  return out / ".claims" / fmt::format("{}.seed{}.lock", r.variant, r.seed);
}

// Refuses, before anything trains, a run folder whose config.toml is not what the configs
// and sets give now.
void check_existing_runs(const std::vector<SweepRun>& runs) {
  for (const SweepRun& r : runs) {
    const TrainConfig wanted = load_config(r.config, r.sets);
    const fs::path existing = r.dir / RunDirectory::kConfigFile;
    if (!fs::exists(existing)) continue;
    const TrainConfig had = parse_config(io::read_file(existing), {}, existing.string());
    const std::vector<std::string> diff = config_differences(had, wanted);
    if (!diff.empty())
      throw std::invalid_argument(fmt::format(
          "sweep: {} was trained with another config ({}); rerun with the settings it had, or "
          "choose another --out",
          r.dir.string(), fmt::join(diff, "; ")));
  }
}

std::string duration_text(double seconds) {
  if (seconds < 120) return fmt::format("{:.0f} s", seconds);
  if (seconds < 7200) return fmt::format("{:.1f} min", seconds / 60);
  return fmt::format("{:.1f} h", seconds / 3600);
}

// {1, 2, 3, 5} -> "1-3, 5"
std::string seed_ranges(const std::vector<int>& seeds) {
  std::vector<std::string> parts;
  for (std::size_t i = 0; i < seeds.size();) {
    std::size_t j = i;
    while (j + 1 < seeds.size() && seeds[j + 1] == seeds[j] + 1)
      ++j;
    parts.push_back(j == i ? std::to_string(seeds[i]) : fmt::format("{}-{}", seeds[i], seeds[j]));
    i = j + 1;
  }
  return fmt::format("{}", fmt::join(parts, ", "));
}

// Rank 0's account of the sweep: one line per report, each run counted once however many
// members report it (a finished run is "already complete" to every member that reaches it).
class SweepLog {
 public:
  SweepLog(const std::vector<SweepRun>& runs, int members)
      : runs_(runs), members_(members), finished_(runs.size(), 0) {}

  void record(const RunReport& r) {
    const SweepRun& run = runs_.at(r.run);
    const std::string who = members_ > 1 ? fmt::format(" [rank {}]", r.member) : std::string();
    switch (r.kind) {
      case RunReport::Kind::kStarted:
        if (finished_[r.run]) return;  // a member's check of a run another has finished
        fmt::print("[{}/{}] {} seed {}{}\n", r.run + 1, runs_.size(), run.variant, run.seed, who);
        break;
      case RunReport::Kind::kTrained:
      case RunReport::Kind::kAlreadyComplete: {
        if (finished_[r.run]) return;
        finished_[r.run] = 1;
        ++finished_runs_;
        if (r.kind == RunReport::Kind::kTrained) ++trained_runs_;
        const double elapsed = seconds();
        const std::string eta = trained_runs_ > 0
                                    ? duration_text(elapsed / double(trained_runs_) *
                                                    double(runs_.size() - finished_runs_))
                                    : std::string("unknown");
        fmt::print("  {} seed {} {}{}; {}/{} runs finished, {} elapsed, ETA {}\n", run.variant,
                   run.seed, r.kind == RunReport::Kind::kTrained ? "done" : "already complete", who,
                   finished_runs_, runs_.size(), duration_text(elapsed), eta);
        break;
      }
      case RunReport::Kind::kStopped:
        fmt::print("  {} seed {} stopped{}; checkpoint written\n", run.variant, run.seed, who);
        break;
      case RunReport::Kind::kFailed:
        fmt::print("  {} seed {} failed{}: {}\n", run.variant, run.seed, who, r.message);
        break;
      case RunReport::Kind::kMemberDone:
        break;
    }
    std::fflush(stdout);
  }

  // Runs neither reported finished nor holding a summary.json (one that the members never
  // reached, after a stop or a failure, may be complete from an earlier sweep).
  std::size_t incomplete() const {
    std::size_t n = 0;
    for (std::size_t k = 0; k < runs_.size(); ++k)
      n += !complete(k);
    return n;
  }

  // "sweep: all N runs complete", or the runs that are not, by variant ("b seeds 1-3, 5").
  void summary() const {
    std::vector<std::string> incomplete;
    std::size_t missing = 0;
    for (std::size_t k = 0; k < runs_.size();) {
      std::size_t end = k;
      std::vector<int> seeds;
      for (; end < runs_.size() && runs_[end].variant == runs_[k].variant; ++end)
        if (!complete(end)) seeds.push_back(runs_[end].seed);
      if (!seeds.empty())
        incomplete.push_back(runs_[k].variant + (seeds.size() == 1 ? " seed " : " seeds ") +
                             seed_ranges(seeds));
      missing += seeds.size();
      k = end;
    }
    if (incomplete.empty())
      fmt::print("sweep: all {} runs complete ({} trained now), {}\n", runs_.size(), trained_runs_,
                 duration_text(seconds()));
    else
      fmt::print("sweep: {} of {} runs incomplete: {}\n", missing, runs_.size(),
                 fmt::join(incomplete, ", "));
    std::fflush(stdout);
  }

 private:
  double seconds() const {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  }
  bool complete(std::size_t k) const {
    return finished_[k] || fs::exists(runs_[k].dir / RunDirectory::kSummaryFile);
  }
  const std::vector<SweepRun>& runs_;
  int members_;
  std::vector<char> finished_;     // (runs) reported trained or already complete
  std::size_t finished_runs_ = 0;  // of them
  std::size_t trained_runs_ = 0;   // of them, trained by this sweep
  std::chrono::steady_clock::time_point start_ = std::chrono::steady_clock::now();
};

TrainArgs train_args(const SweepRun& r, CoreLoan* loan) {
  TrainArgs args;
  args.core_loan = loan;
  if (fs::exists(r.dir / RunDirectory::kConfigFile)) {
    args.resume = r.dir;
  } else {
    args.config_file = r.config;
    args.sets = r.sets;
    args.out = r.dir;
  }
  return args;
}

}  // namespace

int sweep(const SweepArgs& a) {
  const std::unique_ptr<SweepTeam> team = solo_team();
  return sweep(a, *team);
}

namespace {

// How long the relay waits for reports between checks of its members (rank 0, once its own
// workers are done), how long a stopped rank 0 waits for the others' last word, and how long
// a stopped member waits for rank 0's verdict.
constexpr auto kRelayPoll = std::chrono::milliseconds(50);
constexpr auto kStoppedLeaderWait = std::chrono::seconds(1);
constexpr double kStoppedMemberWaitS = 5.0;

// One member's part of a sweep: the runs planned and agreed on (prepare), worker threads that
// claim and train them (start_workers, train_claimed), the calling thread relaying their
// reports (relay: rank 0 to its log, the others to rank 0), and the exit status all members
// agree on (finish).
class SweepMember {
 public:
  SweepMember(const SweepArgs& args, SweepTeam& team)
      : a_(args), team_(team), leader_(team.rank() == 0) {}

  int run() {
    prepare();
    start_workers();
    try {
      relay();
    } catch (...) {
      // A fault of the relay itself (a report it cannot read): the runs checkpoint and stop,
      // and this member leaves the team without waiting for anyone.
      request_stop(SIGTERM);
      join_workers();
      team_.abandon();
      throw;
    }
    join_workers();
    return finish();
  }

 private:
  // Everything that can fail before training ends in one agreement of all members, so that
  // all go on or all stop, and none waits in a collective for one that threw. Rank 0 owns
  // the sweep folder (its .lock: no second sweep, and no serial `mas sweep`, runs in it
  // meanwhile) and checks every run already there.
  void prepare() {
    std::exception_ptr refused;
    try {
      runs_ = plan_sweep(a_);
      if (leader_) {
        fs::create_directories(a_.out / ".claims");
        lock_ = std::make_unique<io::DirLock>(a_.out, io::command_line());
        check_existing_runs(runs_);
      }
      // Only those are reported as "already complete": a run another member finishes now is
      // complete too when this one claims it next, and that member reports it as trained.
      for (const SweepRun& r : runs_)
        complete_before_.push_back(fs::exists(r.dir / RunDirectory::kSummaryFile));
    } catch (...) {
      refused = std::current_exception();
    }
    if (!team_.agree(!refused)) {
      if (refused) std::rethrow_exception(refused);
      throw std::runtime_error("sweep: another member of the MPI job refused " + a_.out.string() +
                               " (its message says why)");
    }
    log_ = std::make_unique<SweepLog>(runs_, team_.size());
    member_status_.assign(static_cast<std::size_t>(team_.size()), -1);
  }

  // a_.jobs threads claim runs in plan order, each training in a TBB arena of its share of
  // the cores. Once one thread is left, its run's updates may take every core (its CoreLoan
  // opens; mas/core_loan.hpp): the last run of a sweep of two jobs on two cores would
  // otherwise leave one idle. Results do not depend on either.
  void start_workers() {
    workers_left_ = a_.jobs;
    const std::size_t cores =
        a_.threads > 0 ? a_.threads
                       : static_cast<std::size_t>(std::max(1, tbb::info::default_concurrency()));
    const int per_job =
        static_cast<int>(std::max<std::size_t>(1, cores / static_cast<std::size_t>(a_.jobs)));
    // One loan serves every worker: it opens when one is left, and only that one enters it.
    if (static_cast<std::size_t>(per_job) < cores)
      loan_ = std::make_unique<CoreLoan>(static_cast<int>(cores));
    for (int j = 0; j < a_.jobs; ++j)
      workers_.emplace_back([this, per_job] {
        tbb::task_arena arena(per_job);
        for (std::size_t k = next_++; k < runs_.size() && stop_requested() == 0; k = next_++)
          train_claimed(k, arena, loan_.get());
        {
          std::lock_guard guard(mutex_);
          if (--workers_left_ == 1 && loan_) loan_->open();
        }
        wake_.notify_one();
      });
  }

  void join_workers() {
    for (std::thread& t : workers_)
      t.join();
    workers_.clear();
  }

  // Trains run k unless another thread or member holds its claim; reports what happened.
  void train_claimed(std::size_t k, tbb::task_arena& arena, CoreLoan* loan) {
    const SweepRun& r = runs_[k];
    const auto index = static_cast<uint32_t>(k);
    std::unique_ptr<io::FileLock> claim;
    try {
      try {
        claim = std::make_unique<io::FileLock>(claim_file(a_.out, r), io::command_line(),
                                               r.dir.string());
      } catch (const io::LockBusy&) {
        return;  // another member (or thread) trains it
      }
      // A run whose summary is missing while this member holds its claim is one no member
      // finished in this sweep: if train_run finds it complete (its final checkpoint in place,
      // the summary lost to a kill), it rebuilds the summary and this member reports it.
      const bool summary_missing = !fs::exists(r.dir / RunDirectory::kSummaryFile);
      if (summary_missing) post({RunReport::Kind::kStarted, index});
      const TrainEnd end =
          arena.execute([&] { return train_run(train_args(r, loan), Verbosity::kQuiet); });
      if (end == TrainEnd::kTrained)
        post({RunReport::Kind::kTrained, index});
      else if (end == TrainEnd::kStopped)
        post({RunReport::Kind::kStopped, index});
      else if (complete_before_[k] || summary_missing)
        post({RunReport::Kind::kAlreadyComplete, index});
    } catch (const std::exception& e) {
      post({RunReport::Kind::kFailed, index, 0, 0, e.what()});
      std::lock_guard guard(mutex_);
      if (!failure_) failure_ = std::current_exception();
      next_ = runs_.size();  // claim no more runs; the other threads finish theirs
    }
  }

  void post(RunReport report) {
    report.member = team_.rank();
    {
      std::lock_guard guard(mutex_);
      outbox_.push_back(std::move(report));
    }
    wake_.notify_one();
  }

  // Until this member's workers are done (rank 0: and every member has said so, or a stop
  // has waited a second for them), passes reports on and hears the other members'.
  void relay() {
    std::optional<std::chrono::steady_clock::time_point> stopped_at;
    for (bool local_done = false;;) {
      std::vector<RunReport> mine;
      {
        std::unique_lock guard(mutex_);
        // Once its workers are done, rank 0 only listens to the others: every 50 ms.
        wake_.wait_for(guard, kRelayPoll,
                       [&] { return !outbox_.empty() || (workers_left_ == 0 && !local_done); });
        mine.swap(outbox_);
        local_done = workers_left_ == 0;
      }
      for (const RunReport& r : mine)
        if (leader_)
          log_->record(r);
        else
          team_.send(r);
      if (leader_)
        for (const RunReport& r : team_.receive()) {
          if (r.kind == RunReport::Kind::kMemberDone)
            member_status_.at(static_cast<std::size_t>(r.member)) = r.status;
          else
            log_->record(r);
        }
      if (!local_done) continue;
      own_ = failure_ ? 1 : stop_requested() != 0 ? signal_exit_status(stop_requested()) : 0;
      if (!leader_) {
        team_.send({RunReport::Kind::kMemberDone, 0, team_.rank(), own_});
        return;
      }
      if (std::all_of(member_status_.begin() + 1, member_status_.end(),
                      [](int m) { return m >= 0; }))
        return;
      // Stopped by a signal (mpirun's SIGTERM, which its SIGKILL follows soon), rank 0 waits
      // a second for the others, not for one that died.
      const auto now = std::chrono::steady_clock::now();
      if (signal_of_exit_status(own_) != 0 && !stopped_at) stopped_at = now;
      if (stopped_at && now - *stopped_at > kStoppedLeaderWait) return;
    }
  }

  // The sweep's exit status: the worst of every member's (rank 0 tells them all).
  int finish() {
    int status = own_;
    if (leader_) {
      bool everyone = true;
      for (int m = 1; m < team_.size(); ++m) {
        const int s = member_status_[static_cast<std::size_t>(m)];
        everyone &= s >= 0;
        status = std::max(status, s);
      }
      log_->summary();
      // Every member gets the verdict, also one that has not answered yet (it may still be
      // training: it reads the verdict when done instead of waiting for a rank 0 that left).
      for (int m = 1; m < team_.size(); ++m)
        team_.send_verdict(m, status);
      if (!everyone) team_.abandon();
    } else {
      // A stopped member hears rank 0 out for a few seconds at most: rank 0 may be gone.
      const std::optional<int> verdict = team_.await_verdict(
          signal_of_exit_status(own_) != 0 ? std::optional<double>(kStoppedMemberWaitS)
                                           : std::nullopt);
      if (verdict)
        status = *verdict;
      else
        team_.abandon();
    }
    if (failure_) std::rethrow_exception(failure_);
    // Every member finished without a fault, yet a run was left: its claim was held by
    // something outside this sweep.
    if (leader_ && status == 0 && log_->incomplete() > 0) status = 1;
    if (signal_of_exit_status(status) != 0 && leader_)
      fmt::print(stderr, "sweep stopped by {}; rerun the same command to continue\n",
                 signal_name(signal_of_exit_status(status)));
    return status;
  }

  const SweepArgs& a_;
  SweepTeam& team_;
  const bool leader_;
  std::vector<SweepRun> runs_;
  std::vector<char> complete_before_;  // (runs) complete before anyone of this sweep trained
  std::unique_ptr<io::DirLock> lock_;
  std::unique_ptr<SweepLog> log_;     // rank 0's
  std::vector<int> member_status_;    // rank 0: each member's exit status, -1 until it is done
  int own_ = 0;                       // this member's exit status
  std::atomic<std::size_t> next_{0};  // the next run a worker claims
  std::mutex mutex_;                  // guards outbox_, workers_left_, failure_
  std::condition_variable wake_;
  std::vector<RunReport> outbox_;
  int workers_left_ = 0;
  std::exception_ptr failure_;
  std::unique_ptr<CoreLoan> loan_;  // where a job has not every core
  std::vector<std::thread> workers_;
};

}  // namespace

int sweep(const SweepArgs& a, SweepTeam& team) {
  return SweepMember(a, team).run();
}

}  // namespace mas
