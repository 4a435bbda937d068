#include "terrafe/control/rollout_models.h"

#include <cmath>
#include <vector>

#include <gtest/gtest.h>

#include "rollout_engine_test_util.h"

#include "../models/test_networks.h"
#include "terrafe/core/body_frame.h"
#include "terrafe/models/function_encoder.h"
#include "terrafe/models/unicycle.h"

namespace terrafe::control {
namespace {

// Steps a DynamicsModel one transition at a time in double: the reference composition.
template <typename Model>
StateArray StepModel(const Model& model, const StateArray& x, float v, float w, double dt) {
  models::ModelBatch b;
  b.states.resize(1, 6);
  b.commands.resize(1, 2);
  b.dt = Eigen::VectorXd::Constant(1, dt);
  const StateArray s = ModelFrameState(x);
  for (int i = 0; i < 6; ++i) b.states(0, i) = s[i];
  b.commands(0, 0) = v;
  b.commands(0, 1) = w;
  const auto dx = model.Predict(b);
  StateArray d;
  for (int i = 0; i < 6; ++i) d[i] = dx(0, i);
  return ApplyBodyFrameDelta(x, d);
}

TEST(RolloutModels, UnicycleMatchesTheModelsUnicycle) {
  Rng rng(1);
  const int k = 5, t = 30;
  const auto u = test::StepwiseRandomControls(rng, k, t);
  std::vector<float> states(k * (t + 1) * 6);
  UnicycleRollout rollout;
  const StateArray x0{1.0, -2.0, 0.7, 0.5, 0.1, 0.2};
  rollout.Rollout(x0, u, k, t, 0.1f, states);
  models::UnicycleModel reference;
  for (int s = 0; s < k; ++s) {
    StateArray x = x0;
    for (int i = 0; i < t; ++i) {
      x = StepModel(reference, x, u[(s * t + i) * 2], u[(s * t + i) * 2 + 1], 0.1);
      for (int c = 0; c < 6; ++c) {
        EXPECT_NEAR(states[(s * (t + 1) + i + 1) * 6 + c], x[c], 2e-4) << "sample " << s << " step " << i << " " << c;
      }
    }
  }
}

TEST(RolloutModels, RejectsMismatchedSpans) {
  UnicycleRollout rollout;
  std::vector<float> u(10), s(10);
  EXPECT_THROW(rollout.Rollout({}, u, 1, 5, 0.1f, s), std::invalid_argument);
  EXPECT_THROW(rollout.Rollout({}, u, 1, 5, 0.0f, std::span<float>()), std::invalid_argument);
}

models::BasisSet RandomBases(int k, std::uint64_t seed) {
  models::ModelConfig config;
  config.num_bases = k;
  config.hidden = {16, 16};
  if (k == 1) config.kind = models::ModelKind::kNeuralOde;
  Rng rng(seed);
  std::vector<models::MlpWeights> nets;
  for (int j = 0; j < k; ++j) nets.push_back(models::testing::RandomMlp(config, rng, 0.3f));
  return models::BasisSet(config, std::move(nets));
}

TEST(RolloutModels, ReferenceNeuralMatchesTheFunctionEncoderStepByStep) {
  const auto bases = RandomBases(3, 4);
  models::FunctionEncoder fe(bases);
  Eigen::VectorXd alpha(3);
  alpha << 0.5, -0.2, 0.9;
  fe.SetCoefficients(alpha);
  ReferenceNeuralRollout rollout(bases);
  rollout.SetCoefficients(std::vector<double>{0.5, -0.2, 0.9});
  Rng rng(2);
  const int k = 4, t = 10;
  const auto u = test::StepwiseRandomControls(rng, k, t);
  std::vector<float> states(k * (t + 1) * 6);
  const StateArray x0{3.0, 1.0, -0.4, 1.0, 0.0, 0.1};
  rollout.Rollout(x0, u, k, t, 0.1f, states);
  for (int s = 0; s < k; ++s) {
    StateArray x = x0;
    for (int i = 0; i < t; ++i) {
      x = StepModel(fe, x, u[(s * t + i) * 2], u[(s * t + i) * 2 + 1], 0.1);
      for (int c = 0; c < 6; ++c) EXPECT_NEAR(states[(s * (t + 1) + i + 1) * 6 + c], x[c], 1e-4 * (1 + std::abs(x[c])));
    }
  }
  EXPECT_THROW(rollout.SetCoefficients(std::vector<double>{1.0}), std::invalid_argument);
}

}  // namespace
}  // namespace terrafe::control
