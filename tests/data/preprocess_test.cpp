#include "terrafe/data/preprocess.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <numbers>

#include "synthetic_log.h"
#include "terrafe/core/body_frame.h"
#include "terrafe/core/error.h"
#include "terrafe/core/se2.h"

namespace terrafe::data {
namespace {

using testing::MakeSyntheticLog;
using testing::SyntheticSpec;

void ExpectAccountingHolds(const PreprocessReport& r) {
  EXPECT_EQ(r.odom_rows_read, r.rows_kept + r.subsampled_out_rows + r.dropped_rows()) << r.Summary();
}

const OdomSample& RowAt(const DrivingLog& log, double t) {
  const auto it = std::find_if(log.odom.begin(), log.odom.end(), [&](const OdomSample& s) { return s.stamp == t; });
  EXPECT_NE(it, log.odom.end()) << "no odometry row at t = " << t;
  return it == log.odom.end() ? log.odom.front() : *it;
}

// Chains ApplyBodyFrameDelta from the first state of each set and compares every
// re-integrated pose with the logged pose of the kept row.
void ExpectReintegrationReproducesLog(const DrivingLog& log, const std::vector<TransitionSet>& sets, double tol) {
  for (const TransitionSet& set : sets) {
    ASSERT_FALSE(set.empty());
    StateArray x = set.transitions.front().state;
    for (std::size_t i = 0; i < set.size(); ++i) {
      const Transition& tr = set.transitions[i];
      x = ApplyBodyFrameDelta(x, tr.delta);
      const double t_next = tr.time + tr.dt;
      const OdomSample& logged = RowAt(log, t_next);
      ASSERT_NEAR(x[kPx], logged.x, tol) << "set at " << set.start_time << ", step " << i;
      ASSERT_NEAR(x[kPy], logged.y, tol) << "set at " << set.start_time << ", step " << i;
      ASSERT_NEAR(WrapAngle(x[kPsi] - logged.yaw), 0.0, 1e-9) << "step " << i;
      ASSERT_NEAR(x[kVx], logged.vx, 1e-9);
      ASSERT_NEAR(x[kVy], logged.vy, 1e-9);
      ASSERT_NEAR(x[kWz], logged.wz, 1e-9);
      if (i + 1 < set.size()) {
        // The set is one unbroken chain.
        ASSERT_EQ(set.transitions[i + 1].time, t_next);
        ASSERT_NEAR(set.transitions[i + 1].state[kPsi], x[kPsi], 1e-9);
      }
    }
    EXPECT_EQ(set.end_time, set.transitions.back().time + set.transitions.back().dt);
  }
}

TEST(PreprocessTest, FrameRoundTripWithYawWrappingManyTimes) {
  const DrivingLog log = MakeSyntheticLog({.duration_s = 60.0, .time_jitter_s = 0.002, .yaw_rate = 2.0});
  PreprocessReport report;
  const auto sets = BuildTransitionSets(log, {}, &report);
  ASSERT_EQ(sets.size(), 1u) << report.Summary();
  ExpectAccountingHolds(report);
  // Yaw crossed +-pi many times, and the states carry it unwrapped.
  int crossings = 0;
  for (std::size_t i = 1; i < log.odom.size(); ++i) crossings += std::abs(log.odom[i].yaw - log.odom[i - 1].yaw) > 3;
  EXPECT_GT(crossings, 15);
  const auto& tr = sets[0].transitions;
  EXPECT_GT(tr.back().state[kPsi] - tr.front().state[kPsi], 30 * std::numbers::pi);
  for (const Transition& t : tr) EXPECT_LT(std::abs(t.delta[kPsi]), 1.0);
  ExpectReintegrationReproducesLog(log, sets, 1e-6);
  // The delta is the model frame of DESIGN.md: (dx_b, dy_b) in body-t coordinates.
  const Transition& t0 = tr[10];
  const OdomSample& next = RowAt(log, t0.time + t0.dt);
  const Vec2 body = Rotate({next.x - t0.state[kPx], next.y - t0.state[kPy]}, -t0.state[kPsi]);
  EXPECT_NEAR(t0.delta[kPx], body.x, 1e-12);
  EXPECT_NEAR(t0.delta[kPy], body.y, 1e-12);
}

TEST(PreprocessTest, SubsamplingKeepsTrueDt) {
  const DrivingLog log = MakeSyntheticLog({.duration_s = 30.0, .odom_rate_hz = 80.0, .time_jitter_s = 0.003});
  PreprocessReport report;
  const auto sets = BuildTransitionSets(log, {}, &report);
  ASSERT_EQ(sets.size(), 1u);
  double sum = 0.0;
  for (const Transition& t : sets[0].transitions) {
    // dt is the difference of two logged stamps, never a nominal value.
    const OdomSample& a = RowAt(log, t.time);
    const OdomSample& b = RowAt(log, t.time + t.dt);
    EXPECT_EQ(t.dt, b.stamp - a.stamp);
    EXPECT_GE(t.dt, 0.1 - 0.5 / 80.0 - 2 * 0.003);
    EXPECT_LE(t.dt, 0.1 + 0.5 / 80.0 + 2 * 0.003);
    sum += t.dt;
  }
  EXPECT_NEAR(sum / sets[0].size(), 0.1, 0.003);
  EXPECT_NEAR(static_cast<double>(sets[0].size()), 300.0, 5.0);
  EXPECT_GT(report.subsampled_out_rows, 2000u);
  EXPECT_EQ(report.dropped_rows(), 0u) << report.Summary();
  ExpectAccountingHolds(report);
}

TEST(PreprocessTest, TargetRateIsAnOption) {
  const DrivingLog log = MakeSyntheticLog({.duration_s = 10.0});
  PreprocessOptions options;
  options.target_rate_hz = 20.0;
  options.min_dt_s = 0.025;
  options.max_gap_s = 0.075;
  const auto sets = BuildTransitionSets(log, options);
  ASSERT_EQ(sets.size(), 1u);
  for (const Transition& t : sets[0].transitions) EXPECT_NEAR(t.dt, 0.05, 1e-9);
}

TEST(PreprocessTest, CommandIsLatestAtOrBefore) {
  DrivingLog log = MakeSyntheticLog({.duration_s = 2.0, .odom_rate_hz = 10.0});
  // Odometry at exactly 0.0, 0.1, ..., 2.0 (as computed by the generator).
  log.commands.clear();
  auto command = [](double t, double v) {
    CommandSample c;
    c.time = t;
    c.linear_x = v;
    c.angular_z = -v;
    return c;
  };
  log.commands.push_back(command(-1.0, 1.0));
  log.commands.push_back(command(log.odom[3].stamp, 2.0));                          // exactly at a row: in force
  log.commands.push_back(command(std::nextafter(log.odom[6].stamp, 10.0), 3.0));    // just after: not yet
  log.commands.push_back(command(log.odom[8].stamp - 1e-9, 4.0));
  log.commands.push_back(command(log.odom[8].stamp - 1e-10, 5.0));                  // later one wins
  log.commands.push_back(command(log.odom[12].stamp, 6.0));
  PreprocessOptions no_timeout;
  no_timeout.max_command_age_s = 0.0;  // the last command stays in force
  const auto sets = BuildTransitionSets(log, no_timeout);
  ASSERT_EQ(sets.size(), 1u);
  const auto& tr = sets[0].transitions;
  ASSERT_EQ(tr.size(), 20u);
  const double expected_v[] = {1, 1, 1, 2, 2, 2, 2, 3, 5, 5};
  for (std::size_t i = 0; i < std::size(expected_v); ++i) {
    EXPECT_EQ(tr[i].command[kVCmd], expected_v[i]) << "row " << i;
    EXPECT_EQ(tr[i].command[kWCmd], -expected_v[i]) << "row " << i;
  }

  // Brute force on an irregular command stream.
  DrivingLog irregular = MakeSyntheticLog({.duration_s = 10.0, .time_jitter_s = 0.003, .command_rate_hz = 33.0});
  PreprocessOptions options;
  const auto irregular_sets = BuildTransitionSets(irregular, options);
  for (const TransitionSet& set : irregular_sets) {
    for (const Transition& t : set.transitions) {
      const CommandSample* latest = nullptr;
      for (const CommandSample& c : irregular.commands) {
        if (c.time <= t.time) latest = &c;
      }
      ASSERT_NE(latest, nullptr);
      EXPECT_EQ(t.command[kVCmd], latest->linear_x);
      EXPECT_EQ(t.command[kWCmd], latest->angular_z);
    }
  }
}

TEST(PreprocessTest, DropsDuplicatesNonIncreasingTimeAndSpikesWithCounts) {
  DrivingLog log = MakeSyntheticLog({.duration_s = 10.0});
  const std::size_t n = log.odom.size();
  std::vector<OdomSample> rows;
  for (std::size_t i = 0; i < n; ++i) {
    rows.push_back(log.odom[i]);
    if (i == 100 || i == 200 || i == 300 || i == 400 || i == 500) rows.push_back(log.odom[i]);  // 5 duplicates
    if (i == 150 || i == 250 || i == 350) {  // 3 rows back in time, different content
      OdomSample back = log.odom[i - 5];
      back.x += 0.001;
      rows.push_back(back);
    }
    if (i == 600 || i == 700 || i == 800 || i == 900) {  // 4 isolated pose spikes
      rows.back().x += 5.0;
    }
  }
  log.odom = rows;
  PreprocessReport report;
  const auto sets = BuildTransitionSets(log, {}, &report);
  EXPECT_EQ(report.duplicate_rows, 5u) << report.Summary();
  EXPECT_EQ(report.non_increasing_time_rows, 3u) << report.Summary();
  EXPECT_EQ(report.spike_rows, 4u) << report.Summary();
  EXPECT_EQ(report.repeated_rows, 0u);
  EXPECT_EQ(report.discontinuity_splits, 0u);
  EXPECT_EQ(report.odom_rows_read, n + 8);
  ExpectAccountingHolds(report);
  EXPECT_NE(report.Summary().find("5 duplicate rows"), std::string::npos) << report.Summary();
  EXPECT_NE(report.Summary().find("4 spike rows"), std::string::npos) << report.Summary();
  EXPECT_EQ(report.BriefDrops(), "duplicate 5, non-increasing 3, spike 4");
  for (const TransitionSet& set : sets) {
    for (const Transition& t : set.transitions) EXPECT_LT(std::hypot(t.delta[kPx], t.delta[kPy]), 0.5);
  }
}

TEST(PreprocessTest, VelocitySpikeIsDropped) {
  DrivingLog log = MakeSyntheticLog({.duration_s = 5.0});
  log.odom[200].vx = 40.0;   // beyond max_speed_mps
  log.odom[300].wz = -25.0;  // beyond max_yaw_rate_rps
  log.odom[301].vy = 1.5;    // 1.45 m/s in 10 ms: 145 m/s^2
  PreprocessReport report;
  BuildTransitionSets(log, {}, &report);
  EXPECT_EQ(report.spike_rows, 3u) << report.Summary();
  ExpectAccountingHolds(report);
}

TEST(PreprocessTest, PersistentJumpIsADiscontinuityNotASpike) {
  DrivingLog log = MakeSyntheticLog({.duration_s = 6.0});
  for (std::size_t i = 300; i < log.odom.size(); ++i) log.odom[i].y += 10.0;  // e.g. a localisation reset
  PreprocessReport report;
  const auto sets = BuildTransitionSets(log, {}, &report);
  EXPECT_EQ(report.spike_rows, 0u) << report.Summary();
  EXPECT_EQ(report.discontinuity_splits, 1u) << report.Summary();
  ASSERT_EQ(sets.size(), 2u);
  EXPECT_GE(sets[1].start_time, log.odom[300].stamp);
  EXPECT_LT(sets[0].end_time, log.odom[300].stamp);
  ExpectReintegrationReproducesLog(log, sets, 1e-6);
}

TEST(PreprocessTest, RepeatedRowsKeepTheFirstOccurrence) {
  // 100 Hz rows that update every 10th row (the Jackal pattern).
  DrivingLog log = MakeSyntheticLog({.duration_s = 10.0});
  for (std::size_t i = 0; i < log.odom.size(); ++i) {
    const std::size_t first = i - i % 10;
    const double t = log.odom[i].stamp;
    log.odom[i] = log.odom[first];
    log.odom[i].stamp = log.odom[i].record_time = t;
  }
  PreprocessReport report;
  const auto sets = BuildTransitionSets(log, {}, &report);
  ASSERT_EQ(sets.size(), 1u) << report.Summary();
  EXPECT_EQ(report.repeated_rows, 900u) << report.Summary();
  EXPECT_EQ(report.stalled_rows, 0u);
  for (const Transition& t : sets[0].transitions) {
    EXPECT_NEAR(t.dt, 0.1, 1e-9);
    const std::size_t row = static_cast<std::size_t>(std::llround(t.time * 100.0));
    EXPECT_EQ(row % 10, 0u) << "a repeat was used instead of the first occurrence at t = " << t.time;
  }
  ExpectAccountingHolds(report);
}

TEST(PreprocessTest, StallWhileCommandedToMoveIsDroppedAndSplits) {
  DrivingLog log = MakeSyntheticLog({.duration_s = 10.0});
  // Frozen from row 400 (t = 4.0) to row 549, commanded speed ~1 m/s throughout.
  for (std::size_t i = 401; i < 550; ++i) {
    const double t = log.odom[i].stamp;
    log.odom[i] = log.odom[400];
    log.odom[i].stamp = log.odom[i].record_time = t;
  }
  PreprocessReport report;
  const auto sets = BuildTransitionSets(log, {}, &report);
  EXPECT_EQ(report.stalled_rows, 149u) << report.Summary();
  EXPECT_EQ(report.stall_splits, 1u) << report.Summary();
  ASSERT_EQ(sets.size(), 2u);
  EXPECT_LE(sets[0].end_time, log.odom[400].stamp);
  EXPECT_GE(sets[1].start_time, log.odom[550].stamp);
  ExpectAccountingHolds(report);
  EXPECT_NE(report.Summary().find("stalled"), std::string::npos);
}

TEST(PreprocessTest, FrozenOdometryWhileStandingStillIsKept) {
  // A parked robot: every row identical but the time, and zero commands.
  DrivingLog log;
  log.name = "parked";
  for (int i = 0; i <= 1000; ++i) {
    OdomSample s;
    s.stamp = s.record_time = 0.01 * i;
    s.x = 1.0;
    s.y = 2.0;
    s.yaw = 3.1;
    log.odom.push_back(s);
  }
  for (int i = -1; i <= 200; ++i) {
    CommandSample c;
    c.time = 0.05 * i;
    log.commands.push_back(c);
  }
  PreprocessReport report;
  const auto sets = BuildTransitionSets(log, {}, &report);
  EXPECT_EQ(report.stalled_rows, 0u) << report.Summary();
  EXPECT_EQ(report.repeated_rows, 0u) << report.Summary();
  ASSERT_EQ(sets.size(), 1u) << report.Summary();
  EXPECT_EQ(sets[0].size(), 100u);
  for (const Transition& t : sets[0].transitions) {
    for (double d : t.delta) EXPECT_EQ(d, 0.0);
  }
  // The same frozen odometry while commanded to move is a stall.
  for (CommandSample& c : log.commands) c.linear_x = 0.5;
  BuildTransitionSets(log, {}, &report);
  EXPECT_EQ(report.stalled_rows, 1000u) << report.Summary();
}

TEST(PreprocessTest, GapSplitsTheRun) {
  DrivingLog log = MakeSyntheticLog({.duration_s = 10.0});
  log.odom.erase(log.odom.begin() + 300, log.odom.begin() + 330);  // 0.31 s without odometry
  PreprocessReport report;
  const auto sets = BuildTransitionSets(log, {}, &report);
  ASSERT_EQ(sets.size(), 2u) << report.Summary();
  EXPECT_EQ(report.gap_splits, 1u);
  EXPECT_EQ(report.dropped_rows(), 0u);
  for (const TransitionSet& set : sets) {
    for (const Transition& t : set.transitions) EXPECT_LE(t.dt, 0.15);
  }
  ExpectReintegrationReproducesLog(log, sets, 1e-6);
}

TEST(PreprocessTest, CommandsBeforeOdometryAndRowsBeforeFirstCommand) {
  // Commands start 0.5 s before the odometry: 10 of them (20 Hz) precede it.
  DrivingLog early = MakeSyntheticLog({.duration_s = 5.0, .command_start_s = -0.5 + 1e-9});
  PreprocessReport report;
  BuildTransitionSets(early, {}, &report);
  EXPECT_EQ(report.commands_before_odometry, 10u) << report.Summary();
  EXPECT_EQ(report.before_first_command_rows, 0u);
  EXPECT_NE(report.Summary().find("10 before the first odometry row"), std::string::npos) << report.Summary();

  // Commands start 1.005 s after the odometry: rows 0..100 (t <= 1.0) have no command.
  DrivingLog late = MakeSyntheticLog({.duration_s = 5.0, .command_start_s = 1.005});
  const auto sets = BuildTransitionSets(late, {}, &report);
  EXPECT_EQ(report.before_first_command_rows, 101u) << report.Summary();
  EXPECT_EQ(report.commands_before_odometry, 0u);
  ASSERT_EQ(sets.size(), 1u);
  EXPECT_GE(sets[0].start_time, 1.005);
  ExpectAccountingHolds(report);
}

TEST(PreprocessTest, StaleCommandsAreNotInForce) {
  DrivingLog log = MakeSyntheticLog({.duration_s = 6.0});
  // No command between 2 s and 3 s: rows more than 0.5 s after the last one are dropped.
  std::erase_if(log.commands, [](const CommandSample& c) { return c.time > 2.0 && c.time < 3.0; });
  PreprocessReport report;
  const auto sets = BuildTransitionSets(log, {}, &report);
  std::size_t expected = 0;
  for (const OdomSample& s : log.odom) {
    const CommandSample* latest = nullptr;
    for (const CommandSample& c : log.commands) {
      if (c.time <= s.stamp) latest = &c;
    }
    expected += latest != nullptr && s.stamp - latest->time > 0.5;
  }
  EXPECT_GT(expected, 40u);
  EXPECT_EQ(report.stale_command_rows, expected) << report.Summary();
  EXPECT_EQ(report.command_splits, 1u);
  EXPECT_EQ(sets.size(), 2u);
  ExpectAccountingHolds(report);
}

TEST(PreprocessTest, CommandsWithNonIncreasingTimeAreDropped) {
  DrivingLog log = MakeSyntheticLog({.duration_s = 3.0});
  log.commands.insert(log.commands.begin() + 10, log.commands[5]);  // back in time
  log.commands.insert(log.commands.begin() + 20, log.commands[19]);  // same time
  PreprocessReport report;
  BuildTransitionSets(log, {}, &report);
  EXPECT_EQ(report.command_non_increasing_rows, 2u);
}

TEST(PreprocessTest, TriggersSplitIntoLabelledSets) {
  DrivingLog log = MakeSyntheticLog({.duration_s = 20.0});
  log.triggers = {{5.0, "scene_1"}, {10.0, "scene_0"}, {12.0, "scene_0"}, {15.0, "Scene 5"}};
  PreprocessReport report;
  auto sets = BuildTransitionSets(log, {}, &report);
  ASSERT_EQ(sets.size(), 3u) << report.Summary();
  EXPECT_EQ(sets[0].scene, "scene1");
  EXPECT_EQ(sets[1].scene, "scene0");  // the repeated scene_0 trigger does not split
  EXPECT_EQ(sets[2].scene, "scene5");
  EXPECT_GE(sets[0].start_time, 5.0);
  EXPECT_LT(sets[0].end_time, 10.0);
  EXPECT_GE(sets[1].start_time, 10.0);
  EXPECT_LT(sets[1].end_time, 15.0);
  EXPECT_GE(sets[2].start_time, 15.0);
  EXPECT_EQ(report.unlabelled_rows, 500u);  // t < 5: terrain unknown
  EXPECT_EQ(report.scene_splits, 2u);
  ExpectAccountingHolds(report);

  // With options.scene, the rows before the first trigger have that terrain.
  PreprocessOptions options;
  options.scene = "scene_0";
  sets = BuildTransitionSets(log, options, &report);
  ASSERT_EQ(sets.size(), 4u);
  EXPECT_EQ(sets[0].scene, "scene0");
  EXPECT_EQ(report.unlabelled_rows, 0u);
}

TEST(PreprocessTest, WithoutTriggersOneSetWithTheOptionLabel) {
  const DrivingLog log = MakeSyntheticLog({.duration_s = 5.0});
  EXPECT_EQ(BuildTransitionSets(log).at(0).scene, "");
  PreprocessOptions options;
  options.scene = "scene_7";
  const auto sets = BuildTransitionSets(log, options);
  ASSERT_EQ(sets.size(), 1u);
  EXPECT_EQ(sets[0].scene, "scene7");
  EXPECT_EQ(sets[0].source, "synthetic");
}

TEST(PreprocessTest, RecordingClockIsAnOption) {
  DrivingLog log = MakeSyntheticLog({.duration_s = 5.0});
  for (OdomSample& s : log.odom) s.stamp = 0.0;  // a log without measurement stamps
  PreprocessReport report;
  EXPECT_TRUE(BuildTransitionSets(log, {}, &report).empty());
  PreprocessOptions options;
  options.odom_clock = OdomClock::kRecording;
  EXPECT_EQ(BuildTransitionSets(log, options).size(), 1u);
}

TEST(PreprocessTest, InvalidOptionsAreRejected) {
  PreprocessOptions options;
  options.target_rate_hz = -1;
  std::string error;
  EXPECT_FALSE(options.IsValid(&error));
  EXPECT_NE(error.find("PreprocessOptions.target_rate_hz = -1"), std::string::npos) << error;
  EXPECT_THROW(BuildTransitionSets(MakeSyntheticLog({.duration_s = 1.0}), options), OptionsError);
  options = {};
  options.max_gap_s = 0.05;
  EXPECT_FALSE(options.IsValid(&error));
  EXPECT_NE(error.find("max_gap_s"), std::string::npos);
  EXPECT_TRUE(PreprocessOptions{}.IsValid(&error));
}

TEST(PreprocessTest, EmptyLogGivesNoSets) {
  DrivingLog log;
  PreprocessReport report;
  EXPECT_TRUE(BuildTransitionSets(log, {}, &report).empty());
  EXPECT_EQ(report.rows_kept, 0u);
}

TEST(PreprocessTest, NormalizesSceneLabels) {
  EXPECT_EQ(NormalizeSceneLabel("scene_1"), "scene1");
  EXPECT_EQ(NormalizeSceneLabel(" Scene-12 "), "scene12");
  EXPECT_EQ(NormalizeSceneLabel("scene 0"), "scene0");
  EXPECT_EQ(NormalizeSceneLabel("scene5"), "scene5");
  EXPECT_EQ(NormalizeSceneLabel("gravel"), "gravel");
  EXPECT_EQ(NormalizeSceneLabel("scene_x"), "scene_x");
}

}  // namespace
}  // namespace terrafe::data
