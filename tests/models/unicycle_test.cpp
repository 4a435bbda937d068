#include "terrafe/models/unicycle.h"

#include <cmath>

#include <gtest/gtest.h>

#include "terrafe/core/body_frame.h"

namespace terrafe::models {
namespace {

TEST(Unicycle, FollowsTheCommandedArc) {
  UnicycleModel model;
  ModelBatch batch;
  batch.states = StateBatch::Zero(2, kStateDim);
  batch.commands.resize(2, kCommandDim);
  batch.commands << 2.0, 0.0,   // straight
      1.0, M_PI / 2;            // quarter circle of radius 2/pi in 1 s
  batch.dt = TimeBatch::Constant(2, 1.0);
  const StateBatch dx = model.Predict(batch);
  EXPECT_NEAR(dx(0, kPx), 2.0, 1e-12);
  EXPECT_NEAR(dx(0, kPy), 0.0, 1e-12);
  const double r = 2.0 / M_PI;
  EXPECT_NEAR(dx(1, kPx), r, 1e-12);
  EXPECT_NEAR(dx(1, kPy), r, 1e-12);
  EXPECT_NEAR(dx(1, kPsi), M_PI / 2, 1e-12);
  // Ends moving forward at the commanded speed in its new heading.
  const StateArray next = ApplyBodyFrameDelta({0, 0, 0, 0, 0, 0}, {dx(1, 0), dx(1, 1), dx(1, 2), dx(1, 3), dx(1, 4), dx(1, 5)});
  EXPECT_NEAR(next[kVx], 1.0, 1e-12);
  EXPECT_NEAR(next[kVy], 0.0, 1e-12);
  EXPECT_NEAR(next[kWz], M_PI / 2, 1e-12);
}

TEST(Unicycle, StraightLimitIsContinuous) {
  UnicycleModel model;
  ModelBatch batch;
  batch.states = StateBatch::Zero(2, kStateDim);
  batch.commands.resize(2, kCommandDim);
  batch.commands << 3.0, 1e-9, 3.0, 1e-4;
  batch.dt = TimeBatch::Constant(2, 0.1);
  const StateBatch dx = model.Predict(batch);
  EXPECT_NEAR(dx(0, kPx), dx(1, kPx), 1e-8);
  EXPECT_NEAR(dx(1, kPy), 3.0 * 0.1 * 0.1 * 1e-4 / 2, 1e-12);
}

}  // namespace
}  // namespace terrafe::models
