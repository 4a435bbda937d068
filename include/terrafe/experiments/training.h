#pragma once
// Training runs as `terrafe train` and `terrafe reproduce` make them: the trainer's
// presets, and one run from loaded driving logs to a trained model folder
// (checkpoint/, metrics.csv, train_config.json, data.json).

#include <filesystem>
#include <string>
#include <vector>

#include "terrafe/experiments/datasets.h"
#include "terrafe/train/trainer.h"

namespace terrafe::experiments {

// model: "fe" | "node"; preset: "paper" (the paper's sizes: 10k steps, 32 functions ×
// (100 + 1000) points) | "quick" (1.5k steps, 8 functions × (100 + 200) points: the same
// method at a laptop-minute per model). Throws OptionsError for other names.
train::TrainerOptions PresetTrainerOptions(const std::string& model, const std::string& preset);

struct TrainRunRequest {
  train::TrainerOptions options;            // options.seed also seeds the 80/20 split
  std::vector<std::string> train_scenes;    // empty: the paper's training scenes
  std::vector<std::string> run_paths;       // recorded in data.json (provenance)
  data::PreprocessOptions loading;          // how the runs were loaded, recorded in data.json
  std::filesystem::path out;
  bool show_progress = true;
  bool verbose = true;                      // print what is trained on what
  bool reset_optimizer = false;             // see train::TrainRunOptions
};

// Splits the training scenes (seeded), writes out/data.json, then trains (resuming a
// checkpoint in `out`, if any).
train::TrainSummary TrainOnRuns(const TrainRunRequest& request, const std::vector<data::TransitionSet>& sets);

// Writes the runtime model (terrafe/models/runtime_model.h) of a trained model folder
// whose checkpoint predates runtime models: the prior α is recomputed from the runs and
// split its data.json records, exactly as training computes it. Returns the folder
// written. Throws when there is no checkpoint or no data.json.
std::filesystem::path ExportRuntimeModel(const std::filesystem::path& model_path);

}  // namespace terrafe::experiments
