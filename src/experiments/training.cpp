#include "terrafe/experiments/training.h"

#include <algorithm>
#include <iostream>

#include "terrafe/core/error.h"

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
  if (model != "fe" && model != "node") throw OptionsError("model: '" + model + "' is not fe or node");
  const auto& names = TrainerPresetNames();
  if (std::find(names.begin(), names.end(), preset) == names.end()) {
    throw OptionsError("preset: '" + preset + "' is not smoke, quick or paper");
  }
  train::TrainerOptions options;  // the defaults are the paper's sizes
  options.model = model == "node" ? models::ModelConfig::PaperNeuralOde() : models::ModelConfig::PaperFunctionEncoder();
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
  }
  return options;
}

train::TrainSummary TrainOnRuns(const TrainRunRequest& request, const std::vector<data::TransitionSet>& sets) {
  const auto& options = request.options;
  const auto scenes = request.train_scenes.empty() ? PaperTrainScenes() : request.train_scenes;
  data::SplitOptions split;
  split.seed = options.seed;
  const auto learning = BuildLearningData(sets, scenes, split);
  if (request.verbose) {
    std::cout << "training " << models::ToString(options.model.kind) << " (k=" << options.model.num_bases << ", "
              << options.model.NumParameters() << " parameters, seed " << options.seed << ") on";
    for (const auto& s : learning.train_scenes) std::cout << " " << s.scene << " (" << s.train.size() << ")";
    std::cout << "; evaluating on";
    for (const auto& e : learning.eval_sets) std::cout << " " << e.name << "/" << e.role;
    std::cout << "\n";
  }
  WriteTrainingProvenance(request.out / "data.json", TrainingProvenance{scenes, split, request.run_paths});
  return train::Train(options, learning.train_scenes, learning.eval_sets, request.out, request.show_progress);
}

}  // namespace terrafe::experiments
