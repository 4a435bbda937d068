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

// The trainer presets, one definition each, shared by `terrafe train` and `terrafe
// reproduce` (whose preset of the same name trains with it):
//   smoke  40 steps, 4 functions × (50 + 100) points: checks that a pipeline runs (seconds)
//   quick  300 steps, 8 functions × (100 + 200) points: the method at minutes per model
//          (the default of `train`; what `reproduce --preset quick` and `make demo` train)
//   paper  the paper's sizes: 10k steps, 32 functions × (100 + 1000) points (hours per model)
const std::vector<std::string>& TrainerPresetNames();  // smoke, quick, paper
// One line per preset, for --help: "smoke: 40 steps, ...; quick: ...; paper: ...".
std::string TrainerPresetHelp();

// model: "fe" | "node"; preset: one of TrainerPresetNames(). Throws OptionsError for other
// names.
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
  // The 80/20 split of each scene: false, a seeded random subset (the paper's); true, the
  // first 80 % of each set trains and its tail tests, so chains of consecutive transitions
  // stay whole (the windows of a multi-step loss). Recorded in data.json.
  bool contiguous_split = false;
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
