// `terrafe sweep`'s configuration and graph (experiments/sweep.h).
#include "terrafe/experiments/sweep.h"

#include <filesystem>

#include <gtest/gtest.h>

#include "terrafe/core/error.h"
#include "terrafe/core/file_io.h"

namespace terrafe::experiments {
namespace {

namespace fs = std::filesystem;

fs::path Write(const std::string& name, const std::string& text) {
  const fs::path dir = fs::path(testing::TempDir()) / "terrafe_sweep_test";
  fs::create_directories(dir);
  WriteFileAtomically(dir / name, text);
  return dir / name;
}

TEST(Sweep, GridIsTheProductOfItsListsInFileOrder) {
  const auto file = Write("grid.yaml",
                          "data: [/logs]\npreset: smoke\nmodels: [fe, node]\nseeds: [0, 1, 2]\n"
                          "grid:\n  learning_rate: [1.0e-3, 3.0e-4]\n  functions_per_batch: [4, 8, 16]\n");
  const SweepConfig config = LoadSweepConfig(file);
  const auto variants = SweepVariants(config);
  ASSERT_EQ(variants.size(), 6u);
  EXPECT_EQ(variants[0], (nlohmann::json{{"learning_rate", 1e-3}, {"functions_per_batch", 4}}));
  EXPECT_EQ(variants[1], (nlohmann::json{{"learning_rate", 1e-3}, {"functions_per_batch", 8}}));
  EXPECT_EQ(variants[5], (nlohmann::json{{"learning_rate", 3e-4}, {"functions_per_batch", 16}}));
  const JobGraph graph = SweepJobGraph(config, fs::path(testing::TempDir()) / "terrafe_sweep_out", "/bin/terrafe");
  EXPECT_EQ(graph.CountByKind().at("train"), 6 * 2 * 3);
  EXPECT_EQ(graph.jobs.back().id, "summary");
  EXPECT_EQ(graph.jobs.back().needs.size(), 36u);
  EXPECT_EQ(graph.jobs.front().id, "train-v00-fe-seed0");
  EXPECT_EQ(graph.jobs.front().folder, fs::path("models/v00/fe-seed0"));
  EXPECT_TRUE(graph.jobs.back().folder.empty());  // the summary writes sweep.csv at the top
  EXPECT_EQ(SweepVariants(SweepConfigFromJson(SweepConfigToJson(config))), variants);
}

TEST(Sweep, BadConfigurationsNameFileLineAndKey) {
  auto expect_error = [](const std::string& text, std::size_t line, const std::string& field) {
    const auto file = Write("bad.yaml", text);
    try {
      LoadSweepConfig(file);
      ADD_FAILURE() << "accepted:\n" << text;
    } catch (const InputError& e) {
      EXPECT_EQ(e.line(), line) << e.what();
      EXPECT_EQ(e.field(), field) << e.what();
      EXPECT_EQ(e.file(), file.string());
    }
  };
  expect_error("data: [/logs]\ngrid:\n  learnig_rate: [1]\n", 3, "grid.learnig_rate");
  expect_error("data: [/logs]\nmodels: [fe, gp]\n", 2, "models");
  expect_error("data: [/logs]\nseeds: []\n", 2, "seeds");
  expect_error("data: [/logs]\ncolour: red\n", 2, "colour");
  expect_error("preset: smoke\n", 1, "data");
  // A value the trainer refuses is an error before any job runs.
  EXPECT_THROW(LoadSweepConfig(Write("lr.yaml", "data: [/logs]\ngrid:\n  learning_rate: [2.0]\n")), OptionsError);
}

}  // namespace
}  // namespace terrafe::experiments
