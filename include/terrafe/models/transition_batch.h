#pragma once
// Model inputs and targets from body-frame transitions (terrafe/data/transition.h):
// inputs [0, 0, 0, vx, vy, wz], u, dt; targets the true increments dx.

#include <vector>

#include "terrafe/data/transition.h"
#include "terrafe/models/batch.h"

namespace terrafe::models {

ModelBatch ToModelBatch(const std::vector<data::Transition>& transitions);
StateBatch TargetBatch(const std::vector<data::Transition>& transitions);

}  // namespace terrafe::models
