#include "app/sweep_team.hpp"

#include <fmt/core.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <stdexcept>

namespace mas {

namespace {

class SoloTeam final : public SweepTeam {
 public:
  int rank() const override { return 0; }
  int size() const override { return 1; }
  bool agree(bool ok) override { return ok; }
  void send(const RunReport&) override {
    throw std::logic_error("a team of one has no rank 0 to send to");
  }
  std::vector<RunReport> receive() override { return {}; }
  std::optional<int> await_verdict(std::optional<double>) override {
    throw std::logic_error("a team of one has no rank 0 to hear");
  }
  void send_verdict(int, int) override {
    throw std::logic_error("a team of one has no member to tell");
  }
  void abandon() override {}
};

}  // namespace

// "<kind> <run> <member> <status>\n<message>"
std::string encode_report(const RunReport& r) {
  return fmt::format("{} {} {} {}\n{}", static_cast<int>(r.kind), r.run, r.member, r.status,
                     r.message);
}

RunReport decode_report(std::string_view bytes) {
  const std::size_t eol = bytes.find('\n');
  const std::string head(bytes.substr(0, eol));
  int kind = -1, member = -1, status = 0;
  unsigned long run = 0;
  char extra = 0;
  if (eol == std::string_view::npos ||
      std::sscanf(head.c_str(), "%d %lu %d %d%c", &kind, &run, &member, &status, &extra) != 4 ||
      kind < 0 || kind > static_cast<int>(RunReport::Kind::kMemberDone) || member < 0 ||
      run > UINT32_MAX)
    throw std::invalid_argument("not a sweep report: \"" + head + "\"");
  return {static_cast<RunReport::Kind>(kind), static_cast<uint32_t>(run), member, status,
          std::string(bytes.substr(eol + 1))};
}

std::unique_ptr<SweepTeam> solo_team() {
  return std::make_unique<SoloTeam>();
}

bool launched_by_mpi() {
  for (const char* name : {"OMPI_COMM_WORLD_SIZE", "PMIX_RANK", "PMI_SIZE"})
    if (const char* v = std::getenv(name); v != nullptr && *v != '\0') return true;
  return false;
}

}  // namespace mas
