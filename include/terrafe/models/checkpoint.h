#pragma once
// Checkpoints: a directory holding the LibTorch weights (weights-<step>.pt) and a
// JSON manifest (manifest.json) with the format version, model kind and
// architecture, λ, the training config, a fingerprint of the training data, metrics
// and the FNV-1a hash of the weights file. Written atomically; loading validates
// everything and throws CheckpointError with a message that says what is wrong.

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

inline constexpr int kCheckpointFormatVersion = 1;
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
  std::string weights_hash;      // FNV-1a 64 of the weights file, hex
  nlohmann::json resume;         // trainer state needed to resume (e.g. optimizer file)
};

nlohmann::json ToJson(const CheckpointManifest& manifest);
// Throws CheckpointError naming `source` and the offending field.
CheckpointManifest ManifestFromJson(const nlohmann::json& json, const std::string& source);

// Reads and validates manifest.json (format, version, config, weights hash).
CheckpointManifest ReadManifest(const std::filesystem::path& dir);

// Throws CheckpointError when the checkpoint's architecture differs from `expected`,
// naming each differing field (e.g. "k: checkpoint 8, expected 4").
void CheckCompatible(const CheckpointManifest& manifest, const ModelConfig& expected);

struct LoadedModel {
  CheckpointManifest manifest;
  BasisSet bases;
};

// Loads a checkpoint's weights into torch-free form.
LoadedModel LoadCheckpoint(const std::filesystem::path& dir);

// A DynamicsModel (FunctionEncoder or NeuralOde) from a loaded checkpoint.
std::unique_ptr<DynamicsModel> MakeDynamicsModel(const LoadedModel& loaded);

// FNV-1a 64 of a file's bytes as 16 hex digits.
std::string HashFile(const std::filesystem::path& path);
std::string HashBytes(const void* data, std::size_t size, std::uint64_t seed = 0xcbf29ce484222325ULL);

}  // namespace terrafe::models
