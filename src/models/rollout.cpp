#include "terrafe/models/rollout.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

#include "terrafe/core/body_frame.h"
#include "terrafe/models/batch.h"

namespace terrafe::models {

namespace {

template <typename T>
bool DivergedValues(const T* x) {
  for (int i = 0; i < kStateDim; ++i) {
    if (!std::isfinite(x[i])) return true;
  }
  const T limit = static_cast<T>(kDivergenceLimit);
  return std::abs(x[kVx]) > limit || std::abs(x[kVy]) > limit || std::abs(x[kWz]) > limit;
}

bool FiniteInput(const RolloutStepInput& in) {
  return std::isfinite(in.command[kVCmd]) && std::isfinite(in.command[kWCmd]) && std::isfinite(in.dt) && in.dt > 0.0;
}

}  // namespace

bool HasDiverged(const StateArray& x) { return DivergedValues(x.data()); }
bool HasDiverged(const float* x) { return DivergedValues(x); }

int RolloutPaths::num_diverged() const {
  return static_cast<int>(std::count_if(diverged_at.begin(), diverged_at.end(), [](int s) { return s > 0; }));
}

RolloutPaths Rollout(const IncrementFunction& increments, std::span<const StateArray> start, std::span<const int> steps,
                     const RolloutInputs& inputs) {
  const std::size_t rows = start.size();
  if (steps.size() != rows) {
    throw std::invalid_argument("models::Rollout: " + std::to_string(rows) + " start states and " +
                                std::to_string(steps.size()) + " step counts");
  }
  if (!increments) throw std::invalid_argument("models::Rollout: no model");
  if (!inputs) throw std::invalid_argument("models::Rollout: no inputs");
  int longest = 0;
  for (int s : steps) {
    if (s < 0) throw std::invalid_argument("models::Rollout: a step count is negative (" + std::to_string(s) + ")");
    longest = std::max(longest, s);
  }

  constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
  const StateArray nan_state{kNaN, kNaN, kNaN, kNaN, kNaN, kNaN};
  RolloutPaths paths;
  paths.states.resize(rows);
  paths.diverged_at.assign(rows, 0);
  for (std::size_t r = 0; r < rows; ++r) {
    paths.states[r].reserve(static_cast<std::size_t>(steps[r]) + 1);
    const bool diverged = HasDiverged(start[r]);
    paths.states[r].push_back(diverged ? nan_state : start[r]);
    // A start that already diverged counts as diverging on the first step it is asked to take.
    if (diverged && steps[r] > 0) paths.diverged_at[r] = 1;
  }
  if (rows == 0 || longest == 0) return paths;

  const auto n = static_cast<Eigen::Index>(rows);
  ModelBatch batch;
  batch.states = StateBatch::Zero(n, kStateDim);
  batch.commands.resize(n, kCommandDim);
  batch.dt.resize(n);
  std::vector<char> active(rows, 0);
  for (int t = 0; t < longest; ++t) {
    for (std::size_t r = 0; r < rows; ++r) {
      const auto row = static_cast<Eigen::Index>(r);
      active[r] = t < steps[r] && paths.diverged_at[r] == 0;
      const RolloutStepInput in = active[r] ? inputs(r, t) : RolloutStepInput{};
      if (active[r] && !FiniteInput(in)) {
        active[r] = 0;
        paths.diverged_at[r] = t + 1;
      }
      // Finished and diverged rows keep a harmless input so the batch stays valid; their
      // outputs are discarded.
      const StateArray s = active[r] ? ModelFrameState(paths.states[r].back()) : StateArray{};
      for (int c = 0; c < kStateDim; ++c) batch.states(row, c) = s[c];
      batch.commands(row, kVCmd) = active[r] ? in.command[kVCmd] : 0.0;
      batch.commands(row, kWCmd) = active[r] ? in.command[kWCmd] : 0.0;
      batch.dt[row] = active[r] ? in.dt : 0.1;
    }
    const StateBatch dx = increments(batch);
    if (dx.rows() != n) {
      throw std::invalid_argument("models::Rollout: the model returned " + std::to_string(dx.rows()) +
                                  " increments for " + std::to_string(n) + " rows");
    }
    for (std::size_t r = 0; r < rows; ++r) {
      if (t >= steps[r]) continue;
      if (!active[r]) {
        paths.states[r].push_back(nan_state);
        continue;
      }
      StateArray delta;
      for (int c = 0; c < kStateDim; ++c) delta[c] = dx(static_cast<Eigen::Index>(r), c);
      const StateArray next = ApplyBodyFrameDelta(paths.states[r].back(), delta);
      if (HasDiverged(next)) {
        paths.diverged_at[r] = t + 1;
        paths.states[r].push_back(nan_state);
      } else {
        paths.states[r].push_back(next);
      }
    }
  }
  return paths;
}

RolloutPaths Rollout(const DynamicsModel& model, std::span<const StateArray> start, std::span<const int> steps,
                     const RolloutInputs& inputs) {
  return Rollout([&](const ModelBatch& batch) { return model.Predict(batch); }, start, steps, inputs);
}

RolloutPaths Rollout(const BasisSet& model, std::span<const StateArray> start, const Eigen::MatrixXd& coefficients,
                     std::span<const int> steps, const RolloutInputs& inputs) {
  const int k = model.num_bases();
  if (static_cast<std::size_t>(coefficients.rows()) != start.size()) {
    throw std::invalid_argument("models::Rollout: " + std::to_string(start.size()) + " start states and " +
                                std::to_string(coefficients.rows()) + " coefficient rows");
  }
  if (coefficients.cols() != k) {
    throw std::invalid_argument("models::Rollout: " + std::to_string(coefficients.cols()) +
                                " coefficients per row for a model of " + std::to_string(k) + " bases");
  }
  // g_res + Σ_j α_rj G_j, row by row.
  const auto combined = [&](const ModelBatch& batch) {
    const std::vector<StateBatch> g = model.Increments(batch);
    StateBatch dx = model.has_residual() ? model.ResidualIncrement(batch) : StateBatch::Zero(batch.rows(), kStateDim);
    for (int j = 0; j < k; ++j) dx += coefficients.col(j).asDiagonal() * g[static_cast<std::size_t>(j)];
    return dx;
  };
  return Rollout(combined, start, steps, inputs);
}

}  // namespace terrafe::models
