#include "terrafe/models/model_config.h"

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
  check.Require(num_bases >= 1, "num_bases", num_bases, "must be >= 1");
  check.Require(kind != ModelKind::kNeuralOde || num_bases == 1, "num_bases", num_bases,
                "must be 1 for a neural ODE");
  check.Require(!hidden.empty(), "hidden", hidden.size(), "needs at least one hidden layer");
  for (std::size_t i = 0; i < hidden.size(); ++i) {
    check.Require(hidden[i] >= 1 && hidden[i] <= 8192, "hidden[" + std::to_string(i) + "]", hidden[i],
                  "must be in [1, 8192]");
  }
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
}

void from_json(const nlohmann::json& j, ModelConfig& config) {
  if (!j.is_object()) throw std::invalid_argument("model config must be a JSON object");
  for (const auto& [key, value] : j.items()) {
    if (key == "kind") config.kind = ParseModelKind(value.get<std::string>());
    else if (key == "num_bases") config.num_bases = value.get<int>();
    else if (key == "hidden") config.hidden = value.get<std::vector<int>>();
    else if (key == "activation") config.activation = ParseActivation(value.get<std::string>());
    else if (key == "integrator") config.integrator = ParseIntegrator(value.get<std::string>());
    else if (key == "ridge_lambda") config.ridge_lambda = value.get<double>();
    else throw std::invalid_argument("unknown model config field '" + key + "'");
  }
}

}  // namespace terrafe::models
