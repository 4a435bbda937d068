#pragma once
// DynamicsModel: batched one-step prediction in the model frame of DESIGN.md,
//   Predict(s, u, dt) -> dx = [dx_b, dy_b, dpsi, dvx, dvy, dwz],
// to be applied with ApplyBodyFrameDelta (terrafe/core/body_frame.h).
// Non-virtual interface: Predict() validates shapes and values, then calls DoPredict().

#include <string>

#include "terrafe/models/batch.h"

namespace terrafe::models {

class DynamicsModel {
 public:
  virtual ~DynamicsModel() = default;

  // Throws std::invalid_argument on mismatched row counts, non-positive or
  // non-finite dt, or non-finite inputs.
  StateBatch Predict(const ModelBatch& batch) const;

  // "unicycle", "node", "fe", ...
  virtual std::string kind() const = 0;

 private:
  virtual StateBatch DoPredict(const ModelBatch& batch) const = 0;
};

// Checks a batch; throws std::invalid_argument naming the problem.
void ValidateBatch(const ModelBatch& batch);

}  // namespace terrafe::models
