// models::Rollout, the one rollout of the runtime, and its divergence rule.
#include <cmath>
#include <limits>
#include <vector>

#include <gtest/gtest.h>

#include "test_networks.h"
#include "terrafe/core/body_frame.h"
#include "terrafe/models/rollout.h"

namespace terrafe::models {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

// Basis 0: d(vx)/dt = a·vx, nothing else moves; basis 1: d(wz)/dt = w_cmd. Linear, so one RK4
// step multiplies vx by r = 1 + h + h²/2 + h³/6 + h⁴/24 (h = a·dt) and adds w_cmd·dt to wz.
BasisSet TwoLinearBases(float a) {
  ModelConfig config;
  config.num_bases = 2;
  config.hidden = {8};
  Eigen::Matrix<float, 6, 6> grow = Eigen::Matrix<float, 6, 6>::Zero();
  grow(kVx, kVx) = a;
  Eigen::Matrix<float, 6, 2> none = Eigen::Matrix<float, 6, 2>::Zero();
  Eigen::Matrix<float, 6, 2> steer = Eigen::Matrix<float, 6, 2>::Zero();
  steer(kWz, kWCmd) = 1.0f;
  return BasisSet(config, {testing::LinearFieldMlp(grow, none),
                           testing::LinearFieldMlp(Eigen::Matrix<float, 6, 6>::Zero(), steer)});
}

double Rk4Factor(double h) { return 1.0 + h + h * h / 2.0 + h * h * h / 6.0 + h * h * h * h / 24.0; }

TEST(RolloutDivergence, TheRuleIsNonFiniteOrASpeedOrYawRateAboveTheLimit) {
  EXPECT_FALSE(HasDiverged(StateArray{1e6, -1e6, 50.0, kDivergenceLimit, -kDivergenceLimit, kDivergenceLimit}))
      << "the pose is not bounded, only velocities";
  EXPECT_TRUE(HasDiverged(StateArray{0, 0, 0, std::nextafter(kDivergenceLimit, kInf), 0, 0}));
  EXPECT_TRUE(HasDiverged(StateArray{0, 0, 0, 0, -1001.0, 0}));
  EXPECT_TRUE(HasDiverged(StateArray{0, 0, 0, 0, 0, 1001.0}));
  EXPECT_TRUE(HasDiverged(StateArray{kNaN, 0, 0, 0, 0, 0}));
  EXPECT_TRUE(HasDiverged(StateArray{0, 0, kInf, 0, 0, 0}));
  const float ok[kStateDim] = {1e6f, 0, 0, 1000.0f, 0, 0};
  const float fast[kStateDim] = {0, 0, 0, 1000.1f, 0, 0};
  const float nan[kStateDim] = {0, std::numeric_limits<float>::quiet_NaN(), 0, 0, 0, 0};
  EXPECT_FALSE(HasDiverged(ok));
  EXPECT_TRUE(HasDiverged(fast));
  EXPECT_TRUE(HasDiverged(nan));
}

TEST(Rollout, FollowsTheCombinedIncrementAndStopsEachRowTheStepItDiverges) {
  const double a = 10.0, dt = 0.1;
  const BasisSet model = TwoLinearBases(static_cast<float>(a));
  const double r = Rk4Factor(a * dt);  // 2.708: vx = r^t passes 1e3 at t = 7 (r^6 = 394, r^7 = 1066)
  // Row 0 grows until it diverges; row 1 only steers (α = [0, 1]), 4 steps; row 2 gets a NaN
  // command at its third step; row 3 starts diverged.
  const std::vector<StateArray> start = {
      {0, 0, 0, 1, 0, 0}, {2, 3, 0.5, 1, 0, 0}, {0, 0, 0, 1, 0, 0}, {0, 0, 0, kNaN, 0, 0}};
  Eigen::MatrixXd alpha(4, 2);
  alpha << 1, 0, 0, 1, 1, 0, 1, 0;
  const std::vector<int> steps = {10, 4, 5, 3};
  const auto inputs = [&](std::size_t row, int t) {
    RolloutStepInput in{{0.0, 0.5}, dt};
    if (row == 2 && t == 2) in.command[kVCmd] = kNaN;
    return in;
  };
  const RolloutPaths paths = Rollout(model, start, alpha, steps, inputs);
  ASSERT_EQ(paths.states.size(), 4u);
  for (std::size_t row = 0; row < 4; ++row) ASSERT_EQ(paths.states[row].size(), steps[row] + 1u) << row;

  EXPECT_EQ(paths.diverged_at, (std::vector<int>{7, 0, 3, 1}));
  EXPECT_EQ(paths.num_diverged(), 3);
  for (int t = 0; t <= 6; ++t) {
    EXPECT_NEAR(paths.states[0][t][kVx], std::pow(r, t), 1e-5 * std::pow(r, t)) << t;
    EXPECT_EQ(paths.states[0][t][kPx], 0.0) << "basis 0 has no pose derivative";
  }
  for (int t = 7; t <= 10; ++t) EXPECT_TRUE(std::isnan(paths.states[0][t][kVx])) << t;

  // Steering only: wz grows by w_cmd·dt a step (exact for a constant field), vx held, and the
  // velocity is rotated into each new body frame (v_{t+1} = R(dψ)ᵀ v_t) with dψ = 0 here.
  for (int t = 0; t <= 4; ++t) {
    EXPECT_NEAR(paths.states[1][t][kWz], 0.5 * dt * t, 1e-7) << t;
    EXPECT_DOUBLE_EQ(paths.states[1][t][kVx], 1.0) << t;
    EXPECT_DOUBLE_EQ(paths.states[1][t][kPx], 2.0) << t;
  }
  for (int t = 0; t <= 2; ++t) EXPECT_NEAR(paths.states[2][t][kVx], std::pow(r, t), 1e-5 * std::pow(r, t)) << t;
  for (int t = 3; t <= 5; ++t) EXPECT_TRUE(std::isnan(paths.states[2][t][kVx])) << t;
  for (const auto& x : paths.states[3]) EXPECT_TRUE(std::isnan(x[kVx]));

  // Rows are independent: row 1 alone gives the same states, bit for bit.
  const RolloutPaths alone = Rollout(model, std::span(start).subspan(1, 1), alpha.middleRows(1, 1),
                                     std::span(steps).subspan(1, 1), inputs);
  for (int t = 0; t <= 4; ++t) {
    for (int c = 0; c < kStateDim; ++c) EXPECT_EQ(alone.states[0][t][c], paths.states[1][t][c]) << t << " " << c;
  }
}

TEST(Rollout, OneStepIsApplyBodyFrameDeltaOfTheCombinedIncrement) {
  Rng rng(5);
  ModelConfig config;
  config.num_bases = 3;
  config.hidden = {16, 16};
  config.residual = true;
  std::vector<MlpWeights> networks;
  for (int j = 0; j < config.NumNetworks(); ++j) networks.push_back(testing::RandomMlp(config, rng));
  const BasisSet model(config, std::move(networks));
  const StateArray x0 = {1.0, -2.0, 0.4, 1.2, 0.1, -0.3};
  Eigen::MatrixXd alpha(1, 3);
  alpha << 0.5, -0.2, 0.9;
  const RolloutPaths paths = Rollout(model, std::vector<StateArray>{x0}, alpha, std::vector<int>{1},
                                     [](std::size_t, int) { return RolloutStepInput{{1.0, 0.2}, 0.1}; });
  ModelBatch batch;
  batch.states = StateBatch::Zero(1, kStateDim);
  const StateArray s = ModelFrameState(x0);
  for (int c = 0; c < kStateDim; ++c) batch.states(0, c) = s[c];
  batch.commands.resize(1, kCommandDim);
  batch.commands << 1.0, 0.2;
  batch.dt = TimeBatch::Constant(1, 0.1);
  const auto g = model.Increments(batch);
  const StateBatch res = model.ResidualIncrement(batch);
  StateArray delta;
  for (int c = 0; c < kStateDim; ++c) delta[c] = res(0, c) + 0.5 * g[0](0, c) - 0.2 * g[1](0, c) + 0.9 * g[2](0, c);
  const StateArray expected = ApplyBodyFrameDelta(x0, delta);
  for (int c = 0; c < kStateDim; ++c) EXPECT_NEAR(paths.states[0][1][c], expected[c], 1e-12) << c;
  EXPECT_EQ(paths.diverged_at, std::vector<int>{0});
}

TEST(Rollout, MismatchedSizesAreRefused) {
  const BasisSet model = TwoLinearBases(1.0f);
  const std::vector<StateArray> start(2, StateArray{});
  const auto inputs = [](std::size_t, int) { return RolloutStepInput{{0, 0}, 0.1}; };
  EXPECT_THROW(Rollout(model, start, Eigen::MatrixXd::Zero(2, 3), std::vector<int>{1, 1}, inputs),
               std::invalid_argument);
  EXPECT_THROW(Rollout(model, start, Eigen::MatrixXd::Zero(1, 2), std::vector<int>{1, 1}, inputs),
               std::invalid_argument);
  EXPECT_THROW(Rollout(model, start, Eigen::MatrixXd::Zero(2, 2), std::vector<int>{1}, inputs), std::invalid_argument);
  EXPECT_THROW(Rollout(model, start, Eigen::MatrixXd::Zero(2, 2), std::vector<int>{1, -1}, inputs),
               std::invalid_argument);
  EXPECT_THROW(Rollout(model, start, Eigen::MatrixXd::Zero(2, 2), std::vector<int>{1, 1}, RolloutInputs{}),
               std::invalid_argument);
}

}  // namespace
}  // namespace terrafe::models
