#pragma once
// Typed config keys with their documentation, range and choices (ParamSpec), and the values
// of one environment's keys (EnvParams): `<env name>.<name>` in a TOML config, checked
// against their spec wherever they are set.

#include <cstdint>
#include <stdexcept>
#include <string>
#include <variant>
#include <vector>

namespace mas::env {

using ParamValue = std::variant<int64_t, double, std::string, bool>;
enum class ParamType { kInteger, kFloat, kString, kBool };

// One config key of an environment: `<env name>.<name>` in a TOML config.
struct ParamSpec {
  std::string name;  // e.g. "episode_steps"
  ParamType type;
  ParamValue default_value;
  std::string doc;                     // one line, for `mas keys`
  double lo = -1e300, hi = 1e300;      // numeric range, inclusive (integers and floats)
  std::vector<std::string> choices{};  // strings: the allowed values (empty: any)
};

// "integer", "float", "string" or "bool".
std::string param_type_name(ParamType type);

// What EnvParams throws about one key: what() is "<name>: <problem>", and problem() the
// problem alone, for callers that name the key their own way ("<env>.<name>" in a TOML file).
class ParamError : public std::invalid_argument {
 public:
  ParamError(const std::string& name, const std::string& problem)
      : std::invalid_argument(name + ": " + problem), problem_(problem) {}
  const std::string& problem() const { return problem_; }

 private:
  std::string problem_;
};

// The values of an environment's keys; a key never set reads as its default.
class EnvParams {
 public:
  EnvParams() = default;
  // Throws std::invalid_argument on two specs of one name or a default its spec refuses.
  explicit EnvParams(std::vector<ParamSpec> specs);
  // Throws ParamError "<name>: <problem>" naming the value and what the key allows (type,
  // range, choices), or an unknown key with the known ones. A float key takes an integer
  // too (stored as a float).
  void set(const std::string& name, ParamValue value);
  // The typed readers throw std::invalid_argument on an unknown name or a key of another type.
  int64_t integer(const std::string& name) const;
  double real(const std::string& name) const;  // integers and floats
  const std::string& text(const std::string& name) const;
  bool flag(const std::string& name) const;
  const std::vector<ParamSpec>& specs() const { return specs_; }
  const ParamValue& value(const std::string& name) const;

 private:
  std::size_t index(const std::string& name) const;
  const ParamSpec& typed(const std::string& name, ParamType type) const;

  std::vector<ParamSpec> specs_;
  std::vector<ParamValue> values_;  // (specs_.size())
};

// The names of specs, in order.
std::vector<std::string> key_names(const std::vector<ParamSpec>& specs);
// "a, b, c", or "(none)" for no names: for messages that list what is known.
std::string join_names(const std::vector<std::string>& names);

}  // namespace mas::env
