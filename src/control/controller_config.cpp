#include "terrafe/control/controller_config.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdint>
#include <set>
#include <sstream>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <vector>

#include <fmt/format.h>
#include <yaml-cpp/yaml.h>

#include "terrafe/core/error.h"
#include "terrafe/core/file_io.h"
#include "terrafe/core/yaml.h"

namespace terrafe::control {
namespace {

std::string Where(const std::string& source, const YAML::Node& node) {
  const auto mark = node.Mark();
  return mark.line >= 0 ? fmt::format("{}:{}", source, mark.line + 1) : source;
}

// One YAML mapping: typed reads of named keys; Finish() rejects the keys nobody read.
class Section {
 public:
  Section(const YAML::Node& node, std::string path, const std::string& source)
      : node_(node), path_(std::move(path)), source_(source) {
    if (node_ && !node_.IsNull() && !node_.IsMap()) Fail(node_, "must be a mapping of key: value");
  }

  template <typename T>
  void Read(const std::string& key, T* value) {
    known_.push_back(key);
    if (!node_ || node_.IsNull()) return;
    const YAML::Node& n = node_;  // const: reading a missing key must not insert it
    const YAML::Node v = n[key];
    if (!v) return;
    if (!v.IsScalar()) Fail(v, "key '" + Key(key) + "' must be a single value");
    if constexpr (!std::is_same_v<T, std::string>) {
      if (IsQuotedYamlScalar(v))
        Fail(v, "key '" + Key(key) + "': '" + v.Scalar() + "' is quoted (a string), not " + TypeName<T>());
    }
    try {
      *value = v.as<T>();
    } catch (const YAML::Exception&) {
      Fail(v, "key '" + Key(key) + "': '" + v.Scalar() + "' is not " + TypeName<T>());
    }
  }

  // A nested mapping (may be absent).
  YAML::Node Child(const std::string& key) {
    known_.push_back(key);
    if (!node_ || node_.IsNull()) return YAML::Node();
    const YAML::Node& n = node_;
    return n[key];
  }

  std::string Key(const std::string& key) const { return path_.empty() ? key : path_ + "." + key; }

  void Finish() const {
    if (!node_ || !node_.IsMap()) return;
    for (const auto& entry : node_) {
      const std::string key = entry.first.Scalar();
      if (std::find(known_.begin(), known_.end(), key) == known_.end()) {
        std::string list;
        for (const auto& k : known_) list += (list.empty() ? "" : ", ") + k;
        Fail(entry.first, "unknown key '" + Key(key) + "' (known: " + list + ")");
      }
    }
  }

  [[noreturn]] void Fail(const YAML::Node& at, const std::string& message) const {
    throw OptionsError(Where(source_, at) + ": " + message);
  }

 private:
  template <typename T>
  static std::string TypeName() {
    if constexpr (std::is_same_v<T, bool>) return "true or false";
    if constexpr (std::is_integral_v<T>) return "an integer";
    if constexpr (std::is_floating_point_v<T>) return "a number";
    return "a string";
  }

  YAML::Node node_;
  std::string path_;
  const std::string& source_;
  std::vector<std::string> known_;
};

// A YAML scalar as the JSON value a critic reads (bool, integer, number or string; a
// quoted scalar is a string).
nlohmann::json ScalarToJson(const YAML::Node& v) {
  if (IsQuotedYamlScalar(v)) return v.Scalar();
  bool b;
  if (YAML::convert<bool>::decode(v, b)) return b;
  long long i;
  if (YAML::convert<long long>::decode(v, i)) return i;
  double d;
  if (YAML::convert<double>::decode(v, d)) return d;
  return v.Scalar();
}

void ReadCritics(const YAML::Node& node, const std::string& source, nlohmann::json* critics) {
  if (!node || node.IsNull()) return;
  if (!node.IsMap()) {
    throw OptionsError(Where(source, node) + ": 'critics' must map critic names to {weight, enabled, ...}");
  }
  nlohmann::json& list = (*critics)["critics"];
  for (const auto& entry : node) {
    const std::string name = entry.first.Scalar();
    const YAML::Node& body = entry.second;
    if (!body.IsNull() && !body.IsMap()) {
      throw OptionsError(Where(source, body) + ": critic '" + name + "' must be a mapping (weight, enabled, ...)");
    }
    nlohmann::json* target = nullptr;
    for (auto& critic : list) {
      if (critic.value("name", "") == name) target = &critic;
    }
    if (target == nullptr) {
      list.push_back({{"name", name}});
      target = &list.back();
    }
    for (const auto& kv : body) {
      if (!kv.second.IsScalar()) {
        throw OptionsError(Where(source, kv.second) + ": critics." + name + "." + kv.first.Scalar() +
                           " must be a single value");
      }
      (*target)[kv.first.Scalar()] = ScalarToJson(kv.second);
    }
    // Validate this critic here, so that the error points at its line.
    try {
      (void)CriticSet::FromJson({{"critics", {*target}}});
    } catch (const std::exception& e) {
      throw OptionsError(Where(source, entry.first) + ": critics." + name + ": " + e.what());
    }
  }
}

template <typename Enum, typename Parse>
void ReadEnum(Section& s, const std::string& key, Enum* value, Parse parse, const std::string& current,
              const YAML::Node& parent) {
  std::string name = current;
  s.Read(key, &name);
  try {
    *value = parse(name);
  } catch (const std::invalid_argument& e) {
    s.Fail(parent[key] ? parent[key] : parent, "key '" + s.Key(key) + "': " + e.what());
  }
}

Threading ParseThreading(const std::string& name) {
  if (name == "partition") return Threading::kPartitionSamples;
  if (name == "openmp") return Threading::kOneDnnOpenMp;
  throw std::invalid_argument("unknown threading '" + name + "' (accepted: partition, openmp)");
}
std::string ThreadingName(Threading t) { return t == Threading::kPartitionSamples ? "partition" : "openmp"; }

// Shortest text that reads back to the same value (floats stored as double print as floats).
std::string Number(double v) {
  if (std::isinf(v)) return v > 0 ? ".inf" : "-.inf";
  if (std::isnan(v)) return ".nan";
  const float f = static_cast<float>(v);
  std::string out = static_cast<double>(f) == v ? fmt::format("{}", f) : fmt::format("{}", v);
  return out;
}
std::string Bool(bool b) { return b ? "true" : "false"; }

std::string JsonScalar(const nlohmann::json& v) {
  if (v.is_boolean()) return Bool(v.get<bool>());
  if (v.is_number_integer()) return std::to_string(v.get<long long>());
  if (v.is_number()) return Number(v.get<double>());
  return v.get<std::string>();
}

}  // namespace

ControllerConfig ParseControllerConfig(const std::string& yaml, const std::string& source,
                                       const ControllerConfig& base) {
  YAML::Node root;
  try {
    root = ParseYamlStrictly(yaml, source);
  } catch (const InputError& e) {
    throw OptionsError(e.what());  // this file's errors are option errors, whichever the check
  }
  ControllerConfig c = base;
  Section top(root, "", source);
  {
    const YAML::Node node = top.Child("controller");
    Section s(node, "controller", source);
    MppiOptions& m = c.mppi;
    s.Read("batch_size", &m.num_samples);
    s.Read("time_steps", &m.horizon);
    s.Read("model_dt_s", &m.dt_s);
    s.Read("iteration_count", &m.num_iterations);
    s.Read("temperature", &m.temperature);
    s.Read("gamma", &m.control_cost_gamma);
    s.Read("vx_std_mps", &m.noise_std[kVCmd]);
    s.Read("wz_std_radps", &m.noise_std[kWCmd]);
    s.Read("zero_mean_fraction", &m.zero_mean_fraction);
    s.Read("savgol_window", &m.savgol_window);
    s.Read("savgol_order", &m.savgol_order);
    s.Read("vx_min_mps", &m.v_min_mps);
    s.Read("vx_max_mps", &m.v_max_mps);
    s.Read("wz_max_radps", &m.w_max_radps);
    s.Read("ax_max_mps2", &m.v_rate_max_mps2);
    s.Read("az_max_radps2", &m.w_rate_max_radps2);
    s.Read("seed", &m.seed);
    s.Finish();
  }
  {
    const YAML::Node node = top.Child("rollout");
    Section s(node, "rollout", source);
    RolloutEngineOptions& e = c.engine;
    ReadEnum(s, "precision", &e.precision, ParsePrecision, ToString(e.precision), node);
    s.Read("num_threads", &e.num_threads);
    s.Read("max_samples", &e.max_samples);
    ReadEnum(s, "threading", &e.threading, ParseThreading, ThreadingName(e.threading), node);
    s.Read("fused_input_layer", &e.fused_input_layer);
    s.Read("amx_input_layer", &e.amx_input_layer);
    s.Read("reference", &c.reference_rollout);
    s.Finish();
  }
  ReadCritics(top.Child("critics"), source, &c.critics);
  {
    const YAML::Node node = top.Child("adaptation");
    Section s(node, "adaptation", source);
    adapt::AdaptationOptions& a = c.adaptation;
    s.Read("enabled", &c.adapt_online);
    s.Read("max_gap_periods", &c.adapt_max_gap_periods);
    ReadEnum(s, "method", &a.method, adapt::ParseEstimatorMethod, adapt::ToString(a.method), node);
    s.Read("ridge_lambda", &a.ridge_lambda);
    s.Read("window_size", &a.window_size);
    s.Read("refresh_interval", &a.refresh_interval);
    s.Read("forgetting", &a.forgetting);
    s.Read("min_effective_samples", &a.min_effective_samples);
    s.Read("min_eigenvalue", &a.min_eigenvalue);
    ReadEnum(s, "low_excitation", &a.low_excitation, adapt::ParseLowExcitationPolicy,
             adapt::ToString(a.low_excitation), node);
    s.Read("max_coefficient_deviation", &a.max_coefficient_deviation);
    s.Read("alarm_retain", &a.alarm_retain);
    s.Read("max_onset_samples", &a.max_onset_samples);
    s.Read("alarm_refractory_samples", &a.alarm_refractory_samples);
    {
      Section d(s.Child("change_detection"), "adaptation.change_detection", source);
      adapt::ChangeDetectorOptions& cd = a.change_detection;
      d.Read("enabled", &cd.enabled);
      d.Read("drift", &cd.drift);
      d.Read("threshold", &cd.threshold);
      d.Read("clip", &cd.clip);
      d.Read("variance_forgetting", &cd.variance_forgetting);
      d.Read("warmup_samples", &cd.warmup_samples);
      d.Read("min_variance", &cd.min_variance);
      d.Finish();
    }
    s.Finish();
  }
  {
    Section s(top.Child("uncertainty"), "uncertainty", source);
    UncertaintyOptions& u = c.uncertainty;
    s.Read("clearance_sigmas", &u.clearance_sigmas);
    s.Read("perturbation", &u.perturbation);
    s.Read("max_inflation_m", &u.max_inflation_m);
    s.Finish();
  }
  {
    Section s(top.Child("recovery"), "recovery", source);
    RecoveryOptions& r = c.recovery;
    s.Read("enabled", &r.enabled);
    s.Read("backoff_speed_mps", &r.backoff_speed_mps);
    s.Read("backoff_time_s", &r.backoff_time_s);
    s.Read("stuck_time_s", &r.stuck_time_s);
    s.Read("stuck_distance_m", &r.stuck_distance_m);
    s.Read("rate_limit_mps2", &r.rate_limit_mps2);
    s.Finish();
  }
  top.Finish();
  std::string error;
  if (!c.IsValid(&error)) throw OptionsError(source + ": " + error);
  return c;
}

namespace {

// ParseControllerConfig's "<file>:<line>: reason" (or "<file>: reason") as the InputError
// of that file and line, with the same text.
InputError InFile(const std::string& file, const std::string& message) {
  if (message.rfind(file + ":", 0) != 0) return InputError(file, 0, "", message);
  std::size_t end = file.size() + 1;
  while (end < message.size() && std::isdigit(static_cast<unsigned char>(message[end]))) ++end;
  if (end > file.size() + 1 && message.compare(end, 2, ": ") == 0) {
    return InputError(file, std::stoul(message.substr(file.size() + 1, end - file.size() - 1)), "",
                      message.substr(end + 2));
  }
  return InputError(file, 0, "", message.compare(file.size(), 2, ": ") == 0 ? message.substr(file.size() + 2)
                                                                              : message.substr(file.size() + 1));
}

}  // namespace

ControllerConfig LoadControllerConfig(const std::filesystem::path& file, const ControllerConfig& base) {
  const std::string name = file.string();
  // Bounded before parsing: yaml-cpp holds a file in nodes many times its size, and a
  // device such as /dev/zero never ends.
  const std::string text = ReadFileAtMost(file, kMaxControllerConfigBytes, "a controller config");
  try {
    return ParseControllerConfig(text, name, base);
  } catch (const OptionsError& e) {
    // The content of an input file, not a flag: exit status 1 in the CLI.
    throw InFile(name, e.what());
  }
}

std::string ToYaml(const ControllerConfig& c) {
  std::ostringstream out;
  const MppiOptions& m = c.mppi;
  out << "# terrafe controller configuration (effective values; format: configs/controller.yaml)\n";
  out << "controller:\n"
      << "  batch_size: " << m.num_samples << "\n"
      << "  time_steps: " << m.horizon << "\n"
      << "  model_dt_s: " << Number(m.dt_s) << "\n"
      << "  iteration_count: " << m.num_iterations << "\n"
      << "  temperature: " << Number(m.temperature) << "\n"
      << "  gamma: " << Number(m.control_cost_gamma) << "\n"
      << "  vx_std_mps: " << Number(m.noise_std[kVCmd]) << "\n"
      << "  wz_std_radps: " << Number(m.noise_std[kWCmd]) << "\n"
      << "  zero_mean_fraction: " << Number(m.zero_mean_fraction) << "\n"
      << "  savgol_window: " << m.savgol_window << "\n"
      << "  savgol_order: " << m.savgol_order << "\n"
      << "  vx_min_mps: " << Number(m.v_min_mps) << "\n"
      << "  vx_max_mps: " << Number(m.v_max_mps) << "\n"
      << "  wz_max_radps: " << Number(m.w_max_radps) << "\n"
      << "  ax_max_mps2: " << Number(m.v_rate_max_mps2) << "\n"
      << "  az_max_radps2: " << Number(m.w_rate_max_radps2) << "\n"
      << "  seed: " << m.seed << "\n";
  const RolloutEngineOptions& e = c.engine;
  out << "rollout:\n"
      << "  precision: " << ToString(e.precision) << "\n"
      << "  num_threads: " << e.num_threads << "\n"
      << "  max_samples: " << e.max_samples << "\n"
      << "  threading: " << ThreadingName(e.threading) << "\n"
      << "  fused_input_layer: " << Bool(e.fused_input_layer) << "\n"
      << "  amx_input_layer: " << Bool(e.amx_input_layer) << "\n"
      << "  reference: " << Bool(c.reference_rollout) << "\n";
  out << "critics:\n";
  const nlohmann::json critics = CriticSet::FromJson(c.critics).ToJson();
  for (const auto& critic : critics["critics"]) {
    out << "  " << critic["name"].get<std::string>() << ":\n";
    for (const auto& [key, value] : critic.items()) {
      if (key != "name") out << "    " << key << ": " << JsonScalar(value) << "\n";
    }
  }
  const adapt::AdaptationOptions& a = c.adaptation;
  const adapt::ChangeDetectorOptions& cd = a.change_detection;
  out << "adaptation:\n"
      << "  enabled: " << Bool(c.adapt_online) << "\n"
      << "  max_gap_periods: " << Number(c.adapt_max_gap_periods) << "\n"
      << "  method: " << adapt::ToString(a.method) << "\n"
      << "  ridge_lambda: " << Number(a.ridge_lambda) << "\n"
      << "  window_size: " << a.window_size << "\n"
      << "  refresh_interval: " << a.refresh_interval << "\n"
      << "  forgetting: " << Number(a.forgetting) << "\n"
      << "  min_effective_samples: " << Number(a.min_effective_samples) << "\n"
      << "  min_eigenvalue: " << Number(a.min_eigenvalue) << "\n"
      << "  low_excitation: " << adapt::ToString(a.low_excitation) << "\n"
      << "  max_coefficient_deviation: " << Number(a.max_coefficient_deviation) << "\n"
      << "  alarm_retain: " << Number(a.alarm_retain) << "\n"
      << "  max_onset_samples: " << a.max_onset_samples << "\n"
      << "  alarm_refractory_samples: " << a.alarm_refractory_samples << "\n"
      << "  change_detection:\n"
      << "    enabled: " << Bool(cd.enabled) << "\n"
      << "    drift: " << Number(cd.drift) << "\n"
      << "    threshold: " << Number(cd.threshold) << "\n"
      << "    clip: " << Number(cd.clip) << "\n"
      << "    variance_forgetting: " << Number(cd.variance_forgetting) << "\n"
      << "    warmup_samples: " << cd.warmup_samples << "\n"
      << "    min_variance: " << Number(cd.min_variance) << "\n";
  const UncertaintyOptions& u = c.uncertainty;
  out << "uncertainty:\n"
      << "  clearance_sigmas: " << Number(u.clearance_sigmas) << "\n"
      << "  perturbation: " << Number(u.perturbation) << "\n"
      << "  max_inflation_m: " << Number(u.max_inflation_m) << "\n";
  const RecoveryOptions& r = c.recovery;
  out << "recovery:\n"
      << "  enabled: " << Bool(r.enabled) << "\n"
      << "  backoff_speed_mps: " << Number(r.backoff_speed_mps) << "\n"
      << "  backoff_time_s: " << Number(r.backoff_time_s) << "\n"
      << "  stuck_time_s: " << Number(r.stuck_time_s) << "\n"
      << "  stuck_distance_m: " << Number(r.stuck_distance_m) << "\n"
      << "  rate_limit_mps2: " << Number(r.rate_limit_mps2) << "\n";
  return out.str();
}

}  // namespace terrafe::control
