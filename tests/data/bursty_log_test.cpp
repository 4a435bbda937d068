// Odometry received in bursts (issue 12, A.1): sample-time recovery keeps such runs whole.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "bursty_log.h"
#include "synthetic_log.h"
#include "terrafe/core/error.h"
#include "terrafe/data/log_io.h"
#include "terrafe/data/preprocess.h"
#include "terrafe/data/sample_times.h"

namespace terrafe::data {
namespace {

using testing::BurstSpec;
using testing::MakeBurstyLog;
using testing::MakeSyntheticLog;
using testing::SyntheticSpec;

std::vector<double> Stamps(const DrivingLog& log) {
  std::vector<double> t;
  for (const auto& s : log.odom) t.push_back(s.stamp);
  return t;
}

TEST(BurstyLogGenerator, BunchesReceiveTimesAndKeepsThePayload) {
  const DrivingLog clean = MakeSyntheticLog({.duration_s = 10.0});
  const DrivingLog bursty = MakeBurstyLog(clean, {.burst_period_s = 0.2, .burst_jitter_s = 0.05});
  ASSERT_EQ(bursty.odom.size(), clean.odom.size());
  std::size_t bunched = 0;
  for (std::size_t i = 0; i < clean.odom.size(); ++i) {
    EXPECT_EQ(bursty.odom[i].x, clean.odom[i].x);
    EXPECT_GE(bursty.odom[i].stamp, clean.odom[i].stamp);           // received after it was sampled
    EXPECT_LE(bursty.odom[i].stamp, clean.odom[i].stamp + 0.26);    // within one burst period + jitter + latency
    EXPECT_EQ(bursty.odom[i].record_time, bursty.odom[i].stamp);
    if (i > 0) {
      EXPECT_GT(bursty.odom[i].stamp, bursty.odom[i - 1].stamp);
      bunched += bursty.odom[i].stamp - bursty.odom[i - 1].stamp < 1e-5 ? 1 : 0;
    }
  }
  EXPECT_GT(bunched, clean.odom.size() * 9 / 10);
}

TEST(SampleTimes, RecoversThePeriodAndTheSampleTimesOfABurstyLog) {
  const DrivingLog clean = MakeSyntheticLog({.duration_s = 30.0, .odom_rate_hz = 100.0});
  const DrivingLog bursty = MakeBurstyLog(clean, {.burst_period_s = 0.2, .burst_jitter_s = 0.05, .latency_s = 0.003});
  SampleTimeReport report;
  const auto t = RecoverSampleTimes(bursty.odom, Stamps(bursty), {}, &report);
  ASSERT_TRUE(report.retimed) << report.Describe();
  EXPECT_EQ(report.pieces, 1u);
  EXPECT_NEAR(report.period_s, 0.01, 1e-5);
  EXPECT_GT(report.bunched_fraction(), 0.9);
  EXPECT_GT(report.agreement_after, 0.99);
  EXPECT_LT(report.agreement_before, 0.2);
  // Every recovered interval is the true 10 ms to 2 %, and the absolute time is off by at
  // most the burst latency plus one period (the freshest row of a burst is sampled up to
  // one period before it leaves).
  for (std::size_t i = 1; i < t.size(); ++i) {
    ASSERT_NEAR(t[i] - t[i - 1], 0.01, 2e-4) << "row " << i;
  }
  for (std::size_t i = 0; i < t.size(); ++i) ASSERT_NEAR(t[i], clean.odom[i].stamp, 0.003 + 0.0101) << "row " << i;
  EXPECT_GT(report.max_shift_s, 0.1);
}

TEST(SampleTimes, CleanAndJitteredLogsKeepTheirTimes) {
  const DrivingLog log = MakeSyntheticLog({.duration_s = 20.0, .time_jitter_s = 0.002});
  SampleTimeReport report;
  const auto logged = Stamps(log);
  EXPECT_EQ(RecoverSampleTimes(log.odom, logged, {}, &report), logged);
  EXPECT_FALSE(report.retimed);
  EXPECT_EQ(report.bunched, 0u);
  EXPECT_TRUE(report.rejected.empty());
}

TEST(SampleTimes, RecoveryIsRejectedWhenPoseIncrementsContradictIt) {
  // Bunched rows whose poses advance 10x what the logged speed says: the recovered
  // times cannot be confirmed, the logged ones are kept and the reason is given.
  DrivingLog clean = MakeSyntheticLog({.duration_s = 20.0});
  for (auto& s : clean.odom) {
    s.x *= 10.0;
    s.y *= 10.0;
  }
  const DrivingLog bursty = MakeBurstyLog(clean);
  SampleTimeReport report;
  const auto logged = Stamps(bursty);
  EXPECT_EQ(RecoverSampleTimes(bursty.odom, logged, {}, &report), logged);
  EXPECT_FALSE(report.retimed);
  EXPECT_NE(report.rejected.find("pose increments"), std::string::npos) << report.Describe();
}

TEST(SampleTimes, AnOutageSplitsTheFitIntoPieces) {
  DrivingLog clean = MakeSyntheticLog({.duration_s = 30.0});
  // 3 s without odometry in the middle.
  clean.odom.erase(std::remove_if(clean.odom.begin(), clean.odom.end(),
                                  [](const OdomSample& s) { return s.stamp > 12.0 && s.stamp < 15.0; }),
                   clean.odom.end());
  const DrivingLog bursty = MakeBurstyLog(clean);
  SampleTimeReport report;
  const auto t = RecoverSampleTimes(bursty.odom, Stamps(bursty), {}, &report);
  ASSERT_TRUE(report.retimed) << report.Describe();
  EXPECT_EQ(report.pieces, 2u);
  for (std::size_t i = 1; i < t.size(); ++i) {
    const double true_dt = clean.odom[i].stamp - clean.odom[i - 1].stamp;
    if (true_dt < 0.02) {
      ASSERT_NEAR(t[i] - t[i - 1], true_dt, 3e-4) << "row " << i;
    }
  }
}

TEST(SampleTimes, DisabledOrInvalidOptions) {
  const DrivingLog bursty = MakeBurstyLog(MakeSyntheticLog({.duration_s = 10.0}));
  SampleTimeOptions off;
  off.enabled = false;
  SampleTimeReport report;
  EXPECT_EQ(RecoverSampleTimes(bursty.odom, Stamps(bursty), off, &report), Stamps(bursty));
  EXPECT_FALSE(report.retimed);
  SampleTimeOptions bad;
  bad.burst_fraction = 0.0;
  EXPECT_THROW(RecoverSampleTimes(bursty.odom, Stamps(bursty), bad), OptionsError);
  EXPECT_THROW(RecoverSampleTimes(bursty.odom, {1.0}), Error);
}

// The failure: a bursty run was split into thousands of 1-2 transition segments.
TEST(PreprocessBursty, ABurstyRunStaysWholeLikeItsCleanOriginal) {
  const DrivingLog clean = MakeSyntheticLog({.duration_s = 60.0});
  const DrivingLog bursty = MakeBurstyLog(clean, {.burst_period_s = 0.15});
  PreprocessReport clean_report, report, raw_report;
  const auto clean_sets = BuildTransitionSets(clean, {}, &clean_report);
  const auto sets = BuildTransitionSets(bursty, {}, &report);
  ASSERT_TRUE(report.timing.retimed) << report.Summary();
  EXPECT_EQ(sets.size(), 1u) << report.Summary();
  EXPECT_EQ(report.discontinuity_splits, 0u);
  EXPECT_EQ(report.spike_rows, 0u);
  EXPECT_GE(report.transitions + 2, clean_report.transitions);
  EXPECT_EQ(report.odom_rows_read, report.rows_kept + report.subsampled_out_rows + report.dropped_rows());
  for (const auto& tr : sets.front().transitions) ASSERT_NEAR(tr.dt, 0.1, 0.0015);
  EXPECT_NE(report.Summary().find("re-timed"), std::string::npos);

  // With recovery off, the loader does what the issue saw: spikes and splits.
  PreprocessOptions off;
  off.sample_times.enabled = false;
  BuildTransitionSets(bursty, off, &raw_report);
  EXPECT_GT(raw_report.segments, 50u) << raw_report.Summary();
  EXPECT_GT(raw_report.spike_rows, 100u);
}

TEST(PreprocessBursty, ABurstyRealLogGivesTheTransitionsOfTheOriginal) {
  const auto dir = testing::SharedDataDir() / "jackal-bluebonnet" / "grass";
  if (!std::filesystem::exists(dir)) GTEST_SKIP() << "no shared data";
  const DrivingLog clean = ReadDrivingLog(dir);
  PreprocessReport clean_report, report;
  BuildTransitionSets(clean, {}, &clean_report);
  EXPECT_FALSE(clean_report.timing.retimed) << clean_report.timing.Describe();  // shipped logs keep their times
  const auto sets = BuildTransitionSets(MakeBurstyLog(clean, {.burst_period_s = 0.15}), {}, &report);
  ASSERT_TRUE(report.timing.retimed) << report.Summary();
  EXPECT_LE(report.segments, clean_report.segments + 1) << report.Summary();
  EXPECT_GE(report.transitions, clean_report.transitions * 99 / 100) << report.Summary();
  EXPECT_NEAR(report.timing.period_s, 0.01, 1e-4);
}

// A 10 Hz odometry re-published at 100 Hz (as the Jackal logs): every measurement row
// followed by nine repeats of it, 10 ms apart.
DrivingLog Republished(const DrivingLog& ten_hz) {
  DrivingLog out = ten_hz;
  out.odom.clear();
  for (const auto& u : ten_hz.odom) {
    for (int m = 0; m < 10; ++m) {
      OdomSample s = u;
      s.stamp = s.record_time = u.stamp + 0.01 * m;
      out.odom.push_back(s);
    }
  }
  return out;
}

// Three pose resets (5 m each) from the given times on: real discontinuities.
void AddPoseJumps(DrivingLog* log, const std::vector<double>& at) {
  for (auto& s : log->odom) {
    for (double t : at) s.x += s.stamp >= t ? 5.0 : 0.0;
  }
}

TEST(BurstyLogGenerator, CongestionNowAndThenAndALoggerThatFlushesEveryThreeUpdates) {
  const DrivingLog clean = Republished(MakeSyntheticLog({.duration_s = 60.0, .odom_rate_hz = 10.0}));
  // Congestion in some 5 s episodes only: a minority of rows bunched, the others on time.
  const DrivingLog some = MakeBurstyLog(clean, {.seed = 3, .congested_fraction = 0.2});
  std::size_t bunched = 0, on_time = 0;
  for (std::size_t i = 1; i < some.odom.size(); ++i) {
    ASSERT_GT(some.odom[i].stamp, some.odom[i - 1].stamp);
    bunched += some.odom[i].stamp - some.odom[i - 1].stamp < 1e-5 ? 1 : 0;
    on_time += std::abs(some.odom[i].stamp - (clean.odom[i].stamp + 0.003)) < 1e-9 ? 1 : 0;
  }
  EXPECT_GT(bunched, clean.odom.size() / 20);
  EXPECT_LT(bunched, clean.odom.size() / 2);
  EXPECT_GT(on_time, clean.odom.size() / 2);
  // The stalling logger: the rows of updates 3b..3b+2 (repeats included) are logged
  // together when update 3b+3 arrives.
  const DrivingLog flushed = MakeBurstyLog(clean, {.row_spacing_s = 0.0, .flush_every_updates = 3});
  ASSERT_EQ(flushed.odom.size(), clean.odom.size());
  for (std::size_t i = 0; i + 30 < clean.odom.size(); ++i) {
    EXPECT_EQ(flushed.odom[i].x, clean.odom[i].x);
    EXPECT_EQ(flushed.odom[i].stamp, flushed.odom[i / 30 * 30].stamp) << i;
    EXPECT_NEAR(flushed.odom[i].stamp, clean.odom[(i / 30 + 1) * 30].stamp + 0.003, 1e-12) << i;
  }
}

// Below the old run-wide 20 % trigger, a run bunched now and then was split at every
// burst into spikes and short segments; each piece is now decided on its own evidence,
// and its real pose jumps stay the only splits.
TEST(PreprocessBursty, ARunBunchedNowAndThenKeepsItsTransitionsAndItsRealPoseJumps) {
  DrivingLog clean = MakeSyntheticLog({.duration_s = 120.0});
  AddPoseJumps(&clean, {30.0, 60.0, 90.0});
  DrivingLog bursty = MakeBurstyLog(clean, {.seed = 5, .congested_fraction = 0.17});
  PreprocessReport clean_report, report;
  BuildTransitionSets(clean, {}, &clean_report);
  BuildTransitionSets(bursty, {}, &report);
  EXPECT_EQ(clean_report.segments, 4u) << clean_report.Summary();
  EXPECT_LT(report.timing.bunched_fraction(), 0.2) << report.timing.Describe();
  EXPECT_GT(report.timing.bunched_fraction(), 0.05) << report.timing.Describe();
  ASSERT_TRUE(report.timing.retimed) << report.Summary();
  EXPECT_EQ(report.segments, clean_report.segments) << report.Summary();
  EXPECT_LE(report.spike_rows, clean_report.spike_rows) << report.Summary();
  EXPECT_GE(report.transitions + 4, clean_report.transitions) << report.Summary();
}

// Re-timed per measurement update, not per row: a 10 Hz odometry re-published at 100 Hz
// whose logger stalls and flushes (its repeats arriving as exact duplicates of each other).
TEST(PreprocessBursty, ALoggerThatStallsAndFlushesIsRetimedPerUpdate) {
  const DrivingLog clean = Republished(MakeSyntheticLog({.duration_s = 120.0, .odom_rate_hz = 10.0}));
  PreprocessReport clean_report;
  BuildTransitionSets(clean, {}, &clean_report);
  ASSERT_EQ(clean_report.segments, 1u) << clean_report.Summary();
  for (const BurstSpec& spec : {BurstSpec{.burst_period_s = 0.03, .burst_jitter_s = 0.0, .row_spacing_s = 0.0},
                                BurstSpec{.row_spacing_s = 0.0, .flush_every_updates = 3},
                                BurstSpec{.flush_every_updates = 3}}) {
    PreprocessReport report;
    const auto sets = BuildTransitionSets(MakeBurstyLog(clean, spec), {}, &report);
    ASSERT_TRUE(report.timing.retimed) << report.Summary();
    EXPECT_NEAR(report.timing.update_period_s, 0.1, 0.006) << report.timing.Describe();
    EXPECT_EQ(report.segments, 1u) << report.Summary();
    EXPECT_EQ(report.spike_rows, 0u) << report.Summary();
    EXPECT_GE(report.transitions + 3, clean_report.transitions) << report.Summary();
  }
}

// The same two patterns on a real 100 Hz / 10 Hz log keep (nearly) its transitions.
TEST(PreprocessBursty, RealLogBunchedNowAndThenOrFlushedKeepsItsTransitions) {
  const auto dir = testing::SharedDataDir() / "jackal-bluebonnet" / "ice5";
  if (!std::filesystem::exists(dir)) GTEST_SKIP() << "no shared data";
  const DrivingLog clean = ReadDrivingLog(dir);
  PreprocessReport clean_report;
  BuildTransitionSets(clean, {}, &clean_report);
  for (const BurstSpec& spec : {BurstSpec{.row_spacing_s = 0.0, .congested_fraction = 0.15},
                                BurstSpec{.burst_period_s = 0.03, .burst_jitter_s = 0.0, .row_spacing_s = 0.0},
                                BurstSpec{.flush_every_updates = 3}}) {
    PreprocessReport report;
    BuildTransitionSets(MakeBurstyLog(clean, spec), {}, &report);
    ASSERT_TRUE(report.timing.retimed) << report.Summary();
    EXPECT_LE(report.segments, clean_report.segments) << report.Summary();
    EXPECT_GE(report.transitions, clean_report.transitions * 998 / 1000) << report.Summary();
  }
}

}  // namespace
}  // namespace terrafe::data
