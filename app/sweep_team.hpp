#pragma once
// The processes that train one sweep together. Under mpirun (or srun) every rank of
// MPI_COMM_WORLD is a member; otherwise the process is a team of one, and `mas sweep` is
// what it always was. Members do not ask anyone for work: each claims runs through lock files
// in the sweep folder (app/sweep.cpp). The team only carries rank 0's go-ahead, the members'
// reports to rank 0 (which prints the progress) and their exit statuses.
//
// The end: every member but rank 0 sends kMemberDone with its exit status; rank 0, once it
// has them all, sends each the verdict (the largest status). A member stopped by a signal
// waits for nothing and abandons the team (no MPI_Finalize: the others may be gone), and so
// does rank 0 when it was stopped and a member does not answer within a second (it sends
// every member the verdict first). A member that dies is the launcher's to handle: mpirun
// (and srun --kill-on-bad-exit) then ends the job, so nothing waits on it for long.
//
// Only the thread that made the team calls it (MPI_THREAD_FUNNELED).

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace mas {

struct RunReport {
  enum class Kind : uint8_t {
    kStarted,
    kTrained,
    kAlreadyComplete,
    kStopped,
    kFailed,
    kMemberDone
  };
  Kind kind = Kind::kStarted;
  uint32_t run = 0;          // index in the sweep's plan (kMemberDone: unused)
  int member = 0;            // the rank that sends it
  int status = 0;            // kMemberDone: the member's exit status (>= 128: stopped by a signal)
  std::string message = {};  // kFailed: what went wrong
};
// One report as bytes and back, for the wire. decode_report throws std::invalid_argument on
// bytes that encode_report did not write.
std::string encode_report(const RunReport& report);
RunReport decode_report(std::string_view bytes);

class SweepTeam {
 public:
  virtual ~SweepTeam() = default;
  virtual int rank() const = 0;
  virtual int size() const = 0;
  // Every member, collective (none returns before all have called it): whether every
  // member's ok holds (rank 0's: its checks of the sweep folder passed).
  virtual bool agree(bool ok) = 0;
  // Members other than rank 0: sends a report to rank 0.
  virtual void send(const RunReport& report) = 0;
  // Rank 0: the reports that have arrived since the last call, without waiting.
  virtual std::vector<RunReport> receive() = 0;
  // Members other than rank 0, after their kMemberDone: rank 0's verdict, waiting at most
  // timeout_s seconds (none: for as long as it takes).
  virtual std::optional<int> await_verdict(std::optional<double> timeout_s) = 0;
  // Rank 0: sends a member its verdict.
  virtual void send_verdict(int member, int status) = 0;
  // Leave without finalising (see above).
  virtual void abandon() = 0;
};

// A team of one.
std::unique_ptr<SweepTeam> solo_team();

// Whether an MPI launcher (mpirun, or srun with PMI / PMIx) started this process as one of
// several: OMPI_COMM_WORLD_SIZE, PMIX_RANK or PMI_SIZE in the environment.
bool launched_by_mpi();

// The team this process belongs to: the MPI one when launched_by_mpi() and the build has MPI
// (MAS_WITH_MPI: mas/sweep_team_mpi.cpp), else solo_team() (mas/sweep_team_solo.cpp, which
// refuses an MPI launch of a build without MPI rather than run N unrelated sweeps).
std::unique_ptr<SweepTeam> join_sweep_team();

}  // namespace mas
