#pragma once
// Internal: what the ALPaCA and MAML trainers share (torch-free).
#include <array>
#include <filesystem>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "terrafe/train/meta_trainer.h"

namespace terrafe::train::meta {

struct LossRow {
  long step;
  double wall_s;
  double loss;
};

// metrics.csv: step,wall_s,train_loss (atomically).
void WriteLossMetrics(const std::filesystem::path& path, const std::vector<LossRow>& rows);

// Refuses scenes with fewer than `min_transitions` training transitions (naming them) and
// non-finite values; returns the usable scenes.
std::vector<const SceneData*> UsableScenes(const std::vector<SceneData>& scenes, std::size_t min_transitions,
                                           const std::string& who);

// true: out_dir/checkpoint already holds this training (manifest_name with these options and
// fingerprint): nothing to do. Throws models::CheckpointError when it holds another.
bool AlreadyTrained(const std::filesystem::path& checkpoint_dir, const std::string& manifest_name,
                    const nlohmann::json& options, const std::string& fingerprint);

// Per-component variance of the training increments (floored at 1e-12).
std::array<double, 6> IncrementVariance(const std::vector<const SceneData*>& scenes);

}  // namespace terrafe::train::meta
