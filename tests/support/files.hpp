#pragma once
// Files for tests: a scratch folder, a file's text, and metrics.csv without its timing columns.

#include <fcntl.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string>

namespace mas::test {

// A scratch folder under the system's temp directory, unique to the test process (ctest runs
// each suite on 1 and 2 threads at once), empty at the start and removed at the end.
struct TempDir {
  std::filesystem::path path;
  explicit TempDir(const std::string& name)
      : path(std::filesystem::temp_directory_path() / (name + "_" + std::to_string(::getpid()))) {
    std::filesystem::remove_all(path);
    std::filesystem::create_directories(path);
  }
  ~TempDir() {
    std::error_code ignored;
    std::filesystem::remove_all(path, ignored);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
};

inline std::string read_text(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// What f prints on the process's standard output (file descriptor 1), which goes to a file
// meanwhile and comes back afterwards. doctest reports to the same descriptor: check f's
// results after stdout_of returns, not inside f.
template <class F>
std::string stdout_of(const std::filesystem::path& file, F&& f) {
  std::fflush(stdout);
  const int saved = ::fcntl(STDOUT_FILENO, F_DUPFD_CLOEXEC, 0);
  const int into = ::open(file.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0600);
  if (saved < 0 || into < 0 || ::dup2(into, STDOUT_FILENO) < 0)
    throw std::runtime_error("stdout_of: cannot redirect standard output to " + file.string());
  ::close(into);
  struct Restore {
    int saved;
    ~Restore() {
      std::fflush(stdout);
      ::dup2(saved, STDOUT_FILENO);
      ::close(saved);
    }
  };
  {
    const Restore restore{saved};
    f();
  }
  return read_text(file);
}

// metrics.csv without the timing columns (wall_s, env_steps_per_s, updates_per_s and the
// stage seconds act_s, env_s, replay_s, update_s), the only ones allowed to differ between
// two runs of one config.
inline std::string without_timing(const std::string& csv) {
  std::stringstream in(csv), out;
  std::string line;
  while (std::getline(in, line)) {
    std::stringstream fields(line);
    std::string f;
    int col = 0;
    while (std::getline(fields, f, ',')) {
      if (col != 1 && (col < 14 || col > 19)) out << f << ',';
      ++col;
    }
    out << '\n';
  }
  return out.str();
}

}  // namespace mas::test
