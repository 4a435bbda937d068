#include "terrafe/experiments/one_step_eval.h"

#include <gtest/gtest.h>

#include <filesystem>

#include "data/synthetic_log.h"
#include "terrafe/core/file_io.h"
#include "terrafe/data/preprocess.h"
#include "terrafe/experiments/datasets.h"
#include "terrafe/experiments/training.h"

namespace terrafe::experiments {
namespace {

TEST(OneStepSummary, MedianMinMaxOverModelsSharingALabel) {
  OneStepTable table;
  table.models = {"FE", "NODE", "FE", "FE", "NODE"};
  table.scenes = {"scene5"};
  table.roles = {"interpolation"};
  table.num_queries = {100};
  table.mse = {{3.0, 10.0, 1.0, 2.0, 20.0}};
  const auto summary = SummarizeByLabel(table);
  ASSERT_EQ(summary.labels, (std::vector<std::string>{"FE", "NODE"}));
  EXPECT_EQ(summary.runs, (std::vector<int>{3, 2}));
  EXPECT_DOUBLE_EQ(summary.median[0][0], 2.0);
  EXPECT_DOUBLE_EQ(summary.min[0][0], 1.0);
  EXPECT_DOUBLE_EQ(summary.max[0][0], 3.0);
  EXPECT_DOUBLE_EQ(summary.median[0][1], 15.0);
  EXPECT_NE(FormatOneStepTable(table).find("2 [1, 3]"), std::string::npos) << FormatOneStepTable(table);
}

std::vector<data::TransitionSet> SyntheticScene(const std::string& scene, double seconds) {
  data::PreprocessOptions options;
  options.scene = scene;
  return data::BuildTransitionSets(data::testing::MakeSyntheticLog({.duration_s = seconds}), options);
}

// Two tiny FE steps on scene "big", one thread, quiet.
TrainRunRequest TinyTrainRequest(const std::filesystem::path& out) {
  TrainRunRequest request;
  request.options = PresetTrainerOptions("fe", "quick");
  request.options.model.num_bases = 2;
  request.options.model.hidden = {8};
  request.options.steps = 2;
  request.options.functions_per_batch = 2;
  request.options.example_points = 5;
  request.options.query_points = 10;
  request.options.eval_every = 1;
  request.options.checkpoint_every = 2;
  request.options.num_threads = 1;
  request.train_scenes = {"big"};
  request.out = out;
  request.show_progress = false;
  request.verbose = false;
  return request;
}

// Issue 12 A.1 and A.6: a scene too small for the requested examples neither aborts a
// training run (its in-training evaluation is skipped with a warning naming it) nor
// disappears silently from `eval` (it is listed with the counts).
TEST(OneStepEval, ScenesTooSmallAreSkippedByTrainingAndNamedByEval) {
  namespace fs = std::filesystem;
  const fs::path out = fs::temp_directory_path() / ("terrafe_small_eval_" + std::to_string(::getpid()));
  fs::remove_all(out);
  std::vector<data::TransitionSet> sets = SyntheticScene("big", 30.0);  // ~300 transitions
  for (auto& s : SyntheticScene("small", 3.0)) sets.push_back(s);      // ~30
  TrainRunRequest request = TinyTrainRequest(out);
  request.options.eval_examples = 100;  // big's 20 % test split (~60) and small (~30) are too small
  ASSERT_NO_THROW(TrainOnRuns(request, sets));

  std::vector<train::EvalSet> eval_sets = {{"big", "in_distribution", sets.front().transitions},
                                           {"small", "heldout", sets.back().transitions}};
  const auto warnings = DropEvalSetsTooSmall(&eval_sets, 100);
  ASSERT_EQ(eval_sets.size(), 1u);
  ASSERT_EQ(warnings.size(), 1u);
  EXPECT_NE(warnings[0].find("'small'"), std::string::npos) << warnings[0];

  train::OneStepOptions options;
  options.num_examples = 100;
  auto table = EvaluateCheckpoints({out}, {"fe"}, sets, options);
  EXPECT_TRUE(table.scenes.empty());
  ASSERT_EQ(table.dropped.size(), 2u);
  EXPECT_EQ(table.dropped[0].rfind("big: too few transitions", 0), 0u) << table.dropped[0];
  EXPECT_NE(table.dropped[0].find("in its test split"), std::string::npos) << table.dropped[0];
  EXPECT_EQ(table.dropped[1].rfind("small:", 0), 0u) << table.dropped[1];
  options.num_examples = 10;
  table = EvaluateCheckpoints({out}, {"fe"}, sets, options);
  EXPECT_EQ(table.scenes, (std::vector<std::string>{"big", "small"}));
  EXPECT_TRUE(table.dropped.empty());
  fs::remove_all(out);
}

// A multi-step loss needs chains of H consecutive train transitions: a random 80/20 split
// breaks them (the error says how to keep them), the contiguous split keeps them.
TEST(TrainOnRuns, TheContiguousSplitKeepsTheChainsOfAMultiStepLoss) {
  namespace fs = std::filesystem;
  const fs::path out = fs::temp_directory_path() / ("terrafe_contiguous_split_" + std::to_string(::getpid()));
  fs::remove_all(out);
  const auto sets = SyntheticScene("big", 30.0);  // ~300 transitions in one chain
  TrainRunRequest request = TinyTrainRequest(out);
  request.options.eval_examples = 10;
  request.options.loss.horizon_steps = 40;  // 0.8^39: no random-split chain is this long
  try {
    TrainOnRuns(request, sets);
    FAIL() << "a random split left 40-step chains";
  } catch (const std::exception& e) {
    EXPECT_NE(std::string(e.what()).find("split contiguously"), std::string::npos) << e.what();
  }
  fs::remove_all(out);
  request.contiguous_split = true;
  ASSERT_NO_THROW(TrainOnRuns(request, sets));
  EXPECT_NE(ReadFile(out / "data.json").find("\"contiguous\": true"), std::string::npos) << ReadFile(out / "data.json");
  fs::remove_all(out);
}

}  // namespace
}  // namespace terrafe::experiments
