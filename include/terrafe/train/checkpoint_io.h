#pragma once
// The training side of checkpoints: loading the LibTorch weights (.pt) of a checkpoint
// into torch-free form, and writing the runtime model (terrafe/models/runtime_model.h)
// that a robot loads without LibTorch.

#include <filesystem>
#include <vector>

#include "terrafe/models/checkpoint.h"
#include "terrafe/models/runtime_model.h"
#include "terrafe/train/trainer.h"

namespace terrafe::train {

// Loads a checkpoint (a run folder, a checkpoint folder or its manifest.json): the
// manifest and its hash, then every tensor — its shape, that its sizes and strides stay
// inside its storage (a crafted file must not make us read past a buffer), and that
// every value is finite (the error names the parameter, basis and index). Throws
// models::CheckpointError.
models::LoadedModel LoadCheckpoint(const std::filesystem::path& path);

// The prior of a runtime model trained on `scenes`: for a function encoder, the mean of
// the per-scene ridge fits over each scene's training transitions (at most 1,000 per
// scene, scenes with fewer than 20 skipped); empty for a neural ODE.
models::ModelPrior TrainingPrior(const models::BasisSet& bases, const std::vector<SceneData>& scenes);

// Writes the runtime model of `bases` (the weights of a checkpoint at `step`) into
// checkpoint_dir with TrainingPrior(bases, scenes). only_if_stale: skip when the folder
// already holds the runtime model of this step.
void WriteTrainingRuntimeModel(const std::filesystem::path& checkpoint_dir, const models::BasisSet& bases, long step,
                               const std::vector<SceneData>& scenes, bool only_if_stale = false);

// Writes the runtime model of a checkpoint's current weights into its folder, with the
// prior given (for checkpoints trained before runtime models existed).
void ExportRuntimeModel(const std::filesystem::path& checkpoint_path, const models::ModelPrior& prior);

}  // namespace terrafe::train
