#pragma once
// `terrafe train --model alpaca|maml`: the meta-learned adaptation methods from
// loaded driving logs, split and recorded like every other training (data.json).

#include <filesystem>
#include <string>
#include <vector>

#include "terrafe/data/transition.h"
#include "terrafe/experiments/datasets.h"
#include "terrafe/train/meta_trainer.h"

namespace terrafe::experiments {

struct MetaTrainRequest {
  std::string model;  // "alpaca" | "maml"
  train::AlpacaTrainerOptions alpaca;
  train::MamlTrainerOptions maml;
  std::vector<std::string> train_scenes;  // empty: the paper's training scenes
  std::vector<std::string> run_paths;
  data::PreprocessOptions loading;
  std::filesystem::path out;
  bool show_progress = true;
  bool verbose = true;
};

// Splits (seeded by the method's seed), writes out/data.json, then meta-trains. Throws
// OptionsError for another model name.
train::MetaTrainSummary TrainMetaOnRuns(const MetaTrainRequest& request, const std::vector<data::TransitionSet>& sets);

}  // namespace terrafe::experiments
