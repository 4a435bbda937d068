#include "terrafe/experiments/training.h"

#include <algorithm>
#include <iostream>

#include "terrafe/core/error.h"
#include "terrafe/core/folder_lock.h"
#include "terrafe/train/checkpoint_io.h"

namespace terrafe::experiments {

const std::vector<std::string>& TrainerPresetNames() {
  static const std::vector<std::string> names{"smoke", "quick", "paper"};
  return names;
}

std::string TrainerPresetHelp() {
  return "smoke: 40 steps, 4 functions x (50 + 100) points (seconds: checks a pipeline runs); "
         "quick: 300 steps, 8 functions x (100 + 200) points (minutes); "
         "paper: the paper's sizes, 10k steps, 32 functions x (100 + 1000) points (hours per model)";
}

train::TrainerOptions PresetTrainerOptions(const std::string& model, const std::string& preset) {
  if (model != "fe" && model != "fe-res" && model != "node") {
    throw OptionsError("model: '" + model + "' is not fe, fe-res or node");
  }
  const auto& names = TrainerPresetNames();
  if (std::find(names.begin(), names.end(), preset) == names.end()) {
    throw OptionsError("preset: '" + preset + "' is not smoke, quick or paper");
  }
  train::TrainerOptions options;  // the defaults are the paper's sizes
  options.model = model == "node" ? models::ModelConfig::PaperNeuralOde() : models::ModelConfig::PaperFunctionEncoder();
  options.model.residual = model == "fe-res";  // FE + Res: the FE's bases and a residual network
  if (preset == "quick") {
    options.steps = 300;
    options.functions_per_batch = 8;
    options.query_points = 200;
    options.eval_every = 50;
    options.checkpoint_every = 250;
  } else if (preset == "smoke") {
    options.steps = 40;
    options.functions_per_batch = 4;
    options.example_points = 50;
    options.query_points = 100;
    options.eval_every = 20;
    options.checkpoint_every = 20;
    options.eval_examples = 50;
  } else {
    // The paper's sizes train through terrafe's own engine (2.5-3.8x LibTorch per step here,
    // the same loss curve within 1e-5: train/native_engine.h); quick and smoke keep LibTorch so
    // the records of earlier runs stay valid.
    // The native engine has no FE + Res: fe-res trains with LibTorch at every preset.
    if (!options.model.residual) options.engine = train::TrainEngine::kNative;
  }
  return options;
}

train::TrainSummary TrainOnRuns(const TrainRunRequest& request, const std::vector<data::TransitionSet>& sets) {
  // One training per run folder: two would interleave checkpoints and metrics.
  const FolderLock lock(request.out);
  const auto& options = request.options;
  const auto scenes = request.train_scenes.empty() ? PaperTrainScenes() : request.train_scenes;
  data::SplitOptions split;
  split.seed = options.seed;
  split.contiguous = request.contiguous_split;
  auto learning = BuildLearningData(sets, scenes, split);
  for (const auto& warning : DropEvalSetsTooSmall(&learning.eval_sets, options.eval_examples)) {
    std::cerr << "warning: " << warning << "\n";
  }
  if (request.verbose) {
    std::cout << "training " << models::ModelName(options.model) << " (k=" << options.model.num_bases << ", "
              << options.model.NumParameters() << " parameters, seed " << options.seed << ") on";
    for (const auto& s : learning.train_scenes) std::cout << " " << s.scene << " (" << s.train.size() << ")";
    std::cout << "; evaluating on";
    for (const auto& e : learning.eval_sets) std::cout << " " << e.name << "/" << e.role;
    std::cout << "\n";
  }
  WriteTrainingProvenance(request.out / "data.json", TrainingProvenance{scenes, split, request.run_paths, request.loading});
  return train::Train(options, learning.train_scenes, learning.eval_sets, request.out,
                      train::TrainRunOptions{request.show_progress, request.reset_optimizer});
}

std::filesystem::path ExportRuntimeModel(const std::filesystem::path& model_path) {
  const auto dir = models::ResolveCheckpointDir(model_path);
  const auto loaded = train::LoadCheckpoint(dir);
  std::vector<train::SceneData> scenes;
  if (loaded.manifest.model.kind == models::ModelKind::kFunctionEncoder) {
    TrainingProvenance provenance;
    if (!ReadTrainingProvenance(dir, &provenance)) {
      throw Error(dir.string() + ": no data.json beside the checkpoint: the prior's training data is unknown");
    }
    std::vector<std::filesystem::path> paths(provenance.runs.begin(), provenance.runs.end());
    const auto runs = LoadRuns(ExpandRunDirs(paths), data::PreprocessOptions{});
    scenes = BuildLearningData(runs.sets, provenance.train_scenes, provenance.split).train_scenes;
  }
  train::WriteTrainingRuntimeModel(dir, loaded.bases, loaded.manifest.step, scenes);
  return dir;
}

}  // namespace terrafe::experiments
