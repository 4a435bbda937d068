#include "terrafe/models/transition_batch.h"

#include "terrafe/core/body_frame.h"

namespace terrafe::models {

ModelBatch ToModelBatch(const std::vector<data::Transition>& transitions) {
  const auto n = static_cast<Eigen::Index>(transitions.size());
  ModelBatch batch;
  batch.states.resize(n, kStateDim);
  batch.commands.resize(n, kCommandDim);
  batch.dt.resize(n);
  for (Eigen::Index i = 0; i < n; ++i) {
    const auto& t = transitions[static_cast<std::size_t>(i)];
    const StateArray s = ModelFrameState(t.state);
    for (int c = 0; c < kStateDim; ++c) batch.states(i, c) = s[c];
    batch.commands(i, kVCmd) = t.command[kVCmd];
    batch.commands(i, kWCmd) = t.command[kWCmd];
    batch.dt[i] = t.dt;
  }
  return batch;
}

StateBatch TargetBatch(const std::vector<data::Transition>& transitions) {
  StateBatch targets(static_cast<Eigen::Index>(transitions.size()), kStateDim);
  for (std::size_t i = 0; i < transitions.size(); ++i) {
    for (int c = 0; c < kStateDim; ++c) targets(static_cast<Eigen::Index>(i), c) = transitions[i].delta[c];
  }
  return targets;
}

}  // namespace terrafe::models
