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

}  // namespace
}  // namespace terrafe
