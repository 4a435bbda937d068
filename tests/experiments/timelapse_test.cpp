#include "terrafe/experiments/timelapse.h"
#include "rollout_test_support.h"
#include "test_support.h"

#include <cmath>
#include <filesystem>

#include <gtest/gtest.h>

#include "terrafe/core/body_frame.h"
#include "terrafe/core/error.h"
#include "terrafe/core/file_io.h"
#include "terrafe/data/preprocess.h"

namespace terrafe::experiments {
namespace {

namespace fs = std::filesystem;

models::BasisSet KinematicNode() {
  Eigen::Matrix<float, 6, 6> a = Eigen::Matrix<float, 6, 6>::Zero();
  Eigen::Matrix<float, 6, 2> b = Eigen::Matrix<float, 6, 2>::Zero();
  a(kPx, kVx) = 1.0f;
  a(kPy, kVy) = 1.0f;
  a(kPsi, kWz) = 1.0f;
  models::ModelConfig config;
  config.kind = models::ModelKind::kNeuralOde;
  config.num_bases = 1;
  config.hidden = {8};
  return models::BasisSet(config, {models::testing::LinearFieldMlp(a, b)});
}

// 200 transitions at 10 Hz: slow and straight except a fast turn over [120, 150).
std::vector<data::TransitionSet> TurnLog() {
  data::TransitionSet set;
  set.source = "turn-run";
  set.scene = "scene1";
  StateArray x{0, 0, 0, 0.5, 0, 0};
  auto speed = [](int i) { return i >= 120 && i < 150 ? std::pair{3.0, 1.0} : std::pair{0.5, 0.0}; };
  for (int i = 0; i < 200; ++i) {
    data::Transition t;
    t.time = 10.0 + 0.1 * i;
    t.state = x;
    t.state[kVx] = speed(i).first;
    t.state[kWz] = speed(i).second;
    t.command = {speed(i).first, speed(i).second};
    t.dt = 0.1;
    StateArray next = ApplyBodyFrameDelta(t.state, {t.state[kVx] * 0.1, 0, t.state[kWz] * 0.1, 0, 0, 0});
    next[kVx] = speed(i + 1).first;
    next[kWz] = speed(i + 1).second;
    t.delta = BodyFrameDelta(t.state, next);
    set.transitions.push_back(t);
    x = next;
  }
  return {set};
}

TimelapseOptions SmallOptions() {
  TimelapseOptions options;
  options.horizon_s = 1.0;
  options.snapshots = 3;
  options.snapshot_every_s = 0.5;
  options.example_transitions = 10;
  return options;
}

TEST(Timelapse, PicksTheFastTurnAndRollsOutFromLoggedStates) {
  const auto sets = TurnLog();
  const auto result = ComputeRolloutTimelapse({KinematicNode(), KinematicNode()}, {"NODE", "NODE"}, sets, SmallOptions());
  EXPECT_EQ(result.horizon_steps, 10);
  EXPECT_EQ(result.every_steps, 5);
  EXPECT_EQ(result.window_steps, 20);
  // Every start in [120, 130] covers 20 turning steps; ties go to the earliest.
  EXPECT_EQ(result.window_start, 120u);
  EXPECT_NEAR(result.start_time, 22.0, 1e-9);
  EXPECT_NEAR(result.end_time, 24.0, 1e-9);
  EXPECT_NEAR(result.mean_speed, 3.0, 1e-12);
  EXPECT_NEAR(result.mean_abs_yaw_rate, 1.0, 1e-12);
  EXPECT_NEAR(result.score, 3.0, 1e-12);
  ASSERT_EQ(result.snapshots.size(), 3u);
  EXPECT_EQ(result.snapshots[2].index, 130u);
  ASSERT_EQ(result.logged.size(), 21u);
  ASSERT_EQ(result.models.size(), 2u);
  const auto& m = result.models[0];
  ASSERT_EQ(m.predicted.size(), 3u);
  ASSERT_EQ(m.predicted[1].size(), 11u);
  EXPECT_EQ(m.predicted[1][0], sets[0].transitions[125].state);
  // This model keeps wz (dwz = 0): 1 s at 1 rad/s turns by 1 rad, as the log does.
  EXPECT_NEAR(m.predicted[0].back()[kPsi] - m.predicted[0].front()[kPsi], 1.0, 1e-5);
  EXPECT_NEAR(result.logged[10][kPsi] - result.logged[0][kPsi], 1.0, 1e-9);
  EXPECT_NE(FormatTimelapseSummary(result).find("turn-run"), std::string::npos);
}

TEST(Timelapse, ModelThatGeneratedTheLogReproducesItAndAWrongOneDoesNot) {
  // Gentle driving with a hard fast turn over steps [150, 200).
  auto commands = [](int i) {
    return i >= 150 && i < 200 ? CommandArray{3.0, 1.2} : CommandArray{1.0, 0.1 * std::sin(0.1 * i)};
  };
  const auto sets = testing::GeneratedLog(testing::VehicleNode(3.0f), {300}, "scene1", commands);
  TimelapseOptions options = SmallOptions();
  options.ridge_lambda = 1e-12;
  const auto result = ComputeRolloutTimelapse({testing::VehicleNode(3.0f), testing::VehicleFe(3.0f),
                                               testing::VehicleNode(1.0f)},
                                              {"exact", "FE", "wrong"}, sets, options);
  // The window lies in the turn (the states lag the commands by about a step).
  EXPECT_GE(result.window_start, 150u);
  EXPECT_LE(result.window_start + static_cast<std::size_t>(result.window_steps), 202u);
  EXPECT_GT(result.mean_speed, 2.0);  // 1 m/s outside the turn
  for (double e : result.models[0].final_position_error_m) EXPECT_EQ(e, 0.0);
  for (double e : result.models[1].final_position_error_m) EXPECT_LT(e, 1e-6);
  for (double e : result.models[2].final_position_error_m) EXPECT_GT(e, 0.05);
}

TEST(Timelapse, WritesDataAndScriptAndRejectsShortData) {
  const auto sets = TurnLog();
  const auto result = ComputeRolloutTimelapse({KinematicNode()}, {"NODE"}, sets, SmallOptions());
  const fs::path dir = terrafe::testing::TempRoot() / "timelapse_test";
  fs::remove_all(dir);
  std::string error;
  const bool plotted = PlotRolloutTimelapse(result, dir / "timelapse.png", &error);
  const std::string dat = ReadFile(dir / "timelapse.dat");
  EXPECT_NE(dat.find("# NODE snapshot 2"), std::string::npos);
  const std::string gp = ReadFile(dir / "timelapse.gp");
  EXPECT_NE(gp.find("set size ratio -1"), std::string::npos);
  EXPECT_NE(gp.find("fastest turn"), std::string::npos);

  TimelapseOptions long_horizon = SmallOptions();
  long_horizon.horizon_s = 30.0;  // 300 steps: longer than the log
  EXPECT_THROW(ComputeRolloutTimelapse({KinematicNode()}, {"NODE"}, sets, long_horizon), Error);
  TimelapseOptions missing = SmallOptions();
  missing.scene = "scene5";
  EXPECT_THROW(ComputeRolloutTimelapse({KinematicNode()}, {"NODE"}, sets, missing), Error);
  TimelapseOptions invalid = SmallOptions();
  invalid.snapshots = 0;
  EXPECT_FALSE(invalid.IsValid(&error));
  EXPECT_NE(error.find("snapshots"), std::string::npos) << error;

  if (std::system("gnuplot --version > /dev/null 2>&1") != 0) GTEST_SKIP() << "no gnuplot";
  ASSERT_TRUE(plotted) << error;
  EXPECT_GT(fs::file_size(dir / "timelapse.png"), 1000u);
  fs::remove_all(dir);
}

// The scripted manoeuvre turns hard at speed. On pavement the robot follows a curve with
// little sideways slip; on ice the same commands spin it out: the body turns while its
// momentum carries it on, so the sideways speed becomes a large part of the motion.
TEST(Timelapse, ScriptedFastTurnSlidesOnIceAndTheWindowIsTheTurn) {
  struct TurnPhase {
    double yaw_rate = 0, max_slip = 0, speed = 0;
  };
  auto turn_phase = [](const DrivingLog& log) {
    TurnPhase p;
    int n = 0;
    for (const auto& o : log.odom) {
      if (o.stamp < 12.0) continue;  // the turn
      p.yaw_rate += std::abs(o.wz);
      p.max_slip = std::max(p.max_slip, std::abs(o.vy));
      p.speed += std::hypot(o.vx, o.vy);
      ++n;
    }
    p.yaw_rate /= n;
    p.speed /= n;
    return p;
  };
  const auto ice_log = SimulateFastTurnLog("scene1");
  ASSERT_EQ(ice_log.commands.size(), 220u);      // 22 s at 10 Hz
  ASSERT_EQ(ice_log.odom.size(), 220u * 5 + 1);  // 50 Hz, from t = 0
  const auto ice = turn_phase(ice_log);
  const auto pavement = turn_phase(SimulateFastTurnLog("scene0"));
  EXPECT_GT(pavement.yaw_rate, 0.3);  // pavement turns
  EXPECT_LT(pavement.max_slip, 1.0);
  EXPECT_GT(ice.max_slip, 3.0);       // ice slides sideways at metres per second
  EXPECT_GT(ice.speed, 2.5);          // and fast
  EXPECT_EQ(SimulateFastTurnLog("scene1").odom.back().x, ice_log.odom.back().x);  // deterministic

  data::PreprocessOptions preprocess;
  preprocess.scene = "scene1";
  const auto sets = data::BuildTransitionSets(ice_log, preprocess);
  ASSERT_EQ(sets.size(), 1u);
  TimelapseOptions options;
  const auto result = ComputeRolloutTimelapse({KinematicNode()}, {"kinematic"}, sets, options);
  EXPECT_GE(result.start_time, 10.0) << "the window should be the hard turn, not the slalom";
}

}  // namespace
}  // namespace terrafe::experiments
