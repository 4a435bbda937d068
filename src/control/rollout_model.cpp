#include "terrafe/control/rollout_model.h"

#include <cmath>
#include <stdexcept>
#include <string>

namespace terrafe::control {

void CheckRolloutArgs(std::span<const float> controls, int num_samples, int horizon, float dt,
                      std::span<float> states) {
  if (num_samples < 1 || horizon < 0) {
    throw std::invalid_argument("Rollout: num_samples = " + std::to_string(num_samples) +
                                ", horizon = " + std::to_string(horizon) + ": need num_samples >= 1, horizon >= 0");
  }
  if (!(dt > 0.0f) || !std::isfinite(dt)) {
    throw std::invalid_argument("Rollout: dt = " + std::to_string(dt) + ": must be finite and > 0");
  }
  const std::size_t k = static_cast<std::size_t>(num_samples), t = static_cast<std::size_t>(horizon);
  if (controls.size() != k * t * kCommandDim) {
    throw std::invalid_argument("Rollout: controls.size() = " + std::to_string(controls.size()) + ", expected K*T*2 = " +
                                std::to_string(k * t * kCommandDim));
  }
  if (states.size() != k * (t + 1) * kStateDim) {
    throw std::invalid_argument("Rollout: states.size() = " + std::to_string(states.size()) +
                                ", expected K*(T+1)*6 = " + std::to_string(k * (t + 1) * kStateDim));
  }
}

void RolloutModel::Rollout(const StateArray& x0, std::span<const float> controls, int num_samples, int horizon,
                           float dt, std::span<float> states, std::span<const double> coefficients) {
  try {
    CheckRolloutArgs(controls, num_samples, horizon, dt, states);
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(name() + ": " + e.what());
  }
  if (num_samples > max_samples()) {
    throw std::invalid_argument(name() + ": Rollout: num_samples = " + std::to_string(num_samples) +
                                " exceeds max_samples = " + std::to_string(max_samples()) +
                                " (the workspaces this model was built for)");
  }
  if (!coefficients.empty()) {
    if (static_cast<int>(coefficients.size()) != num_coefficients()) {
      throw std::invalid_argument(name() + ": Rollout: " + std::to_string(coefficients.size()) +
                                  " coefficients given, the model takes " + std::to_string(num_coefficients()));
    }
    for (std::size_t j = 0; j < coefficients.size(); ++j) {
      if (!std::isfinite(coefficients[j])) {
        throw std::invalid_argument(name() + ": Rollout: coefficient " + std::to_string(j) + " is not finite");
      }
    }
  }
  const std::size_t traj = static_cast<std::size_t>(horizon + 1) * kStateDim;
  for (int k = 0; k < num_samples; ++k) {
    for (int i = 0; i < kStateDim; ++i) {
      states[static_cast<std::size_t>(k) * traj + static_cast<std::size_t>(i)] = static_cast<float>(x0[i]);
    }
  }
  if (horizon == 0) return;
  DoRollout(x0, controls, num_samples, horizon, dt, states, coefficients);
}

void RolloutModel::RolloutPerSampleCoefficients(const StateArray& x0, std::span<const float> controls,
                                                int num_samples, int horizon, float dt, std::span<float> states,
                                                std::span<const double> coefficients) {
  const int k = num_coefficients();
  if (k < 1) {
    throw std::invalid_argument(name() + ": RolloutPerSampleCoefficients: the model takes no coefficients");
  }
  if (num_samples >= 1 && coefficients.size() != static_cast<std::size_t>(num_samples) * static_cast<std::size_t>(k)) {
    throw std::invalid_argument(name() + ": RolloutPerSampleCoefficients: " + std::to_string(coefficients.size()) +
                                " coefficients given, expected K*k = " + std::to_string(num_samples) + "*" +
                                std::to_string(k));
  }
  for (std::size_t j = 0; j < coefficients.size(); ++j) {
    if (!std::isfinite(coefficients[j])) {
      throw std::invalid_argument(name() + ": RolloutPerSampleCoefficients: coefficient " + std::to_string(j) +
                                  " is not finite");
    }
  }
  // Sizes, dt, max_samples and states[k][0] = x0 as Rollout (no shared coefficients).
  try {
    CheckRolloutArgs(controls, num_samples, horizon, dt, states);
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(name() + ": " + e.what());
  }
  if (num_samples > max_samples()) {
    throw std::invalid_argument(name() + ": RolloutPerSampleCoefficients: num_samples = " +
                                std::to_string(num_samples) + " exceeds max_samples = " +
                                std::to_string(max_samples()));
  }
  const std::size_t traj = static_cast<std::size_t>(horizon + 1) * kStateDim;
  for (int s = 0; s < num_samples; ++s) {
    for (int i = 0; i < kStateDim; ++i) states[static_cast<std::size_t>(s) * traj + i] = static_cast<float>(x0[i]);
  }
  if (horizon == 0) return;
  DoRolloutPerSampleCoefficients(x0, controls, num_samples, horizon, dt, states, coefficients);
}

void RolloutModel::DoRolloutPerSampleCoefficients(const StateArray& x0, std::span<const float> controls,
                                                  int num_samples, int horizon, float dt, std::span<float> states,
                                                  std::span<const double> coefficients) {
  const std::size_t seq = static_cast<std::size_t>(horizon) * kCommandDim;
  const std::size_t traj = static_cast<std::size_t>(horizon + 1) * kStateDim;
  const std::size_t k = static_cast<std::size_t>(num_coefficients());
  for (int s = 0; s < num_samples; ++s) {
    const auto i = static_cast<std::size_t>(s);
    DoRollout(x0, controls.subspan(i * seq, seq), 1, horizon, dt, states.subspan(i * traj, traj),
              coefficients.subspan(i * k, k));
  }
}

}  // namespace terrafe::control
