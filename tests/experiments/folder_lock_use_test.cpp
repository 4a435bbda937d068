// `reproduce` and `train` refuse an output folder another run holds (issue 12 C.15),
// before writing anything into it.
#include <filesystem>
#include <string>

#include <unistd.h>

#include <gtest/gtest.h>

#include "terrafe/core/folder_lock.h"
#include "terrafe/experiments/collect.h"
#include "terrafe/experiments/navigation.h"
#include "terrafe/experiments/reproduce.h"
#include "terrafe/experiments/training.h"

namespace terrafe::experiments {
namespace {

namespace fs = std::filesystem;

fs::path FreshDir(const std::string& name) {
  const fs::path dir = fs::path(testing::TempDir()) / ("terrafe_lock_use_" + name);
  fs::remove_all(dir);
  return dir;
}

TEST(FolderLockUse, ReproduceRefusesAFolderAnotherRunHoldsNamingItsPid) {
  const fs::path out = FreshDir("reproduce");
  const FolderLock other_run(out);  // its own open file description: another run as far as flock is concerned
  ReproduceRequest request;
  request.out = out;
  request.data = {out.parent_path() / "terrafe_lock_use_no_such_logs"};  // unlocked, it fails fast in collect
  request.show_progress = false;
  try {
    RunReproduce(request);
    FAIL() << "a second reproduce ran on a held folder";
  } catch (const FolderLockedError& e) {
    EXPECT_EQ(e.holder().pid, ::getpid());
    EXPECT_NE(std::string(e.what()).find("pid " + std::to_string(::getpid())), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(out / "reproduce_config.json"));
  EXPECT_FALSE(fs::exists(out / "logs"));
}

TEST(FolderLockUse, TrainRefusesARunFolderAnotherTrainingHolds) {
  const fs::path out = FreshDir("train");
  TrainRunRequest request;
  request.options = PresetTrainerOptions("fe", "quick");
  request.out = out;
  request.verbose = false;
  request.show_progress = false;
  {
    const FolderLock other_training(out);
    EXPECT_THROW(TrainOnRuns(request, {}), FolderLockedError);
    EXPECT_FALSE(fs::exists(out / "data.json"));
  }
  // Released: the same call gets past the lock (and fails on the empty data instead).
  try {
    TrainOnRuns(request, {});
  } catch (const FolderLockedError& e) {
    FAIL() << e.what();
  } catch (const std::exception&) {
  }
}

TEST(FolderLockUse, NavigateAndCollectRefuseAFolderAnotherRunHolds) {
  const fs::path nav = FreshDir("navigate");
  NavigationOptions o;
  o.trials = 1;
  o.max_time_s = 0.2;
  o.mppi.num_samples = 8;
  o.mppi.horizon = 4;
  o.num_threads = 1;
  o.plot_rollouts = 0;
  {
    const FolderLock other_run(nav);
    EXPECT_THROW(RunNavigation(o, nav), FolderLockedError);
    EXPECT_FALSE(fs::exists(nav / "config.json"));
    EXPECT_FALSE(fs::exists(nav / "trials.csv"));
  }
  EXPECT_NO_THROW(RunNavigation(o, nav));
  EXPECT_TRUE(fs::exists(nav / "trials.csv"));

  const fs::path logs = FreshDir("collect");
  CollectRequest request;
  request.scenes = {"scene0"};
  request.minutes = 0.02;
  request.out = logs;
  request.show_progress = false;
  {
    const FolderLock other_run(logs);
    EXPECT_THROW(CollectScenes(request), FolderLockedError);
    EXPECT_FALSE(fs::exists(logs / "odom.csv"));
  }
  EXPECT_NO_THROW(CollectScenes(request));
  EXPECT_TRUE(fs::exists(logs / "odom.csv"));
}

}  // namespace
}  // namespace terrafe::experiments
