#pragma once
// Checkpoints (training side): a directory holding the LibTorch weights
// (weights-<step>.pt) and a JSON manifest (manifest.json) with the format version, model
// kind and architecture, λ, the training config, a fingerprint of the training data,
// metrics and the hash of the weights file ("sha256:<64 hex>"; manifests written before
// SHA-256 hold a bare 16-hex FNV-1a hash, still accepted and verified as such, so older
// trainings resume). Format version 2 adds "definition_sha256", the DefinitionHash of
// "model", so that an edit of the architecture (kind, k, hidden, activation, integrator,
// residual, λ) after training is refused; a version 1 manifest, without it, loads as
// before. Written atomically; reading validates everything and throws CheckpointError with
// a message that says what is wrong. This header is torch-free; loading the .pt weights is
// train::LoadCheckpoint (terrafe/train/checkpoint_io.h), and what a robot loads is the
// runtime model (terrafe/models/runtime_model.h).

#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>

#include <nlohmann/json.hpp>

#include "terrafe/core/error.h"
#include "terrafe/models/basis_set.h"
#include "terrafe/models/dynamics_model.h"
#include "terrafe/models/model_config.h"

namespace terrafe::models {

inline constexpr int kCheckpointFormatVersion = 2;  // 1: no definition_sha256
inline constexpr const char* kCheckpointFormatName = "terrafe-checkpoint";

class CheckpointError : public Error {
 public:
  using Error::Error;
};

struct CheckpointManifest {
  int format_version = kCheckpointFormatVersion;
  ModelConfig model;
  long step = 0;                 // training steps done
  nlohmann::json training;       // the effective training config
  std::string data_fingerprint;  // hash of the training transitions
  nlohmann::json metrics;        // latest evaluation
  std::string weights_file;      // relative to the checkpoint directory
  std::string weights_hash;      // "sha256:<hex>" of the weights file (legacy: FNV-1a 64, 16 hex)
  nlohmann::json resume;         // trainer state needed to resume (e.g. optimizer file)
};

nlohmann::json ToJson(const CheckpointManifest& manifest);
// Throws CheckpointError naming `source` and the offending field.
CheckpointManifest ManifestFromJson(const nlohmann::json& json, const std::string& source);

// The checkpoint folder for a path the CLI accepts: a run folder (its checkpoint/), a
// checkpoint folder or its manifest.json. Throws CheckpointError.
std::filesystem::path ResolveCheckpointDir(const std::filesystem::path& path);

// Reads and validates manifest.json (format, version, config, weights hash).
CheckpointManifest ReadManifest(const std::filesystem::path& dir);

// Throws CheckpointError when the checkpoint's architecture differs from `expected`,
// naming each differing field (e.g. "k: checkpoint 8, expected 4").
void CheckCompatible(const CheckpointManifest& manifest, const ModelConfig& expected);

// A checkpoint's weights in torch-free form (train::LoadCheckpoint makes one).
struct LoadedModel {
  CheckpointManifest manifest;
  BasisSet bases;
};

// A DynamicsModel (FunctionEncoder or NeuralOde) from a loaded checkpoint.
std::unique_ptr<DynamicsModel> MakeDynamicsModel(const LoadedModel& loaded);

// The integrity hash a manifest records for a weights file: "sha256:<64 hex>".
std::string WeightsHash(const std::filesystem::path& path);

// The SHA-256 (64 lower-case hex digits) of a model definition given as JSON: of its
// compact dump, keys sorted, so the same definition always gives the same hash. What
// manifests record as "definition_sha256".
std::string DefinitionHash(const nlohmann::json& definition);

// FNV-1a 64 of bytes as 16 hex digits: fingerprints and seeds, not integrity.
std::string HashBytes(const void* data, std::size_t size, std::uint64_t seed = 0xcbf29ce484222325ULL);

}  // namespace terrafe::models
