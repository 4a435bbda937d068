#pragma once
// Shared helpers of the rollout-engine tests: random models of a given architecture,
// random inputs, and the reference rollout (exported BasisSet in float networks,
// state integration in double).

#include <cmath>
#include <vector>

#include "terrafe/core/body_frame.h"
#include "terrafe/core/rng.h"
#include "terrafe/models/basis_set.h"
#include "terrafe/models/rollout.h"

namespace terrafe::control::test {

// Weights ~ N(0, scale²/in); the output layer scaled by out_scale so that rollouts of
// 100 steps stay in a robot-like range.
inline models::BasisSet RandomBasisSet(const models::ModelConfig& config, std::uint64_t seed, float scale = 1.0f,
                                       float out_scale = 0.3f) {
  Rng rng(seed);
  std::vector<models::MlpWeights> nets;
  for (int j = 0; j < config.NumNetworks(); ++j) {
    models::MlpWeights mlp;
    mlp.activation = config.activation;
    int in = models::ModelConfig::kInputDim;
    std::vector<int> widths = config.hidden;
    widths.push_back(models::ModelConfig::kOutputDim);
    for (std::size_t l = 0; l < widths.size(); ++l) {
      const float s = (l + 1 == widths.size() ? out_scale : 1.0f) * scale / std::sqrt(static_cast<float>(in));
      models::DenseLayer layer;
      layer.weight.resize(widths[l], in);
      layer.bias.resize(widths[l]);
      for (int r = 0; r < widths[l]; ++r) {
        for (int c = 0; c < in; ++c) layer.weight(r, c) = static_cast<float>(rng.Normal(0.0, s));
        layer.bias[r] = static_cast<float>(rng.Normal(0.0, 0.1));
      }
      mlp.layers.push_back(std::move(layer));
      in = widths[l];
    }
    nets.push_back(std::move(mlp));
  }
  return models::BasisSet(config, std::move(nets));
}

inline std::vector<double> RandomCoefficients(int k, std::uint64_t seed) {
  Rng rng(seed);
  std::vector<double> alpha(static_cast<std::size_t>(k));
  for (double& a : alpha) a = rng.Uniform(-0.5, 1.0);
  return alpha;
}

// [K][T][2] commands, piecewise constant over 10 steps, in the robot's range.
inline std::vector<float> RandomControls(int samples, int horizon, std::uint64_t seed) {
  Rng rng(seed);
  std::vector<float> u(static_cast<std::size_t>(samples) * horizon * 2);
  for (int k = 0; k < samples; ++k) {
    float v = 0, w = 0;
    for (int t = 0; t < horizon; ++t) {
      if (t % 10 == 0) {
        v = static_cast<float>(rng.Uniform(0.0, 4.0));
        w = static_cast<float>(rng.Uniform(-1.0, 1.0));
      }
      u[(static_cast<std::size_t>(k) * horizon + t) * 2] = v;
      u[(static_cast<std::size_t>(k) * horizon + t) * 2 + 1] = w;
    }
  }
  return u;
}

// [K][T][2] commands drawn independently every step from rng: v in [-0.5, 3] m/s (some
// reversing), w in [-1, 1] rad/s.
inline std::vector<float> StepwiseRandomControls(Rng& rng, int samples, int horizon) {
  std::vector<float> u(static_cast<std::size_t>(samples) * horizon * 2);
  for (std::size_t i = 0; i < u.size(); i += 2) {
    u[i] = static_cast<float>(rng.Uniform(-0.5, 3.0));
    u[i + 1] = static_cast<float>(rng.Uniform(-1.0, 1.0));
  }
  return u;
}

// The rollout of DESIGN.md from the exported model (models::Rollout, the one rollout of the
// runtime, in double), the engine's parity reference. Returns [K][T+1][6].
inline std::vector<double> ReferenceRollout(const models::BasisSet& bases, const std::vector<double>& alpha,
                                            const StateArray& x0, const std::vector<float>& controls, int samples,
                                            int horizon, double dt) {
  const auto K = static_cast<std::size_t>(samples), T = static_cast<std::size_t>(horizon);
  const Eigen::MatrixXd coefficients =
      Eigen::Map<const Eigen::RowVectorXd>(alpha.data(), static_cast<Eigen::Index>(alpha.size())).replicate(samples, 1);
  const models::RolloutPaths paths =
      models::Rollout(bases, std::vector<StateArray>(K, x0), coefficients, std::vector<int>(K, horizon),
                      [&](std::size_t k, int t) {
                        const std::size_t at = (k * T + static_cast<std::size_t>(t)) * 2;
                        return models::RolloutStepInput{{controls[at], controls[at + 1]}, dt};
                      });
  std::vector<double> out(K * (T + 1) * 6);
  for (std::size_t k = 0; k < K; ++k) {
    for (std::size_t t = 0; t <= T; ++t) {
      for (int m = 0; m < 6; ++m) out[(k * (T + 1) + t) * 6 + m] = paths.states[k][t][static_cast<std::size_t>(m)];
    }
  }
  return out;
}

}  // namespace terrafe::control::test
