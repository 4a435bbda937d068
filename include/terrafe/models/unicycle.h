#pragma once
// Kinematic unicycle: no learning, the robot does exactly what it is told.
// Over dt it follows the arc of the commanded (v, w) and ends with body velocity
// (v, 0, w); this is the "kinematic" baseline of the closed-loop comparisons.

#include "terrafe/models/dynamics_model.h"

namespace terrafe::models {

class UnicycleModel final : public DynamicsModel {
 public:
  std::string kind() const override { return "unicycle"; }

 private:
  StateBatch DoPredict(const ModelBatch& batch) const override;
};

}  // namespace terrafe::models
