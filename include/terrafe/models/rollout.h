#pragma once
// The one rollout of a learned model in terrafe, and its one divergence rule.
//
// Every multi-step prediction of a models::BasisSet (function encoder, neural ODE, FE + Res)
// goes through Rollout(): the k-step evaluation, the rollout fit of the coefficients, the
// reference rollout that the oneDNN engine is checked against, and that engine's parity
// tests. The MPPI controller applies the same rule (HasDiverged on the float states) to the
// engine's trajectories, so a sample counts as diverged in a plan exactly when it would in
// an evaluation.
//
//   x_{t+1} = x_t ⊕ (g_res(s_t, u_t, dt_t) + Σ_j α_j G_j(s_t, u_t, dt_t)),  s_t = ModelFrameState(x_t)
//
// Divergence: a row diverges on the first step whose state is not finite, or whose body
// velocity |vx|, |vy| (m/s) or yaw rate |wz| (rad/s) exceeds kDivergenceLimit, a speed no
// ground robot reaches, or whose input (command, dt) is not finite. From that step on its
// states are NaN: a diverged rollout never looks like a bad but usable one.

#include <cstddef>
#include <functional>
#include <span>
#include <vector>

#include <Eigen/Core>

#include "terrafe/core/types.h"
#include "terrafe/models/basis_set.h"
#include "terrafe/models/batch.h"
#include "terrafe/models/dynamics_model.h"

namespace terrafe::models {

// |vx|, |vy| (m/s) and |wz| (rad/s) above this: the rollout has diverged.
inline constexpr double kDivergenceLimit = 1e3;

// The divergence rule on one state (kStateDim values, the layout of core/types.h).
bool HasDiverged(const StateArray& x);
bool HasDiverged(const float* x);

// What a row is given at one step: the command held over the step and its duration (s).
struct RolloutStepInput {
  CommandArray command{};
  double dt = 0.0;
};

// inputs(row, step) for 0 <= step < steps[row].
using RolloutInputs = std::function<RolloutStepInput(std::size_t row, int step)>;

struct RolloutPaths {
  // states[r][t], t = 0..steps[r]: states[r][0] is the start; NaN from diverged_at[r] on.
  std::vector<std::vector<StateArray>> states;
  // The first step whose state diverged (1-based: states[r][diverged_at[r]] is the first NaN
  // state); 0 for a row that never diverged.
  std::vector<int> diverged_at;

  int num_diverged() const;
};

// The model-frame increments [R, 6] of every row of a batch of R rows.
using IncrementFunction = std::function<StateBatch(const ModelBatch&)>;

// Rolls out rows r = 0..R-1 from start[r] for steps[r] steps through `increments`, all rows
// in one batch per step (finished and diverged rows get a harmless input whose increment is
// discarded). Throws std::invalid_argument when the sizes disagree or a step count is negative.
RolloutPaths Rollout(const IncrementFunction& increments, std::span<const StateArray> start, std::span<const int> steps,
                     const RolloutInputs& inputs);

// The same through a fixed model (the unicycle, zero change).
RolloutPaths Rollout(const DynamicsModel& model, std::span<const StateArray> start, std::span<const int> steps,
                     const RolloutInputs& inputs);

// Rolls out rows r = 0..R-1 from start[r] with coefficients.row(r) (k = model.num_bases()
// values; a neural ODE's single basis takes 1) for steps[r] steps, all rows in one batch per
// step. Throws std::invalid_argument when the sizes disagree or a step count is negative.
RolloutPaths Rollout(const BasisSet& model, std::span<const StateArray> start, const Eigen::MatrixXd& coefficients,
                     std::span<const int> steps, const RolloutInputs& inputs);

}  // namespace terrafe::models
