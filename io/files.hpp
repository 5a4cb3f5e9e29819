#pragma once
// Files the project writes: every write is checked, and a file that must be whole is written
// atomically. A failure throws std::runtime_error naming the file and the reason (errno's
// text), and leaves the earlier version of the file as it was.
//
//   AtomicFile / write_file_atomic: the bytes go to "<path>.tmp.<pid>", which is flushed,
//     fsynced and closed (each checked), then renamed over <path>, and the folder is
//     fsynced. A crash at any moment leaves the old file or the new one, and at most a
//     temporary file that remove_stale_temps() deletes. What the path names decides how:
//       a regular file or a new name   replaced atomically, as above;
//       a symbolic link                its target (which must exist) is replaced atomically
//                                      in the target's folder; the link stays;
//       a device, FIFO or socket       (/dev/null, /dev/full, /dev/stdout, a pipe) written
//                                      through directly, never replaced, every write checked
//                                      (/dev/full's ENOSPC is an error);
//       a folder, or a link to nothing refused.
//   append_file: appends, fsyncs and closes, each checked. A crash may leave a torn last
//     line; the run directory cuts metrics.csv back to its checkpoint's length on resume.
//   FileLock: an advisory flock on one file held for the life of the object. A second
//     holder, in this process or another, is refused (LockBusy) with the pid that holds it.
//     The lock file is opened without following a symbolic link and must be a regular file,
//     so a planted link cannot make the lock truncate another file.
//     The kernel drops the lock when its process dies, SIGKILL included, so a lock never
//     outlives its holder. DirLock: the FileLock on "<dir>/.lock".

#include <cstddef>
#include <filesystem>
#include <stdexcept>
#include <string>
#include <string_view>

namespace mas::io {

class AtomicFile {
 public:
  // Creates the temporary file next to path (its folder must exist).
  explicit AtomicFile(std::filesystem::path path);
  ~AtomicFile();  // without commit(): removes the temporary file, path is untouched
  AtomicFile(const AtomicFile&) = delete;
  AtomicFile& operator=(const AtomicFile&) = delete;

  void write(std::string_view bytes);
  // Flushes, fsyncs, closes, renames over path and fsyncs the folder.
  void commit();
  const std::filesystem::path& path() const { return path_; }

 private:
  void flush();
  void write_through(std::string_view bytes);  // on failure: closes and removes the temporary
  std::filesystem::path path_;  // what is replaced: the given path, or its link's target
  std::filesystem::path tmp_;   // empty when writing through to a device, FIFO or socket
  int fd_ = -1;
  std::string buffer_;
};

void write_file_atomic(const std::filesystem::path& path, std::string_view bytes);
void append_file(const std::filesystem::path& path, std::string_view bytes);

// The whole file, of any kind but a folder (a FIFO and a device are read to their end), read
// in bounded chunks: throws naming the path if it is missing, a folder, unreadable or longer
// than max_bytes (the cap counts the bytes read, so /dev/zero stops there).
inline constexpr std::size_t kUnbounded = ~std::size_t{0};
std::string read_file(const std::filesystem::path& path, std::size_t max_bytes = kUnbounded);

// Deletes "<name>.tmp.<digits>" files in dir, the leftovers of a writer that died. Call it
// only while holding the folder's DirLock (a live writer's temporary file looks the same).
// Returns how many were removed.
std::size_t remove_stale_temps(const std::filesystem::path& dir);

// What FileLock throws when another holder has the lock.
class LockBusy : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class FileLock {
 public:
  // Takes the lock on file (created if missing; its folder must exist). Throws LockBusy
  // "<name> is in use by pid N (<what>); ..." where name is what_is_locked, or
  // std::runtime_error if the file cannot be opened or written. `what` names this holder to
  // the next one.
  FileLock(const std::filesystem::path& file, std::string_view what,
           const std::string& what_is_locked);
  ~FileLock();
  FileLock(const FileLock&) = delete;
  FileLock& operator=(const FileLock&) = delete;

 private:
  int fd_ = -1;
};

class DirLock {
 public:
  static constexpr const char* kFileName = ".lock";  // the lock's file in its folder
  // Takes the lock on dir (which must exist) or throws LockBusy
  // "<dir> is in use by pid N (<what>)"; `what` names this holder to the next one.
  DirLock(const std::filesystem::path& dir, std::string_view what);
  const std::filesystem::path& dir() const { return dir_; }

 private:
  std::filesystem::path dir_;
  FileLock lock_;
};

// This process's command line (/proc/self/cmdline, words joined by spaces, at most 200
// characters): what a DirLock tells the next process.
std::string command_line();

}  // namespace mas::io
