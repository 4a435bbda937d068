#pragma once
// `terrafe eval`: one-step MSE per scene for one or more trained models, with the
// FE's coefficients identified from example transitions of that scene, as the paper.

#include <filesystem>
#include <string>
#include <vector>

#include "terrafe/data/transition.h"
#include "terrafe/models/checkpoint.h"
#include "terrafe/train/evaluate.h"

namespace terrafe::experiments {

struct OneStepTable {
  std::vector<std::string> models;  // model labels (checkpoint folder names or given)
  std::vector<std::string> scenes;
  std::vector<std::string> roles;
  std::vector<long> num_queries;
  std::vector<std::vector<double>> mse;  // [scene][model]
  // Scenes present in the data but not evaluated, each "scene: why".
  std::vector<std::string> dropped;
};

// Evaluates every checkpoint on every scene of `sets` (grouped by scene label); roles
// by EvaluationRole (datasets.h) with `heldout` (empty: the paper's names). Throws
// std::invalid_argument when a `heldout` scene is absent from `sets` or a model was
// trained on it (its data.json). A scene with too few transitions for
// options.num_examples (for any model) is not evaluated and listed in
// OneStepTable::dropped with the counts.
OneStepTable EvaluateCheckpoints(const std::vector<std::filesystem::path>& checkpoint_dirs,
                                 const std::vector<std::string>& labels, const std::vector<data::TransitionSet>& sets,
                                 const train::OneStepOptions& options, const std::vector<std::string>& heldout = {});

// The scenes each model folder was trained on (its data.json; empty when it has none).
std::vector<std::string> TrainedScenes(const std::filesystem::path& model_dir);

// Models that share a label (e.g. one per training seed) summarised together.
struct OneStepSummary {
  std::vector<std::string> labels;
  std::vector<int> runs;                    // models per label
  std::vector<std::string> scenes;
  std::vector<std::string> roles;
  std::vector<std::vector<double>> median;  // [scene][label]
  std::vector<std::vector<double>> min;
  std::vector<std::vector<double>> max;
};
OneStepSummary SummarizeByLabel(const OneStepTable& table);

// One column per model, or per label with "median [min, max]" when labels repeat.
std::string FormatOneStepTable(const OneStepTable& table);
void WriteOneStepSummaryCsv(const std::filesystem::path& path, const OneStepSummary& summary);
void WriteOneStepCsv(const std::filesystem::path& path, const OneStepTable& table);

// Moved to models (terrafe/models/checkpoint.h); kept visible here for callers.
using models::ResolveCheckpointDir;

}  // namespace terrafe::experiments
