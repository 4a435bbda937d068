#pragma once
// Fixed-step integrators for batched autonomous fields with per-row step sizes,
// returning the increment x(t + dt) - x(t) (the neural-ODE output of DESIGN.md).
// X is an Eigen matrix type with one state per row; field(X) returns dX/dt.

#include <Eigen/Core>

namespace terrafe::models {

template <typename Matrix, typename Field>
Matrix Rk4Increment(const Matrix& x, const Eigen::Matrix<typename Matrix::Scalar, Eigen::Dynamic, 1>& dt,
                    Field&& field) {
  using Scalar = typename Matrix::Scalar;
  const auto half = (Scalar(0.5) * dt).eval();
  const Matrix k1 = field(x);
  const Matrix k2 = field((x + half.asDiagonal() * k1).eval());
  const Matrix k3 = field((x + half.asDiagonal() * k2).eval());
  const Matrix k4 = field((x + dt.asDiagonal() * k3).eval());
  return (dt / Scalar(6)).asDiagonal() * (k1 + Scalar(2) * k2 + Scalar(2) * k3 + k4);
}

template <typename Matrix, typename Field>
Matrix EulerIncrement(const Matrix& x, const Eigen::Matrix<typename Matrix::Scalar, Eigen::Dynamic, 1>& dt,
                      Field&& field) {
  return dt.asDiagonal() * field(x);
}

}  // namespace terrafe::models
