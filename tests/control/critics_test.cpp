#include "terrafe/control/critics.h"

#include <cmath>
#include <vector>

#include <gtest/gtest.h>

#include "terrafe/core/error.h"

namespace terrafe::control {
namespace {

// One sample of T steps at constant states (the same state at every step).
struct OneSample {
  explicit OneSample(int horizon, StateArray s) : states(static_cast<std::size_t>(horizon + 1) * 6), controls(horizon * 2, 0.0f), costs(1, 0.0f) {
    for (int t = 0; t <= horizon; ++t) {
      for (int i = 0; i < 6; ++i) states[t * 6 + i] = static_cast<float>(s[i]);
    }
    data.states = states;
    data.controls = controls;
    data.costs = costs;
    data.num_samples = 1;
    data.horizon = horizon;
  }
  std::vector<float> states, controls, costs;
  CriticData data;
};

PlanningScene Scene() {
  PlanningScene scene;
  scene.waypoints = {{10.0, 0.0, 1.0}, {10.0, 10.0, 1.0}};
  scene.trees = {{5.0, 5.0, 0.3}};
  return scene;
}

TEST(Critics, BuiltByNameFromJson) {
  const auto set = CriticSet::FromJson(CriticSet::DefaultConfig());
  ASSERT_EQ(set.size(), CriticNames().size());
  for (std::size_t i = 0; i < set.size(); ++i) EXPECT_EQ(set.critic(i).name(), CriticNames()[i]);
  const auto round_trip = CriticSet::FromJson(set.ToJson());
  EXPECT_EQ(round_trip.ToJson(), set.ToJson());
  const auto one = CriticSet::FromJson(nlohmann::json::parse(R"({"critics": [{"name": "speed", "weight": 3, "enabled": false}]})"));
  EXPECT_FLOAT_EQ(one.critic(0).weight(), 3.0f);
  EXPECT_FALSE(one.critic(0).enabled());
}

TEST(Critics, UnknownNamesKeysAndValuesAreRejectedByName) {
  try {
    CriticSet::FromJson(nlohmann::json::parse(R"({"critics": [{"name": "teleport"}]})"));
    FAIL();
  } catch (const OptionsError& e) {
    EXPECT_NE(std::string(e.what()).find("unknown critic 'teleport'"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("goal"), std::string::npos) << e.what();
  }
  try {
    CriticSet::FromJson(nlohmann::json::parse(R"({"critics": [{"name": "speed", "target": 2}]})"));
    FAIL();
  } catch (const OptionsError& e) {
    EXPECT_NE(std::string(e.what()).find("unknown key 'target'"), std::string::npos) << e.what();
  }
  try {
    CriticSet::FromJson(nlohmann::json::parse(R"({"critics": [{"name": "goal", "weight": -1}]})"));
    FAIL();
  } catch (const OptionsError& e) {
    EXPECT_NE(std::string(e.what()).find("weight = -1"), std::string::npos) << e.what();
  }
  EXPECT_THROW(CriticSet::FromJson(nlohmann::json::parse(R"({"critic": []})")), OptionsError);
  EXPECT_THROW(MakeCritic("nope"), OptionsError);
}

TEST(Critics, GoalAndProgressMeasureTheRemainingPath) {
  auto goal = MakeCritic("goal");
  goal->Initialize({{"weight", 2.0}});
  goal->SetScene(Scene());
  OneSample at_origin(4, {0, 0, 0, 0, 0, 0});
  goal->Score(at_origin.data);
  // 10 m to the first waypoint + 10 m leg after it.
  EXPECT_NEAR(at_origin.costs[0], 2.0 * 20.0, 1e-4);
  // Inside the first waypoint's radius: the target becomes the second one.
  OneSample at_first(4, {9.5, 0, 0, 0, 0, 0});
  goal->Score(at_first.data);
  EXPECT_NEAR(at_first.costs[0], 2.0 * std::hypot(0.5, 10.0), 1e-4);
  // Progress index from the robot: heading for waypoint 1 already.
  OneSample skip(4, {0, 0, 0, 0, 0, 0});
  skip.data.next_waypoint = 1;
  goal->Score(skip.data);
  EXPECT_NEAR(skip.costs[0], 2.0 * std::hypot(10.0, 10.0), 1e-4);
  auto progress = MakeCritic("waypoint_progress");
  progress->Initialize({{"weight", 1.0}});
  progress->SetScene(Scene());
  OneSample p(4, {0, 0, 0, 0, 0, 0});
  progress->Score(p.data);
  EXPECT_NEAR(p.costs[0], 20.0, 1e-4);
}

TEST(Critics, TreeClearancePenalisesCollisionAndProximity) {
  auto trees = MakeCritic("tree_clearance");
  trees->Initialize({{"weight", 1.0}, {"collision_cost", 1000.0}, {"margin_m", 1.0}});
  trees->SetScene(Scene());
  OneSample on_tree(3, {5.0, 5.6, 0, 0, 0, 0});
  trees->Score(on_tree.data);
  EXPECT_FLOAT_EQ(on_tree.costs[0], 1000.0f);
  // 1.5 m from the centre: surface 1.2 m, clearance 1.2 − 0.69 = 0.51 m (no contact:
  // the footprint's half-length 0.76 along x < 1.5 − 0.3).
  OneSample near(3, {3.5, 5.0, 0, 0, 0, 0});
  trees->Score(near.data);
  const double clearance = 1.2 - 0.5 * 1.38;
  EXPECT_NEAR(near.costs[0], (1.0 - clearance) * (1.0 - clearance), 1e-2);
  OneSample far(3, {0.0, 0.0, 0, 0, 0, 0});
  trees->Score(far.data);
  EXPECT_FLOAT_EQ(far.costs[0], 0.0f);
}

TEST(Critics, SpeedLimitsAndSmoothness) {
  auto speed = MakeCritic("speed");
  speed->Initialize({{"target_speed_mps", 2.0}});
  OneSample s(5, {0, 0, 0, 1.0, 0.5, 0.0});
  speed->Score(s.data);
  EXPECT_NEAR(s.costs[0], 1.0, 1e-5);
  auto limits = MakeCritic("limits");
  limits->Initialize({{"max_lateral_mps", 0.3}});
  OneSample l(5, {0, 0, 0, -1.0, 0.5, 0.0});
  limits->Score(l.data);
  EXPECT_NEAR(l.costs[0], 0.2 * 0.2 + 1.0, 1e-5);
  auto smooth = MakeCritic("smoothness");
  smooth->Initialize({{"weight", 1.0}});
  OneSample m(2, {0, 0, 0, 0, 0, 0});
  m.controls = {1.0f, 0.0f, 1.0f, 0.0f};
  m.data.controls = m.controls;
  m.data.dt = 0.5f;
  smooth->Score(m.data);
  EXPECT_NEAR(m.costs[0], (2.0 * 2.0) / 2.0, 1e-5);  // one jump of 1 in 0.5 s, averaged over 2 steps
}

TEST(Critics, RecordsContributions) {
  auto set = CriticSet::FromJson(CriticSet::DefaultConfig());
  set.SetScene(Scene());
  OneSample s(3, {0, 0, 0, 1.0, 0, 0});
  set.Score(s.data, true);
  double total = 0.0;
  for (double c : set.contributions()) total += c;
  EXPECT_NEAR(total, s.costs[0], 1e-3);
}

}  // namespace
}  // namespace terrafe::control
