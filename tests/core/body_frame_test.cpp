#include "terrafe/core/body_frame.h"

#include <cmath>

#include <gtest/gtest.h>

#include "terrafe/core/rng.h"

namespace terrafe {
namespace {

TEST(BodyFrame, DeltaThenApplyRoundTrips) {
  Rng rng(3);
  for (int trial = 0; trial < 500; ++trial) {
    const StateArray x{rng.Uniform(-100, 100), rng.Uniform(-100, 100), rng.Uniform(-20, 20),
                       rng.Uniform(-5, 5),     rng.Uniform(-2, 2),     rng.Uniform(-4, 4)};
    const StateArray y{x[kPx] + rng.Uniform(-1, 1), x[kPy] + rng.Uniform(-1, 1), x[kPsi] + rng.Uniform(-0.5, 0.5),
                       rng.Uniform(-5, 5),          rng.Uniform(-2, 2),          rng.Uniform(-4, 4)};
    const StateArray back = ApplyBodyFrameDelta(x, BodyFrameDelta(x, y));
    for (int i = 0; i < kStateDim; ++i) EXPECT_NEAR(back[i], y[i], 1e-12) << "index " << i;
  }
}

TEST(BodyFrame, DeltaIsInvariantToThePose) {
  // The same motion seen from two different world poses gives the same increment.
  const StateArray a{0, 0, 0, 2.0, 0.1, 0.3};
  const StateArray a_next{0.2, 0.01, 0.03, 2.1, 0.12, 0.31};
  const double c = std::cos(1.2), s = std::sin(1.2);
  auto moved = [&](const StateArray& x) {
    return StateArray{5 + c * x[kPx] - s * x[kPy], -3 + s * x[kPx] + c * x[kPy], x[kPsi] + 1.2, x[kVx], x[kVy], x[kWz]};
  };
  const StateArray d1 = BodyFrameDelta(a, a_next);
  const StateArray d2 = BodyFrameDelta(moved(a), moved(a_next));
  for (int i = 0; i < kStateDim; ++i) EXPECT_NEAR(d1[i], d2[i], 1e-12) << "index " << i;
}

TEST(BodyFrame, PureRotationOfConstantWorldVelocity) {
  // Robot turning in place by 90° while its world velocity stays (1, 0): at t it moves
  // forward (vx = 1); at t+1 the same world velocity is (0, -1) in the new body frame.
  const StateArray x{0, 0, 0, 1.0, 0.0, 0.0};
  const StateArray y{0, 0, M_PI / 2, 0.0, -1.0, 0.0};
  const StateArray d = BodyFrameDelta(x, y);
  EXPECT_NEAR(d[kVx], 0.0, 1e-12);  // same velocity in body-t coordinates
  EXPECT_NEAR(d[kVy], 0.0, 1e-12);
  EXPECT_NEAR(d[kPsi], M_PI / 2, 1e-12);
}

// Constant speed v and yaw rate w: the exact arc is (v sin(wT)/w, v (1 − cos(wT))/w, wT).
TEST(TwistPoseIncrement, IsExactOnStraightLinesAndSecondOrderOnArcs) {
  const Pose2 straight = TwistPoseIncrement({0, 0, 0, 1.5, -0.2, 0}, {9, 9, 9, 1.5, -0.2, 0}, 0.1);
  EXPECT_NEAR(straight.x, 0.15, 1e-15);
  EXPECT_NEAR(straight.y, -0.02, 1e-15);
  EXPECT_EQ(straight.psi, 0.0);
  const double v = 2.0, w = 0.8;
  auto error = [&](double dt) {
    // In the body frame of each state the velocity of a constant arc is (v, 0), yaw rate w.
    const Pose2 p = TwistPoseIncrement({0, 0, 0, v, 0, w}, {0, 0, 0, v, 0, w}, dt);
    EXPECT_NEAR(p.psi, w * dt, 1e-15);
    return std::hypot(p.x - v * std::sin(w * dt) / w, p.y - v * (1 - std::cos(w * dt)) / w);
  };
  // Local error O(dt³): halving dt divides it by 8.
  EXPECT_NEAR(error(0.2) / error(0.1), 8.0, 0.05);
  EXPECT_NEAR(error(0.1) / error(0.05), 8.0, 0.05);
}

TEST(TwistPoseIncrement, WithTwistIntegratedPoseComposesFromTheStartPose) {
  const StateArray x{3.0, -1.0, 1.1, 1.0, 0.1, 0.4};
  const StateArray next{100, 100, 100, 1.2, 0.0, 0.6};
  const StateArray out = WithTwistIntegratedPose(x, next, 0.1);
  const Pose2 expected = Compose({x[kPx], x[kPy], x[kPsi]}, TwistPoseIncrement(x, next, 0.1));
  EXPECT_DOUBLE_EQ(out[kPx], expected.x);
  EXPECT_DOUBLE_EQ(out[kPy], expected.y);
  EXPECT_DOUBLE_EQ(out[kPsi], 1.1 + 0.05);
  EXPECT_EQ(out[kVx], 1.2);
  EXPECT_EQ(out[kVy], 0.0);
  EXPECT_EQ(out[kWz], 0.6);
}

}  // namespace
}  // namespace terrafe
