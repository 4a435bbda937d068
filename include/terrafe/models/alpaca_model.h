#pragma once
// ALPaCA (Harrison, Sharma, Pavone 2018): a Bayesian last layer over learned features.
// The runtime form (no LibTorch) of what `terrafe train --model alpaca` learns.
//
//   ψ(x, u, dt) = dt · φ(s, u) ∈ R^m,  φ an MLP on the model-frame input [s (6, pose
//                 zeroed), u (2)] (the same input as the FE bases and the NODE);
//   dx = Kᵀ ψ + ε,  K ∈ R^{m×6},  ε ~ N(0, Σε),  Σε = diag(σ²) (6 learned variances);
//   prior  K ~ MN(K̄, Λ0⁻¹, Σε): mean K̄ (m × 6), row precision Λ0 (m × m, SPD), learned.
//
// After n transitions (Ψ rows ψ_iᵀ, Y rows dx_iᵀ) the posterior is closed form:
//   Λn = Λ0 + ΨᵀΨ,  Kn = Λn⁻¹ (ΨᵀY + Λ0 K̄),
// and the predictive of a new ψ is N(Knᵀψ, (1 + ψᵀ Λn⁻¹ ψ) Σε) (adapt::AlpacaEstimator).
// The features multiply dt so that an increment scales with the step like an Euler step of
// a vector field Kᵀφ (ψ = 0 at dt = 0).
//
// Stored in a folder (training writes <out>/checkpoint/):
//   alpaca.json          the manifest, written last and atomically:
//     {"format": "terrafe-alpaca-model", "format_version": 1,
//      "hidden": [..], "activation": "tanh", "feature_dim": m, "step": N,
//      "training": {...}, "data_fingerprint": "...",
//      "weights_file": "alpaca-<step>.bin", "weights_bytes": B, "weights_sha256": "<64 hex>"}
//   alpaca-<step>.bin    little-endian float64, no header, in this order: for each MLP layer
//                        l (widths 8, hidden..., m) its weight [out, in] row-major then its
//                        bias [out]; K̄ [m, 6] row-major; Λ0 [m, m] row-major; σ² [6].
// Loading checks the format, every field's type and range, that the weights file is a
// regular file in the folder whose size is the size the dimensions imply, its SHA-256,
// that every value is finite, Λ0 symmetric positive definite and σ² > 0; each failure
// throws AlpacaModelError naming the file and the reason.

#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "terrafe/core/error.h"
#include "terrafe/core/types.h"
#include "terrafe/models/basis_set.h"
#include "terrafe/models/model_config.h"

namespace terrafe::models {

using Vector6d = Eigen::Matrix<double, 6, 1>;  // the same type as adapt::Vector6d

inline constexpr int kAlpacaFormatVersion = 1;
inline constexpr const char* kAlpacaFormatName = "terrafe-alpaca-model";
inline constexpr const char* kAlpacaManifestName = "alpaca.json";
inline constexpr int kMaxAlpacaFeatures = 512;

class AlpacaModelError : public Error {
 public:
  using Error::Error;
};

struct AlpacaModel {
  std::vector<int> hidden = {64, 64};
  Activation activation = Activation::kTanh;
  int feature_dim = 32;  // m
  MlpWeights features;   // [8, hidden..., m]; no activation after the last layer
  Eigen::MatrixXd prior_mean;       // K̄ [m, 6]
  Eigen::MatrixXd prior_precision;  // Λ0 [m, m], SPD
  Vector6d noise_variance = Vector6d::Ones();  // σ², raw units²

  long step = 0;
  nlohmann::json training;        // the effective training options
  std::string data_fingerprint;

  // ψ = dt · φ(ModelFrameState(state), command) (m values). Throws std::invalid_argument for
  // non-finite inputs or dt <= 0.
  Eigen::VectorXd Features(const StateArray& state, const CommandArray& command, double dt) const;
  // Throws std::invalid_argument naming the inconsistent part (layer shapes, sizes, Λ0 not
  // SPD, σ² <= 0, non-finite values).
  void Check() const;
  // Number of float64 values in the weights file.
  long NumValues() const;
};

// Writes alpaca-<step>.bin, then alpaca.json (atomically), then removes older alpaca-*.bin.
void WriteAlpacaModel(const std::filesystem::path& dir, const AlpacaModel& model);
// `path`: a training run folder (its checkpoint/), the checkpoint folder or alpaca.json. A
// folder that holds another kind of model (an FE/NODE checkpoint) is told so.
AlpacaModel LoadAlpacaModel(const std::filesystem::path& path);

}  // namespace terrafe::models
