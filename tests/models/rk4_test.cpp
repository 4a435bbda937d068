#include "terrafe/models/rk4.h"

#include <cmath>

#include <Eigen/Dense>
#include <unsupported/Eigen/MatrixFunctions>
#include <gtest/gtest.h>

#include "terrafe/models/basis_set.h"
#include "test_networks.h"

namespace terrafe::models {
namespace {

using Mat = Eigen::Matrix<double, Eigen::Dynamic, 2, Eigen::RowMajor>;

// Harmonic oscillator x'' = -x: exact solution (cos t, -sin t) from (1, 0).
Mat Oscillator(const Mat& x) {
  Mat d(x.rows(), 2);
  d.col(0) = x.col(1);
  d.col(1) = -x.col(0);
  return d;
}

double GlobalError(int steps, bool rk4) {
  const double t_end = 2.0;
  Mat x(1, 2);
  x << 1.0, 0.0;
  const Eigen::VectorXd dt = Eigen::VectorXd::Constant(1, t_end / steps);
  for (int i = 0; i < steps; ++i) x += rk4 ? Rk4Increment(x, dt, Oscillator) : EulerIncrement(x, dt, Oscillator);
  return std::hypot(x(0, 0) - std::cos(t_end), x(0, 1) + std::sin(t_end));
}

TEST(Rk4, ShowsFourthOrderConvergence) {
  // Halving the step must divide the global error by ~2^4 = 16.
  for (int steps : {10, 20, 40, 80}) {
    const double order = std::log2(GlobalError(steps, true) / GlobalError(2 * steps, true));
    EXPECT_NEAR(order, 4.0, 0.1) << "steps " << steps;
  }
}

TEST(Euler, ShowsFirstOrderConvergence) {
  const double order = std::log2(GlobalError(400, false) / GlobalError(800, false));
  EXPECT_NEAR(order, 1.0, 0.05);
}

TEST(BasisSet, RunsRk4OnItsVectorField) {
  // A network that is exactly the linear field ds/dt = A s + B u: one RK4 step of
  // the network must equal the RK4 step of the field computed in double (float tolerance),
  // and be within RK4's local error of the exact increment expm(A dt).
  Eigen::Matrix<float, 6, 6> a = Eigen::Matrix<float, 6, 6>::Zero();
  a(kPx, kVx) = 1;  a(kPy, kVy) = 1;  a(kPsi, kWz) = 1;   // kinematics
  a(kVx, kVx) = -1.5f; a(kVy, kVy) = -2.0f; a(kWz, kWz) = -1.0f; a(kVy, kWz) = 0.5f;
  Eigen::Matrix<float, 6, 2> b = Eigen::Matrix<float, 6, 2>::Zero();
  ModelConfig config;
  config.num_bases = 1;
  config.kind = ModelKind::kNeuralOde;
  config.hidden = {8};
  BasisSet set(config, {testing::LinearFieldMlp(a, b)});

  ModelBatch batch;
  batch.states = StateBatch::Zero(1, kStateDim);
  batch.states(0, kVx) = 2.0;
  batch.states(0, kVy) = -0.5;
  batch.states(0, kWz) = 0.8;
  batch.commands = CommandBatch::Zero(1, kCommandDim);
  batch.dt = TimeBatch::Constant(1, 0.1);
  const StateBatch g = set.Increments(batch)[0];

  const Eigen::Matrix<double, 6, 6> ad = a.cast<double>();
  const Eigen::Matrix<double, 6, 1> s0 = batch.states.row(0).transpose();
  const Eigen::Matrix<double, 6, 1> exact = (ad * 0.1).exp() * s0 - s0;
  using Row = Eigen::Matrix<double, Eigen::Dynamic, 6, Eigen::RowMajor>;
  const Row rk4 = Rk4Increment(Row(s0.transpose()), Eigen::VectorXd::Constant(1, 0.1),
                               [&](const Row& x) { return Row(x * ad.transpose()); });
  for (int i = 0; i < kStateDim; ++i) {
    EXPECT_NEAR(g(0, i), rk4(0, i), 2e-5) << i;
    EXPECT_NEAR(rk4(0, i), exact(i), 1e-5) << i;  // local error ~ (|λ| dt)^5 / 120
  }
}

}  // namespace
}  // namespace terrafe::models
