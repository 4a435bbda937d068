#include "terrafe/models/dynamics_model.h"

#include <cmath>
#include <stdexcept>
#include <string>

#include "terrafe/models/unicycle.h"
#include "terrafe/models/zero_change.h"

namespace terrafe::models {

void ValidateBatch(const ModelBatch& batch) {
  const auto n = batch.states.rows();
  if (batch.commands.rows() != n || batch.dt.size() != n) {
    throw std::invalid_argument("model batch: row counts differ (states " + std::to_string(n) + ", commands " +
                                std::to_string(batch.commands.rows()) + ", dt " + std::to_string(batch.dt.size()) +
                                ")");
  }
  if (!batch.states.allFinite() || !batch.commands.allFinite()) {
    throw std::invalid_argument("model batch: non-finite state or command");
  }
  for (Eigen::Index i = 0; i < n; ++i) {
    if (!(batch.dt[i] > 0.0) || !std::isfinite(batch.dt[i])) {
      throw std::invalid_argument("model batch: dt[" + std::to_string(i) + "] = " + std::to_string(batch.dt[i]) +
                                  " must be finite and > 0");
    }
  }
}

StateBatch DynamicsModel::Predict(const ModelBatch& batch) const {
  ValidateBatch(batch);
  return DoPredict(batch);
}

StateBatch UnicycleModel::DoPredict(const ModelBatch& batch) const {
  StateBatch dx(batch.rows(), kStateDim);
  for (Eigen::Index i = 0; i < batch.rows(); ++i) {
    const double v = batch.commands(i, kVCmd);
    const double w = batch.commands(i, kWCmd);
    const double dt = batch.dt[i];
    const double dpsi = w * dt;
    // Arc displacement; the series form avoids 0/0 when driving straight.
    double sin_term, cos_term;
    if (std::abs(dpsi) < 1e-6) {
      sin_term = dt * (1.0 - dpsi * dpsi / 6.0);
      cos_term = dt * (dpsi / 2.0);
    } else {
      sin_term = std::sin(dpsi) / w;
      cos_term = (1.0 - std::cos(dpsi)) / w;
    }
    dx(i, kPx) = v * sin_term;
    dx(i, kPy) = v * cos_term;
    dx(i, kPsi) = dpsi;
    // The new body velocity (v, 0) seen from body-t coordinates, minus the old one.
    dx(i, kVx) = v * std::cos(dpsi) - batch.states(i, kVx);
    dx(i, kVy) = v * std::sin(dpsi) - batch.states(i, kVy);
    dx(i, kWz) = w - batch.states(i, kWz);
  }
  return dx;
}

StateBatch ZeroChangeModel::DoPredict(const ModelBatch& batch) const {
  StateBatch dx(batch.rows(), kStateDim);
  for (Eigen::Index i = 0; i < batch.rows(); ++i) {
    const double vx = batch.states(i, kVx), vy = batch.states(i, kVy), dt = batch.dt[i];
    const double dpsi = batch.states(i, kWz) * dt;
    const double c = std::cos(dpsi), s = std::sin(dpsi);
    // v_{t+1} = R(dpsi)ᵀ (v_t + dv) = v_t  ⇔  dv = R(dpsi) v_t − v_t.
    dx(i, kPx) = vx * dt;
    dx(i, kPy) = vy * dt;
    dx(i, kPsi) = dpsi;
    dx(i, kVx) = c * vx - s * vy - vx;
    dx(i, kVy) = s * vx + c * vy - vy;
    dx(i, kWz) = 0.0;
  }
  return dx;
}

}  // namespace terrafe::models
