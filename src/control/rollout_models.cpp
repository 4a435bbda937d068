#include "terrafe/control/rollout_models.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>
#include <thread>

#include "terrafe/core/body_frame.h"
#include "terrafe/core/se2.h"
#include "terrafe/models/batch.h"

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
  const std::size_t traj = static_cast<std::size_t>(horizon + 1) * kStateDim;
  std::vector<StateArray> current(static_cast<std::size_t>(num_samples), x0);
  for (int k = 0; k < num_samples; ++k) {
    for (int i = 0; i < kStateDim; ++i) states[k * traj + i] = static_cast<float>(x0[i]);
  }
  models::ModelBatch batch;
  batch.states.resize(num_samples, kStateDim);
  batch.commands.resize(num_samples, kCommandDim);
  batch.dt = Eigen::VectorXd::Constant(num_samples, dt);
  for (int t = 0; t < horizon; ++t) {
    bool all_finite = true;
    for (int k = 0; k < num_samples; ++k) {
      const StateArray s = ModelFrameState(current[k]);
      for (int i = 0; i < kStateDim; ++i) {
        // A diverged sample stays NaN but must not make the batch invalid for the others.
        batch.states(k, i) = std::isfinite(s[i]) ? s[i] : 0.0;
        all_finite = all_finite && std::isfinite(s[i]);
      }
      const float* u = controls.data() + (static_cast<std::size_t>(k) * horizon + t) * kCommandDim;
      batch.commands(k, kVCmd) = std::isfinite(u[0]) ? u[0] : 0.0;
      batch.commands(k, kWCmd) = std::isfinite(u[1]) ? u[1] : 0.0;
    }
    (void)all_finite;
    const std::vector<models::StateBatch> g = bases_.Increments(batch);
    // FE + Res: g_res + Σ α_j G_j.
    const models::StateBatch g_res = bases_.has_residual() ? bases_.ResidualIncrement(batch) : models::StateBatch();
    for (int k = 0; k < num_samples; ++k) {
      StateArray delta{};
      if (g_res.rows() > 0) {
        for (int i = 0; i < kStateDim; ++i) delta[i] = g_res(k, i);
      }
      for (std::size_t j = 0; j < g.size(); ++j) {
        for (int i = 0; i < kStateDim; ++i) delta[i] += alpha[j] * g[j](k, i);
      }
      bool finite = true;
      for (double v : current[k]) finite = finite && std::isfinite(v);
      current[k] = finite ? ApplyBodyFrameDelta(current[k], delta) : current[k];
      for (int i = 0; i < kStateDim; ++i) {
        states[k * traj + (t + 1) * kStateDim + i] = static_cast<float>(current[k][i]);
      }
    }
  }
}

}  // namespace terrafe::control
