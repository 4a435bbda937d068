#pragma once
// MAML (Finn et al. 2017) for the neural ODE: a meta-learned initialisation θ0 of the NODE,
// adapted at run time by a few gradient steps on the recent window (adapt::MamlEstimator).
// `terrafe train --model maml` writes into <out>/checkpoint/ a standard runtime model
// (model.json + weights, kind "node": θ0, loadable by models::LoadModel) and maml.json, the
// inner loop it was meta-trained with:
//   {"format": "terrafe-maml", "format_version": 1, "inner_steps": 3, "inner_lr": 0.1,
//    "window": 40, "first_order": false, "loss_weights": [6 numbers], "weights_sha256": "..."
//    "training": {...}}
// loss_weights are the 1/σ_c² of the training increments: the inner loss is the one-step MSE
// in those units (raw units would make a step size useless for the small components).
// weights_sha256 pins maml.json to the model.json beside it (a runtime model replaced
// under it is refused).

#include <filesystem>

#include <Eigen/Core>

#include <nlohmann/json.hpp>

#include "terrafe/core/types.h"
#include "terrafe/models/runtime_model.h"

namespace terrafe::models {

using Vector6d = Eigen::Matrix<double, 6, 1>;  // the same type as adapt::Vector6d

inline constexpr const char* kMamlFormatName = "terrafe-maml";
inline constexpr int kMamlFormatVersion = 1;
inline constexpr const char* kMamlManifestName = "maml.json";

struct MamlSettings {
  int inner_steps = 3;
  double inner_lr = 0.1;
  int window = 40;  // transitions
  bool first_order = false;
  Vector6d loss_weights = Vector6d::Ones();
  nlohmann::json training;
  std::string data_fingerprint;  // of the meta-training transitions
  bool IsValid(std::string* error) const;
};

struct MamlModel {
  RuntimeModel node;  // θ0, kind node
  MamlSettings settings;
};

// Writes maml.json (atomically) beside the runtime model already in dir.
void WriteMamlSettings(const std::filesystem::path& dir, const MamlSettings& settings);
// A run folder, its checkpoint/ or maml.json. Throws RuntimeModelError naming the file and
// the problem (no maml.json: "not a MAML model"; a NODE kind mismatch; a hash mismatch).
MamlModel LoadMamlModel(const std::filesystem::path& path);

}  // namespace terrafe::models
