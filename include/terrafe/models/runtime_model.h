#pragma once
// The runtime model: what a robot loads, with no LibTorch. Training writes it into the
// checkpoint folder beside its .pt files:
//
//   model.json          the manifest (below), written last and atomically
//   weights-<step>.bin  the weights, flat little-endian IEEE-754 float32, no header
//
// model.json:
//   {"format": "terrafe-runtime-model", "format_version": 2,
//    "model": {ModelConfig: kind, num_bases, hidden, activation, integrator, ridge_lambda},
//    "step": training steps done,
//    "prior": {"alpha": [k numbers], "scenes": ["scene0", ...]},   // FE; empty for a NODE
//    "weights_file": "weights-<step>.bin", "weights_bytes": N,
//    "weights_sha256": "<64 hex digits>",
//    "definition_sha256": "<64 hex digits>"}
// definition_sha256 (format version 2) is DefinitionHash({"model": ..., "prior": ...})
// (models/checkpoint.h): an edit of the architecture or the prior after writing is refused.
// A version 1 manifest has no definition_sha256 and loads as before.
//
// weights-<step>.bin, in this order: for basis j = 0..k-1, for layer l = 0..L (L = number
// of hidden layers; widths w_0 = 8, w_1..w_L = hidden, w_{L+1} = 6):
//   weight_l of basis j, [w_{l+1} rows (out), w_l columns (in)] row-major, then
//   bias_l of basis j, [w_{l+1}];
// i.e. exactly DenseLayer::weight (row-major) followed by DenseLayer::bias, so the file
// is k * ModelConfig::ParametersPerBasis() floats (4 bytes each) and nothing else.
// An FE + Res ("residual": true in "model", absent otherwise) stores its residual network
// after the k bases, as network k (messages call it "basis k"): (k + 1) networks of floats.
//
// Loading checks, before anything is allocated: the format and version, every JSON field's
// type and range (num_bases ≤ kMaxRuntimeBases, hidden widths ≤ kMaxRuntimeWidth, at most
// kMaxRuntimeHiddenLayers), that weights_file is a plain regular file inside the folder
// (no symlink, FIFO or device, no path outside it) whose size equals the size the
// architecture implies; the definition hash (version 2); then the SHA-256 of the bytes and
// the finiteness of every weight.
// Every failure throws RuntimeModelError naming the file, the field or the parameter
// (basis, layer, index) and the reason.

#include <filesystem>
#include <memory>
#include <nlohmann/json_fwd.hpp>
#include <string>
#include <vector>

#include "terrafe/core/error.h"
#include "terrafe/models/basis_set.h"
#include "terrafe/models/dynamics_model.h"
#include "terrafe/models/model_config.h"

namespace terrafe::models {

inline constexpr int kRuntimeFormatVersion = 2;  // 1: no definition_sha256
inline constexpr const char* kRuntimeFormatName = "terrafe-runtime-model";
inline constexpr const char* kRuntimeManifestName = "model.json";

// Sanity bounds applied to a manifest before allocating anything (ModelConfig's).
inline constexpr int kMaxRuntimeBases = ModelConfig::kMaxBases;
inline constexpr int kMaxRuntimeWidth = ModelConfig::kMaxWidth;
inline constexpr int kMaxRuntimeHiddenLayers = ModelConfig::kMaxHiddenLayers;

class RuntimeModelError : public Error {
 public:
  using Error::Error;
};

// The FE prior: the mean of per-terrain coefficient fits over the training scenes.
struct ModelPrior {
  std::vector<double> alpha;        // k values (FE); empty for a neural ODE
  std::vector<std::string> scenes;  // the scenes alpha was averaged over
};

struct RuntimeManifest {
  int format_version = kRuntimeFormatVersion;
  ModelConfig model;  // architecture; model.ridge_lambda is λ
  long step = 0;      // training steps of the weights
  ModelPrior prior;
  std::string weights_file;  // relative to the manifest's folder
  long weights_bytes = 0;
  std::string weights_sha256;  // 64 lower-case hex digits

  double lambda() const { return model.ridge_lambda; }
};

struct RuntimeModel {
  RuntimeManifest manifest;
  std::filesystem::path dir;  // the folder model.json was read from
  BasisSet bases;
};

// The folder holding model.json for a path the CLI accepts: a run folder (its
// checkpoint/ subfolder), a checkpoint folder, or the manifest file itself. Throws
// RuntimeModelError; a folder with a LibTorch checkpoint but no runtime model is
// told how to export one.
std::filesystem::path ResolveModelDir(const std::filesystem::path& path);

// Loads and validates a runtime model (see the top of this file). No LibTorch.
RuntimeModel LoadModel(const std::filesystem::path& path);

// FunctionEncoder (coefficients set to the prior α when there is one, else 1/k) or
// NeuralOde.
std::unique_ptr<DynamicsModel> MakeDynamicsModel(const RuntimeModel& model);

// Writes weights-<step>.bin and then model.json (atomically) into dir, then removes
// older weights-*.bin files. The prior's size must be 0 or k.
void WriteRuntimeModel(const std::filesystem::path& dir, const BasisSet& bases, long step, const ModelPrior& prior);

// The manifest JSON (for tests and tools) and its strict parser; source names the file
// in messages.
nlohmann::json ToJson(const RuntimeManifest& manifest);
RuntimeManifest RuntimeManifestFromJson(const nlohmann::json& json, const std::string& source);

}  // namespace terrafe::models
