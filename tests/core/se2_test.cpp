#include "terrafe/core/se2.h"

#include <cmath>
#include <numbers>

#include <gtest/gtest.h>

#include "terrafe/core/rng.h"

namespace terrafe {
namespace {

constexpr double kPi = std::numbers::pi;

TEST(WrapAngle, MapsIntoHalfOpenInterval) {
  EXPECT_DOUBLE_EQ(WrapAngle(0.0), 0.0);
  EXPECT_DOUBLE_EQ(WrapAngle(kPi), -kPi);
  EXPECT_DOUBLE_EQ(WrapAngle(-kPi), -kPi);
  EXPECT_NEAR(WrapAngle(3.0 * kPi + 0.1), -kPi + 0.1, 1e-12);
  EXPECT_NEAR(WrapAngle(-7.0 * kPi / 2.0), kPi / 2.0, 1e-12);
}

TEST(UnwrapAngles, RemovesJumpsAcrossPi) {
  // A steady 0.3 rad step wrapped into [-pi, pi) must unwrap to a straight ramp.
  std::vector<double> wrapped;
  for (int i = 0; i < 100; ++i) wrapped.push_back(WrapAngle(0.3 * i - 1.0));
  const auto unwrapped = UnwrapAngles(std::span<const double>(wrapped));
  for (int i = 0; i < 100; ++i) EXPECT_NEAR(unwrapped[i], 0.3 * i - 1.0, 1e-9) << i;
}

TEST(Se2, ComposeAndBetweenRoundTrip) {
  Rng rng(7);
  for (int trial = 0; trial < 200; ++trial) {
    const Pose2 a{rng.Uniform(-50, 50), rng.Uniform(-50, 50), rng.Uniform(-10, 10)};
    const Pose2 b{rng.Uniform(-50, 50), rng.Uniform(-50, 50), rng.Uniform(-10, 10)};
    const Pose2 rel = Between(a, b);
    const Pose2 back = Compose(a, rel);
    EXPECT_NEAR(back.x, b.x, 1e-9);
    EXPECT_NEAR(back.y, b.y, 1e-9);
    EXPECT_NEAR(back.psi, b.psi, 1e-12);
    const Pose2 identity = Compose(a, Inverse(a));
    EXPECT_NEAR(identity.x, 0.0, 1e-9);
    EXPECT_NEAR(identity.y, 0.0, 1e-9);
    EXPECT_NEAR(identity.psi, 0.0, 1e-12);
  }
}

TEST(Se2, BetweenExpressesInLocalFrame) {
  // Robot at (1, 2) facing +y; a point 3 m ahead of it is at (1, 5) in the world.
  const Pose2 robot{1.0, 2.0, kPi / 2};
  const Pose2 ahead = Between(robot, {1.0, 5.0, kPi / 2});
  EXPECT_NEAR(ahead.x, 3.0, 1e-12);
  EXPECT_NEAR(ahead.y, 0.0, 1e-12);
  EXPECT_NEAR(ahead.psi, 0.0, 1e-12);
}

}  // namespace
}  // namespace terrafe
