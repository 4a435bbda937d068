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

}  // namespace
}  // namespace terrafe::experiments
