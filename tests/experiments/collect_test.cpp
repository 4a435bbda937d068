#include "terrafe/experiments/collect.h"
#include "test_support.h"

#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include <fcntl.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include "terrafe/core/error.h"
#include "terrafe/core/file_io.h"
#include "terrafe/data/dataset.h"
#include "terrafe/data/log_io.h"
#include "terrafe/data/preprocess.h"

extern char** environ;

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

// A run whose log files have been altered since it was written is collected again, not
// reported "up to date".
TEST_F(CollectTest, AlteredLogIsCollectedAgain) {
  CollectRequest request;
  request.scenes = {"scene0"};
  request.minutes = 0.1;
  request.out = out_;
  request.show_progress = false;
  CollectScenes(request);
  const std::string odom = ReadFile(out_ / "odom.csv");
  WriteFileAtomically(out_ / "odom.csv", odom.substr(0, odom.size() / 2));  // truncated
  CollectScenes(request);
  EXPECT_EQ(ReadFile(out_ / "odom.csv"), odom);
}

// The request of DiskFullDuringCollect, small: cmd_vel.csv (10 Hz) several times odom.csv (1 Hz).
CollectRequest DiskFullRequest(const fs::path& out, std::uint64_t seed) {
  CollectRequest request;
  request.scenes = {"scene0"};
  request.minutes = 0.2;
  request.seed = seed;
  request.base.odom_rate_hz = 1.0;
  request.out = out;
  request.show_progress = false;
  return request;
}

// Run only as the child of DiskFullDuringCollectLeavesNoCompletionRecord, under its file-size
// limit; exits as the CLI does (1 on a terrafe error).
TEST_F(CollectTest, DiskFullChild) {
  const char* out = std::getenv("TERRAFE_TEST_COLLECT_DISK_FULL_OUT");
  if (out == nullptr) GTEST_SKIP() << "runs only as a child process of the disk-full test";
  try {
    CollectScenes(DiskFullRequest(out, 2));
  } catch (const Error& e) {
    std::fprintf(stderr, "terrafe: error: %s\n", e.what());
    std::fflush(stderr);
    std::_Exit(1);
  }
  std::_Exit(0);
}

// Disk full part-way through a run (odom.csv written, cmd_vel.csv not): the old run's
// completion record must not vouch for the mix, so a rerun of the old request collects again.
TEST_F(CollectTest, DiskFullDuringCollectLeavesNoCompletionRecord) {
  CollectScenes(DiskFullRequest(out_, 1));
  const std::string odom = ReadFile(out_ / "odom.csv"), commands = ReadFile(out_ / "cmd_vel.csv");
  const auto limit = static_cast<rlim_t>(2 * odom.size());
  ASSERT_LT(limit, commands.size() * 3 / 4) << "the log files' sizes do not allow the test";
  const fs::path child_stderr = out_.parent_path() / "terrafe_collect_disk_full_stderr.txt";
  std::vector<std::string> environment{"TERRAFE_TEST_COLLECT_DISK_FULL_OUT=" + out_.string()};
  for (char** e = environ; *e != nullptr; ++e) environment.emplace_back(*e);
  std::vector<char*> envp;
  for (auto& entry : environment) envp.push_back(entry.data());
  envp.push_back(nullptr);
  std::string filter = "--gtest_filter=CollectTest.DiskFullChild";
  char* argv[] = {filter.data(), filter.data(), nullptr};
  const pid_t child = ::fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    const int err = ::open(child_stderr.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    const int null = ::open("/dev/null", O_WRONLY);
    ::dup2(null, 1);
    ::dup2(err, 2);
    std::signal(SIGXFSZ, SIG_IGN);
    const rlimit file_size{limit, limit};
    ::setrlimit(RLIMIT_FSIZE, &file_size);
    ::execve("/proc/self/exe", argv, envp.data());
    ::_exit(127);
  }
  int status = 0;
  ASSERT_EQ(::waitpid(child, &status, 0), child);
  const std::string error = ReadFile(child_stderr);
  ASSERT_TRUE(WIFEXITED(status)) << error;
  EXPECT_EQ(WEXITSTATUS(status), 1) << error;
  EXPECT_NE(error.find("cmd_vel.csv"), std::string::npos) << error;
  EXPECT_NE(ReadFile(out_ / "odom.csv"), odom) << "the new run's odom.csv was not written: the test proves nothing";
  EXPECT_EQ(ReadFile(out_ / "cmd_vel.csv"), commands);
  EXPECT_FALSE(fs::exists(out_ / "collect_config.json")) << "a completion record beside a half-written run";
  // The old request is not "up to date" on the mix: it collects its run again.
  CollectScenes(DiskFullRequest(out_, 1));
  EXPECT_EQ(ReadFile(out_ / "odom.csv"), odom);
  EXPECT_EQ(ReadFile(out_ / "cmd_vel.csv"), commands);
  fs::remove(child_stderr);
}

}  // namespace
}  // namespace terrafe::experiments
