// join_sweep_team() of a build with MPI: the ranks of MPI_COMM_WORLD as one team.
#include "app/sweep_team.hpp"

#include <mpi.h>

#include <chrono>
#include <stdexcept>
#include <string>
#include <thread>

namespace mas {

namespace {

constexpr int kReportTag = 17, kVerdictTag = 18;

class MpiTeam final : public SweepTeam {
 public:
  MpiTeam() {
    int provided = 0;
    if (MPI_Init_thread(nullptr, nullptr, MPI_THREAD_FUNNELED, &provided) != MPI_SUCCESS)
      throw std::runtime_error("sweep: MPI_Init_thread failed");
    // The runs train on other threads, which never call MPI: FUNNELED is all it takes.
    if (provided < MPI_THREAD_FUNNELED) {
      MPI_Finalize();
      throw std::runtime_error(
          "sweep: this MPI library gives no thread support (MPI_THREAD_FUNNELED)");
    }
    MPI_Comm_rank(MPI_COMM_WORLD, &rank_);
    MPI_Comm_size(MPI_COMM_WORLD, &size_);
  }
  ~MpiTeam() override {
    if (!abandoned_) MPI_Finalize();
  }
  MpiTeam(const MpiTeam&) = delete;
  MpiTeam& operator=(const MpiTeam&) = delete;

  int rank() const override { return rank_; }
  int size() const override { return size_; }

  bool agree(bool ok) override {
    int mine = ok ? 1 : 0, all = 0;
    MPI_Allreduce(&mine, &all, 1, MPI_INT, MPI_MIN, MPI_COMM_WORLD);
    return all != 0;
  }

  void send(const RunReport& report) override {
    std::string bytes = encode_report(report);
    MPI_Send(bytes.data(), static_cast<int>(bytes.size()), MPI_CHAR, 0, kReportTag, MPI_COMM_WORLD);
  }

  std::vector<RunReport> receive() override {
    std::vector<RunReport> reports;
    for (;;) {
      int arrived = 0;
      MPI_Status status;
      MPI_Iprobe(MPI_ANY_SOURCE, kReportTag, MPI_COMM_WORLD, &arrived, &status);
      if (!arrived) return reports;
      int count = 0;
      MPI_Get_count(&status, MPI_CHAR, &count);
      std::string bytes(static_cast<std::size_t>(count), '\0');
      MPI_Recv(bytes.data(), count, MPI_CHAR, status.MPI_SOURCE, kReportTag, MPI_COMM_WORLD,
               MPI_STATUS_IGNORE);
      reports.push_back(decode_report(bytes));
    }
  }

  std::optional<int> await_verdict(std::optional<double> timeout_s) override {
    int status = 0;
    if (!timeout_s) {
      MPI_Recv(&status, 1, MPI_INT, 0, kVerdictTag, MPI_COMM_WORLD, MPI_STATUS_IGNORE);
      return status;
    }
    MPI_Request request;
    MPI_Irecv(&status, 1, MPI_INT, 0, kVerdictTag, MPI_COMM_WORLD, &request);
    const auto deadline =
        std::chrono::steady_clock::now() + std::chrono::duration<double>(*timeout_s);
    for (;;) {
      int arrived = 0;
      MPI_Test(&request, &arrived, MPI_STATUS_IGNORE);
      if (arrived) return status;
      if (std::chrono::steady_clock::now() > deadline) {
        // A receive that matched meanwhile completes instead of cancelling; then it counts.
        MPI_Status cancelled;
        MPI_Cancel(&request);
        MPI_Wait(&request, &cancelled);
        int was_cancelled = 0;
        MPI_Test_cancelled(&cancelled, &was_cancelled);
        if (!was_cancelled) return status;
        return std::nullopt;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
  }

  void send_verdict(int member, int status) override {
    MPI_Send(&status, 1, MPI_INT, member, kVerdictTag, MPI_COMM_WORLD);
  }

  void abandon() override { abandoned_ = true; }

 private:
  int rank_ = 0, size_ = 1;
  bool abandoned_ = false;
};

}  // namespace

std::unique_ptr<SweepTeam> join_sweep_team() {
  if (!launched_by_mpi()) return solo_team();
  return std::make_unique<MpiTeam>();
}

}  // namespace mas
