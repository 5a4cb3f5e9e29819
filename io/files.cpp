#include "io/files.hpp"

#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <stdexcept>

namespace mas::io {

namespace fs = std::filesystem;

namespace {

[[noreturn]] void fail(const fs::path& path, const std::string& what, int err) {
  throw std::runtime_error("cannot " + what + " " + path.string() + ": " + std::strerror(err));
}

void write_all(int fd, std::string_view bytes, const fs::path& path) {
  while (!bytes.empty()) {
    const ssize_t n = ::write(fd, bytes.data(), bytes.size());
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) fail(path, "write", errno);
    if (n == 0) fail(path, "write", EIO);
    bytes.remove_prefix(static_cast<std::size_t>(n));
  }
}

void sync_and_close(int fd, const fs::path& path) {
  if (::fsync(fd) != 0) {
    const int err = errno;
    ::close(fd);
    fail(path, "fsync", err);
  }
  if (::close(fd) != 0) fail(path, "close", errno);
}

void sync_folder(const fs::path& path) {
  const fs::path dir = path.has_parent_path() ? path.parent_path() : fs::path(".");
  const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) fail(dir, "open the folder", errno);
  const int rc = ::fsync(fd);
  const int err = errno;
  ::close(fd);
  if (rc != 0) fail(dir, "fsync the folder", err);
}

bool is_temp_name(const std::string& name) {
  const std::size_t at = name.rfind(".tmp.");
  if (at == std::string::npos || at == 0 || at + 5 == name.size()) return false;
  for (std::size_t i = at + 5; i < name.size(); ++i)
    if (name[i] < '0' || name[i] > '9') return false;
  return true;
}

}  // namespace

AtomicFile::AtomicFile(fs::path path) : path_(std::move(path)) {
  struct stat link {
  }, target{};
  const bool exists = ::lstat(path_.c_str(), &link) == 0;
  if (!exists && errno != ENOENT) fail(path_, "write", errno);
  if (exists && ::stat(path_.c_str(), &target) != 0) {
    // Only a link whose target does not exist is a link to nothing; a target that cannot be
    // reached (EACCES, ELOOP, ...) is reported as what it is.
    if (errno != ENOENT) fail(path_, "write", errno);
    throw std::runtime_error("cannot write " + path_.string() +
                             ": it is a symbolic link to nothing (" +
                             fs::read_symlink(path_).string() + ")");
  }
  if (exists && S_ISDIR(target.st_mode)) fail(path_, "write", EISDIR);
  if (exists && !S_ISREG(target.st_mode)) {
    // A device, FIFO or socket: written through, never replaced.
    fd_ = ::open(path_.c_str(), O_WRONLY | O_CLOEXEC);
    if (fd_ < 0) fail(path_, "write", errno);
    return;
  }
  if (exists && S_ISLNK(link.st_mode)) path_ = fs::canonical(path_);
  tmp_ = path_.string() + ".tmp." + std::to_string(::getpid());
  fd_ = ::open(tmp_.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd_ < 0) fail(tmp_, "create", errno);
}

AtomicFile::~AtomicFile() {
  if (fd_ < 0) return;
  ::close(fd_);
  if (!tmp_.empty()) ::unlink(tmp_.c_str());
}

void AtomicFile::write(std::string_view bytes) {
  if (fd_ < 0) throw std::logic_error("AtomicFile::write after commit: " + path_.string());
  constexpr std::size_t kBuffered = std::size_t{1} << 20;
  if (bytes.size() >= kBuffered) {
    // A large array goes to the file as it is, not through a copy in the buffer.
    flush();
    write_through(bytes);
    return;
  }
  buffer_.append(bytes);
  if (buffer_.size() >= kBuffered) flush();
}

void AtomicFile::flush() {
  write_through(buffer_);
  buffer_.clear();
}

void AtomicFile::write_through(std::string_view bytes) {
  try {
    write_all(fd_, bytes, tmp_.empty() ? path_ : tmp_);
  } catch (...) {
    ::close(fd_);
    fd_ = -1;
    if (!tmp_.empty()) ::unlink(tmp_.c_str());
    throw;
  }
}

void AtomicFile::commit() {
  if (fd_ < 0) throw std::logic_error("AtomicFile::commit twice: " + path_.string());
  flush();
  const int fd = fd_;
  fd_ = -1;
  if (tmp_.empty()) {  // written through: nothing to sync or rename (devices refuse fsync)
    if (::close(fd) != 0) fail(path_, "close", errno);
    return;
  }
  try {
    sync_and_close(fd, tmp_);
    if (::rename(tmp_.c_str(), path_.c_str()) != 0)
      fail(path_, "rename " + tmp_.string() + " over", errno);
  } catch (...) {
    ::unlink(tmp_.c_str());
    throw;
  }
  sync_folder(path_);
}

void write_file_atomic(const fs::path& path, std::string_view bytes) {
  AtomicFile file(path);
  file.write(bytes);
  file.commit();
}

void append_file(const fs::path& path, std::string_view bytes) {
  const int fd = ::open(path.c_str(), O_WRONLY | O_APPEND | O_CLOEXEC);
  if (fd < 0) fail(path, "append to", errno);
  try {
    write_all(fd, bytes, path);
  } catch (...) {
    ::close(fd);
    throw;
  }
  sync_and_close(fd, path);
}

std::string read_file(const fs::path& path, std::size_t max_bytes) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) fail(path, "read", errno);
  struct stat st {};
  const int err = ::fstat(fd, &st) != 0 ? errno : S_ISDIR(st.st_mode) ? EISDIR : 0;
  if (err != 0) {
    ::close(fd);
    fail(path, "read", err);
  }
  std::string bytes;
  char chunk[1 << 16];
  for (;;) {
    const ssize_t n = ::read(fd, chunk, sizeof(chunk));
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) {
      const int read_err = errno;
      ::close(fd);
      fail(path, "read", read_err);
    }
    if (n == 0) break;
    if (static_cast<std::size_t>(n) > max_bytes - bytes.size()) {
      ::close(fd);
      throw std::runtime_error("cannot read " + path.string() + ": longer than the " +
                               std::to_string(max_bytes) + " bytes such a file may have");
    }
    bytes.append(chunk, static_cast<std::size_t>(n));
  }
  ::close(fd);
  return bytes;
}

std::size_t remove_stale_temps(const fs::path& dir) {
  std::size_t removed = 0;
  std::error_code ec;
  for (const fs::directory_entry& e : fs::directory_iterator(dir, ec)) {
    if (!e.is_regular_file() || !is_temp_name(e.path().filename().string())) continue;
    if (fs::remove(e.path(), ec)) ++removed;
  }
  return removed;
}

FileLock::FileLock(const fs::path& file, std::string_view what, const std::string& what_is_locked) {
  fd_ = ::open(file.c_str(), O_RDWR | O_CREAT | O_NOFOLLOW | O_CLOEXEC, 0644);
  if (fd_ < 0 && errno == ELOOP)
    throw std::runtime_error("cannot use " + file.string() +
                             " as a lock file: it is a symbolic link (a lock never follows one)");
  if (fd_ < 0) fail(file, "open the lock file", errno);
  struct stat st {};
  if (::fstat(fd_, &st) != 0 || !S_ISREG(st.st_mode)) {
    ::close(fd_);
    fd_ = -1;
    throw std::runtime_error("cannot use " + file.string() +
                             " as a lock file: it is not a regular file");
  }
  if (::flock(fd_, LOCK_EX | LOCK_NB) != 0) {
    const int err = errno;
    std::string holder(256, '\0');
    const ssize_t n = ::pread(fd_, holder.data(), holder.size(), 0);
    holder.resize(n > 0 ? static_cast<std::size_t>(n) : 0);
    while (!holder.empty() && (holder.back() == '\n' || holder.back() == '\0'))
      holder.pop_back();
    ::close(fd_);
    fd_ = -1;
    if (err != EWOULDBLOCK) fail(file, "lock", err);
    throw LockBusy(what_is_locked + " is in use by " +
                   (holder.empty() ? std::string("another process") : holder) +
                   "; wait for it to finish or stop it first");
  }
  const std::string me = "pid " + std::to_string(::getpid()) + " (" + std::string(what) + ")\n";
  if (::ftruncate(fd_, 0) != 0 ||
      ::pwrite(fd_, me.data(), me.size(), 0) != static_cast<ssize_t>(me.size())) {
    const int err = errno;
    ::close(fd_);
    fd_ = -1;
    fail(file, "write", err);
  }
}

FileLock::~FileLock() {
  if (fd_ >= 0) ::close(fd_);
}

DirLock::DirLock(const fs::path& dir, std::string_view what)
    : dir_(dir), lock_(dir / kFileName, what, dir.string()) {}

std::string command_line() {
  std::string words;
  try {
    words = read_file("/proc/self/cmdline");
  } catch (const std::runtime_error&) {
    return "?";
  }
  while (!words.empty() && words.back() == '\0')
    words.pop_back();
  for (char& ch : words)
    if (ch == '\0' || ch == '\n') ch = ' ';
  return words.size() > 200 ? words.substr(0, 197) + "..." : words;
}

}  // namespace mas::io
