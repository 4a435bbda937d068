#include "terrafe/control/critics.h"

#include <cmath>
#include <limits>
#include <vector>

#include <gtest/gtest.h>

#include "critic_test_util.h"
#include "terrafe/core/error.h"

namespace terrafe::control {
namespace {

using test::OneSample;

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
  // A weight that overflows the float costs (2.4e55 became +inf) is refused, and the
  // largest accepted one survives the effective config's round trip.
  try {
    CriticSet::FromJson(nlohmann::json::parse(R"({"critics": [{"name": "limits", "weight": 2.4e55}]})"));
    FAIL();
  } catch (const OptionsError& e) {
    EXPECT_NE(std::string(e.what()).find("must be in [0, 1e6]"), std::string::npos) << e.what();
  }
  const CriticSet heavy = CriticSet::FromJson(nlohmann::json::parse(R"({"critics": [{"name": "limits", "weight": 1e6}]})"));
  EXPECT_EQ(CriticSet::FromJson(heavy.ToJson()).ToJson(), heavy.ToJson());
  EXPECT_THROW(CriticSet::FromJson(nlohmann::json::parse(R"({"critic": []})")), OptionsError);
  EXPECT_THROW(MakeCritic("nope"), OptionsError);
}

TEST(Critics, GoalAndProgressMeasureTheRemainingPath) {
  auto goal = MakeCritic("goal");
  goal->Initialize({{"weight", 2.0}, {"geodesic", false}});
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
  progress->Initialize({{"weight", 1.0}, {"geodesic", false}});
  progress->SetScene(Scene());
  OneSample p(4, {0, 0, 0, 0, 0, 0});
  progress->Score(p.data);
  EXPECT_NEAR(p.costs[0], 20.0, 1e-4);
}

TEST(Critics, GeodesicPathGoesAroundTreesAndMatchesStraightLinesInTheOpen) {
  PlanningScene scene;
  scene.waypoints = {{10.0, 0.0, 1.0}};
  auto goal = MakeCritic("goal");
  goal->Initialize({{"weight", 1.0}, {"inflation_m", 0.0}, {"obstacle_factor", 1000.0}});
  // In the open: the straight line, within the 16-connected grid's 2.7 %.
  goal->SetScene(scene);
  OneSample open(2, {0, 0, 0, 0, 0, 0});
  goal->Score(open.data);
  EXPECT_NEAR(open.costs[0], 10.0, 0.27);
  // A wall of touching trees across x = 5 from y = −4 to 4, grown by half the footprint
  // width (0.69): the way round passes its end at (5, ±(4 + 0.5 + 0.69)); the critic
  // must see at least that detour, and the Euclidean critic does not.
  for (double y = -4.0; y <= 4.0; y += 0.5) scene.trees.push_back({5.0, y, 0.5});
  goal->SetScene(scene);
  OneSample behind(2, {0, 0, 0, 0, 0, 0});
  goal->Score(behind.data);
  const double around = 2.0 * std::hypot(5.0, 4.0 + 0.5 + 0.69);
  EXPECT_GT(behind.costs[0], around - 0.1);
  EXPECT_LT(behind.costs[0], 1.05 * around + 0.5);
  auto straight = MakeCritic("goal");
  straight->Initialize({{"weight", 1.0}, {"geodesic", false}});
  straight->SetScene(scene);
  OneSample euclid(2, {0, 0, 0, 0, 0, 0});
  straight->Score(euclid.data);
  EXPECT_NEAR(euclid.costs[0], 10.0, 1e-4);
}

TEST(Critics, TreeClearanceUsesTheFootprintAndGrowsTheMarginWithSpeed) {
  PlanningScene scene;
  scene.trees = {{2.0, 0.0, 0.3}};  // footprint 1.52 × 1.38: half 0.76 × 0.69
  auto trees = MakeCritic("tree_clearance");
  trees->Initialize({{"weight", 1.0}, {"collision_cost", 1000.0}, {"margin_m", 1.0}, {"margin_per_speed_s", 0.5}});
  trees->SetScene(scene);
  // Facing the tree at rest: clearance 2 − 0.76 − 0.3 = 0.94, short of the 1.0 m margin by 0.06.
  OneSample facing(4, {0, 0, 0, 0, 0, 0});
  trees->Score(facing.data);
  EXPECT_NEAR(facing.costs[0], 0.06 * 0.06, 1e-5);
  // Side-on (the tree abeam): clearance 2 − 0.69 − 0.3 = 1.01 > 1.0: no cost at rest.
  OneSample side_on(4, {0, 0, M_PI / 2, 0, 0, 0});
  trees->Score(side_on.data);
  EXPECT_FLOAT_EQ(side_on.costs[0], 0.0f);
  // At |v| = 1 m/s (vx 0.6, vy 0.8) the margin is 1.0 + 0.5 = 1.5: short by 0.49.
  OneSample fast(4, {0, 0, M_PI / 2, 0.6, 0.8, 0});
  trees->Score(fast.data);
  EXPECT_NEAR(fast.costs[0], 0.49 * 0.49, 1e-5);
  // Corner-on at 45°: the nearest footprint point is the corner (0.76, 0.69) rotated,
  // so the clearance is the distance from the tree centre in body axes to the rectangle.
  OneSample corner(4, {0, 0, M_PI / 4, 0, 0, 0});
  trees->Score(corner.data);
  const double lx = 2.0 * std::cos(M_PI / 4), ly = 2.0 * std::sin(M_PI / 4);
  const double c = std::hypot(lx - 0.76, ly - 0.69) - 0.3;
  EXPECT_NEAR(corner.costs[0], (1.0 - c) * (1.0 - c), 1e-5);
}

TEST(Critics, TreeCollisionCostsTheStepsLostAfterTheFirstContact) {
  PlanningScene scene;
  scene.trees = {{2.0, 0.0, 0.3}};
  auto trees = MakeCritic("tree_clearance");
  trees->Initialize({{"weight", 1.0}, {"collision_cost", 1000.0}, {"margin_m", 0.0}, {"margin_per_speed_s", 0.0}});
  trees->SetScene(scene);
  // T = 4; steps 1..4 at x = 0, 0.5, 1.0, 1.5: contact when 2 − x − 0.76 − 0.3 <= 0, i.e.
  // x >= 0.94: steps 3 and 4. Cost = 1000 · (2 + (4 − 3 + 1)) / 8 = 500.
  OneSample drive(4, {0, 0, 0, 0, 0, 0});
  for (int t = 0; t <= 4; ++t) drive.states[t * 6 + 0] = static_cast<float>(0.5 * (t - 1));
  trees->Score(drive.data);
  EXPECT_NEAR(drive.costs[0], 500.0, 1e-3);
  // Already touching at every step: 1000 · (4 + 4) / 8.
  OneSample pinned(4, {1.2, 0, 0, 0, 0, 0});
  trees->Score(pinned.data);
  EXPECT_NEAR(pinned.costs[0], 1000.0, 1e-3);
  // Backing out: in contact at step 1 only: 1000 · (1 + 4) / 8 = 625 < 1000.
  OneSample leaving(4, {0, 0, 0, 0, 0, 0});
  for (int t = 0; t <= 4; ++t) leaving.states[t * 6 + 0] = static_cast<float>(1.2 - 0.4 * t + 0.4);
  trees->Score(leaving.data);
  EXPECT_NEAR(leaving.costs[0], 625.0, 1e-3);
  // Far away: nothing.
  OneSample far(4, {-10.0, 0, 0, 0, 0, 0});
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

// Every critic, default-configured as navigate uses them (geodesic path fields, tree
// field), scoring one sample whose state at step 2 of 4 holds `value` in component c.
float ScoreWithStateValue(const std::string& name, int c, float value) {
  const auto set = CriticSet::FromJson(CriticSet::DefaultConfig());
  for (std::size_t i = 0; i < set.size(); ++i) {
    if (set.critic(i).name() != name) continue;
    auto critic = MakeCritic(name);
    critic->Initialize(set.critic(i).ToJson());
    critic->SetScene(Scene());
    OneSample sample(4, {4.0, 4.6, 0.3, 1.0, 0.1, 0.2});  // near the tree at (5, 5)
    sample.states[2 * 6 + c] = value;
    critic->Score(sample.data);
    return sample.costs[0];
  }
  ADD_FAILURE() << "no critic " << name;
  return 0.0f;
}

TEST(Critics, EveryCriticCostsANonFiniteStateInfinity) {
  const float nan = std::numeric_limits<float>::quiet_NaN(), inf = std::numeric_limits<float>::infinity();
  for (const auto& name : CriticNames()) {
    if (name == "smoothness") continue;  // reads controls only (below)
    for (int c = 0; c < 6; ++c) {
      for (float bad : {nan, inf, -inf}) {
        const float cost = ScoreWithStateValue(name, c, bad);
        EXPECT_TRUE(std::isinf(cost) && cost > 0) << name << " state[" << c << "] = " << bad << ": cost " << cost;
      }
    }
  }
  auto smooth = MakeCritic("smoothness");
  for (float bad : {nan, inf, -inf}) {
    OneSample m(3, {0, 0, 0, 0, 0, 0});
    m.controls[3] = bad;
    smooth->Score(m.data);
    EXPECT_TRUE(std::isinf(m.costs[0]) && m.costs[0] > 0) << "control " << bad << ": cost " << m.costs[0];
  }
}

TEST(Critics, HugeFiniteStatesNeverIndexOutsideTheFieldsNorCostNaN) {
  for (const auto& name : CriticNames()) {
    for (int c = 0; c < 6; ++c) {
      for (float huge : {1e30f, -1e30f, std::numeric_limits<float>::max(), -std::numeric_limits<float>::max()}) {
        const float cost = ScoreWithStateValue(name, c, huge);
        EXPECT_FALSE(std::isnan(cost)) << name << " state[" << c << "] = " << huge;
        EXPECT_GE(cost, 0.0f) << name << " state[" << c << "] = " << huge;
      }
    }
  }
  // Far off the geodesic grid the goal cost is the straight line to the grid plus the
  // field at its edge: ~1e30 m, finite in float.
  auto goal = MakeCritic("goal");
  goal->Initialize({{"weight", 1.0}});
  goal->SetScene(Scene());
  OneSample far(2, {1e30, 0, 0, 0, 0, 0});
  goal->Score(far.data);
  EXPECT_TRUE(std::isfinite(far.costs[0]));
  EXPECT_NEAR(far.costs[0] / 1e30f, 1.0f, 1e-6f);
  // A term beyond float's range is +∞, not an undefined conversion.
  auto speed = MakeCritic("speed");
  OneSample fast(2, {0, 0, 0, 1e30, 0, 0});
  speed->Score(fast.data);
  EXPECT_TRUE(std::isinf(fast.costs[0]) && fast.costs[0] > 0);
}

TEST(Critics, ANonFiniteSampleLeavesTheOthersUntouched) {
  auto set = CriticSet::FromJson(CriticSet::DefaultConfig());
  set.SetScene(Scene());
  constexpr int kT = 4;
  const StateArray x{4.0, 4.6, 0.3, 1.0, 0.1, 0.2};
  std::vector<float> states(3 * (kT + 1) * 6), controls(3 * kT * 2, 0.5f), costs(3, 0.0f);
  for (int k = 0; k < 3; ++k) {
    for (int t = 0; t <= kT; ++t) {
      for (int i = 0; i < 6; ++i) states[(k * (kT + 1) + t) * 6 + i] = static_cast<float>(x[i]);
    }
  }
  states[(1 * (kT + 1) + 3) * 6 + 0] = std::numeric_limits<float>::quiet_NaN();  // sample 1, step 3, px
  CriticData data;
  data.states = states;
  data.controls = controls;
  data.costs = costs;
  data.num_samples = 3;
  data.horizon = kT;
  set.Score(data, true);
  OneSample alone(kT, x);
  alone.controls.assign(kT * 2, 0.5f);
  alone.data.controls = alone.controls;
  set.Score(alone.data);
  EXPECT_EQ(costs[0], alone.costs[0]);
  EXPECT_TRUE(std::isinf(costs[1]));
  EXPECT_EQ(costs[2], alone.costs[0]);
  // Contributions are means over the finite samples: finite, and they add up to a finite sample's cost.
  double total = 0.0;
  for (double c : set.contributions()) {
    EXPECT_TRUE(std::isfinite(c));
    total += c;
  }
  EXPECT_NEAR(total, alone.costs[0], 1e-3 * alone.costs[0]);
}

// Grid resolutions that would take minutes (geodesic fields) or gigabytes (the clearance
// field) are refused when the critic is configured; a scene whose grid would still be too
// large is refused by SetScene, naming the key to raise, before anything is allocated.
TEST(Critics, GridResolutionsAreBounded) {
  for (const char* config : {R"({"critics": [{"name": "tree_clearance", "resolution_m": 0.002}]})",
                             R"({"critics": [{"name": "goal", "grid_resolution_m": 0.005}]})",
                             R"({"critics": [{"name": "waypoint_progress", "grid_resolution_m": 0.01}]})"}) {
    try {
      CriticSet::FromJson(nlohmann::json::parse(config));
      ADD_FAILURE() << "accepted " << config;
    } catch (const OptionsError& e) {
      EXPECT_NE(std::string(e.what()).find("resolution_m = 0.0"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("must be >= 0.0"), std::string::npos) << e.what();
    }
  }
}

TEST(Critics, GridsTooLargeForTheSceneAreRefusedBySetScene) {
  PlanningScene far = Scene();
  far.trees.push_back({3000.0, 2000.0, 0.3});
  far.waypoints.push_back({3000.0, 0.0, 1.0});
  auto clearance = MakeCritic("tree_clearance");
  clearance->Initialize({{"resolution_m", 0.1}});
  try {
    clearance->SetScene(far);
    FAIL() << "a 30000 × 20000 clearance field was built";
  } catch (const OptionsError& e) {
    EXPECT_NE(std::string(e.what()).find("critic tree_clearance: resolution_m = 0.1: a "), std::string::npos)
        << e.what();
    EXPECT_NE(std::string(e.what()).find("raise resolution_m"), std::string::npos) << e.what();
  }
  auto goal = MakeCritic("goal");
  goal->Initialize({{"grid_resolution_m", 0.2}});
  try {
    goal->SetScene(far);
    FAIL() << "a 15000 × 10000 geodesic field was built";
  } catch (const OptionsError& e) {
    EXPECT_NE(std::string(e.what()).find("critic goal: grid_resolution_m = 0.2"), std::string::npos) << e.what();
  }
  // The bounds leave the defaults and the paper's forest alone.
  clearance->SetScene(Scene());
  goal->SetScene(Scene());
}

}  // namespace
}  // namespace terrafe::control
