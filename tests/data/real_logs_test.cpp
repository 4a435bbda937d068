// The five real logs of ../shared/data (see its README): they load, preprocess, and give
// sane transitions. Skipped when the logs are not there.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <iostream>
#include <map>

#include "synthetic_log.h"
#include "terrafe/core/body_frame.h"
#include "terrafe/core/se2.h"
#include "terrafe/data/log_io.h"
#include "terrafe/data/preprocess.h"
#include "terrafe/data/stats.h"

namespace terrafe::data {
namespace {

namespace fs = std::filesystem;

struct LoadedRun {
  DrivingLog log;
  PreprocessReport report;
  std::vector<TransitionSet> sets;
};

const char* const kRuns[] = {"phoenix-warthog/pavement-ice-switching", "jackal-bluebonnet/grass",
                             "jackal-bluebonnet/gravel", "jackal-bluebonnet/mulch", "jackal-bluebonnet/ice5"};

// Each log is read and preprocessed once for all tests.
const LoadedRun* Load(const std::string& run) {
  static std::map<std::string, LoadedRun> cache;
  const fs::path dir = testing::SharedDataDir() / run;
  if (!fs::exists(dir / "odom.csv")) return nullptr;
  auto it = cache.find(run);
  if (it == cache.end()) {
    LoadedRun loaded;
    loaded.log = ReadDrivingLog(dir);
    loaded.sets = BuildTransitionSets(loaded.log, {}, &loaded.report);
    it = cache.emplace(run, std::move(loaded)).first;
  }
  return &it->second;
}

std::size_t DataRows(const fs::path& file) {
  std::ifstream in(file);
  std::string line;
  std::size_t n = 0;
  while (std::getline(in, line)) n += !line.empty();
  return n - 1;
}

class RealLogTest : public ::testing::TestWithParam<const char*> {};

TEST_P(RealLogTest, LoadsAndPreprocessesToSaneTransitions) {
  const LoadedRun* run = Load(GetParam());
  if (run == nullptr) GTEST_SKIP() << "real logs not found under " << testing::SharedDataDir();
  const PreprocessReport& r = run->report;
  const fs::path dir = testing::SharedDataDir() / GetParam();
  EXPECT_EQ(r.odom_rows_read, DataRows(dir / "odom.csv"));
  EXPECT_EQ(r.command_rows_read, DataRows(dir / "cmd_vel.csv"));
  EXPECT_EQ(r.odom_rows_read, r.rows_kept + r.subsampled_out_rows + r.dropped_rows()) << r.Summary();
  EXPECT_FALSE(r.Summary().empty());
  ASSERT_FALSE(run->sets.empty());
  EXPECT_EQ(r.segments, run->sets.size());

  // About 10 transitions per second of log, each ~0.1 s.
  const double duration = run->log.odom.back().stamp - run->log.odom.front().stamp;
  std::vector<double> dts;
  for (const TransitionSet& set : run->sets) {
    EXPECT_FALSE(set.scene.empty() && !run->log.triggers.empty());
    for (const Transition& t : set.transitions) {
      ASSERT_GE(t.dt, 0.05);
      ASSERT_LE(t.dt, 0.15);
      for (double v : t.state) ASSERT_TRUE(std::isfinite(v));
      for (double v : t.delta) ASSERT_TRUE(std::isfinite(v));
      for (double v : t.command) ASSERT_TRUE(std::isfinite(v));
      ASSERT_LT(std::hypot(t.delta[kPx], t.delta[kPy]), 15.0 * t.dt);
      ASSERT_LT(std::abs(t.delta[kPsi]), 1.0);
      dts.push_back(t.dt);
    }
  }
  std::sort(dts.begin(), dts.end());
  EXPECT_NEAR(dts[dts.size() / 2], 0.1, 0.01);
  EXPECT_GT(static_cast<double>(dts.size()), 0.85 * 10.0 * duration) << r.Summary();
  std::cout << r.Summary();
}

TEST_P(RealLogTest, ReintegrationReproducesLoggedPoses) {
  const LoadedRun* run = Load(GetParam());
  if (run == nullptr) GTEST_SKIP() << "real logs not found";
  // Several Jackal rows share a stamp (a stale re-publication and the new measurement):
  // the kept row is one of them.
  std::multimap<double, const OdomSample*> by_time;
  for (const OdomSample& s : run->log.odom) by_time.emplace(s.stamp, &s);
  std::size_t checked = 0;
  for (const TransitionSet& set : run->sets) {
    StateArray x = set.transitions.front().state;
    for (const Transition& t : set.transitions) {
      x = ApplyBodyFrameDelta(x, t.delta);
      const auto [begin, end] = by_time.equal_range(t.time + t.dt);
      ASSERT_NE(begin, end);
      double best = 1e9;
      for (auto it = begin; it != end; ++it) {
        const OdomSample& s = *it->second;
        best = std::min(best, std::max({std::abs(x[kPx] - s.x), std::abs(x[kPy] - s.y),
                                        std::abs(WrapAngle(x[kPsi] - s.yaw))}));
      }
      ASSERT_LT(best, 1e-6) << "at t = " << t.time + t.dt;
      ++checked;
    }
  }
  EXPECT_EQ(checked, run->report.transitions);
}

INSTANTIATE_TEST_SUITE_P(SharedData, RealLogTest, ::testing::ValuesIn(kRuns),
                         [](const ::testing::TestParamInfo<const char*>& info) {
                           std::string name = fs::path(info.param).filename().string();
                           std::replace(name.begin(), name.end(), '-', '_');
                           return name;
                         });

TEST(RealLogs, JackalDropsTheRepeatedRowsOfItsTenHertzOdometry) {
  const LoadedRun* run = Load("jackal-bluebonnet/grass");
  if (run == nullptr) GTEST_SKIP() << "real logs not found";
  // 100 Hz rows, ~10 Hz measurements: about 90 % are re-publications or exact duplicates.
  const PreprocessReport& r = run->report;
  EXPECT_GT(r.repeated_rows + r.duplicate_rows, 0.85 * r.odom_rows_read);
  EXPECT_GT(r.duplicate_rows, 0u);
  EXPECT_EQ(run->sets.size(), 1u) << r.Summary();
  EXPECT_GT(r.commands_before_odometry, 0u);  // grass: cmd_vel starts before the odometry
}

TEST(RealLogs, PhoenixSplitsAtItsTriggers) {
  const LoadedRun* run = Load("phoenix-warthog/pavement-ice-switching");
  if (run == nullptr) GTEST_SKIP() << "real logs not found";
  const auto& triggers = run->log.triggers;
  ASSERT_EQ(triggers.size(), 5u);
  ASSERT_EQ(run->sets.size(), triggers.size()) << run->report.Summary();
  for (std::size_t i = 0; i < run->sets.size(); ++i) {
    const TransitionSet& set = run->sets[i];
    EXPECT_EQ(set.scene, NormalizeSceneLabel(triggers[i].scene));
    EXPECT_EQ(set.scene, i % 2 == 0 ? "scene1" : "scene0");
    EXPECT_GE(set.start_time, triggers[i].time);
    EXPECT_LT(set.start_time, triggers[i].time + 0.1);
    if (i + 1 < triggers.size()) {
      EXPECT_LT(set.end_time, triggers[i + 1].time);
      EXPECT_GT(set.end_time, triggers[i + 1].time - 0.2);
    }
    EXPECT_GT(set.size(), 250u);
  }
  // Before the first trigger the terrain is unknown.
  EXPECT_GT(run->report.unlabelled_rows, 0u);
  EXPECT_EQ(run->report.scene_splits, 4u);
}

TEST(RealLogs, PrintsTheStatsTable) {
  std::vector<RunStats> stats;
  for (const char* name : kRuns) {
    const LoadedRun* run = Load(name);
    if (run == nullptr) GTEST_SKIP() << "real logs not found";
    stats.push_back(ComputeRunStats(run->log, run->report, run->sets));
  }
  const std::string table = FormatRunStatsTable(stats);
  std::cout << table;
  EXPECT_NE(table.find("pavement-ice-switching"), std::string::npos);
  EXPECT_NE(table.find("scene0,scene1"), std::string::npos);
  for (const RunStats& s : stats) {
    EXPECT_NEAR(s.mean_dt_s, 0.1, 0.005);
    EXPECT_GT(s.transitions, 1000u);
    EXPECT_LE(s.speed_mps.min, s.speed_mps.max);
    EXPECT_GT(s.lateral_velocity_rms_mps, 0.0);
  }
  // The Jackal logs publish at 100 Hz but measure at ~10 Hz.
  EXPECT_NEAR(stats[1].odom_rate_hz, 100.0, 2.0);
  EXPECT_NEAR(stats[1].odom_update_rate_hz, 10.0, 1.0);
  // The per-dir entry point gives the same numbers.
  const RunStats direct = ComputeRunStats(testing::SharedDataDir() / kRuns[1]);
  EXPECT_EQ(direct.transitions, stats[1].transitions);
  EXPECT_EQ(direct.name, "grass");
}

// Sample-time recovery leaves the shipped logs as they were: none is re-timed, and each
// keeps the transitions it kept before recovery was decided per piece and per update.
TEST(RealLogs, SampleTimeRecoveryKeepsTheTransitionsOfTheShippedLogs) {
  const std::map<std::string, std::size_t> kept = {{"phoenix-warthog/pavement-ice-switching", 1444},
                                                   {"jackal-bluebonnet/grass", 1184},
                                                   {"jackal-bluebonnet/gravel", 1559},
                                                   {"jackal-bluebonnet/mulch", 1677},
                                                   {"jackal-bluebonnet/ice5", 2554}};
  for (const auto& [run, transitions] : kept) {
    const LoadedRun* loaded = Load(run);
    if (loaded == nullptr) GTEST_SKIP() << "real logs not found";
    EXPECT_FALSE(loaded->report.timing.retimed) << run << ": " << loaded->report.timing.Describe();
    EXPECT_GE(loaded->report.transitions, transitions * 998 / 1000) << run << ": " << loaded->report.Summary();
    EXPECT_LE(loaded->report.transitions, transitions + 2) << run << ": " << loaded->report.Summary();
  }
}

}  // namespace
}  // namespace terrafe::data
