#include "terrafe/sim/collect.h"
#include "test_support.h"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <numbers>

#include "terrafe/core/error.h"
#include "terrafe/sim/terrain.h"

namespace terrafe::sim {
namespace {

CollectOptions Short(double duration = 300.0) {
  CollectOptions options;
  options.duration_s = duration;
  options.seed = 42;
  return options;
}

bool SameOdom(const OdomSample& a, const OdomSample& b) {
  return a.record_time == b.record_time && a.stamp == b.stamp && a.x == b.x && a.y == b.y && a.yaw == b.yaw &&
         a.vx == b.vx && a.vy == b.vy && a.wz == b.wz;
}

TEST(Collect, CommandsWithinBoundsAtTheCommandRateAndTimesMonotonic) {
  const CollectOptions options = Short();
  const DrivingLog log = CollectDrivingLog(options);
  ASSERT_EQ(log.commands.size(), 3000u);
  ASSERT_EQ(log.odom.size(), 15001u);  // 0 .. 300 s inclusive at 50 Hz
  EXPECT_TRUE(log.triggers.empty()) << "one terrain: no triggers";
  double min_v = 1e9, max_v = -1e9, min_w = 1e9, max_w = -1e9;
  for (std::size_t i = 0; i < log.commands.size(); ++i) {
    const CommandSample& c = log.commands[i];
    EXPECT_NEAR(c.time, 0.1 * static_cast<double>(i), 1e-9);
    min_v = std::min(min_v, c.linear_x);
    max_v = std::max(max_v, c.linear_x);
    min_w = std::min(min_w, c.angular_z);
    max_w = std::max(max_w, c.angular_z);
    EXPECT_EQ(c.linear_y, 0.0);
  }
  EXPECT_GE(min_v, 0.0);
  EXPECT_LE(max_v, 5.0);
  EXPECT_GE(min_w, -1.1);
  EXPECT_LE(max_w, 1.1);
  // The excitation spans the range: standstill/braking, near top speed, hard turns both ways.
  EXPECT_LT(min_v, 0.1);
  EXPECT_GT(max_v, 4.5);
  EXPECT_LT(min_w, -1.0);
  EXPECT_GT(max_w, 1.0);
  for (std::size_t i = 1; i < log.odom.size(); ++i) {
    ASSERT_GT(log.odom[i].stamp, log.odom[i - 1].stamp);
    ASSERT_EQ(log.odom[i].record_time, log.odom[i].stamp);
    ASSERT_GE(log.odom[i].yaw, -std::numbers::pi);
    ASSERT_LT(log.odom[i].yaw, std::numbers::pi);
  }
  EXPECT_NEAR(log.odom.back().stamp, 300.0, 1e-9);
  // It actually drives: covers distance and reaches a good speed.
  double max_vx = 0.0;
  for (const auto& o : log.odom) max_vx = std::max(max_vx, o.vx);
  EXPECT_GT(max_vx, 4.0);
}

TEST(Collect, SameSeedIsBitIdenticalDifferentSeedDiffers) {
  CollectOptions options = Short(120.0);
  options.scene = "scene5";
  const DrivingLog a = CollectDrivingLog(options);
  const DrivingLog b = CollectDrivingLog(options);
  ASSERT_EQ(a.odom.size(), b.odom.size());
  ASSERT_EQ(a.commands.size(), b.commands.size());
  for (std::size_t i = 0; i < a.odom.size(); ++i) ASSERT_TRUE(SameOdom(a.odom[i], b.odom[i])) << i;
  for (std::size_t i = 0; i < a.commands.size(); ++i) {
    ASSERT_EQ(a.commands[i].linear_x, b.commands[i].linear_x);
    ASSERT_EQ(a.commands[i].angular_z, b.commands[i].angular_z);
  }
  options.seed = 43;
  const DrivingLog c = CollectDrivingLog(options);
  EXPECT_NE(a.odom.back().x, c.odom.back().x);
}

TEST(Collect, MapCrossingProducesTriggers) {
  TerrainMap map("scene0", Pavement());
  const int ice = map.AddTerrain("scene1", Ice());
  map.AddHalfPlane(1.0, 0.0, 0.0, ice);  // x >= 0 is ice, the robot starts on it at the origin
  map.AddHalfPlane(1.0, 0.0, 15.0, 0);   // x >= 15 is pavement again
  CollectOptions options = Short(600.0);
  options.area_half_size_m = 30.0;
  const DrivingLog log = CollectDrivingLog(options, &map);
  ASSERT_GE(log.triggers.size(), 3u);
  EXPECT_EQ(log.triggers[0].time, 0.0);
  EXPECT_EQ(log.triggers[0].scene, "scene1");
  for (std::size_t i = 1; i < log.triggers.size(); ++i) {
    EXPECT_GT(log.triggers[i].time, log.triggers[i - 1].time);
    EXPECT_NE(log.triggers[i].scene, log.triggers[i - 1].scene);
    // The odometry at the trigger time is at a boundary (x = 0 or x = 15).
    const auto row = static_cast<std::size_t>(std::llround(log.triggers[i].time * 50.0));
    ASSERT_LT(row, log.odom.size());
    const double x = log.odom[row].x;
    EXPECT_LT(std::min(std::abs(x), std::abs(x - 15.0)), 0.2) << "trigger at x = " << x;
  }
}

TEST(Collect, NoiseAndJitterWhenAskedFor) {
  CollectOptions options = Short(30.0);
  options.odometry.stamp_jitter_s = 0.01;
  options.odometry.velocity_noise_std_mps = 0.05;
  const DrivingLog noisy = CollectDrivingLog(options);
  const DrivingLog clean = CollectDrivingLog(Short(30.0));
  ASSERT_EQ(noisy.odom.size(), clean.odom.size());
  double diff2 = 0.0;
  bool jittered = false;
  for (std::size_t i = 0; i < noisy.odom.size(); ++i) {
    EXPECT_EQ(noisy.odom[i].stamp, clean.odom[i].stamp);
    EXPECT_GE(noisy.odom[i].record_time, noisy.odom[i].stamp);
    EXPECT_LE(noisy.odom[i].record_time, noisy.odom[i].stamp + 0.01);
    jittered = jittered || noisy.odom[i].record_time != noisy.odom[i].stamp;
    EXPECT_EQ(noisy.odom[i].x, clean.odom[i].x);  // the noise does not feed back into driving
    diff2 += std::pow(noisy.odom[i].vx - clean.odom[i].vx, 2);
  }
  EXPECT_TRUE(jittered);
  EXPECT_NEAR(std::sqrt(diff2 / static_cast<double>(noisy.odom.size())), 0.05, 0.005);
}

TEST(Collect, ProgressIsReported) {
  int calls = 0;
  double last = 0.0;
  CollectDrivingLog(Short(20.0), nullptr, [&](double t) {
    ++calls;
    EXPECT_GT(t, last);
    last = t;
  });
  EXPECT_EQ(calls, 20);
}

TEST(Collect, RejectsInvalidOptionsNamingFields) {
  CollectOptions options;
  options.duration_s = -1;
  options.command_rate_hz = 0;
  options.max_yaw_rate_radps = 9;
  options.odometry.stamp_jitter_s = -0.1;
  std::string error;
  EXPECT_FALSE(options.IsValid(&error));
  for (const char* field : {"CollectOptions.duration_s = -1", "CollectOptions.command_rate_hz = 0",
                            "CollectOptions.max_yaw_rate_radps = 9", "OdometryOptions.stamp_jitter_s = -0.1"}) {
    EXPECT_NE(error.find(field), std::string::npos) << field << " not in " << error;
  }
  EXPECT_THROW(CollectDrivingLog(options), OptionsError);
}

TEST(Collect, UnknownSceneFailsListingKnownOnes) {
  CollectOptions options = Short(1.0);
  options.scene = "sceneX";
  try {
    CollectDrivingLog(options);
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("sceneX"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("scene0"), std::string::npos);
  }
  options.scene = "scene_1";  // the alias works
  EXPECT_NO_THROW(CollectDrivingLog(options));
}

TEST(Collect, UserTerrainFromConfig) {
  const auto path = terrafe::testing::TempRoot() / "terrafe_sim_collect_terrains.json";
  std::ofstream(path) << R"({"slush": {"iciness": 0.6}})";
  CollectOptions options = Short(20.0);
  options.scene = "slush";
  options.terrain_config = path.string();
  const DrivingLog slush = CollectDrivingLog(options);
  options.scene = "scene0";
  const DrivingLog pavement = CollectDrivingLog(options);
  std::filesystem::remove(path);
  EXPECT_EQ(slush.odom.size(), pavement.odom.size());
  EXPECT_NE(slush.odom.back().x, pavement.odom.back().x);
}

// `collect --minutes 1e9` used to pass validation and end in std::bad_alloc.
TEST(Collect, DurationIsBoundedToADay) {
  CollectOptions options;
  options.duration_s = 1e9 * 60.0;
  std::string error;
  EXPECT_FALSE(options.IsValid(&error));
  EXPECT_NE(error.find("CollectOptions.duration_s = 6e+10: must be in (0, 86400] s"), std::string::npos) << error;
  options.duration_s = CollectOptions::kMaxDurationS;
  EXPECT_TRUE(options.IsValid(&error)) << error;
}

}  // namespace
}  // namespace terrafe::sim
