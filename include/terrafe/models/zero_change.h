#pragma once
// Zero change: no learning, the robot keeps the body velocity (vx, vy, wz) it has. Over dt it
// moves (vx·dt, vy·dt) in its body frame at t and turns wz·dt, and ends with the same body
// velocity in its new frame; the "nothing changes" baseline of the comparisons.

#include "terrafe/models/dynamics_model.h"

namespace terrafe::models {

class ZeroChangeModel final : public DynamicsModel {
 public:
  std::string kind() const override { return "zero-change"; }

 private:
  StateBatch DoPredict(const ModelBatch& batch) const override;
};

}  // namespace terrafe::models
