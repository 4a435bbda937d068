// FE + Res on the control side: the reference rollout and the oneDNN engine roll out
// g_res + Σ α_j G_j (the residual with coefficient 1, never one of the caller's α), and
// the estimators fit α on dx − g_res and predict g_res + G α.
#include <cmath>
#include <memory>
#include <vector>

#include <gtest/gtest.h>

#include "rollout_engine_test_util.h"

#include "../models/test_networks.h"
#include "terrafe/adapt/coefficient_estimator.h"
#include "terrafe/adapt/estimators.h"
#include "terrafe/adapt/rollout_fit.h"
#include "terrafe/control/rollout_engine.h"
#include "terrafe/control/rollout_models.h"
#include "terrafe/core/body_frame.h"
#include "terrafe/models/function_encoder.h"

namespace terrafe::control {
namespace {

constexpr int kSamples = 6, kHorizon = 40;
constexpr float kDt = 0.1f;

models::ModelConfig FeResConfig() {
  models::ModelConfig config;
  config.num_bases = 3;
  config.hidden = {32, 32};
  config.residual = true;
  return config;
}

// The step-by-step rollout of models::FunctionEncoder (g_res + Σ α G per step), in double.
std::vector<double> StepByStep(const models::FunctionEncoder& fe, const StateArray& x0,
                               const std::vector<float>& controls) {
  std::vector<double> out(static_cast<std::size_t>(kSamples) * (kHorizon + 1) * 6);
  for (int k = 0; k < kSamples; ++k) {
    StateArray x = x0;
    for (int m = 0; m < 6; ++m) out[static_cast<std::size_t>(k * (kHorizon + 1)) * 6 + m] = x[m];
    for (int t = 0; t < kHorizon; ++t) {
      models::ModelBatch b;
      b.states.resize(1, 6);
      b.commands.resize(1, 2);
      b.dt = Eigen::VectorXd::Constant(1, kDt);
      const StateArray s = ModelFrameState(x);
      for (int i = 0; i < 6; ++i) b.states(0, i) = s[i];
      b.commands(0, 0) = controls[(static_cast<std::size_t>(k) * kHorizon + t) * 2];
      b.commands(0, 1) = controls[(static_cast<std::size_t>(k) * kHorizon + t) * 2 + 1];
      const auto dx = fe.Predict(b);
      StateArray d;
      for (int i = 0; i < 6; ++i) d[i] = dx(0, i);
      x = ApplyBodyFrameDelta(x, d);
      for (int m = 0; m < 6; ++m) out[static_cast<std::size_t>(k * (kHorizon + 1) + t + 1) * 6 + m] = x[m];
    }
  }
  return out;
}

double MaxError(const std::vector<float>& a, const std::vector<double>& b) {
  double worst = 0.0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    worst = std::max(worst, std::abs(a[i] - b[i]) / std::max(1.0, std::abs(b[i])));
  }
  return worst;
}

class FeResRolloutTest : public ::testing::Test {
 protected:
  FeResRolloutTest()
      : bases_(test::RandomBasisSet(FeResConfig(), 21)),
        alpha_{0.6, -0.4, 0.9},
        controls_(test::RandomControls(kSamples, kHorizon, 22)),
        fe_(bases_) {
    fe_.SetCoefficients(Eigen::Map<const Eigen::VectorXd>(alpha_.data(), 3));
  }
  models::BasisSet bases_;
  std::vector<double> alpha_;
  std::vector<float> controls_;
  models::FunctionEncoder fe_;
  StateArray x0_ = {1.0, 2.0, 0.3, 1.2, 0.0, 0.1};
};

TEST_F(FeResRolloutTest, ReferenceRolloutIsTheStepByStepResidualPlusSpan) {
  const std::vector<double> expected = StepByStep(fe_, x0_, controls_);
  ReferenceNeuralRollout rollout(bases_);
  EXPECT_EQ(rollout.num_coefficients(), 3);
  rollout.SetCoefficients(alpha_);
  std::vector<float> states(expected.size());
  rollout.Rollout(x0_, controls_, kSamples, kHorizon, kDt, states);
  // The same float networks and double state: only the float output and the order of the sum differ.
  EXPECT_LT(MaxError(states, expected), 1e-6);
  // The residual is really in it: the bases alone (a plain FE of the same networks) roll out elsewhere.
  models::ModelConfig plain = FeResConfig();
  plain.residual = false;
  std::vector<models::MlpWeights> nets(bases_.bases().begin(), bases_.bases().end());
  ReferenceNeuralRollout without(models::BasisSet(plain, nets));
  without.SetCoefficients(alpha_);
  std::vector<float> other(expected.size());
  without.Rollout(x0_, controls_, kSamples, kHorizon, kDt, other);
  EXPECT_GT(MaxError(other, expected), 1e-2);
}

TEST_F(FeResRolloutTest, EngineMatchesTheStepByStepRolloutAndTakesKCoefficients) {
  const std::vector<double> expected = StepByStep(fe_, x0_, controls_);
  for (bool fused : {true, false}) {
    RolloutEngineOptions o;
    o.num_threads = 2;
    o.max_samples = 64;
    o.fused_input_layer = fused;
    NeuralRolloutEngine engine(bases_, o);
    EXPECT_EQ(engine.num_coefficients(), 3);
    EXPECT_EQ(engine.num_bases(), 3);
    EXPECT_NE(engine.name().find("fe-res"), std::string::npos) << engine.name();
    EXPECT_THROW(engine.SetCoefficients(std::vector<double>{1, 0.6, -0.4, 0.9}), std::invalid_argument);
    engine.SetCoefficients(alpha_);
    std::vector<float> states(expected.size());
    engine.Rollout(x0_, controls_, kSamples, kHorizon, kDt, states);
    EXPECT_LT(MaxError(states, expected), 1e-3) << (fused ? "fused" : "oneDNN");
    // The same α passed with the call, and per sample: the same rollout.
    std::vector<float> with_call(expected.size()), per_sample(expected.size());
    engine.SetCoefficients(std::vector<double>{0.0, 0.0, 0.0});
    engine.Rollout(x0_, controls_, kSamples, kHorizon, kDt, with_call, alpha_);
    EXPECT_EQ(with_call, states);
    std::vector<double> rows;
    for (int k = 0; k < kSamples; ++k) rows.insert(rows.end(), alpha_.begin(), alpha_.end());
    engine.RolloutPerSampleCoefficients(x0_, controls_, kSamples, kHorizon, kDt, per_sample, rows);
    EXPECT_LT(MaxError(per_sample, expected), 1e-3);
    // One step: PredictIncrements is g_res + Σ α G.
    engine.SetCoefficients(alpha_);
    Rng rng(5);
    const models::ModelBatch batch = models::testing::RandomBatch(rng, 10, kDt);
    std::vector<float> s(60), u(20), dx(60);
    for (int i = 0; i < 10; ++i) {
      for (int c = 0; c < 6; ++c) s[i * 6 + c] = static_cast<float>(batch.states(i, c));
      for (int c = 0; c < 2; ++c) u[i * 2 + c] = static_cast<float>(batch.commands(i, c));
    }
    models::ModelBatch same = batch;
    same.dt.setConstant(kDt);
    for (int i = 0; i < 10; ++i) {
      for (int c = 0; c < 6; ++c) same.states(i, c) = s[i * 6 + c];
      for (int c = 0; c < 2; ++c) same.commands(i, c) = u[i * 2 + c];
    }
    engine.PredictIncrements(s, u, 10, kDt, dx);
    const models::StateBatch want = fe_.Predict(same);
    for (int i = 0; i < 10; ++i) {
      for (int c = 0; c < 6; ++c) EXPECT_NEAR(dx[i * 6 + c], want(i, c), 1e-5 * std::max(1.0, std::abs(want(i, c))));
    }
  }
}

// Transitions whose increments are exactly g_res + Σ α G of the model.
std::vector<data::Transition> InSpan(const models::FunctionEncoder& fe, int n, std::uint64_t seed) {
  Rng rng(seed);
  const models::ModelBatch batch = models::testing::RandomBatch(rng, n);
  const models::StateBatch dx = fe.Predict(batch);
  std::vector<data::Transition> out;
  for (int i = 0; i < n; ++i) {
    data::Transition t;
    for (int c = 0; c < 6; ++c) {
      t.state[c] = batch.states(i, c);
      t.delta[c] = dx(i, c);
    }
    t.command = {batch.commands(i, 0), batch.commands(i, 1)};
    t.dt = batch.dt[i];
    out.push_back(t);
  }
  return out;
}

TEST_F(FeResRolloutTest, EstimatorsFitOnTargetsMinusTheResidualAndPredictResidualPlusSpan) {
  const auto transitions = InSpan(fe_, 120, 31);
  const auto bases = std::make_shared<const models::BasisSet>(bases_);
  // The batch fit of the adapters' samples: exact (λ = 0).
  const auto fit = adapt::BatchRidge(adapt::MakeSamples(*bases, transitions), 0.0, Eigen::VectorXd::Zero(3));
  for (int j = 0; j < 3; ++j) EXPECT_NEAR(fit.coefficients[j], alpha_[j], 1e-9);
  // RLS through the estimator interface converges to α (tiny ridge, no forgetting).
  adapt::AdaptationOptions a;
  a.ridge_lambda = 1e-9;
  a.forgetting = 1.0;
  adapt::AdapterEstimator rls("fe-rls", bases, a, Eigen::VectorXd::Zero(3));
  for (const auto& t : transitions) rls.Update(t);
  for (int j = 0; j < 3; ++j) EXPECT_NEAR(rls.coefficients()[j], alpha_[j], 1e-5);
  // Predictions: g_res + G α, the FunctionEncoder's.
  const auto& t = transitions.front();
  const auto p = rls.Predict(t.state, t.command, t.dt);
  for (int c = 0; c < 6; ++c) EXPECT_NEAR(p.mean[c], t.delta[c], 1e-5 * std::max(1.0, std::abs(t.delta[c])));
  // Fixed coefficients of 0: the residual alone.
  adapt::FixedCoefficientsEstimator zero("fe-prior", bases, Eigen::VectorXd::Zero(3));
  models::ModelBatch one;
  one.states.resize(1, 6);
  one.commands.resize(1, 2);
  one.dt = Eigen::VectorXd::Constant(1, t.dt);
  const StateArray s = ModelFrameState(t.state);
  for (int c = 0; c < 6; ++c) one.states(0, c) = s[c];
  one.commands << t.command[0], t.command[1];
  const models::StateBatch r = bases_.ResidualIncrement(one);
  const auto z = zero.Predict(t.state, t.command, t.dt);
  for (int c = 0; c < 6; ++c) EXPECT_EQ(z.mean[c], r(0, c));
}

// A logged chain driven by the FE + Res itself: the rollout fit's cost is zero at the true α
// only when the residual is rolled out too, and Gauss–Newton from elsewhere comes back to it.
TEST_F(FeResRolloutTest, RolloutFitRollsOutTheResidualAndRecoversAlpha) {
  std::vector<data::Transition> chain;
  StateArray x = x0_;
  for (int t = 0; t < 30; ++t) {
    data::Transition tr;
    tr.time = 0.1 * t;
    tr.state = x;
    tr.command = {controls_[static_cast<std::size_t>(t) * 2], controls_[static_cast<std::size_t>(t) * 2 + 1]};
    tr.dt = 0.1;
    models::ModelBatch b;
    b.states.resize(1, 6);
    b.commands.resize(1, 2);
    b.dt = Eigen::VectorXd::Constant(1, 0.1);
    const StateArray s = ModelFrameState(x);
    for (int i = 0; i < 6; ++i) b.states(0, i) = s[i];
    b.commands << tr.command[0], tr.command[1];
    const auto dx = fe_.Predict(b);
    for (int i = 0; i < 6; ++i) tr.delta[i] = dx(0, i);
    x = ApplyBodyFrameDelta(x, tr.delta);
    chain.push_back(tr);
  }
  const Eigen::Vector3d truth(alpha_[0], alpha_[1], alpha_[2]);
  // Rounding level: the order of the sum differs from FunctionEncoder's, and a last-bit change
  // of a state can move its float cast by one ulp (≈ 1e-8 relative) at the next step.
  EXPECT_LT(adapt::RolloutCost(bases_, chain, truth, 10), 1e-12);
  models::ModelConfig plain = FeResConfig();
  plain.residual = false;
  const models::BasisSet without(plain, std::vector<models::MlpWeights>(bases_.bases().begin(), bases_.bases().end()));
  EXPECT_GT(adapt::RolloutCost(without, chain, truth, 10), 1e-4);
  adapt::RolloutFitOptions options;
  options.horizon_steps = 10;
  options.iterations = 8;
  const auto fit = adapt::FitRolloutCoefficients(bases_, chain, truth + Eigen::Vector3d(0.05, -0.04, 0.03), options);
  EXPECT_LT(fit.final_cost, 1e-3 * fit.initial_cost);
  EXPECT_LT((fit.coefficients - truth).norm(), 1e-3) << fit.coefficients.transpose();
}

}  // namespace
}  // namespace terrafe::control
