#include "terrafe/experiments/datasets.h"
#include "test_support.h"

#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "terrafe/core/error.h"

namespace terrafe::experiments {
namespace {

namespace fs = std::filesystem;

data::TransitionSet MakeSet(const std::string& scene, int n) {
  data::TransitionSet set;
  set.scene = scene;
  set.source = "run_" + scene;
  for (int i = 0; i < n; ++i) {
    data::Transition t;
    t.time = 0.1 * i;
    t.dt = 0.1;
    t.state[kVx] = i;
    set.transitions.push_back(t);
  }
  return set;
}

TEST(Datasets, SplitsTrainingScenesAndHoldsOutTheRest) {
  const std::vector<data::TransitionSet> sets{MakeSet("scene0", 100), MakeSet("scene5", 50), MakeSet("scene1", 40),
                                              MakeSet("scene2", 100)};
  const auto learning = BuildLearningData(sets, {"scene0", "scene2"}, {});
  ASSERT_EQ(learning.train_scenes.size(), 2u);
  EXPECT_EQ(learning.train_scenes[0].train.size(), 80u);
  EXPECT_EQ(learning.train_scenes[0].test.size(), 20u);
  ASSERT_EQ(learning.eval_sets.size(), 4u);
  EXPECT_EQ(learning.eval_sets[0].role, "in_distribution");
  EXPECT_EQ(learning.eval_sets[0].transitions.size(), 20u);
  // Held-out scenes come in full with the paper's roles.
  for (const auto& set : learning.eval_sets) {
    if (set.name == "scene5") EXPECT_EQ(set.role, "interpolation");
    if (set.name == "scene1") {
      EXPECT_EQ(set.role, "extrapolation");
      EXPECT_EQ(set.transitions.size(), 40u);
    }
  }
}

TEST(Datasets, MissingTrainingSceneIsNamed) {
  try {
    BuildLearningData({MakeSet("grass", 10)}, {"gravel"}, {});
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("'gravel' is not in the data (scenes found: grass)"), std::string::npos)
        << e.what();
  }
}

TEST(Datasets, ExpandRunDirsFindsRunsAndRejectsOtherPaths) {
  const fs::path shared = TERRAFE_SHARED_DATA_DIR;
  if (!fs::exists(shared)) GTEST_SKIP() << "no shared data";
  const auto runs = ExpandRunDirs({shared / "jackal-bluebonnet", shared / "phoenix-warthog/pavement-ice-switching"});
  ASSERT_EQ(runs.size(), 5u);
  EXPECT_EQ(runs[0].filename(), "grass");
  EXPECT_EQ(runs[4].filename(), "pavement-ice-switching");
  EXPECT_THROW(ExpandRunDirs({shared / "no-such-folder"}), InputError);
  EXPECT_THROW(ExpandRunDirs({shared.parent_path() / "hooks"}), InputError);
  // Runs without triggers are labelled with their folder name.
  const auto loaded = LoadRuns({runs[0]}, {});
  ASSERT_FALSE(loaded.sets.empty());
  EXPECT_EQ(loaded.sets[0].scene, "grass");
}

}  // namespace
}  // namespace terrafe::experiments

namespace terrafe::experiments {
namespace {

TEST(TrainingProvenance, RoundTripsAndIsFoundFromTheCheckpointFolder) {
  const fs::path dir = terrafe::testing::TempRoot() / "terrafe_provenance_test";
  fs::remove_all(dir);
  TrainingProvenance p;
  p.train_scenes = {"scene0", "scene2"};
  p.split.seed = 7;
  p.split.train_fraction = 0.75;
  p.runs = {"runs/sim"};
  WriteTrainingProvenance(dir / "data.json", p);
  fs::create_directories(dir / "checkpoint");
  TrainingProvenance back;
  ASSERT_TRUE(ReadTrainingProvenance(dir / "checkpoint", &back));
  EXPECT_EQ(back.train_scenes, p.train_scenes);
  EXPECT_EQ(back.split.seed, 7u);
  EXPECT_DOUBLE_EQ(back.split.train_fraction, 0.75);
  EXPECT_FALSE(ReadTrainingProvenance(dir / "checkpoint" / "none", &back));
  std::ofstream(dir / "data.json") << "{ broken";
  EXPECT_THROW(ReadTrainingProvenance(dir, &back), InputError);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace terrafe::experiments
