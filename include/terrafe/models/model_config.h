#pragma once
// Architecture of a learned dynamics model. Defaults are the paper's function
// encoder: k = 8 neural-ODE bases, MLP [8, 128, 128, 6], ReLU, one RK4 step, λ = 1e-3.

#include <string>
#include <vector>

#include <nlohmann/json_fwd.hpp>

namespace terrafe::models {

enum class ModelKind { kNeuralOde, kFunctionEncoder };
enum class Activation { kRelu, kTanh, kSilu };
enum class Integrator { kRk4, kEuler };

struct ModelConfig {
  ModelKind kind = ModelKind::kFunctionEncoder;
  int num_bases = 8;                // k; a neural ODE has exactly 1
  std::vector<int> hidden = {128, 128};
  Activation activation = Activation::kRelu;
  Integrator integrator = Integrator::kRk4;
  double ridge_lambda = 1e-3;       // λ of (G + λI) α = F, raw units
  // FE + Res (function encoder only): one more network, the residual g_res, integrated
  // like a basis and added with coefficient 1: dx = g_res + Σ_j α_j G_j; α is fitted on
  // dx − g_res. num_bases stays k (the fitted bases). Written to JSON only when true, so
  // files and hashes of plain FEs are unchanged.
  bool residual = false;

  static constexpr int kInputDim = 8;   // [s (6), u (2)]
  static constexpr int kOutputDim = 6;  // ds/dt
  // Sanity bounds, checked by IsValid and by from_json before any value is converted
  // (a manifest must not make a loader allocate gigabytes or overflow an int).
  static constexpr int kMaxBases = 64;
  static constexpr int kMaxWidth = 4096;
  static constexpr int kMaxHiddenLayers = 8;

  // The paper's function encoder and its neural-ODE baseline ([8, 362, 362, 6]).
  static ModelConfig PaperFunctionEncoder();
  static ModelConfig PaperNeuralOde();

  bool IsValid(std::string* error) const;
  // Parameters per basis network and in total.
  long ParametersPerBasis() const;
  long NumParameters() const { return ParametersPerBasis() * NumNetworks(); }
  // Networks stored: the k bases, then the residual when there is one.
  int NumNetworks() const { return num_bases + (residual ? 1 : 0); }
  bool operator==(const ModelConfig&) const = default;
};

std::string ToString(ModelKind kind);
// "fe", "fe-res" or "node": the kind as the CLI names it.
std::string ModelName(const ModelConfig& config);
std::string ToString(Activation activation);
std::string ToString(Integrator integrator);
// Throw std::invalid_argument listing the accepted names.
ModelKind ParseModelKind(const std::string& name);
Activation ParseActivation(const std::string& name);
Integrator ParseIntegrator(const std::string& name);

void to_json(nlohmann::json& j, const ModelConfig& config);
// Missing fields keep their defaults; unknown, ill-typed or out-of-range fields throw
// std::invalid_argument naming the field (numbers are range-checked as JSON numbers,
// before any conversion to int).
void from_json(const nlohmann::json& j, ModelConfig& config);

}  // namespace terrafe::models
