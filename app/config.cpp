#include "app/config.hpp"

#include "io/files.hpp"

#include <fmt/core.h>
#include <fmt/ranges.h>
#include <toml++/toml.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cstdlib>
#include <functional>
#include <limits>
#include <map>
#include <regex>
#include <sstream>
#include <stdexcept>
#include <variant>

namespace mas {

namespace {

constexpr std::size_t kMaxConfigBytes = std::size_t{16} << 20;  // a TOML config's cap
constexpr double kMaxAlpha = 1e6;  // sac.alpha's bound, and every alpha distribution's

// The alpha distribution and the algorithm depend on each other: parse_config resolves
// them after every key is read, from these raw values.
struct Pending {
  std::string alpha_dist = "unif(0, 2)";
  float alpha = 0.2f;
};

using Setter =
    std::function<void(TrainConfig&, Pending&, const toml::node&, const std::string& where)>;
using Getter = std::function<std::string(const TrainConfig&)>;

struct Key {
  std::string name;  // section.key
  std::string type;  // for messages and docs
  std::string doc;
  Setter set;
  Getter get;
};

[[noreturn]] void bad(const std::string& where, const std::string& what) {
  throw std::invalid_argument(where + ": " + what);
}

template <class T>
std::string num(T v) {
  if constexpr (std::is_floating_point_v<T>) {
    std::string s = fmt::format("{}", v);
    return s.find_first_of(".e") == std::string::npos && s.find("inf") == std::string::npos
               ? s + ".0"
               : s;
  } else {
    return fmt::format("{}", v);
  }
}

// toml++'s name of a node's type ("integer", "string", ...), through its public stream operator.
std::string type_name(const toml::node& n) {
  std::ostringstream out;
  out << n.type();
  return out.str();
}

double as_number(const toml::node& n, const std::string& where, bool integer) {
  if (const auto* i = n.as_integer()) return static_cast<double>(i->get());
  if (const auto* f = n.as_floating_point()) {
    if (integer)
      bad(where, fmt::format("expected an integer, got the float {} (write it without a point)",
                             num(f->get())));
    return f->get();
  }
  bad(where,
      std::string("expected ") + (integer ? "an integer" : "a number") + ", got a " + type_name(n));
}

template <class T, class Access>
Key number_key_at(std::string name, std::string doc, Access access, double lo, double hi) {
  constexpr bool integer = std::is_integral_v<T>;
  const std::string type = integer ? "integer" : "float";
  return {name, type, doc,
          [=](TrainConfig& c, Pending&, const toml::node& n, const std::string& where) {
            const double v = as_number(n, where, integer);
            if (!(v >= lo && v <= hi))
              bad(where, fmt::format("must be in [{}, {}], got {}", lo, hi, v));
            access(c) = static_cast<T>(v);
          },
          [=](const TrainConfig& c) { return num(access(const_cast<TrainConfig&>(c))); }};
}

template <class T>
Key number_key(std::string name, std::string doc, T TrainConfig::*field, double lo, double hi) {
  return number_key_at<T>(
      std::move(name), std::move(doc), [field](TrainConfig& c) -> T& { return c.*field; }, lo, hi);
}

Key string_key(std::string name, std::string doc, std::vector<std::string> allowed,
               std::function<void(TrainConfig&, const std::string&)> set,
               std::function<std::string(const TrainConfig&)> get) {
  return {name, "string", doc,
          [=](TrainConfig& c, Pending&, const toml::node& n, const std::string& where) {
            const auto* s = n.as_string();
            if (!s) bad(where, "expected a string");
            if (!allowed.empty() &&
                std::find(allowed.begin(), allowed.end(), s->get()) == allowed.end())
              bad(where,
                  fmt::format("got \"{}\", allowed: {}", s->get(), fmt::join(allowed, ", ")));
            set(c, s->get());
          },
          [=](const TrainConfig& c) { return "\"" + get(c) + "\""; }};
}

template <class T>
Key list_key(std::string name, std::string doc, std::function<std::vector<T>&(TrainConfig&)> access,
             double lo, double hi, std::size_t min_len) {
  constexpr bool integer = std::is_integral_v<T>;
  return {name, integer ? "integer list" : "float list", doc,
          [=](TrainConfig& c, Pending&, const toml::node& n, const std::string& where) {
            const auto* arr = n.as_array();
            if (!arr) bad(where, "expected a list, e.g. [1, 2]");
            if (arr->size() < min_len) bad(where, fmt::format("needs at least {} values", min_len));
            std::vector<T> values;
            for (std::size_t i = 0; i < arr->size(); ++i) {
              const double v =
                  as_number(*arr->get(i), where + "[" + std::to_string(i) + "]", integer);
              if (!(v >= lo && v <= hi))
                bad(where, fmt::format("values must be in [{}, {}], got {}", lo, hi, v));
              values.push_back(static_cast<T>(v));
            }
            access(c) = values;
          },
          [=](const TrainConfig& c) {
            std::vector<std::string> parts;
            for (T v : access(const_cast<TrainConfig&>(c)))
              parts.push_back(num(v));
            return fmt::format("[{}]", fmt::join(parts, ", "));
          }};
}

// The TOML value of an environment key, as EnvParams::set takes it.
env::ParamValue param_value(const toml::node& n, const env::ParamSpec& p,
                            const std::string& where) {
  if (const auto* i = n.as_integer()) return int64_t{i->get()};
  if (const auto* f = n.as_floating_point()) return f->get();
  if (const auto* s = n.as_string()) return s->get();
  if (const auto* b = n.as_boolean()) return b->get();
  bad(where, fmt::format("expected a {}, got a {}", env::param_type_name(p.type), type_name(n)));
}

std::string format_param(const env::ParamValue& v) {
  if (const auto* i = std::get_if<int64_t>(&v)) return num(*i);
  if (const auto* d = std::get_if<double>(&v)) return num(*d);
  if (const auto* b = std::get_if<bool>(&v)) return *b ? "true" : "false";
  std::vector<std::string> items;
  if (const auto* is = std::get_if<std::vector<int64_t>>(&v))
    for (int64_t i : *is)
      items.push_back(num(i));
  if (const auto* ds = std::get_if<std::vector<double>>(&v))
    for (double d : *ds)
      items.push_back(num(d));
  if (!std::holds_alternative<std::string>(v)) return fmt::format("[{}]", fmt::join(items, ", "));
  std::string quoted = "\"";
  for (char ch : std::get<std::string>(v))
    quoted += ch == '"' || ch == '\\' ? std::string{'\\', ch} : std::string{ch};
  return quoted + "\"";
}

// `<env>.<param>`: stored in config.env_params[env], checked by EnvParams::set.
Key env_key(const std::string& env_name, const env::ParamSpec& p) {
  return {
      env_name + "." + p.name, env::param_type_name(p.type), p.doc,
      [=](TrainConfig& c, Pending&, const toml::node& n, const std::string& where) {
        auto [it, _] = c.env_params.try_emplace(env_name, env::default_params(env_name));
        try {
          it->second.set(p.name, param_value(n, p, where));
        } catch (const env::ParamError& e) {
          bad(where, e.problem());  // where names the key already
        }
      },
      [=](const TrainConfig& c) {
        const auto it = c.env_params.find(env_name);
        return format_param(it != c.env_params.end() ? it->second.value(p.name) : p.default_value);
      }};
}

const std::vector<Key>& keys() {
  static const std::vector<Key> all = [] {
    constexpr double kMaxU = 9.0e15;
    std::vector<Key> k;
    k.push_back(string_key(
        "run.env", fmt::format("environment: {}", fmt::join(env::env_names(), ", ")),
        env::env_names(), [](TrainConfig& c, const std::string& v) { c.env = v; },
        [](const TrainConfig& c) { return c.env; }));
    k.push_back(number_key("run.seed", "random seed of everything", &TrainConfig::seed, 0, kMaxU));
    k.push_back(number_key("run.num_agents", "agents stepped together", &TrainConfig::num_agents, 1,
                           1 << 20));
    k.push_back(number_key("run.total_steps", "transitions (agent-steps) to collect",
                           &TrainConfig::total_steps, 1, kMaxU));
    k.push_back(number_key("run.warmup_steps", "transitions of uniform random actions first",
                           &TrainConfig::warmup_steps, 0, kMaxU));
    k.push_back(number_key("run.replay_ratio", "gradient updates per transition",
                           &TrainConfig::replay_ratio, 1e-6, 1024));
    k.push_back(number_key("run.replay_capacity", "transitions the replay buffer holds",
                           &TrainConfig::replay_capacity, 1, 1e8));
    k.push_back(number_key("run.eval_every", "transitions between evaluations",
                           &TrainConfig::eval_every, 1, kMaxU));
    k.push_back(number_key("run.eval_episodes", "episodes per evaluated alpha",
                           &TrainConfig::eval_episodes, 1, 65536));
    k.push_back(list_key<float>(
        "run.eval_alphas", "alphas MAS is evaluated at ([] = 0 and the mean)",
        [](TrainConfig& c) -> std::vector<float>& { return c.eval_alphas; }, 0, 1e6, 0));
    k.push_back(number_key("proj.refresh_every", "Proj: updates between refits of V(alpha)",
                           &TrainConfig::proj_refresh_every, 1, kMaxU));
    k.push_back(number_key("proj.fit_steps", "Proj: Adam steps per refit",
                           &TrainConfig::proj_fit_steps, 0, 1e7));
    k.push_back(number_key("proj.pairs", "Proj: (alpha, return) pairs kept for the fit",
                           &TrainConfig::proj_pairs, 1, 1e8));
    for (const env::EnvEntry& e : env::env_registry())
      for (const env::ParamSpec& p : e.params)
        k.push_back(env_key(e.name, p));
    k.push_back(string_key(
        "sac.algo", "sacv0 (fixed alpha), sacv1 (learned alpha) or mas",
        [] {
          std::vector<std::string> keys;
          for (const AlgoName& a : kAlgoNames)
            keys.emplace_back(a.key);
          return keys;
        }(),
        [](TrainConfig& c, const std::string& v) { c.sac.mode = algo_from_key(v); },
        [](const TrainConfig& c) { return std::string(algo_name(c.sac.mode).key); }));
    k.push_back(list_key<std::size_t>(
        "sac.hidden", "hidden layer widths of every network",
        [](TrainConfig& c) -> std::vector<std::size_t>& { return c.sac.hidden; }, 1, 65536, 1));
    auto sac = [](auto field) {
      return [field](TrainConfig & c) -> auto& {
        return c.sac.*field;
      };
    };
    k.push_back(number_key_at<std::size_t>("sac.batch", "minibatch size", sac(&SacConfig::batch), 1,
                                           1 << 20));
    k.push_back(number_key_at<float>("sac.gamma", "discount", sac(&SacConfig::gamma), 0, 1));
    k.push_back(number_key_at<float>("sac.tau", "Polyak rate of the target critics",
                                     sac(&SacConfig::tau), 1e-9, 1));
    k.push_back(number_key_at<float>("sac.actor_lr", "Adam learning rate of the actor",
                                     sac(&SacConfig::actor_lr), 1e-12, 10));
    k.push_back(number_key_at<float>("sac.critic_lr", "Adam learning rate of the critics",
                                     sac(&SacConfig::critic_lr), 1e-12, 10));
    k.push_back(number_key_at<float>("sac.alpha_lr", "Adam learning rate of SACV1's log alpha",
                                     sac(&SacConfig::alpha_lr), 1e-12, 10));
    k.push_back(number_key_at<float>("sac.reward_scale", "rewards are multiplied by this",
                                     sac(&SacConfig::reward_scale), 1e-9, 1e9));
    k.push_back(number_key_at<float>("sac.target_entropy_offset",
                                     "SACV1 target entropy = -dim(A) + this",
                                     sac(&SacConfig::target_entropy_offset), -1e6, 1e6));
    k.push_back({"sac.alpha", "float", "SACV0's fixed alpha, SACV1's initial alpha",
                 [](TrainConfig&, Pending& pending, const toml::node& n, const std::string& where) {
                   const double v = as_number(n, where, false);
                   if (!(v >= 0 && v <= kMaxAlpha))
                     bad(where, fmt::format("must be in [0, {}], got {}", kMaxAlpha, v));
                   pending.alpha = static_cast<float>(v);
                 },
                 [](const TrainConfig& c) {
                   return num(c.sac.mode == AlphaMode::kSampled ? 0.2f : c.sac.alpha.a);
                 }});
    k.push_back({"sac.alpha_dist", "string",
                 "MAS's P: unif(lo, hi), gamma(k, theta), proj(c), fixed(a), or mix(p, one of "
                 "those): alpha = 0 with probability p",
                 [](TrainConfig&, Pending& pending, const toml::node& n, const std::string& where) {
                   const auto* s = n.as_string();
                   if (!s) bad(where, "expected a string such as \"unif(0, 2)\"");
                   pending.alpha_dist = s->get();
                 },
                 [](const TrainConfig& c) {
                   return "\"" +
                          (c.sac.mode == AlphaMode::kSampled ? format_alpha_dist(c.sac.alpha)
                                                             : std::string("unif(0, 2)")) +
                          "\"";
                 }});
    k.push_back(number_key_at<std::size_t>(
        "sac.proj_grid", "grid points M of Proj([0, c])",
        [](TrainConfig& c) -> std::size_t& { return c.sac.alpha.grid; }, 2, 100000));
    k.push_back({"sac.alpha_per_sample", "bool",
                 "MAS: one alpha per sample instead of per minibatch",
                 [](TrainConfig& c, Pending&, const toml::node& n, const std::string& where) {
                   const auto* b = n.as_boolean();
                   if (!b) bad(where, "expected true or false");
                   c.sac.alpha_per_sample = b->get();
                 },
                 [](const TrainConfig& c) {
                   return std::string(c.sac.alpha_per_sample ? "true" : "false");
                 }});
    k.push_back(string_key(
        "sac.alpha_input", "MAS's alpha feature: log (log(alpha + 0.01)) or linear",
        {"log", "linear"},
        [](TrainConfig& c, const std::string& v) {
          c.sac.conditioning.input = v == "log" ? nn::AlphaInput::kLog : nn::AlphaInput::kLinear;
        },
        [](const TrainConfig& c) {
          return std::string(c.sac.conditioning.input == nn::AlphaInput::kLinear ? "linear"
                                                                                 : "log");
        }));
    k.push_back(string_key(
        "sac.precision",
        "dense products: fp32, or bf16 (bf16 operands, fp32 accumulation; fp32 where the CPU lacks "
        "AVX512_BF16)",
        {"fp32", "bf16"},
        [](TrainConfig& c, const std::string& v) {
          c.sac.precision = v == "bf16" ? nn::Precision::kBf16 : nn::Precision::kFp32;
        },
        [](const TrainConfig& c) { return std::string(nn::precision_name(c.sac.precision)); }));
    k.push_back(number_key_at<float>(
        "sac.alpha_log_eps", "MAS's log feature: log(alpha + eps)",
        [](TrainConfig& c) -> float& { return c.sac.conditioning.eps; }, 1e-6, 10));
    k.push_back(number_key_at<float>(
        "sac.log_std_min", "lower bound of the policy's log-std",
        [](TrainConfig& c) -> float& { return c.sac.log_std.lo; }, -100, 100));
    k.push_back(number_key_at<float>(
        "sac.log_std_max", "upper bound of the policy's log-std",
        [](TrainConfig& c) -> float& { return c.sac.log_std.hi; }, -100, 100));
    return k;
  }();
  return all;
}

void apply(TrainConfig& c, Pending& pending, const std::string& name, const toml::node& value,
           const std::string& where) {
  for (const Key& k : keys())
    if (k.name == name) return k.set(c, pending, value, where);
  // In an environment's section, the keys of that environment; elsewhere every key.
  const std::string section = name.substr(0, name.find('.'));
  const std::vector<std::string> envs = env::env_names();
  const bool env_section = std::find(envs.begin(), envs.end(), section) != envs.end();
  std::vector<std::string> names;
  for (const Key& k : keys())
    if (!env_section || k.name.starts_with(section + ".")) names.push_back(k.name);
  if (env_section)
    bad(where, fmt::format("unknown key '{}'; the keys of {}: {}", name, section,
                           names.empty() ? std::string("(none)")
                                         : fmt::format("{}", fmt::join(names, ", "))));
  bad(where, fmt::format("unknown key '{}'; known keys: {}", name, fmt::join(names, ", ")));
}

void walk(TrainConfig& c, Pending& pending, const toml::table& t, const std::string& prefix,
          const std::string& source) {
  for (const auto& [k, v] : t) {
    const std::string name =
        prefix.empty() ? std::string(k.str()) : prefix + "." + std::string(k.str());
    if (const auto* sub = v.as_table()) {
      if (!prefix.empty())
        bad(source, fmt::format("'{}': tables nest one level ([section] key = value)", name));
      walk(c, pending, *sub, name, source);
    } else {
      if (prefix.empty())
        bad(source, fmt::format("'{}' must sit in a section such as [run] or [sac]", name));
      apply(c, pending, name, v, source + ": " + name);
    }
  }
}

}  // namespace

namespace {

// A parameter of sac.alpha_dist: a finite number in [lo, hi].
float dist_param(const std::string& text, const std::string& word, const char* what, double lo,
                 double hi) {
  char* stop = nullptr;
  errno = 0;
  const double v = std::strtod(word.c_str(), &stop);
  if (stop != word.c_str() + word.size() || word.empty())
    throw std::invalid_argument(
        fmt::format("sac.alpha_dist: \"{}\": {} \"{}\" is not a number", text, what, word));
  if (errno == ERANGE || !(v >= lo && v <= hi))
    throw std::invalid_argument(fmt::format(
        "sac.alpha_dist: \"{}\": {} must be in [{}, {}], got {}", text, what, lo, hi, word));
  return static_cast<float>(v);
}

}  // namespace

AlphaDistSpec parse_alpha_dist(const std::string& text, std::size_t proj_grid) {
  // mix(p, P): a share p of exact zeros over any other form.
  static const std::regex mix(R"(\s*mix\s*\(\s*([-+0-9.eE]+)\s*,(.*)\)\s*)");
  std::smatch mm;
  if (std::regex_match(text, mm, mix)) {
    const std::string inner = mm[2];
    if (inner.find("mix") != std::string::npos)
      throw std::invalid_argument(fmt::format("sac.alpha_dist: \"{}\" nests mix()", text));
    AlphaDistSpec s = parse_alpha_dist(inner, proj_grid);
    s.zero_share = dist_param(text, mm[1], "mix's share of zeros", 0, 1);
    s.validate();
    return s;
  }
  static const std::regex pattern(
      R"(\s*(unif|gamma|proj|fixed)\s*\(\s*([-+0-9.eE]+)\s*(?:,\s*([-+0-9.eE]+)\s*)?\)\s*)");
  std::smatch m;
  if (!std::regex_match(text, m, pattern))
    throw std::invalid_argument(
        fmt::format("sac.alpha_dist: cannot read \"{}\"; write unif(lo, hi), gamma(k, theta), "
                    "proj(c), fixed(a) or mix(p, any of those)",
                    text));
  const std::string kind = m[1];
  const bool two = m[3].matched;
  if ((kind == "unif" || kind == "gamma") != two)
    throw std::invalid_argument(
        fmt::format("sac.alpha_dist: \"{}\" has the wrong number of parameters", text));
  // Alphas as large as sac.alpha allows; gamma's shape (a count) to 1000.
  const bool gamma = kind == "gamma";
  const float x =
      dist_param(text, m[2], gamma ? "the shape k" : "alpha", 0, gamma ? 1e3 : kMaxAlpha);
  const float y =
      two ? dist_param(text, m[3], gamma ? "the scale theta" : "alpha", 0, kMaxAlpha) : 0.0f;
  if (gamma && double(x) * double(y) > kMaxAlpha)
    throw std::invalid_argument(
        fmt::format("sac.alpha_dist: \"{}\": the mean k theta must be <= {}", text, kMaxAlpha));
  AlphaDistSpec s;
  s.grid = proj_grid;
  if (kind == "unif") s = {AlphaKind::kUniform, x, y, proj_grid};
  if (kind == "gamma") s = {AlphaKind::kGamma, x, y, proj_grid};
  if (kind == "proj") s = {AlphaKind::kProjection, 0.0f, x, proj_grid};
  if (kind == "fixed") s = {AlphaKind::kFixed, x, 0.0f, proj_grid};
  s.validate();
  return s;
}

std::string format_alpha_dist(const AlphaDistSpec& s) {
  if (s.zero_share > 0.0f) {
    AlphaDistSpec base = s;
    base.zero_share = 0.0f;
    return fmt::format("mix({}, {})", s.zero_share, format_alpha_dist(base));
  }
  switch (s.kind) {
    case AlphaKind::kFixed:
      return fmt::format("fixed({})", s.a);
    case AlphaKind::kUniform:
      return fmt::format("unif({}, {})", s.a, s.b);
    case AlphaKind::kGamma:
      return fmt::format("gamma({}, {})", s.a, s.b);
    case AlphaKind::kProjection:
      return fmt::format("proj({})", s.b);
  }
  return "";
}

namespace {

// Keys the run's algorithm does not read are refused where they differ from their defaults
// (config.toml records every key, the unused ones at their defaults): a setting that changes
// nothing is a mistake the user should hear of, not a value the recorded config misstates.
void refuse_unused_keys(const TrainConfig& c, const Pending& pending, const std::string& source) {
  const TrainConfig defaults;
  const Pending raw_defaults;
  const char* algo = algo_name(c.sac.mode).display;
  const bool mas = c.sac.mode == AlphaMode::kSampled;
  const bool proj = mas && c.sac.alpha.kind == AlphaKind::kProjection;
  auto refuse = [&](const char* key, bool changed, const char* who_reads_it) {
    if (changed)
      bad(source, fmt::format("{} is set, but {} does not use it ({}); remove it", key, algo,
                              who_reads_it));
  };
  if (mas) {
    refuse("sac.alpha", pending.alpha != raw_defaults.alpha,
           "SACV0's fixed and SACV1's initial alpha; MAS samples alpha from sac.alpha_dist");
  } else {
    // Read as MAS would read it, so that a malformed one is named for what it is.
    const AlphaDistSpec given = parse_alpha_dist(pending.alpha_dist, c.sac.alpha.grid);
    const AlphaDistSpec standard = parse_alpha_dist(raw_defaults.alpha_dist, c.sac.alpha.grid);
    refuse("sac.alpha_dist", given.describe() != standard.describe(),
           "MAS's distribution of alpha");
    refuse("sac.alpha_per_sample", c.sac.alpha_per_sample != defaults.sac.alpha_per_sample,
           "MAS's one alpha per sample");
    refuse("sac.alpha_input", c.sac.conditioning.input != defaults.sac.conditioning.input,
           "MAS's alpha feature");
    refuse("sac.alpha_log_eps", c.sac.conditioning.eps != defaults.sac.conditioning.eps,
           "MAS's alpha feature");
  }
  if (c.sac.mode != AlphaMode::kLearned) {
    refuse("sac.alpha_lr", c.sac.alpha_lr != defaults.sac.alpha_lr, "SACV1's learned alpha");
    refuse("sac.target_entropy_offset",
           c.sac.target_entropy_offset != defaults.sac.target_entropy_offset,
           "SACV1's entropy target");
  }
  if (!proj) {
    refuse("sac.proj_grid", c.sac.alpha.grid != defaults.sac.alpha.grid, "MAS's Proj");
    refuse("proj.refresh_every", c.proj_refresh_every != defaults.proj_refresh_every, "MAS's Proj");
    refuse("proj.fit_steps", c.proj_fit_steps != defaults.proj_fit_steps, "MAS's Proj");
    refuse("proj.pairs", c.proj_pairs != defaults.proj_pairs, "MAS's Proj");
  }
}

}  // namespace

TrainConfig parse_config(std::string_view text, const std::vector<std::string>& overrides,
                         const std::string& source) {
  TrainConfig c;
  Pending pending;
  toml::table table;
  try {
    table = toml::parse(text, source);
  } catch (const toml::parse_error& e) {
    bad(source, fmt::format("line {}: {}", e.source().begin.line, e.description()));
  }
  walk(c, pending, table, "", source);
  for (const std::string& o : overrides) {
    const auto eq = o.find('=');
    if (eq == std::string::npos || eq == 0)
      bad("--set " + o, "expected section.key=value, e.g. run.seed=3");
    const std::string name = o.substr(0, eq), value = o.substr(eq + 1);
    if (value.find_first_of("\n\r") != std::string::npos)
      bad("--set " + name, "a value is one line; this one holds a line break");
    toml::table one;
    try {
      one = toml::parse("v = " + value);
    } catch (const toml::parse_error& e) {
      // Bare text is a string (--set sac.algo=mas, --set sac.alpha_dist='unif(0, 1)'); what
      // starts like a number, a list or a quoted string was meant as one.
      const bool bare =
          !value.empty() &&
          std::string_view("+-.0123456789[{\"'").find(value.front()) == std::string_view::npos;
      if (!bare) bad("--set " + name, fmt::format("cannot read {}: {}", value, e.description()));
      std::string quoted;
      for (char ch : value) {
        if (ch == '"' || ch == '\\') quoted += '\\';
        quoted += ch;
      }
      try {
        one = toml::parse("v = \"" + quoted + "\"");
      } catch (const toml::parse_error& again) {
        bad("--set " + name,
            fmt::format("cannot read {} as a string: {}", value, again.description()));
      }
    }
    if (one.size() != 1) bad("--set " + name, "takes one value");
    apply(c, pending, name, *one.get("v"), "--set " + name);
  }
  if (c.sac.mode == AlphaMode::kSampled) {
    c.sac.alpha = parse_alpha_dist(pending.alpha_dist, c.sac.alpha.grid);
  } else {
    c.sac.alpha = {AlphaKind::kFixed, pending.alpha, 0.0f, c.sac.alpha.grid};
  }
  refuse_unused_keys(c, pending, source);
  if (!(c.sac.log_std.lo < c.sac.log_std.hi))
    bad(source, fmt::format("sac.log_std_min ({}) must be below sac.log_std_max ({})",
                            c.sac.log_std.lo, c.sac.log_std.hi));
  c.validate();
  SacConfig probe = c.sac;
  probe.obs_dim = probe.act_dim = 1;
  probe.validate();
  return c;
}

TrainConfig load_config(const std::filesystem::path& file,
                        const std::vector<std::string>& overrides) {
  if (std::filesystem::is_directory(file))
    throw std::invalid_argument(fmt::format(
        "config {} is a folder; train takes one .toml file (sweep --config takes a folder)",
        file.string()));
  std::string text;
  try {
    text = io::read_file(file, kMaxConfigBytes);
  } catch (const std::runtime_error& e) {
    throw std::invalid_argument(fmt::format("config: {}", e.what()));
  }
  try {
    if (toml::parse(text, file.string()).empty())
      throw std::invalid_argument(
          fmt::format("config {} sets no key (an empty file?); a config names at least run.env",
                      file.string()));
  } catch (const toml::parse_error&) {
    // parse_config reports it with the line
  }
  return parse_config(text, overrides, file.string());
}

std::vector<std::string> config_differences(const TrainConfig& a, const TrainConfig& b) {
  std::vector<std::string> diff;
  for (const Key& k : keys()) {
    const std::string va = k.get(a), vb = k.get(b);
    if (va != vb) diff.push_back(fmt::format("{}: {} -> {}", k.name, va, vb));
  }
  return diff;
}

std::string to_toml(const TrainConfig& c) {
  std::string out, section;
  for (const Key& k : keys()) {
    const std::string s = k.name.substr(0, k.name.find('.'));
    if (s != section) {
      out += (section.empty() ? "" : "\n") + fmt::format("[{}]\n", s);
      section = s;
    }
    out += fmt::format("{} = {}\n", k.name.substr(k.name.find('.') + 1), k.get(c));
  }
  return out;
}

std::vector<std::string> config_key_docs() {
  const TrainConfig defaults;
  std::vector<std::string> lines;
  for (const Key& k : keys())
    lines.push_back(fmt::format("{:<28} {:<13} {:<14} {}", k.name, k.type, k.get(defaults), k.doc));
  return lines;
}

}  // namespace mas
