#pragma once
// Experiment configs: TOML files (configs/) plus `--set section.key=value` overrides, parsed
// into a TrainConfig. Every key is checked before any work starts: an unknown key, a value of
// the wrong type or out of range fails with the key, what it got and what it allows.
//
// The keys, their types, defaults and meaning are listed by `mas keys` (config_key_docs()).

#include "mas/trainer.hpp"

#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

namespace mas {

// Throws std::invalid_argument naming the source, the key and the problem.
TrainConfig parse_config(std::string_view toml_text, const std::vector<std::string>& overrides,
                         const std::string& source = "config");
// Also refuses a folder, an unreadable file and one that sets no key.
TrainConfig load_config(const std::filesystem::path& file,
                        const std::vector<std::string>& overrides);

// The resolved config with every key, as TOML that parse_config() reads back to the same.
std::string to_toml(const TrainConfig& config);

// The keys whose values differ, each as "key: <a's value> -> <b's value>" (to_toml's spelling).
std::vector<std::string> config_differences(const TrainConfig& a, const TrainConfig& b);

// One line per key: "section.key  type  default  meaning".
std::vector<std::string> config_key_docs();

}  // namespace mas
