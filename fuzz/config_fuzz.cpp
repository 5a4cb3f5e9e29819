// The TOML config loader with --set overrides. Input: the TOML text, then optionally a line
// "%%" and one override per line. parse_config must return a config or throw
// std::invalid_argument; a config it returns must read back from to_toml() to itself.

#include "app/config.hpp"

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, std::size_t size) {
  const std::string_view input(reinterpret_cast<const char*>(data), size);
  const std::size_t split = input.find("\n%%\n");
  const std::string_view toml = input.substr(0, split);
  std::vector<std::string> overrides;
  if (split != std::string_view::npos) {
    std::string_view rest = input.substr(split + 4);
    while (!rest.empty()) {
      const std::size_t end = rest.find('\n');
      overrides.emplace_back(rest.substr(0, end));
      rest = end == std::string_view::npos ? std::string_view() : rest.substr(end + 1);
    }
  }
  mas::TrainConfig config;
  try {
    config = mas::parse_config(toml, overrides, "fuzz");
  } catch (const std::invalid_argument&) {
    return 0;
  }
  const std::string text = mas::to_toml(config);
  const std::vector<std::string> diff =
      mas::config_differences(config, mas::parse_config(text, {}, "round trip"));
  if (!diff.empty()) {
    std::fprintf(stderr, "config does not read back to itself: %s\n%s", diff.front().c_str(),
                 text.c_str());
    std::abort();
  }
  return 0;
}
