#pragma once
// Checkpoint files: named arrays of float32, uint64 or float64 in one versioned,
// checksummed file.
//
//   "MASCKPT\0" | u32 format version | u32 record count
//   per record:  u32 name length | name | u8 kind (1 float32, 2 uint64, 3 float64) | u64 count |
//   data u64 XXH64 (seed 0) of every byte before it
// Little-endian, as written by the machine that saved it.
//
// save() writes through io::write_file_atomic (a temporary file, fsynced, renamed over the
// target, the folder fsynced): a crash at any moment leaves the old file or the new one, never
// a mix. load() validates the whole file (magic, version, checksum, every record's name,
// kind and size) before it copies anything, so a bad file changes nothing.

#include "nn/adam.hpp"
#include "nn/mlp.hpp"

#include <cstdint>
#include <filesystem>
#include <functional>
#include <span>
#include <string>
#include <string_view>
#include <variant>
#include <vector>

namespace mas::nn {

// Raised whenever the container or a record's meaning changes, so that an older file is
// refused by its version, not by a missing record. Version 2 holds the replay buffer's
// transitions as one record of rows (ReplayBuffer::append_records).
inline constexpr uint32_t kCheckpointVersion = 2;

// What load() does with a record: kLoad copies the file's values into it; kMustMatch copies
// nothing and fails unless the file holds exactly the record's values (an identity, a shape).
enum class OnLoad { kLoad, kMustMatch };

// A named array: read from by save(), written into (or checked) by load().
// A float record with sized_by_file set takes its length from the file: load() calls it
// with the stored count while validating, and copies into the span it returns, which must
// hold exactly that many values (return an empty span to refuse the count).
struct Record {
  std::string name;
  std::variant<std::span<float>, std::span<uint64_t>, std::span<double>> data;
  OnLoad on_load = OnLoad::kLoad;
  std::function<std::span<float>(uint64_t count)> sized_by_file = {};
};

// Throws std::runtime_error naming the path and what went wrong.
void save_records(const std::filesystem::path& path, const std::vector<Record>& records);
// What load_records does with a file's records that the caller did not ask for: kRefuse
// (a whole state is being restored: the file must hold exactly the given records) or kSkip
// (a part of it is read, e.g. a policy from a trainer's checkpoint; the whole file is still
// validated).
enum class OtherRecords { kRefuse, kSkip };

// Throws std::runtime_error naming the path and the first problem found; copies nothing then.
// The file must hold every given record (any order), and with OtherRecords::kRefuse no other.
void load_records(const std::filesystem::path& path, const std::vector<Record>& records,
                  OtherRecords others = OtherRecords::kRefuse);
// The same from a checkpoint's bytes; source names them in messages.
void load_records_from_bytes(std::string_view bytes, const std::string& source,
                             const std::vector<Record>& records,
                             OtherRecords others = OtherRecords::kRefuse);

// The records of a network and, if given, its optimiser: <prefix>.shape (in, hidden...,
// out, members; OnLoad::kMustMatch, kept in `shape`, which must outlive the records),
// <prefix>.params and <prefix>.adam.{m,v,steps}.
void append_records(std::vector<Record>& records, const std::string& prefix, Mlp& mlp,
                    std::vector<uint64_t>& shape, Adam* adam = nullptr);

}  // namespace mas::nn
