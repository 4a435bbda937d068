#pragma once
// Row-major batches passed to and from dynamics models: one row per sample.

#include <Eigen/Core>

#include "terrafe/core/types.h"

namespace terrafe::models {

using StateBatch = Eigen::Matrix<double, Eigen::Dynamic, kStateDim, Eigen::RowMajor>;
using CommandBatch = Eigen::Matrix<double, Eigen::Dynamic, kCommandDim, Eigen::RowMajor>;
using TimeBatch = Eigen::VectorXd;

// Model inputs in the model frame (DESIGN.md): states are [0, 0, 0, vx, vy, wz]
// (the pose columns are ignored by pose-invariant models), commands [v, w], dt in s.
struct ModelBatch {
  StateBatch states;
  CommandBatch commands;
  TimeBatch dt;
  Eigen::Index rows() const { return states.rows(); }
};

}  // namespace terrafe::models
