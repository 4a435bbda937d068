// Row accounting (issue 12, C.18), --initial-scene (A.2) and command bounds (A.7).
#include <gtest/gtest.h>

#include <cmath>

#include "bursty_log.h"
#include "synthetic_log.h"
#include "terrafe/core/error.h"
#include "terrafe/core/rng.h"
#include "terrafe/data/log_io.h"
#include "terrafe/data/preprocess.h"

namespace terrafe::data {
namespace {

using testing::MakeSyntheticLog;

void ExpectAccountingHolds(const PreprocessReport& r, const std::string& what) {
  ASSERT_EQ(r.odom_rows_read, r.rows_kept + r.subsampled_out_rows + r.dropped_rows()) << what << "\n" << r.Summary();
  ASSERT_LE(r.dropped_rows(), r.odom_rows_read) << what;
}

// A log with every defect the loader knows, placed at random.
DrivingLog RandomDefectiveLog(std::uint64_t seed) {
  Rng rng(seed);
  DrivingLog log = MakeSyntheticLog({.duration_s = rng.Uniform(1.0, 8.0),
                                     .odom_rate_hz = rng.Uniform(20.0, 120.0),
                                     .time_jitter_s = rng.Bernoulli(0.5) ? 0.002 : 0.0,
                                     .command_start_s = rng.Uniform(-0.5, 1.0),
                                     .seed = seed});
  std::vector<OdomSample> out;
  for (std::size_t i = 0; i < log.odom.size(); ++i) {
    OdomSample s = log.odom[i];
    const double u = rng.Uniform();
    if (u < 0.05 && !out.empty()) out.push_back(out.back());                   // duplicate
    else if (u < 0.10 && !out.empty()) { s = out.back(); s.stamp += 0.001; s.record_time = s.stamp; }  // repeat
    else if (u < 0.14) s.vx = 100.0;                                           // absolute spike
    else if (u < 0.20) s.x += rng.Uniform(-50.0, 50.0);                       // pose jump
    else if (u < 0.23) { s.stamp -= 0.5; s.record_time = s.stamp; }            // time going back
    out.push_back(s);
    if (rng.Bernoulli(0.02)) {                                                 // a stall
      const OdomSample frozen = out.back();
      const int n = static_cast<int>(rng.UniformInt(5, 60));
      for (int k = 1; k <= n && i + 1 < log.odom.size(); ++k, ++i) {
        OdomSample f = frozen;
        f.stamp = log.odom[i + 1].stamp;
        f.record_time = f.stamp;
        out.push_back(f);
      }
    }
    if (rng.Bernoulli(0.01) && i + 30 < log.odom.size()) i += 30;               // a gap
  }
  log.odom = out;
  if (rng.Bernoulli(0.5)) {
    const double t0 = log.odom.front().stamp;
    log.triggers.push_back({t0 + rng.Uniform(0.0, 2.0), "scene_1"});
    log.triggers.push_back({t0 + rng.Uniform(2.0, 5.0), "scene0"});
  }
  if (rng.Bernoulli(0.3)) log = testing::MakeBurstyLog(log, {.seed = seed});
  return log;
}

TEST(PreprocessInvariant, RowsReadEqualKeptPlusSubsampledPlusDroppedOverRandomLogs) {
  for (std::uint64_t seed = 0; seed < 300; ++seed) {
    const DrivingLog log = RandomDefectiveLog(seed);
    PreprocessOptions options;
    Rng rng(seed + 1000);
    options.max_consecutive_spikes = static_cast<int>(rng.UniformInt(1, 5));
    options.min_segment_transitions = static_cast<std::size_t>(rng.UniformInt(1, 4));
    if (rng.Bernoulli(0.5)) options.initial_scene = "scene3";
    PreprocessReport report;
    const auto sets = BuildTransitionSets(log, options, &report);
    ExpectAccountingHolds(report, "seed " + std::to_string(seed));
    std::size_t transitions = 0;
    for (const auto& set : sets) transitions += set.size();
    ASSERT_EQ(transitions, report.transitions);
  }
}

// The case: an absolutely bad row among the rejected rows of a pose jump is
// revisited when the jump is accepted as a discontinuity, and was counted twice.
TEST(PreprocessInvariant, ASpikeRowRevisitedAfterARewindIsCountedOnce) {
  DrivingLog log = MakeSyntheticLog({.duration_s = 4.0, .odom_rate_hz = 50.0});
  for (std::size_t i = 100; i < log.odom.size(); ++i) log.odom[i].x += 30.0;  // persistent jump at row 100
  log.odom[101].vx = 100.0;                                                  // bad in itself
  PreprocessReport report;
  BuildTransitionSets(log, {}, &report);
  EXPECT_EQ(report.discontinuity_splits, 1u) << report.Summary();
  EXPECT_EQ(report.spike_rows, 1u) << report.Summary();
  ExpectAccountingHolds(report, "jump with a bad row");
}

TEST(InitialScene, RowsBeforeTheFirstTriggerAreDroppedWithTheirDurationOrLabelled) {
  DrivingLog log = MakeSyntheticLog({.duration_s = 20.0});
  log.triggers = {{5.0, "scene_2"}, {12.0, "scene_5"}};
  PreprocessReport report;
  auto sets = BuildTransitionSets(log, {}, &report);
  EXPECT_GT(report.unlabelled_rows, 400u);
  EXPECT_NEAR(report.unlabelled_s, 5.0, 0.011);
  EXPECT_EQ(report.first_trigger_time, 5.0);
  EXPECT_NE(report.Summary().find("5.0 s) before the first terrain trigger"), std::string::npos) << report.Summary();
  EXPECT_NE(report.BriefDrops().find("5.0 s before the first trigger"), std::string::npos) << report.BriefDrops();
  EXPECT_EQ(sets.front().scene, "scene2");

  PreprocessOptions options;
  options.initial_scene = "Scene 4";
  sets = BuildTransitionSets(log, options, &report);
  EXPECT_EQ(report.unlabelled_rows, 0u);
  EXPECT_EQ(report.unlabelled_s, 0.0);
  ASSERT_EQ(sets.size(), 3u);
  EXPECT_EQ(sets[0].scene, "scene4");
  EXPECT_LT(sets[0].start_time, 0.05);
  EXPECT_EQ(sets[1].scene, "scene2");

  // A log without triggers is labelled by `scene`, never by initial_scene.
  log.triggers.clear();
  options.scene = "grass";
  EXPECT_EQ(BuildTransitionSets(log, options).front().scene, "grass");
}

TEST(CommandLimits, ImplausibleCommandsAreErrorsNamingFileLineAndField) {
  const std::string header = "Time,linear.x,linear.y,linear.z,angular.x,angular.y,angular.z\n";
  const std::string ok = header + "0,1,0,0,0,0,0.5\n0.1,2,0,0,0,0,-1\n";
  EXPECT_EQ(ParseCommandCsv(ok, "cmd_vel.csv").size(), 2u);
  try {
    ParseCommandCsv(header + "0,1,0,0,0,0,0.5\n0.1,2,0,0,0,0,1e300\n", "run/cmd_vel.csv");
    FAIL() << "1e300 rad/s accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(e.file(), "run/cmd_vel.csv");
    EXPECT_EQ(e.line(), 3u);
    EXPECT_EQ(e.field(), "angular.z");
    EXPECT_NE(e.reason().find("1e+300"), std::string::npos) << e.what();
  }
  CommandLimits tight;
  tight.max_linear_mps = 1.5;
  try {
    ParseCommandCsv(ok, "cmd_vel.csv", tight);
    FAIL();
  } catch (const InputError& e) {
    EXPECT_EQ(e.line(), 3u);
    EXPECT_EQ(e.field(), "linear.x");
  }
  tight.max_linear_mps = -1;
  EXPECT_THROW(ParseCommandCsv(ok, "cmd_vel.csv", tight), OptionsError);
  PreprocessOptions options;
  options.command_limits.max_angular_rps = 0;
  EXPECT_THROW(BuildTransitionSets(MakeSyntheticLog({.duration_s = 1.0}), options), OptionsError);
}

}  // namespace
}  // namespace terrafe::data
