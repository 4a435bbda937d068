#include "terrafe/data/twist_pose.h"

#include <cmath>
#include <vector>

#include <gtest/gtest.h>

#include "terrafe/core/body_frame.h"

namespace terrafe::data {
namespace {

// n transitions of constant body velocity (v, 0, w) whose logged pose increments are the
// exact arc scaled by `pose_scale` and turned by `drift` (rad) in the body frame.
TransitionSet Drive(int n, double v, double w, double pose_scale, double drift) {
  TransitionSet set;
  StateArray x{0.0, 0.0, 0.0, v, 0.0, w};
  const double dt = 0.1, th = w * dt;
  const double ax = std::abs(w) < 1e-12 ? v * dt : v * std::sin(th) / w;
  const double ay = std::abs(w) < 1e-12 ? 0.0 : v * (1 - std::cos(th)) / w;
  for (int i = 0; i < n; ++i) {
    Transition t;
    t.time = i * dt;
    t.dt = dt;
    t.state = x;
    const double c = std::cos(drift), s = std::sin(drift);
    StateArray next_pose_delta{pose_scale * (c * ax - s * ay), pose_scale * (s * ax + c * ay), th, 0, 0, 0};
    // The same body velocity in the next frame: dv = R(th) v − v.
    next_pose_delta[kVx] = v * std::cos(th) - v;
    next_pose_delta[kVy] = v * std::sin(th);
    t.delta = next_pose_delta;
    x = ApplyBodyFrameDelta(x, t.delta);
    set.transitions.push_back(t);
  }
  return set;
}

TEST(TwistPoseAgreement, AConsistentLogAgreesAndSlipOrDriftAreMeasured) {
  const auto consistent = MeasureTwistPoseAgreement({Drive(50, 1.0, 0.5, 1.0, 0.0)});
  EXPECT_EQ(consistent.transitions, 50u);
  EXPECT_NEAR(consistent.speed_ratio, 1.0, 1e-3);  // the trapezoid on an arc: O((w dt)²)
  EXPECT_NEAR(consistent.direction_deg, 0.0, 1e-6);
  EXPECT_LT(consistent.displacement_error, 1e-3);
  EXPECT_NEAR(consistent.yaw_rate_error_rps, 0.0, 1e-12);

  // Wheels spinning: the pose moves half as far as the twist says.
  const auto spinning = MeasureTwistPoseAgreement({Drive(50, 1.0, 0.0, 0.5, 0.0)});
  EXPECT_NEAR(spinning.speed_ratio, 2.0, 1e-9);
  EXPECT_NEAR(spinning.displacement_error, 1.0, 1e-9);

  // Sliding sideways by 20°.
  const auto sliding = MeasureTwistPoseAgreement({Drive(50, 1.0, 0.0, 1.0, 20.0 * M_PI / 180.0)});
  EXPECT_NEAR(sliding.direction_deg, 20.0, 1e-9);
  EXPECT_NEAR(sliding.speed_ratio, 1.0, 1e-9);
  EXPECT_NE(sliding.Describe().find("direction 20.0°"), std::string::npos) << sliding.Describe();

  // Standing still: nothing to measure, said so.
  const auto still = MeasureTwistPoseAgreement({Drive(10, 0.0, 0.0, 1.0, 0.0)});
  EXPECT_EQ(still.transitions, 0u);
  EXPECT_TRUE(std::isnan(still.speed_ratio));
  EXPECT_NE(still.Describe().find("not measurable"), std::string::npos);
}

}  // namespace
}  // namespace terrafe::data
