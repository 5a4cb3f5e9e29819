#include "nn/serialize.hpp"

#define XXH_INLINE_ALL
#include <xxhash.h>

#include "io/files.hpp"

#include <cstring>
#include <map>
#include <stdexcept>

namespace mas::nn {

namespace {

constexpr char kMagic[8] = {'M', 'A', 'S', 'C', 'K', 'P', 'T', '\0'};
constexpr uint8_t kFloat32 = 1, kUint64 = 2, kFloat64 = 3;
constexpr uint32_t kMaxNameLength = 4096;

[[noreturn]] void fail(const std::string& source, const std::string& what) {
  throw std::runtime_error("checkpoint " + source + ": " + what);
}

// A checkpoint's bytes on their way to its file, hashed as they go (the file's last 8 bytes
// are the XXH64 of all before them). The record table's small fields gather in a buffer
// between the arrays, which go to the hash and the file as they are.
class HashedWriter {
 public:
  explicit HashedWriter(const std::filesystem::path& path) : file_(path) { XXH64_reset(&hash_, 0); }
  template <class T>
  void put(const T& value) {
    fields_.append(reinterpret_cast<const char*>(&value), sizeof(T));
  }
  void put_name(const std::string& name) { fields_.append(name); }
  void put_array(std::span<const char> bytes) {
    pass_fields();
    pass(bytes.data(), bytes.size());
  }
  void commit() {
    pass_fields();
    const uint64_t digest = XXH64_digest(&hash_);
    file_.write(std::string_view(reinterpret_cast<const char*>(&digest), sizeof(digest)));
    file_.commit();
  }

 private:
  void pass_fields() {
    pass(fields_.data(), fields_.size());
    fields_.clear();
  }
  void pass(const char* data, std::size_t bytes) {
    XXH64_update(&hash_, data, bytes);
    file_.write(std::string_view(data, bytes));
  }
  io::AtomicFile file_;
  XXH64_state_t hash_;
  std::string fields_;
};

struct Payload {
  uint8_t kind;
  uint64_t count;
  const char* data;
};

uint8_t kind_of(const Record& r) {
  if (std::holds_alternative<std::span<float>>(r.data)) return kFloat32;
  return std::holds_alternative<std::span<uint64_t>>(r.data) ? kUint64 : kFloat64;
}

uint64_t element_size(uint8_t kind) {
  return kind == kFloat32 ? sizeof(float) : (kind == kUint64 || kind == kFloat64) ? 8 : 0;
}

// The bytes of a record's array, whichever its kind.
std::span<char> bytes_of(const Record& r) {
  return std::visit(
      [](const auto& s) {
        return std::span<char>(reinterpret_cast<char*>(s.data()), s.size_bytes());
      },
      r.data);
}

uint64_t count_of(const Record& r) {
  return std::visit([](const auto& s) { return static_cast<uint64_t>(s.size()); }, r.data);
}

}  // namespace

void save_records(const std::filesystem::path& path, const std::vector<Record>& records) {
  HashedWriter out(path);
  out.put(kMagic);
  out.put(kCheckpointVersion);
  out.put(static_cast<uint32_t>(records.size()));
  for (const Record& r : records) {
    out.put(static_cast<uint32_t>(r.name.size()));
    out.put_name(r.name);
    out.put(kind_of(r));
    out.put(count_of(r));
    out.put_array(bytes_of(r));
  }
  out.commit();
}

void load_records(const std::filesystem::path& path, const std::vector<Record>& records,
                  OtherRecords others) {
  load_records_from_bytes(io::read_file(path), path.string(), records, others);
}

void load_records_from_bytes(std::string_view bytes, const std::string& path,
                             const std::vector<Record>& records, OtherRecords others) {
  const std::size_t header = sizeof(kMagic) + 2 * sizeof(uint32_t);
  if (bytes.size() < header + sizeof(uint64_t))
    fail(path,
         "truncated: " + std::to_string(bytes.size()) + " bytes is smaller than any checkpoint");
  if (std::memcmp(bytes.data(), kMagic, sizeof(kMagic)) != 0) fail(path, "not a checkpoint file");

  std::size_t pos = sizeof(kMagic);
  auto take = [&](void* dst, std::size_t n) {
    if (pos + n > bytes.size() - sizeof(uint64_t))
      fail(path, "truncated or corrupted record table");
    std::memcpy(dst, bytes.data() + pos, n);
    pos += n;
  };
  uint32_t version = 0, count = 0;
  take(&version, sizeof(version));
  if (version != kCheckpointVersion)
    fail(path, "format version " + std::to_string(version) + ", this build reads version " +
                   std::to_string(kCheckpointVersion));
  uint64_t stored = 0;
  std::memcpy(&stored, bytes.data() + bytes.size() - sizeof(uint64_t), sizeof(stored));
  if (stored != XXH64(bytes.data(), bytes.size() - sizeof(uint64_t), 0))
    fail(path, "checksum mismatch: the file is truncated or corrupted");
  take(&count, sizeof(count));

  std::map<std::string, Payload> found;
  for (uint32_t i = 0; i < count; ++i) {
    uint32_t len = 0;
    take(&len, sizeof(len));
    // Checked before the name is allocated: a file's length field is no allocation size.
    if (len > kMaxNameLength || len > bytes.size() - sizeof(uint64_t) - pos)
      fail(path,
           "record " + std::to_string(i) + " has a name of " + std::to_string(len) + " bytes");
    std::string name(len, '\0');
    take(name.data(), len);
    Payload p{};
    take(&p.kind, sizeof(p.kind));
    take(&p.count, sizeof(p.count));
    const uint64_t elem = element_size(p.kind);
    if (elem == 0) fail(path, "record '" + name + "' has unknown kind " + std::to_string(p.kind));
    if (p.count > bytes.size() / elem) fail(path, "record '" + name + "' is larger than the file");
    p.data = bytes.data() + pos;
    pos += p.count * elem;
    if (pos > bytes.size() - sizeof(uint64_t)) fail(path, "record '" + name + "' is truncated");
    if (!found.emplace(name, p).second) fail(path, "record '" + name + "' appears twice");
  }

  std::vector<std::span<char>> destinations;
  for (const Record& r : records) {
    const auto it = found.find(r.name);
    if (it == found.end()) fail(path, "has no record '" + r.name + "'");
    const uint8_t kind = kind_of(r);
    std::span<char> dst = bytes_of(r);
    uint64_t expected = count_of(r);
    if (r.sized_by_file && kind == it->second.kind) {
      const std::span<float> sized = r.sized_by_file(it->second.count);
      dst = std::span<char>(reinterpret_cast<char*>(sized.data()), sized.size_bytes());
      expected = sized.size();
      if (expected != it->second.count)
        fail(path, "record '" + r.name + "' holds " + std::to_string(it->second.count) +
                       " values, more than this configuration has room for");
    }
    destinations.push_back(dst);
    if (it->second.kind != kind || it->second.count != expected)
      fail(path, "record '" + r.name + "' holds " + std::to_string(it->second.count) +
                     " values of kind " + std::to_string(it->second.kind) + ", expected " +
                     std::to_string(count_of(r)) + " of kind " + std::to_string(kind) +
                     " (a checkpoint of another configuration?)");
    if (r.on_load == OnLoad::kMustMatch &&
        std::memcmp(it->second.data, dst.data(), dst.size()) != 0)
      fail(path, "record '" + r.name +
                     "' differs from this configuration's (a checkpoint of another run?)");
  }
  if (others == OtherRecords::kRefuse && found.size() != records.size())
    fail(path, "holds " + std::to_string(found.size()) + " records, expected " +
                   std::to_string(records.size()));

  for (std::size_t k = 0; k < records.size(); ++k) {
    const Record& r = records[k];
    if (r.on_load == OnLoad::kMustMatch || destinations[k].empty()) continue;
    std::memcpy(destinations[k].data(), found.at(r.name).data, destinations[k].size());
  }
}

void append_records(std::vector<Record>& records, const std::string& prefix, Mlp& mlp,
                    std::vector<uint64_t>& shape, Adam* adam) {
  shape.assign({mlp.spec().in});
  for (std::size_t h : mlp.spec().hidden)
    shape.push_back(h);
  shape.push_back(mlp.spec().out);
  shape.push_back(mlp.members());
  shape.push_back(static_cast<uint64_t>(mlp.spec().hidden_act));
  shape.push_back(static_cast<uint64_t>(mlp.spec().out_act));
  records.push_back({prefix + ".shape", std::span<uint64_t>(shape), OnLoad::kMustMatch});
  records.push_back({prefix + ".params", mlp.params()});
  if (adam) {
    records.push_back({prefix + ".adam.m", adam->m()});
    records.push_back({prefix + ".adam.v", adam->v()});
    records.push_back({prefix + ".adam.steps", adam->steps()});
  }
}

}  // namespace mas::nn
