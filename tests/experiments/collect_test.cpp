#include "terrafe/experiments/collect.h"
#include "test_support.h"

#include <filesystem>

#include <gtest/gtest.h>

#include "terrafe/data/dataset.h"
#include "terrafe/data/log_io.h"
#include "terrafe/data/preprocess.h"

namespace terrafe::experiments {
namespace {

namespace fs = std::filesystem;

class CollectTest : public ::testing::Test {
 protected:
  void SetUp() override {
    out_ = terrafe::testing::TempRoot() /
           ("terrafe_collect_" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
    fs::remove_all(out_);
  }
  void TearDown() override { fs::remove_all(out_); }
  fs::path out_;
};

TEST_F(CollectTest, WritesLogsInTheRealLayoutAndSkipsUpToDateRuns) {
  CollectRequest request;
  request.scenes = {"scene_5", "scene1"};
  request.minutes = 0.5;
  request.out = out_;
  request.show_progress = false;
  const auto dirs = CollectScenes(request);
  ASSERT_EQ(dirs.size(), 2u);
  EXPECT_EQ(dirs[0], out_ / "scene5");
  for (const auto& dir : dirs) {
    EXPECT_TRUE(fs::exists(dir / "odom.csv"));
    EXPECT_TRUE(fs::exists(dir / "cmd_vel.csv"));
    EXPECT_FALSE(fs::exists(dir / "triggers.csv"));  // one terrain, no switches
    EXPECT_TRUE(fs::exists(dir / "collect_config.json"));
    const auto log = data::ReadDrivingLog(dir);
    EXPECT_NEAR(log.odom.back().stamp, 30.0, 0.05);
    data::PreprocessReport report;
    const auto sets = data::BuildTransitionSets(log, {}, &report);
    EXPECT_EQ(report.dropped_rows(), 0u) << report.Summary();
    EXPECT_GE(data::CountTransitions(sets), 290u);
  }
  // A second identical request writes nothing new.
  const auto stamp = fs::last_write_time(dirs[0] / "odom.csv");
  CollectScenes(request);
  EXPECT_EQ(fs::last_write_time(dirs[0] / "odom.csv"), stamp);
  // Different seeds give different logs; the per-scene seed depends only on (seed, scene).
  EXPECT_NE(SceneSeed(0, "scene5"), SceneSeed(1, "scene5"));
  EXPECT_NE(SceneSeed(0, "scene5"), SceneSeed(0, "scene1"));
  EXPECT_EQ(SceneSeed(7, "scene5"), SceneSeed(7, "scene5"));
}

TEST_F(CollectTest, CrossingTerrainsWritesTriggers) {
  CollectRequest request;
  request.scenes = {"scene0"};
  request.cross_scene = "scene1";
  request.minutes = 3;
  request.out = out_ / "mixed";
  request.show_progress = false;
  CollectScenes(request);
  const auto log = data::ReadDrivingLog(out_ / "mixed");
  ASSERT_GE(log.triggers.size(), 2u);
  EXPECT_EQ(log.triggers[0].scene, "scene0");
  const auto sets = data::BuildTransitionSets(log);
  bool saw_ice = false, saw_pavement = false;
  for (const auto& set : sets) {
    saw_ice |= set.scene == "scene1";
    saw_pavement |= set.scene == "scene0";
  }
  EXPECT_TRUE(saw_ice && saw_pavement);
}

TEST_F(CollectTest, UnknownSceneIsRejected) {
  CollectRequest request;
  request.scenes = {"moon"};
  request.minutes = 0.1;
  request.out = out_;
  request.show_progress = false;
  EXPECT_THROW(CollectScenes(request), std::exception);
  EXPECT_FALSE(fs::exists(out_ / "odom.csv"));
}

}  // namespace
}  // namespace terrafe::experiments
