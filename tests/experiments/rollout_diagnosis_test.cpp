#include "terrafe/experiments/rollout_diagnosis.h"
#include "rollout_test_support.h"

#include <cmath>
#include <string>
#include <vector>

#include <gtest/gtest.h>

namespace terrafe::experiments {
namespace {

using testing::GeneratedLog;
using testing::VehicleNode;

KStepOptions Options() {
  KStepOptions options;
  options.scenes = {"sceneA"};
  options.horizon_steps = 20;
  options.rollouts_per_model = 10;
  options.example_transitions = 10;
  return options;
}

TEST(RolloutDiagnosis, SplitsThePositionErrorIntoItsVelocityPartAndTheLogsOwnTwist) {
  const auto sets = GeneratedLog(VehicleNode(2.0f), {150});
  const auto d = DiagnoseRollouts({VehicleNode(2.0f), VehicleNode(1.0f)}, {"exact", "slow"}, sets, Options());
  ASSERT_EQ(d.models.size(), 2u);
  const auto& exact = d.models[0].errors;
  ASSERT_EQ(exact.position_from_velocity.size(), 20u);
  ASSERT_EQ(exact.logged_twist_position.size(), 20u);
  for (std::size_t k = 0; k < 20; ++k) {
    EXPECT_EQ(exact.px_py[k], 0.0) << k;
    // The exact model's velocities are the log's: both integrated poses are the same.
    EXPECT_EQ(exact.position_from_velocity[k], exact.logged_twist_position[k]) << k;
    // The generator integrates the pose by RK4, the diagnosis by the trapezoid: close, not equal.
    EXPECT_GT(exact.logged_twist_position[k], 0.0) << k;
    EXPECT_LT(exact.logged_twist_position[k], 0.02) << k;
  }
  // A wrong model: its own pose and the pose from its velocities both drift from the log;
  // the log's twist column does not depend on the model.
  const auto& slow = d.models[1].errors;
  EXPECT_EQ(slow.logged_twist_position, exact.logged_twist_position);
  EXPECT_GT(slow.px_py.back(), 0.05);
  EXPECT_GT(slow.position_from_velocity.back(), 0.05);
  const std::string md = FormatRolloutDiagnosis(d);
  EXPECT_NE(md.find("position from its velocities"), std::string::npos);
  EXPECT_NE(md.find("Local stability of the velocity dynamics"), std::string::npos);
}

TEST(RolloutDiagnosis, StabilityIsTheSpectralRadiusOfTheOneStepVelocityMap) {
  const auto sets = GeneratedLog(VehicleNode(2.0f), {150});
  // gain > 0 relaxes vx and wz towards the command: ρ < 1 everywhere; gain < 0 pushes them
  // away: the vx and wz modes grow by the RK4 factor of +0.5·dt ≈ 1.05 per step.
  const auto d = DiagnoseRollouts({VehicleNode(2.0f), VehicleNode(-0.5f)}, {"stable", "unstable"}, sets, Options());
  const auto& stable = d.models[0].stability;
  const auto& unstable = d.models[1].stability;
  EXPECT_EQ(stable.samples, 10 * 2);  // steps 0 and 10 of each of the 10 windows
  EXPECT_LT(stable.radius_max, 1.0);
  EXPECT_GT(stable.radius_median, 0.85);  // the slowest mode, vy: r(−dt) ≈ 0.905
  EXPECT_EQ(stable.expanding_fraction, 0.0);
  EXPECT_EQ(unstable.expanding_fraction, 1.0);
  const double h = 0.5 * 0.1;
  EXPECT_NEAR(unstable.radius_median, 1 + h + h * h / 2 + h * h * h / 6, 0.01);
}

}  // namespace
}  // namespace terrafe::experiments
