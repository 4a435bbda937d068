#include "terrafe/models/model_config.h"

#include <cstdint>
#include <stdexcept>

#include <nlohmann/json.hpp>

#include "terrafe/core/options.h"

namespace terrafe::models {

ModelConfig ModelConfig::PaperFunctionEncoder() { return ModelConfig{}; }

ModelConfig ModelConfig::PaperNeuralOde() {
  ModelConfig config;
  config.kind = ModelKind::kNeuralOde;
  config.num_bases = 1;
  config.hidden = {362, 362};
  return config;
}

bool ModelConfig::IsValid(std::string* error) const {
  OptionsChecker check("ModelConfig");
  check.Require(num_bases >= 1 && num_bases <= kMaxBases, "num_bases", num_bases,
                "must be in [1, " + std::to_string(kMaxBases) + "]");
  check.Require(kind != ModelKind::kNeuralOde || num_bases == 1, "num_bases", num_bases,
                "must be 1 for a neural ODE");
  check.Require(!hidden.empty() && hidden.size() <= static_cast<std::size_t>(kMaxHiddenLayers), "hidden",
                hidden.size(), "needs 1 to " + std::to_string(kMaxHiddenLayers) + " hidden layers");
  for (std::size_t i = 0; i < hidden.size(); ++i) {
    check.Require(hidden[i] >= 1 && hidden[i] <= kMaxWidth, "hidden[" + std::to_string(i) + "]", hidden[i],
                  "must be in [1, " + std::to_string(kMaxWidth) + "]");
  }
  check.Require(!residual || kind == ModelKind::kFunctionEncoder, "residual", residual,
                "is for a function encoder (fe-res), not a neural ODE");
  check.Require(ridge_lambda >= 0.0 && ridge_lambda < 1e6, "ridge_lambda", ridge_lambda, "must be in [0, 1e6)");
  return check.Finish(error);
}

long ModelConfig::ParametersPerBasis() const {
  long total = 0;
  int in = kInputDim;
  for (int width : hidden) {
    total += static_cast<long>(in) * width + width;
    in = width;
  }
  total += static_cast<long>(in) * kOutputDim + kOutputDim;
  return total;
}

std::string ToString(ModelKind kind) { return kind == ModelKind::kNeuralOde ? "node" : "fe"; }

std::string ModelName(const ModelConfig& config) {
  return config.residual ? "fe-res" : ToString(config.kind);
}

std::string ToString(Activation activation) {
  switch (activation) {
    case Activation::kRelu: return "relu";
    case Activation::kTanh: return "tanh";
    case Activation::kSilu: return "silu";
  }
  return "?";
}

std::string ToString(Integrator integrator) { return integrator == Integrator::kRk4 ? "rk4" : "euler"; }

ModelKind ParseModelKind(const std::string& name) {
  if (name == "fe" || name == "function_encoder") return ModelKind::kFunctionEncoder;
  if (name == "node" || name == "neural_ode") return ModelKind::kNeuralOde;
  throw std::invalid_argument("unknown model kind '" + name + "' (expected fe or node)");
}

Activation ParseActivation(const std::string& name) {
  if (name == "relu") return Activation::kRelu;
  if (name == "tanh") return Activation::kTanh;
  if (name == "silu") return Activation::kSilu;
  throw std::invalid_argument("unknown activation '" + name + "' (expected relu, tanh or silu)");
}

Integrator ParseIntegrator(const std::string& name) {
  if (name == "rk4") return Integrator::kRk4;
  if (name == "euler") return Integrator::kEuler;
  throw std::invalid_argument("unknown integrator '" + name + "' (expected rk4 or euler)");
}

void to_json(nlohmann::json& j, const ModelConfig& config) {
  j = nlohmann::json{{"kind", ToString(config.kind)},
                     {"num_bases", config.num_bases},
                     {"hidden", config.hidden},
                     {"activation", ToString(config.activation)},
                     {"integrator", ToString(config.integrator)},
                     {"ridge_lambda", config.ridge_lambda}};
  if (config.residual) j["residual"] = true;
}

namespace {

// An integer JSON value in [min, max], checked as a JSON number before converting
// (8.9e22 or 1e300 must not reach a float-to-int conversion).
int BoundedInt(const nlohmann::json& value, const std::string& field, int min, int max) {
  const std::string rule = "must be an integer in [" + std::to_string(min) + ", " + std::to_string(max) + "]";
  bool in_range = false;
  if (value.is_number_unsigned()) {
    const std::uint64_t v = value.get<std::uint64_t>();
    in_range = v <= static_cast<std::uint64_t>(max) && static_cast<std::int64_t>(v) >= min;
  } else if (value.is_number_integer()) {
    const std::int64_t v = value.get<std::int64_t>();
    in_range = v >= min && v <= max;
  }
  if (!in_range) throw std::invalid_argument("field '" + field + "' = " + value.dump() + ": " + rule);
  return value.get<int>();
}

std::string String(const nlohmann::json& value, const std::string& field) {
  if (!value.is_string()) throw std::invalid_argument("field '" + field + "' = " + value.dump() + ": must be a string");
  return value.get<std::string>();
}

}  // namespace

void from_json(const nlohmann::json& j, ModelConfig& config) {
  if (!j.is_object()) throw std::invalid_argument("model config must be a JSON object");
  for (const auto& [key, value] : j.items()) {
    if (key == "kind") {
      config.kind = ParseModelKind(String(value, key));
    } else if (key == "num_bases") {
      config.num_bases = BoundedInt(value, key, 1, ModelConfig::kMaxBases);
    } else if (key == "hidden") {
      if (!value.is_array() || value.empty() || value.size() > static_cast<std::size_t>(ModelConfig::kMaxHiddenLayers)) {
        throw std::invalid_argument("field 'hidden' = " + value.dump().substr(0, 80) + ": must be an array of 1 to " +
                                    std::to_string(ModelConfig::kMaxHiddenLayers) + " widths");
      }
      std::vector<int> hidden;
      for (std::size_t i = 0; i < value.size(); ++i) {
        hidden.push_back(BoundedInt(value[i], "hidden[" + std::to_string(i) + "]", 1, ModelConfig::kMaxWidth));
      }
      config.hidden = std::move(hidden);
    } else if (key == "activation") {
      config.activation = ParseActivation(String(value, key));
    } else if (key == "integrator") {
      config.integrator = ParseIntegrator(String(value, key));
    } else if (key == "ridge_lambda") {
      if (!value.is_number()) throw std::invalid_argument("field 'ridge_lambda' = " + value.dump() + ": must be a number");
      config.ridge_lambda = value.get<double>();
    } else if (key == "residual") {
      if (!value.is_boolean()) throw std::invalid_argument("field 'residual' = " + value.dump() + ": must be true or false");
      config.residual = value.get<bool>();
    } else {
      throw std::invalid_argument("unknown model config field '" + key + "'");
    }
  }
}

}  // namespace terrafe::models
