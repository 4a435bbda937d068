#include <cstdio>

#include "terrafe/models/prior.h"
#include "terrafe/train/checkpoint_io.h"

namespace terrafe::train {

models::ModelPrior TrainingPrior(const models::BasisSet& bases, const std::vector<SceneData>& scenes) {
  if (bases.config().kind != models::ModelKind::kFunctionEncoder) return {};
  constexpr std::size_t kMinTransitions = 20;
  std::vector<models::TerrainTransitions> terrains;
  for (const auto& scene : scenes) {
    if (scene.train.size() >= kMinTransitions) terrains.push_back({scene.scene, scene.train});
  }
  if (terrains.empty()) {
    // Tiny trainings (tests, smoke runs): the runtime model then starts at α = 1/k.
    std::fprintf(stderr, "train: no scene has %zu training transitions; the runtime model has no prior\n",
                 kMinTransitions);
    return {};
  }
  return models::MeanTerrainPrior(bases, terrains, kMinTransitions, 1000);
}

void WriteTrainingRuntimeModel(const std::filesystem::path& checkpoint_dir, const models::BasisSet& bases, long step,
                               const std::vector<SceneData>& scenes, bool only_if_stale) {
  if (only_if_stale) {
    try {
      if (models::LoadModel(checkpoint_dir).manifest.step == step) return;
    } catch (const models::RuntimeModelError&) {
      // Missing or unreadable: write it.
    }
  }
  models::WriteRuntimeModel(checkpoint_dir, bases, step, TrainingPrior(bases, scenes));
}

void ExportRuntimeModel(const std::filesystem::path& checkpoint_path, const models::ModelPrior& prior) {
  const auto dir = models::ResolveCheckpointDir(checkpoint_path);
  const auto loaded = LoadCheckpoint(dir);
  models::WriteRuntimeModel(dir, loaded.bases, loaded.manifest.step, prior);
}

}  // namespace terrafe::train
