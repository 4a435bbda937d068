#include "terrafe/control/rollout_models.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>
#include <thread>

#include "terrafe/core/body_frame.h"
#include "terrafe/core/se2.h"
#include "terrafe/models/rollout.h"

namespace terrafe::control {

// ---------------------------------------------------------------------------------------
void UnicycleRollout::DoRollout(const StateArray& x0, std::span<const float> controls, int num_samples, int horizon,
                                float dt, std::span<float> states, std::span<const double> /*coefficients*/) {
  const std::size_t traj = static_cast<std::size_t>(horizon + 1) * kStateDim;
  for (int k = 0; k < num_samples; ++k) {
    float* s = states.data() + k * traj;
    const float* u = controls.data() + static_cast<std::size_t>(k) * horizon * kCommandDim;
    for (int i = 0; i < kStateDim; ++i) s[i] = static_cast<float>(x0[i]);
    float px = s[kPx], py = s[kPy], psi = s[kPsi];
    for (int t = 0; t < horizon; ++t) {
      const float v = u[2 * t], w = u[2 * t + 1];
      // The arc of models::UnicycleModel, in the body frame at t, then to the world.
      const float dpsi = w * dt;
      float sin_term, cos_term;
      if (std::abs(dpsi) < 1e-4f) {
        sin_term = dt * (1.0f - dpsi * dpsi / 6.0f);
        cos_term = dt * (dpsi / 2.0f);
      } else {
        sin_term = std::sin(dpsi) / w;
        cos_term = (1.0f - std::cos(dpsi)) / w;
      }
      const float dxb = v * sin_term, dyb = v * cos_term;
      const float c = std::cos(psi), sn = std::sin(psi);
      px += c * dxb - sn * dyb;
      py += sn * dxb + c * dyb;
      psi += dpsi;
      float* next = s + (t + 1) * kStateDim;
      next[kPx] = px;
      next[kPy] = py;
      next[kPsi] = psi;
      next[kVx] = v;
      next[kVy] = 0.0f;
      next[kWz] = w;
    }
  }
}

// ---------------------------------------------------------------------------------------
ReferenceNeuralRollout::ReferenceNeuralRollout(models::BasisSet bases)
    : bases_(std::move(bases)),
      coefficients_(static_cast<std::size_t>(bases_.num_bases()), 1.0 / bases_.num_bases()) {}

std::string ReferenceNeuralRollout::name() const {
  return bases_.config().kind == models::ModelKind::kNeuralOde ? "node-reference" : "fe-reference";
}

void ReferenceNeuralRollout::SetCoefficients(std::span<const double> coefficients) {
  if (static_cast<int>(coefficients.size()) != bases_.num_bases()) {
    throw std::invalid_argument("ReferenceNeuralRollout::SetCoefficients: " + std::to_string(coefficients.size()) +
                                " values for k = " + std::to_string(bases_.num_bases()));
  }
  coefficients_.assign(coefficients.begin(), coefficients.end());
}

int ReferenceNeuralRollout::num_coefficients() const {
  return bases_.config().kind == models::ModelKind::kNeuralOde ? 0 : bases_.num_bases();
}

void ReferenceNeuralRollout::DoRollout(const StateArray& x0, std::span<const float> controls, int num_samples,
                                       int horizon, float dt, std::span<float> states,
                                       std::span<const double> coefficients) {
  const std::span<const double> alpha = coefficients.empty() ? std::span<const double>(coefficients_) : coefficients;
  const auto k = static_cast<Eigen::Index>(alpha.size());
  const Eigen::MatrixXd rows =
      Eigen::Map<const Eigen::RowVectorXd>(alpha.data(), k).replicate(static_cast<Eigen::Index>(num_samples), 1);
  const std::vector<StateArray> start(static_cast<std::size_t>(num_samples), x0);
  const std::vector<int> lengths(static_cast<std::size_t>(num_samples), horizon);
  const models::RolloutPaths paths = models::Rollout(bases_, start, rows, lengths, [&](std::size_t sample, int t) {
    const float* u = controls.data() + (sample * static_cast<std::size_t>(horizon) + static_cast<std::size_t>(t)) * kCommandDim;
    return models::RolloutStepInput{{u[kVCmd], u[kWCmd]}, dt};
  });
  const std::size_t traj = static_cast<std::size_t>(horizon + 1) * kStateDim;
  for (std::size_t sample = 0; sample < paths.states.size(); ++sample) {
    for (int t = 0; t <= horizon; ++t) {
      for (int i = 0; i < kStateDim; ++i) {
        states[sample * traj + static_cast<std::size_t>(t) * kStateDim + i] = static_cast<float>(paths.states[sample][t][i]);
      }
    }
  }
}

}  // namespace terrafe::control
