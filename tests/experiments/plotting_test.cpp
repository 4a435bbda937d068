#include "terrafe/experiments/plotting.h"
#include "test_support.h"

#include <filesystem>

#include <gtest/gtest.h>

#include "terrafe/core/error.h"
#include "terrafe/core/file_io.h"

namespace terrafe::experiments {
namespace {

namespace fs = std::filesystem;

TEST(Plotting, TrainingCurvesSummariseSeedsPerRole) {
  const fs::path dir = terrafe::testing::TempRoot() / "terrafe_plot_test";
  fs::remove_all(dir);
  const std::string header = "step,wall_s,train_loss,mse_scene0,mse_scene2,mse_scene5,mse_scene1\n";
  WriteFileAtomically(dir / "a" / "metrics.csv", header + "100,1,0.1,1,3,5,7\n200,2,0.1,1,1,4,6\n");
  WriteFileAtomically(dir / "b" / "metrics.csv", header + "100,1,0.1,3,5,1,9\n200,2,0.1,1,1,2,8\n");
  const fs::path png = dir / "curves.png";
  try {
    PlotTrainingCurves({dir / "a", dir / "b"}, {"FE", "FE"}, png);
  } catch (const Error& e) {
    if (std::system("gnuplot --version > /dev/null 2>&1") != 0) GTEST_SKIP() << "no gnuplot";
    FAIL() << e.what();
  }
  EXPECT_GT(fs::file_size(png), 1000u);
  // In-distribution = mean of scene0 and scene2 per run: run a step 100 → 2, run b → 4; median 3, band [2, 4].
  const std::string dat = ReadFile(dir / "curves.dat");
  EXPECT_NE(dat.find("# in_distribution FE\n100 3 2 4\n200 1 1 1\n"), std::string::npos) << dat;
  EXPECT_NE(dat.find("# extrapolation FE\n100 8 7 9\n"), std::string::npos) << dat;
  EXPECT_THROW(PlotTrainingCurves({dir / "missing"}, {}, png), Error);
  fs::remove_all(dir);
}

// Per run and held-out scene: the lowest MSE and its step against the final one; the
// training scenes (by the run's data.json, here scene0 and scene5) as one mean row.
TEST(Plotting, HeldOutDuringTrainingComparesTheLowestEvaluationWithTheFinalOne) {
  const fs::path dir = terrafe::testing::TempRoot() / "terrafe_heldout_during_training_test";
  fs::remove_all(dir);
  const std::string header = "step,wall_s,train_loss,mse_scene0,mse_scene5,mse_scene1\n";
  WriteFileAtomically(dir / "fe-seed0" / "metrics.csv",
                      header + "250,1,0.1,4,8,2\n500,2,0.1,2,6,1\n750,3,0.1,1,2,3\n");
  WriteFileAtomically(dir / "fe-seed0" / "data.json", R"({"train_scenes": ["scene0", "scene5"], "runs": ["logs"],
                           "split": {"contiguous": false, "seed": 0, "train_fraction": 0.8}})");
  WriteFileAtomically(dir / "fe-seed1" / "metrics.csv", header + "250,1,0.1,1,1,nan\n");
  const std::string md = FormatHeldOutDuringTraining({dir / "fe-seed0", dir / "fe-seed1"});
  EXPECT_NE(md.find("| fe-seed0 | scene1 (extrapolation) | 1.000e+00 (500) | 3.000e+00 (750) | 3.00 |"),
            std::string::npos)
      << md;
  // (4 + 8) / 2 = 6, (2 + 6) / 2 = 4, (1 + 2) / 2 = 1.5: lowest at the end.
  EXPECT_NE(md.find("| fe-seed0 | training scenes (mean of 2) | 1.500e+00 (750) | 1.500e+00 (750) | 1.00 |"),
            std::string::npos)
      << md;
  EXPECT_EQ(md.find("| fe-seed0 | scene5"), std::string::npos) << "a training scene of this run is not held out: " << md;
  // Without data.json the paper's roles apply (scene5 interpolation); a NaN-only column is n/a.
  EXPECT_NE(md.find("| fe-seed1 | scene5 (interpolation) | 1.000e+00 (250) | 1.000e+00 (250) | 1.00 |"),
            std::string::npos)
      << md;
  EXPECT_NE(md.find("| fe-seed1 | scene1 (extrapolation) | n/a | n/a | n/a |"), std::string::npos) << md;
  WriteFileAtomically(dir / "bad" / "metrics.csv", header + "250,1,0.1,1\n");
  EXPECT_THROW(FormatHeldOutDuringTraining({dir / "bad"}), InputError);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace terrafe::experiments

namespace terrafe::experiments {
namespace {

OneStepSummary TwoLabelSummary() {
  OneStepSummary summary;
  summary.labels = {"FE", "NODE"};
  summary.runs = {3, 3};
  summary.scenes = {"scene1", "scene0", "scene5"};
  summary.roles = {"extrapolation", "in_distribution", "interpolation"};
  summary.median = {{1e-4, 2e-3}, {3e-4, 4e-4}, {2e-4, 5e-4}};
  summary.min = {{0.5e-4, 1e-3}, {2e-4, 3e-4}, {1e-4, 4e-4}};
  summary.max = {{2e-4, 3e-3}, {4e-4, 6e-4}, {3e-4, 7e-4}};
  return summary;
}

TEST(Plotting, ErrorPerSceneOrdersScenesByIcinessWithMedianAndRange) {
  const fs::path dir = terrafe::testing::TempRoot() / "terrafe_error_per_scene_test";
  fs::remove_all(dir);
  const fs::path png = dir / "per_scene.png";
  try {
    PlotErrorPerScene(TwoLabelSummary(), png);
  } catch (const Error& e) {
    if (std::system("gnuplot --version > /dev/null 2>&1") != 0) GTEST_SKIP() << "no gnuplot";
    FAIL() << e.what();
  }
  EXPECT_GT(fs::file_size(png), 1000u);
  // x = position by iciness (scene0, scene5, scene1) ± 0.25 per label.
  const std::string dat = ReadFile(dir / "per_scene.dat");
  EXPECT_NE(dat.find("# FE: x median min max scene\n-0.25 0.0003 0.0002 0.0004 scene0\n0.75 0.0002 0.0001 0.0003 "
                     "scene5\n1.75 0.0001 5e-05 0.0002 scene1\n"),
            std::string::npos)
      << dat;
  EXPECT_NE(dat.find("# NODE: x median min max scene\n0.25 0.0004 0.0003 0.0006 scene0\n"), std::string::npos) << dat;
  const std::string gp = ReadFile(dir / "per_scene.gp");
  EXPECT_NE(gp.find("\"scene5\\nθ = 0.812\\n(interp.)\" 1"), std::string::npos) << gp;
  EXPECT_NE(gp.find("FE (3 models)"), std::string::npos) << gp;
  EXPECT_THROW(PlotErrorPerScene(OneStepSummary{}, png), Error);
  fs::remove_all(dir);
}

TEST(Plotting, ReadsOneStepSummaryAndPerModelTables) {
  const fs::path dir = terrafe::testing::TempRoot() / "terrafe_read_summary_test";
  fs::remove_all(dir);
  const auto summary = TwoLabelSummary();
  WriteOneStepSummaryCsv(dir / "one_step.summary.csv", summary);
  const auto read = ReadOneStepSummaryCsv(dir / "one_step.summary.csv");
  EXPECT_EQ(read.labels, summary.labels);
  EXPECT_EQ(read.scenes, summary.scenes);
  EXPECT_EQ(read.roles, summary.roles);
  EXPECT_EQ(read.median, summary.median);
  EXPECT_EQ(read.max, summary.max);
  // A per-model table: models sharing a name are summarised.
  WriteFileAtomically(dir / "one_step.csv",
                      "scene,role,queries,mse_FE,mse_FE,mse_NODE\nscene5,interpolation,100,1,3,7\n");
  const auto table = ReadOneStepSummaryCsv(dir / "one_step.csv");
  ASSERT_EQ(table.labels, (std::vector<std::string>{"FE", "NODE"}));
  EXPECT_EQ(table.runs, (std::vector<int>{2, 1}));
  EXPECT_DOUBLE_EQ(table.median[0][0], 2.0);
  EXPECT_DOUBLE_EQ(table.max[0][0], 3.0);
  WriteFileAtomically(dir / "bad.csv", "scene,role,median_FE,min_FE,max_FE\nscene5,interpolation,1,x,3\n");
  try {
    ReadOneStepSummaryCsv(dir / "bad.csv");
    FAIL() << "expected an InputError";
  } catch (const InputError& e) {
    EXPECT_EQ(e.line(), 2u);
    EXPECT_EQ(e.field(), "min_FE");
  }
  fs::remove_all(dir);
}

}  // namespace
}  // namespace terrafe::experiments
