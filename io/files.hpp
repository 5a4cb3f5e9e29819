#pragma once
// Files the project writes: every write is checked, and a file that must be whole is written
// atomically. A failure throws std::runtime_error naming the file and the reason (errno's
// text), and leaves the earlier version of the file as it was.
//
//   AtomicFile / write_file_atomic: the bytes go to "<path>.tmp.<pid>", which is flushed,
//     fsynced and closed (each checked), then renamed over <path>, and the folder is
//     fsynced. A crash at any moment leaves the old file or the new one, and at most a
//     temporary file that remove_stale_temps() deletes.
//   append_file: appends, fsyncs and closes, each checked. A crash may leave a torn last
//     line; the run directory cuts metrics.csv back to its checkpoint's length on resume.
//   DirLock: an advisory flock on "<dir>/.lock" held for the life of the object. A second
//     holder, in this process or another, is refused with the pid that holds it.

#include <filesystem>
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
  std::filesystem::path path_, tmp_;
  int fd_ = -1;
  std::string buffer_;
};

void write_file_atomic(const std::filesystem::path& path, std::string_view bytes);
void append_file(const std::filesystem::path& path, std::string_view bytes);

// The whole file; throws naming the path if it is missing, a folder or unreadable.
std::string read_file(const std::filesystem::path& path);

// Deletes "<name>.tmp.<digits>" files in dir, the leftovers of a writer that died. Call it
// only while holding the folder's DirLock (a live writer's temporary file looks the same).
// Returns how many were removed.
std::size_t remove_stale_temps(const std::filesystem::path& dir);

class DirLock {
 public:
  // Takes the lock on dir (which must exist) or throws std::runtime_error
  // "<dir> is in use by pid N (<what>)"; `what` names this holder to the next one.
  DirLock(const std::filesystem::path& dir, std::string_view what);
  ~DirLock();
  DirLock(const DirLock&) = delete;
  DirLock& operator=(const DirLock&) = delete;
  const std::filesystem::path& dir() const { return dir_; }

 private:
  std::filesystem::path dir_;
  int fd_ = -1;
};

// This process's command line (/proc/self/cmdline, words joined by spaces, at most 200
// characters): what a DirLock tells the next process.
std::string command_line();

}  // namespace mas::io
