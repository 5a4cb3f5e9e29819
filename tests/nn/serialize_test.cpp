#include "nn/serialize.hpp"

#define XXH_INLINE_ALL
#include <xxhash.h>

#include "simd/random.hpp"
#include "tests/support/files.hpp"

#include <doctest/doctest.h>

#include <cstring>
#include <filesystem>
#include <fstream>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

using namespace mas;
using namespace mas::nn;
namespace fs = std::filesystem;

namespace {

// A network after a few Adam steps, so that parameters, moments and the count are non-trivial.
struct Trained {
  Mlp mlp;
  Adam adam;
  std::vector<uint64_t> shape;
  explicit Trained(MlpSpec spec, uint64_t seed) : mlp(spec, 2), adam(mlp) {
    mlp.init(seed);
    for (uint32_t t = 0; t < 3; ++t) {
      simd::MatView g{mlp.grads().data(), 1, mlp.size(), mlp.size()};
      simd::fill_uniform(simd::Rng{seed}, {99, t}, g);
      adam.step(mlp);
    }
  }
  std::vector<Record> records() {
    std::vector<Record> r;
    append_records(r, "critic", mlp, shape, &adam);
    return r;
  }
};

std::vector<char> read_file(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}
void write_file(const fs::path& p, const std::vector<char>& bytes) {
  std::ofstream(p, std::ios::binary)
      .write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

const MlpSpec kSpec{7, {33, 17}, 1};

}  // namespace

TEST_CASE("a checkpoint round-trips parameters, Adam moments and the step count bitwise") {
  test::TempDir dir("mas_serialize_test");
  Trained a(kSpec, 1), b(kSpec, 2);
  save_records(dir.path / "ckpt.bin", a.records());
  load_records(dir.path / "ckpt.bin", b.records());
  CHECK(std::equal(a.mlp.params().begin(), a.mlp.params().end(), b.mlp.params().begin()));
  CHECK(std::equal(a.adam.m().begin(), a.adam.m().end(), b.adam.m().begin()));
  CHECK(std::equal(a.adam.v().begin(), a.adam.v().end(), b.adam.v().begin()));
  CHECK(b.adam.step_count() == 3);
  CHECK(fs::directory_iterator(dir.path) != fs::directory_iterator());
  for (const auto& e : fs::directory_iterator(dir.path))
    CHECK(e.path().filename() == "ckpt.bin");
}

TEST_CASE("a truncated or corrupted checkpoint is refused and loads nothing") {
  test::TempDir dir("mas_serialize_test");
  Trained a(kSpec, 1);
  const fs::path good = dir.path / "good.bin", bad = dir.path / "bad.bin";
  save_records(good, a.records());
  const std::vector<char> bytes = read_file(good);
  std::vector<std::vector<char>> broken;
  for (std::size_t keep : {std::size_t{0}, std::size_t{10}, bytes.size() / 2, bytes.size() - 1})
    broken.emplace_back(bytes.begin(), bytes.begin() + static_cast<std::ptrdiff_t>(keep));
  for (std::size_t at : {std::size_t{9}, std::size_t{40}, bytes.size() / 2, bytes.size() - 3}) {
    broken.push_back(bytes);
    broken.back()[at] ^= 0x10;
  }
  for (const auto& b : broken) {
    CAPTURE(b.size());
    write_file(bad, b);
    Trained target(kSpec, 7);
    const std::vector<float> before(target.mlp.params().begin(), target.mlp.params().end());
    CHECK_THROWS_WITH_AS(load_records(bad, target.records()), doctest::Contains(bad.c_str()),
                         std::runtime_error);
    CHECK(std::equal(before.begin(), before.end(), target.mlp.params().begin()));
    CHECK(target.adam.step_count() == 3);
  }
}

TEST_CASE("a checkpoint with a valid checksum but hostile lengths or duplicate names is refused") {
  // magic, this version, one record whose name claims 4 GiB, then a correct checksum
  std::string bytes("MASCKPT\0", 8);
  auto put32 = [&](uint32_t v) { bytes.append(reinterpret_cast<const char*>(&v), 4); };
  put32(kCheckpointVersion);
  put32(1);
  put32(0xFFFFFFFFu);
  bytes += "abc";
  const uint64_t sum = XXH64(bytes.data(), bytes.size(), 0);
  bytes.append(reinterpret_cast<const char*>(&sum), 8);
  Trained a(kSpec, 1);
  CHECK_THROWS_WITH_AS(load_records_from_bytes(bytes, "hostile", a.records()),
                       doctest::Contains("a name of 4294967295 bytes"), std::runtime_error);

  test::TempDir dir("mas_serialize_twice");
  std::vector<Record> twice = a.records();
  twice.push_back(twice.back());
  save_records(dir.path / "twice.bin", twice);
  CHECK_THROWS_WITH_AS(load_records(dir.path / "twice.bin", a.records()),
                       doctest::Contains("appears twice"), std::runtime_error);
}

TEST_CASE("a checkpoint's bytes are the documented layout, arrays of a MiB and more included") {
  // magic, version, record count; per record: name length, name, kind (1 float, 2 uint64,
  // 3 double), element count, the elements; then the XXH64 of all the bytes before it.
  std::vector<float> big((std::size_t{1} << 18) + 5);  // 1 MiB and 20 bytes
  for (std::size_t i = 0; i < big.size(); ++i)
    big[i] = 0.25f * static_cast<float>(i % 1000) - 3.0f;
  std::vector<uint64_t> counters = {7, 1ull << 40};
  std::vector<double> sums = {0.5, -2.0, 1e300};
  std::vector<float> empty;
  const std::vector<Record> records = {{"replay.records", std::span<float>(big)},
                                       {"c", std::span<uint64_t>(counters)},
                                       {"trainer.sums", std::span<double>(sums)},
                                       {"none", std::span<float>(empty)}};
  std::string expected("MASCKPT\0", 8);
  auto put = [&](const auto& v) { expected.append(reinterpret_cast<const char*>(&v), sizeof v); };
  auto put_array = [&](uint8_t kind, const auto& v) {
    put(kind);
    put(static_cast<uint64_t>(v.size()));
    expected.append(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(v[0]));
  };
  put(kCheckpointVersion);
  put(static_cast<uint32_t>(records.size()));
  for (const Record& r : records) {
    put(static_cast<uint32_t>(r.name.size()));
    expected += r.name;
    if (r.name == "replay.records") put_array(uint8_t{1}, big);
    if (r.name == "c") put_array(uint8_t{2}, counters);
    if (r.name == "trainer.sums") put_array(uint8_t{3}, sums);
    if (r.name == "none") put_array(uint8_t{1}, empty);
  }
  put(static_cast<uint64_t>(XXH64(expected.data(), expected.size(), 0)));

  test::TempDir dir("mas_serialize_layout");
  save_records(dir.path / "ckpt.bin", records);
  const std::vector<char> bytes = read_file(dir.path / "ckpt.bin");
  CHECK(bytes.size() == expected.size());
  CHECK(std::string(bytes.begin(), bytes.end()) == expected);
}

TEST_CASE("a checkpoint of an older format version is refused by its version") {
  test::TempDir dir("mas_serialize_version");
  Trained a(kSpec, 1), b(kSpec, 2);
  save_records(dir.path / "ckpt.bin", a.records());
  // The same file as an older build wrote it: version field one lower, checksum made valid.
  std::vector<char> bytes = read_file(dir.path / "ckpt.bin");
  const uint32_t older = kCheckpointVersion - 1;
  std::memcpy(bytes.data() + 8, &older, sizeof older);
  const uint64_t sum = XXH64(bytes.data(), bytes.size() - 8, 0);
  std::memcpy(bytes.data() + bytes.size() - 8, &sum, sizeof sum);
  write_file(dir.path / "older.bin", bytes);
  const std::string expected = "format version " + std::to_string(older) +
                               ", this build reads version " + std::to_string(kCheckpointVersion);
  CHECK_THROWS_WITH_AS(load_records(dir.path / "older.bin", b.records()),
                       doctest::Contains(expected.c_str()), std::runtime_error);
  CHECK(!std::equal(a.mlp.params().begin(), a.mlp.params().end(), b.mlp.params().begin()));
}

TEST_CASE("a checkpoint of another network shape is refused, naming the record") {
  test::TempDir dir("mas_serialize_test");
  Trained a(kSpec, 1);
  save_records(dir.path / "c.bin", a.records());
  Trained wider({7, {33, 18}, 1}, 2);
  CHECK_THROWS_WITH_AS(load_records(dir.path / "c.bin", wider.records()),
                       doctest::Contains("critic.shape"), std::runtime_error);
  // Same sizes everywhere, another activation: only the shape record tells them apart.
  Trained tanh({7, {33, 17}, 1, Act::kTanh}, 3);
  CHECK_THROWS_WITH_AS(load_records(dir.path / "c.bin", tanh.records()),
                       doctest::Contains("differs from this configuration"), std::runtime_error);
}

TEST_CASE("a missing checkpoint names its path") {
  Trained a(kSpec, 1);
  CHECK_THROWS_WITH_AS(load_records("/nonexistent/ckpt.bin", a.records()),
                       doctest::Contains("/nonexistent/ckpt.bin"), std::runtime_error);
}

TEST_CASE("a checkpoint path that is a folder is refused with the reason") {
  test::TempDir dir("mas_serialize_folder");
  Trained a(kSpec, 1);
  fs::create_directories(dir.path / "ckpt.bin");
  CHECK_THROWS_WITH_AS(load_records(dir.path / "ckpt.bin", a.records()),
                       doctest::Contains("Is a directory"), std::runtime_error);
  CHECK_THROWS_WITH_AS(save_records(dir.path / "ckpt.bin", a.records()),
                       doctest::Contains("Is a directory"), std::runtime_error);
}

TEST_CASE("saving over a checkpoint replaces it whole") {
  test::TempDir dir("mas_serialize_test");
  Trained a(kSpec, 1), b(kSpec, 2), c(kSpec, 3);
  save_records(dir.path / "c.bin", a.records());
  save_records(dir.path / "c.bin", b.records());
  load_records(dir.path / "c.bin", c.records());
  CHECK(std::equal(b.mlp.params().begin(), b.mlp.params().end(), c.mlp.params().begin()));
}

TEST_CASE("a part of a checkpoint is read only where the caller skips the other records") {
  test::TempDir dir("mas_serialize_part");
  Trained a(kSpec, 1), b(kSpec, 2);
  save_records(dir.path / "c.bin", a.records());
  // The network without its optimiser: refused as a whole state, read as a part of one.
  std::vector<Record> params_only;
  std::vector<uint64_t> shape;
  append_records(params_only, "critic", b.mlp, shape);
  CHECK_THROWS_WITH_AS(load_records(dir.path / "c.bin", params_only),
                       doctest::Contains("holds 5 records, expected 2"), std::runtime_error);
  CHECK(!std::equal(a.mlp.params().begin(), a.mlp.params().end(), b.mlp.params().begin()));
  load_records(dir.path / "c.bin", params_only, OtherRecords::kSkip);
  CHECK(std::equal(a.mlp.params().begin(), a.mlp.params().end(), b.mlp.params().begin()));
  CHECK(b.adam.step_count() == 3);  // b's own optimiser, untouched
  // Skipping still checks the records asked for, and the whole file.
  Trained wider({7, {34, 17}, 1}, 3);
  std::vector<Record> wider_params;
  std::vector<uint64_t> wider_shape;
  append_records(wider_params, "critic", wider.mlp, wider_shape);
  CHECK_THROWS_WITH_AS(load_records(dir.path / "c.bin", wider_params, OtherRecords::kSkip),
                       doctest::Contains("critic.shape"), std::runtime_error);
  std::vector<char> bytes = read_file(dir.path / "c.bin");
  bytes[bytes.size() / 2] ^= 1;
  write_file(dir.path / "bad.bin", bytes);
  CHECK_THROWS_WITH_AS(load_records(dir.path / "bad.bin", params_only, OtherRecords::kSkip),
                       doctest::Contains("checksum"), std::runtime_error);
}

TEST_CASE("Adam counts its steps and rejects a non-positive learning rate") {
  Mlp mlp({3, {4}, 1});
  Adam adam(mlp);
  CHECK(adam.step_count() == 0);
  adam.step(mlp);
  CHECK(adam.step_count() == 1);
  AdamConfig bad;
  bad.lr = 0.0f;
  CHECK_THROWS_WITH_AS(Adam(mlp, bad), doctest::Contains("lr 0.0"), std::invalid_argument);
}
