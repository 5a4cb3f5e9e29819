#include "io/files.hpp"

#include "tests/support/files.hpp"

#include <doctest/doctest.h>
#include <fcntl.h>
#include <sys/resource.h>
#include <sys/stat.h>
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

TEST_CASE("an atomic file's small and large writes land in their order") {
  // Writes of 1 MiB and more go to the file directly, the rest through the file's buffer.
  test::TempDir dir("mas_io_mixed");
  const fs::path file = dir.path / "checkpoint.bin";
  std::string expected;
  {
    io::AtomicFile f(file);
    for (const std::size_t bytes :
         {std::size_t{3}, std::size_t{1} << 20, std::size_t{0}, std::size_t{5},
          (std::size_t{1} << 20) - 1, (std::size_t{1} << 21) + 7, std::size_t{1}}) {
      std::string piece(bytes, '\0');
      for (std::size_t i = 0; i < bytes; ++i)
        piece[i] = static_cast<char>('a' + (expected.size() + i) % 26);
      f.write(piece);
      expected += piece;
    }
    f.commit();
  }
  CHECK(test::read_text(file) == expected);
  CHECK(names_in(dir.path) == std::vector<std::string>{"checkpoint.bin"});
  // A large write that fails part-way throws, naming the reason, and keeps the old file.
  {
    FileSizeLimit limit(1 << 16);
    io::AtomicFile f(file);
    f.write("header");
    CHECK_THROWS_WITH_AS(f.write(std::string(std::size_t{1} << 20, 'z')),
                         doctest::Contains("File too large"), std::runtime_error);
  }
  CHECK(test::read_text(file) == expected);
  CHECK(names_in(dir.path) == std::vector<std::string>{"checkpoint.bin"});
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

TEST_CASE("reads are bounded by their cap whatever the file is, and FIFOs and devices are read") {
  test::TempDir dir("mas_io_bounded");
  io::write_file_atomic(dir.path / "ten", "0123456789");
  CHECK(io::read_file(dir.path / "ten", 10) == "0123456789");
  CHECK_THROWS_WITH_AS(io::read_file(dir.path / "ten", 9),
                       doctest::Contains("longer than the 9 bytes"), std::runtime_error);
  // /dev/zero never ends: the cap is on the bytes read, not on a size the file reports.
  CHECK_THROWS_WITH_AS(io::read_file("/dev/zero", 1 << 20),
                       doctest::Contains("/dev/zero: longer than the 1048576 bytes"),
                       std::runtime_error);
  CHECK(io::read_file("/dev/null", 16).empty());
  const fs::path fifo = dir.path / "fifo";
  REQUIRE(::mkfifo(fifo.c_str(), 0600) == 0);
  const pid_t writer = ::fork();
  REQUIRE(writer >= 0);
  if (writer == 0) {
    const int fd = ::open(fifo.c_str(), O_WRONLY);
    const ssize_t n = ::write(fd, "piped", 5);
    ::_exit(fd >= 0 && n == 5 ? 0 : 1);
  }
  CHECK(io::read_file(fifo, 64) == "piped");
  int status = 0;
  ::waitpid(writer, &status, 0);
  CHECK(WIFEXITED(status));
}

TEST_CASE("an output path that is a link, a device or a link to nothing is written as documented") {
  test::TempDir dir("mas_io_targets");
  // A link: its target is replaced atomically, the link stays a link.
  io::write_file_atomic(dir.path / "target.csv", "old\n");
  fs::create_symlink("target.csv", dir.path / "link.csv");
  io::write_file_atomic(dir.path / "link.csv", "new\n");
  CHECK(fs::is_symlink(dir.path / "link.csv"));
  CHECK(test::read_text(dir.path / "target.csv") == "new\n");
  CHECK(names_in(dir.path) == std::vector<std::string>{"link.csv", "target.csv"});
  // Devices are written through, never replaced: /dev/null takes anything, /dev/full fails
  // with its ENOSPC, and both stay character devices.
  io::write_file_atomic("/dev/null", "discarded\n");
  CHECK_THROWS_WITH_AS(io::write_file_atomic("/dev/full", "row\n"),
                       doctest::Contains("No space left on device"), std::runtime_error);
  CHECK(fs::is_character_file("/dev/null"));
  CHECK(fs::is_character_file("/dev/full"));
  // A link to nothing is refused, naming what it points at; nothing is created.
  fs::create_symlink("missing/file.csv", dir.path / "dangling.csv");
  CHECK_THROWS_WITH_AS(io::write_file_atomic(dir.path / "dangling.csv", "x"),
                       doctest::Contains("a symbolic link to nothing (missing/file.csv)"),
                       std::runtime_error);
  CHECK_FALSE(fs::exists(dir.path / "missing"));
  // A link whose target cannot be reached is no link to nothing: the reason is named.
  fs::create_symlink("loop_b.csv", dir.path / "loop_a.csv");
  fs::create_symlink("loop_a.csv", dir.path / "loop_b.csv");
  CHECK_THROWS_WITH_AS(io::write_file_atomic(dir.path / "loop_a.csv", "x"),
                       doctest::Contains("Too many levels of symbolic links"), std::runtime_error);
  CHECK(fs::is_symlink(dir.path / "loop_a.csv"));
}

TEST_CASE("a lock file that is a symbolic link or not a regular file is refused, untouched") {
  test::TempDir dir("mas_io_lock_link");
  io::write_file_atomic(dir.path / "precious", "keep me\n");
  fs::create_symlink(dir.path / "precious", dir.path / ".lock");
  CHECK_THROWS_WITH_AS(io::DirLock(dir.path, "test"), doctest::Contains("is a symbolic link"),
                       std::runtime_error);
  CHECK(test::read_text(dir.path / "precious") == "keep me\n");
  fs::remove(dir.path / ".lock");
  REQUIRE(::mkfifo((dir.path / ".lock").c_str(), 0600) == 0);
  CHECK_THROWS_WITH_AS(io::DirLock(dir.path, "test"), doctest::Contains("not a regular file"),
                       std::runtime_error);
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
