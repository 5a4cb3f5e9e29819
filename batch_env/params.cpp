#include "batch_env/params.hpp"

#include <algorithm>
#include <cstdlib>
#include <sstream>
#include <stdexcept>
#include <utility>

namespace mas::env {

namespace {

// The shortest text that reads back to the same double ("0.1", "16777216", "1e-06").
std::string number(double v) {
  std::ostringstream s;
  for (int digits = 1; digits <= 17; ++digits) {
    s.str("");
    s.precision(digits);
    s << v;
    if (std::strtod(s.str().c_str(), nullptr) == v) break;
  }
  return s.str();
}

std::string describe(const ParamValue& v) {
  if (const auto* i = std::get_if<int64_t>(&v)) return std::to_string(*i);
  if (const auto* d = std::get_if<double>(&v)) {
    // A float that holds a whole number still reads as a float: "8.0", not "8".
    const std::string text = number(*d);
    return text.find_first_of(".en") == std::string::npos ? text + ".0" : text;
  }
  if (const auto* s = std::get_if<std::string>(&v)) return "\"" + *s + "\"";
  return std::get<bool>(v) ? "true" : "false";
}

// What a key allows: "an integer in [1, 16777216]", "one of dense, sparse", ...
std::string allowed(const ParamSpec& p) {
  const ParamSpec unbounded{};
  const std::string range = p.lo == unbounded.lo && p.hi == unbounded.hi
                                ? std::string()
                                : " in [" + number(p.lo) + ", " + number(p.hi) + "]";
  switch (p.type) {
    case ParamType::kInteger:
      return "an integer" + range;
    case ParamType::kFloat:
      return (range.empty() ? "a finite float" : "a float") + range;
    case ParamType::kString:
      return p.choices.empty() ? "a string" : "one of " + join_names(p.choices);
    case ParamType::kBool:
      return "true or false";
  }
  return "";
}

// The value as the key stores it (a float key's integer as a double), or a message
// "<problem>" without the key's name.
std::variant<ParamValue, std::string> checked(const ParamSpec& p, const ParamValue& v) {
  auto wrong_type = [&] { return "expected " + allowed(p) + ", got " + describe(v); };
  auto outside = [&] { return "must be " + allowed(p) + ", got " + describe(v); };
  switch (p.type) {
    case ParamType::kInteger: {
      const auto* i = std::get_if<int64_t>(&v);
      if (!i) return wrong_type();
      const auto x = static_cast<double>(*i);
      if (!(x >= p.lo && x <= p.hi)) return outside();
      return v;
    }
    case ParamType::kFloat: {
      const auto* i = std::get_if<int64_t>(&v);
      const auto* d = std::get_if<double>(&v);
      if (!i && !d) return wrong_type();
      const double x = i ? static_cast<double>(*i) : *d;
      if (!(x >= p.lo && x <= p.hi)) return outside();
      return ParamValue(x);
    }
    case ParamType::kString: {
      const auto* s = std::get_if<std::string>(&v);
      if (!s) return wrong_type();
      if (!p.choices.empty() &&
          std::find(p.choices.begin(), p.choices.end(), *s) == p.choices.end())
        return outside();
      return v;
    }
    case ParamType::kBool:
      if (!std::holds_alternative<bool>(v)) return wrong_type();
      return v;
  }
  return wrong_type();
}

}  // namespace

std::vector<std::string> key_names(const std::vector<ParamSpec>& specs) {
  std::vector<std::string> names;
  for (const ParamSpec& p : specs)
    names.push_back(p.name);
  return names;
}

std::string join_names(const std::vector<std::string>& names) {
  std::string out;
  for (const std::string& name : names)
    out += (out.empty() ? "" : ", ") + name;
  return names.empty() ? "(none)" : out;
}

std::string param_type_name(ParamType type) {
  switch (type) {
    case ParamType::kInteger:
      return "integer";
    case ParamType::kFloat:
      return "float";
    case ParamType::kString:
      return "string";
    case ParamType::kBool:
      return "bool";
  }
  return "";
}

EnvParams::EnvParams(std::vector<ParamSpec> specs) : specs_(std::move(specs)) {
  for (std::size_t k = 0; k < specs_.size(); ++k) {
    const ParamSpec& p = specs_[k];
    for (std::size_t j = 0; j < k; ++j)
      if (specs_[j].name == p.name) throw std::invalid_argument("two keys named '" + p.name + "'");
    auto v = checked(p, p.default_value);
    if (auto* problem = std::get_if<std::string>(&v))
      throw std::invalid_argument(p.name + ": the default " + *problem);
    values_.push_back(std::get<ParamValue>(std::move(v)));
  }
}

std::size_t EnvParams::index(const std::string& name) const {
  for (std::size_t k = 0; k < specs_.size(); ++k)
    if (specs_[k].name == name) return k;
  throw ParamError(name, "unknown key; known keys: " + join_names(key_names(specs_)));
}

const ParamSpec& EnvParams::typed(const std::string& name, ParamType type) const {
  const ParamSpec& p = specs_[index(name)];
  if (p.type != type)
    throw std::invalid_argument(name + ": is a " + param_type_name(p.type) + " key, read as a " +
                                param_type_name(type));
  return p;
}

void EnvParams::set(const std::string& name, ParamValue value) {
  const std::size_t k = index(name);
  auto v = checked(specs_[k], value);
  if (auto* problem = std::get_if<std::string>(&v)) throw ParamError(name, *problem);
  values_[k] = std::get<ParamValue>(std::move(v));
}

const ParamValue& EnvParams::value(const std::string& name) const {
  return values_[index(name)];
}

int64_t EnvParams::integer(const std::string& name) const {
  typed(name, ParamType::kInteger);
  return std::get<int64_t>(value(name));
}

double EnvParams::real(const std::string& name) const {
  const ParamSpec& p = specs_[index(name)];
  if (p.type == ParamType::kInteger) return static_cast<double>(integer(name));
  typed(name, ParamType::kFloat);
  return std::get<double>(value(name));
}

const std::string& EnvParams::text(const std::string& name) const {
  typed(name, ParamType::kString);
  return std::get<std::string>(value(name));
}

bool EnvParams::flag(const std::string& name) const {
  typed(name, ParamType::kBool);
  return std::get<bool>(value(name));
}

}  // namespace mas::env
