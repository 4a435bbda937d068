#include "terrafe/experiments/meta_training.h"

#include <iostream>

#include "terrafe/core/error.h"
#include "terrafe/core/folder_lock.h"

namespace terrafe::experiments {

train::MetaTrainSummary TrainMetaOnRuns(const MetaTrainRequest& request, const std::vector<data::TransitionSet>& sets) {
  if (request.model != "alpaca" && request.model != "maml") {
    throw OptionsError("model: '" + request.model + "' is not alpaca or maml");
  }
  const FolderLock lock(request.out);
  const auto scenes = request.train_scenes.empty() ? PaperTrainScenes() : request.train_scenes;
  data::SplitOptions split;
  split.seed = request.model == "alpaca" ? request.alpaca.seed : request.maml.seed;
  const auto learning = BuildLearningData(sets, scenes, split);
  if (request.verbose) {
    std::cout << "meta-training " << request.model << " (seed " << split.seed << ") on";
    for (const auto& s : learning.train_scenes) std::cout << " " << s.scene << " (" << s.train.size() << ")";
    std::cout << "\n";
  }
  WriteTrainingProvenance(request.out / "data.json", TrainingProvenance{scenes, split, request.run_paths, request.loading});
  if (request.model == "alpaca") {
    return train::TrainAlpaca(request.alpaca, learning.train_scenes, request.out, request.show_progress);
  }
  return train::TrainMaml(request.maml, learning.train_scenes, request.out, request.show_progress);
}

}  // namespace terrafe::experiments
