#include "io/files.hpp"

#include "tests/support/files.hpp"

#include <doctest/doctest.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <csignal>
#include <filesystem>
#include <stdexcept>
#include <string>
#include <vector>

using namespace mas;
namespace fs = std::filesystem;

namespace {

std::vector<std::string> names_in(const fs::path& dir) {
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(dir))
    names.push_back(e.path().filename().string());
  std::sort(names.begin(), names.end());
  return names;
}

// Writes past `bytes` fail with EFBIG (SIGXFSZ ignored) while this object lives: a disk
// that fills up in the middle of a write.
class FileSizeLimit {
 public:
  explicit FileSizeLimit(rlim_t bytes) {
    ::getrlimit(RLIMIT_FSIZE, &saved_);
    old_handler_ = std::signal(SIGXFSZ, SIG_IGN);
    rlimit limit = saved_;
    limit.rlim_cur = bytes;
    REQUIRE(::setrlimit(RLIMIT_FSIZE, &limit) == 0);
  }
  ~FileSizeLimit() {
    ::setrlimit(RLIMIT_FSIZE, &saved_);
    std::signal(SIGXFSZ, old_handler_);
  }

 private:
  rlimit saved_{};
  void (*old_handler_)(int) = SIG_DFL;
};

}  // namespace

TEST_CASE("an atomic write replaces the file whole and leaves no temporary file") {
  test::TempDir dir("mas_io_atomic");
  const fs::path file = dir.path / "config.toml";
  io::write_file_atomic(file, "first version, longer than the second\n");
  io::write_file_atomic(file, "second\n");
  CHECK(test::read_text(file) == "second\n");
  io::write_file_atomic(file, "");
  CHECK(test::read_text(file).empty());
  CHECK(names_in(dir.path) == std::vector<std::string>{"config.toml"});
}

TEST_CASE(
    "a write that fails part-way throws naming the file and the reason, and keeps the old file") {
  test::TempDir dir("mas_io_full");
  const fs::path file = dir.path / "summary.json";
  io::write_file_atomic(file, "old\n");
  {
    FileSizeLimit limit(16);
    CHECK_THROWS_WITH_AS(io::write_file_atomic(file, std::string(4096, 'x')),
                         doctest::Contains("summary.json.tmp."), std::runtime_error);
    CHECK_THROWS_WITH_AS(io::write_file_atomic(file, std::string(4096, 'x')),
                         doctest::Contains("File too large"), std::runtime_error);
    io::AtomicFile streamed(file);
    for (int i = 0; i < 64; ++i)
      streamed.write(std::string(1024, 'y'));
    CHECK_THROWS_AS(streamed.commit(), std::runtime_error);
  }
  CHECK(test::read_text(file) == "old\n");
  CHECK(names_in(dir.path) == std::vector<std::string>{"summary.json"});
}

TEST_CASE("an atomic file that is never committed leaves the target untouched") {
  test::TempDir dir("mas_io_abandon");
  const fs::path file = dir.path / "metrics.csv";
  io::write_file_atomic(file, "kept\n");
  {
    io::AtomicFile f(file);
    f.write("never committed\n");
  }
  CHECK(test::read_text(file) == "kept\n");
  CHECK(names_in(dir.path) == std::vector<std::string>{"metrics.csv"});
}

TEST_CASE("a failed append names the file and the reason") {
  test::TempDir dir("mas_io_append");
  const fs::path file = dir.path / "metrics.csv";
  CHECK_THROWS_WITH_AS(io::append_file(file, "row\n"),
                       doctest::Contains("metrics.csv: No such file"), std::runtime_error);
  io::write_file_atomic(file, "header\n");
  io::append_file(file, "row 1\n");
  io::append_file(file, "row 2\n");
  CHECK(test::read_text(file) == "header\nrow 1\nrow 2\n");
  CHECK_THROWS_WITH_AS(io::append_file("/dev/full", "row\n"),
                       doctest::Contains("No space left on device"), std::runtime_error);
  {
    FileSizeLimit limit(test::read_text(file).size() + 2);
    CHECK_THROWS_WITH_AS(io::append_file(file, "row 3\n"), doctest::Contains("File too large"),
                         std::runtime_error);
  }
}

TEST_CASE("reading a folder or a missing file says so") {
  test::TempDir dir("mas_io_read");
  CHECK_THROWS_WITH_AS(io::read_file(dir.path), doctest::Contains("Is a directory"),
                       std::runtime_error);
  CHECK_THROWS_WITH_AS(io::read_file(dir.path / "none"), doctest::Contains("No such file"),
                       std::runtime_error);
  io::write_file_atomic(dir.path / "bytes", std::string("a\0b", 3));
  CHECK(io::read_file(dir.path / "bytes") == std::string("a\0b", 3));
}

TEST_CASE("stale temporary files are removed, nothing else") {
  test::TempDir dir("mas_io_stale");
  for (const char* name : {"checkpoint.bin.tmp.4242", "config.toml.tmp.7", "checkpoint.bin",
                           "notes.tmp", "a.tmp.12x", ".tmp.5", "run.tmp."})
    io::write_file_atomic(dir.path / name, "x");
  CHECK(io::remove_stale_temps(dir.path) == 2);
  CHECK(names_in(dir.path) ==
        std::vector<std::string>{".tmp.5", "a.tmp.12x", "checkpoint.bin", "notes.tmp", "run.tmp."});
}

TEST_CASE("a folder lock has one holder; the next is told who holds it") {
  test::TempDir dir("mas_io_lock");
  {
    io::DirLock first(dir.path, "mas train");
    const std::string holder = "pid " + std::to_string(::getpid()) + " (mas train)";
    CHECK_THROWS_WITH_AS(io::DirLock(dir.path, "mas sweep"), doctest::Contains(holder.c_str()),
                         std::runtime_error);
    const pid_t child = ::fork();
    if (child == 0) {  // another process: refused as well
      try {
        io::DirLock other(dir.path, "child");
        ::_exit(1);
      } catch (const std::runtime_error&) {
        ::_exit(0);
      }
    }
    int status = -1;
    REQUIRE(::waitpid(child, &status, 0) == child);
    CHECK(WIFEXITED(status));
    CHECK(WEXITSTATUS(status) == 0);
  }
  io::DirLock again(dir.path, "mas train --resume");  // released with its holder
  CHECK(test::read_text(dir.path / ".lock").find("--resume") != std::string::npos);
  CHECK_THROWS_WITH_AS(io::DirLock(dir.path / "missing", "x"), doctest::Contains("missing/.lock"),
                       std::runtime_error);
}
