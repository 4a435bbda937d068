// The OnlineEstimator methods (issue 14) on synthetic regressions with known answers.
#include <cmath>
#include <memory>
#include <vector>

#include <Eigen/LU>
#include <gtest/gtest.h>

#include "../models/test_networks.h"
#include "regression_samples.h"
#include "terrafe/adapt/calibration.h"
#include "terrafe/adapt/estimators.h"
#include "terrafe/core/body_frame.h"
#include "terrafe/core/error.h"
#include "terrafe/core/rng.h"

namespace terrafe::adapt {
namespace {

constexpr int kK = 4;

std::shared_ptr<const models::BasisSet> RandomBases(std::uint64_t seed, int k = kK) {
  models::ModelConfig config;
  config.num_bases = k;
  config.hidden = {16};
  Rng rng(seed);
  std::vector<models::MlpWeights> mlps;
  for (int j = 0; j < k; ++j) mlps.push_back(models::testing::RandomMlp(config, rng, 1.0f));
  return std::make_shared<const models::BasisSet>(config, std::move(mlps));
}

Eigen::VectorXd RandomVector(Rng& rng, int k, double sd = 1.0) {
  Eigen::VectorXd a(k);
  for (int j = 0; j < k; ++j) a[j] = rng.Normal(0.0, sd);
  return a;
}

data::Transition RandomTransition(Rng& rng) {
  data::Transition t;
  t.state = {rng.Uniform(-10, 10), rng.Uniform(-10, 10), rng.Uniform(-3, 3),
             rng.Uniform(0, 3),    rng.Uniform(-0.5, 0.5), rng.Uniform(-1, 1)};
  t.command = {rng.Uniform(0, 3), rng.Uniform(-1, 1)};
  t.dt = 0.1;
  return t;
}

TEST(KalmanEstimator, ForgettingFormWithRenewedRegulariserIsExactlyRecursiveLs) {
  Rng rng(11);
  const auto bases = RandomBases(1);
  const Eigen::VectorXd prior = RandomVector(rng, kK, 0.3);
  const Eigen::VectorXd truth = RandomVector(rng, kK);
  const double rho = 0.9, lambda = 0.05;
  RecursiveLs rls(kK, rho, lambda, prior);
  KalmanOptions o;
  o.forgetting = rho;
  o.renew_lambda = lambda;
  KalmanEstimator kalman("kalman", bases, o, prior, Eigen::MatrixXd::Identity(kK, kK) / lambda, Vector6d::Ones());
  for (int i = 0; i < 60; ++i) {
    const auto s = testing::RandomSample(rng, truth, 0.05);
    rls.Add(s.basis, s.target);
    kalman.UpdateSample(s.basis, s.target);
    const Eigen::VectorXd a = rls.Solve();
    EXPECT_LT((kalman.coefficients() - a).norm(), 1e-9 * (1.0 + a.norm())) << "step " << i;
    // And the covariances: P = Λ⁻¹.
    EXPECT_LT((kalman.covariance() - rls.Covariance()).norm(), 1e-8 * (1.0 + rls.Covariance().norm())) << i;
  }
}

TEST(KalmanEstimator, NoProcessNoiseUnitNoiseIsTheBatchRidge) {
  Rng rng(12);
  const auto bases = RandomBases(2);
  const Eigen::VectorXd prior = RandomVector(rng, kK, 0.3);
  const Eigen::VectorXd truth = RandomVector(rng, kK);
  const double lambda = 0.2;
  KalmanOptions o;
  o.process_noise = 0.0;
  KalmanEstimator kalman("kalman", bases, o, prior, Eigen::MatrixXd::Identity(kK, kK) / lambda, Vector6d::Ones());
  std::vector<RegressionSample> samples;
  for (int i = 0; i < 40; ++i) {
    samples.push_back(testing::RandomSample(rng, truth, 0.1));
    kalman.UpdateSample(samples.back().basis, samples.back().target);
  }
  // BatchRidge's λ multiplies the normalised Gram (1/n)ΣGᵀG: λ_batch = λ / n.
  const Eigen::VectorXd ridge = BatchRidge(samples, lambda / 40.0, prior).coefficients;
  EXPECT_LT((kalman.coefficients() - ridge).norm(), 1e-10 * (1.0 + ridge.norm()));
}

TEST(KalmanEstimator, ConstantProcessNoiseInflatesThePredictiveCovariance) {
  const auto bases = RandomBases(3);
  KalmanOptions o;
  o.process_noise = 0.5;
  KalmanEstimator kalman("kalman", bases, o, Eigen::VectorXd::Zero(kK), Eigen::MatrixXd::Identity(kK, kK),
                         Vector6d::Constant(0.01));
  Rng rng(3);
  const auto t = RandomTransition(rng);
  const auto before = kalman.PredictedCovariance();
  EXPECT_DOUBLE_EQ((before - Eigen::MatrixXd::Identity(kK, kK)).norm(), 0.0);  // first prediction: P0 itself
  data::Transition u = t;
  u.delta = {0.1, 0, 0, 0, 0, 0};
  kalman.Update(u);
  const Eigen::MatrixXd p = kalman.covariance();
  EXPECT_LT((kalman.PredictedCovariance() - (p + 0.5 * Eigen::MatrixXd::Identity(kK, kK))).norm(), 1e-14);
}

TEST(NlmsEstimator, ConvergesOnANoiselessProblem) {
  Rng rng(13);
  const auto bases = RandomBases(4);
  const Eigen::VectorXd truth = RandomVector(rng, kK);
  NlmsEstimator nlms("nlms", bases, {0.8, 1e-9}, Eigen::VectorXd::Zero(kK));
  for (int i = 0; i < 3000; ++i) {
    const auto s = testing::RandomSample(rng, truth, 0.0);
    nlms.UpdateSample(s.basis, s.target);
  }
  EXPECT_LT((nlms.coefficients() - truth).norm(), 1e-6);
}

TEST(BayesEstimator, PosteriorIsTheClosedForm) {
  Rng rng(14);
  const auto bases = RandomBases(5);
  BayesPrior prior;
  prior.mean = RandomVector(rng, kK, 0.5);
  Eigen::MatrixXd a = Eigen::MatrixXd::Random(kK, kK);
  prior.covariance = a * a.transpose() + 0.5 * Eigen::MatrixXd::Identity(kK, kK);
  prior.noise_variance << 0.01, 0.02, 0.03, 0.04, 0.05, 0.06;
  BayesEstimator bayes("fe-bayes", bases, prior, 1.0);
  const Eigen::VectorXd truth = RandomVector(rng, kK);
  const Eigen::MatrixXd lambda0 = prior.covariance.inverse();
  Eigen::MatrixXd lambda = lambda0;
  Eigen::VectorXd eta = lambda0 * prior.mean;
  const Matrix6d inv_noise = prior.noise_variance.cwiseInverse().asDiagonal();
  for (int i = 0; i < 25; ++i) {
    const auto s = testing::RandomSample(rng, truth, 0.1);
    bayes.UpdateSample(s.basis, s.target);
    lambda += s.basis.transpose() * inv_noise * s.basis;
    eta += s.basis.transpose() * inv_noise * s.target;
  }
  const Eigen::VectorXd mean = lambda.ldlt().solve(eta);
  EXPECT_LT((bayes.coefficients() - mean).norm(), 1e-10 * (1.0 + mean.norm()));
  EXPECT_LT((bayes.information() - lambda).norm(), 1e-9 * lambda.norm());
  const auto s = testing::RandomSample(rng, truth, 0.1);
  const auto p = bayes.PredictSample(s.basis);
  const Matrix6d expected = s.basis * lambda.inverse() * s.basis.transpose() + Matrix6d(prior.noise_variance.asDiagonal());
  EXPECT_LT((p.covariance - expected).norm(), 1e-10 * expected.norm());
  EXPECT_LT((p.mean - s.basis * mean).norm(), 1e-10);
}

TEST(FitBayesPrior, RecoversTheTerrainSpreadAndTheNoiseOfEachComponent) {
  // Three terrains of a known FE, each with its own α, Gaussian noise σ_c per component.
  Rng rng(20);
  const auto bases = RandomBases(10);
  const Vector6d sigma = (Vector6d() << 0.01, 0.02, 0.005, 0.03, 0.01, 0.02).finished();
  std::vector<data::TransitionSet> sets;
  std::vector<Eigen::VectorXd> alphas;
  for (int s = 0; s < 3; ++s) {
    alphas.push_back(RandomVector(rng, kK));
    FixedCoefficientsEstimator truth("t", bases, alphas.back());
    data::TransitionSet set;
    for (int i = 0; i < 1500; ++i) {
      auto t = RandomTransition(rng);
      const auto p = truth.Predict(t.state, t.command, t.dt);
      for (int c = 0; c < kStateDim; ++c) t.delta[c] = p.mean[c] + rng.Normal(0.0, sigma[c]);
      set.transitions.push_back(t);
    }
    sets.push_back(set);
  }
  const BayesPrior prior = FitBayesPrior(*bases, sets, 1e-9, 0.1);
  EXPECT_EQ(prior.sets, 3);
  EXPECT_EQ(prior.transitions, 4500);
  const Eigen::VectorXd mean = (alphas[0] + alphas[1] + alphas[2]) / 3.0;
  EXPECT_LT((prior.mean - mean).norm(), 0.05 * (1.0 + mean.norm()));
  // Out-of-sample residuals of iid noise: σ² (1 + k/(6 n/2)) ≈ σ² for n = 1500.
  for (int c = 0; c < kStateDim; ++c) EXPECT_NEAR(prior.noise_variance[c] / (sigma[c] * sigma[c]), 1.0, 0.1) << c;
  // P0 = sample covariance of the three fits + 0.1 · (its trace / k) · I.
  Eigen::MatrixXd scatter = Eigen::MatrixXd::Zero(kK, kK);
  for (const auto& a : alphas) scatter += (a - mean) * (a - mean).transpose() / 2.0;
  const Eigen::MatrixXd expected = scatter + 0.1 * scatter.trace() / kK * Eigen::MatrixXd::Identity(kK, kK);
  EXPECT_LT((prior.covariance - expected).norm(), 0.1 * expected.norm());
  // The recorded variances are P0's diagonal, not its first column (P0 is not diagonal here).
  ASSERT_GT(std::abs(prior.covariance(1, 0)), 1e-6);
  const std::vector<double> variances = prior.variances();
  ASSERT_EQ(variances.size(), static_cast<std::size_t>(kK));
  for (int j = 0; j < kK; ++j) EXPECT_EQ(variances[static_cast<std::size_t>(j)], prior.covariance(j, j)) << j;
  EXPECT_THROW(FitBayesPrior(*bases, {}, 1e-3), std::invalid_argument);

  // α drifting within a set is noise for a model with one α per terrain: the cross-fitted
  // residuals see it (an in-sample fit would hide half of it).
  data::TransitionSet drifting;
  FixedCoefficientsEstimator a("a", bases, alphas[0]), b("b", bases, alphas[1]);
  for (int i = 0; i < 1000; ++i) {
    auto t = RandomTransition(rng);
    const auto p = (i < 500 ? a : b).Predict(t.state, t.command, t.dt);
    for (int c = 0; c < kStateDim; ++c) t.delta[c] = p.mean[c] + rng.Normal(0.0, sigma[c]);
    drifting.transitions.push_back(t);
  }
  const BayesPrior drift = FitBayesPrior(*bases, {drifting}, 1e-9, 0.1);
  Vector6d expected_var = sigma.cwiseAbs2();
  FixedCoefficientsEstimator diff("d", bases, alphas[1] - alphas[0]);
  Vector6d mismatch = Vector6d::Zero();
  for (const auto& t : drifting.transitions) mismatch += diff.Predict(t.state, t.command, t.dt).mean.cwiseAbs2();
  expected_var += mismatch / 1000.0;
  for (int c = 0; c < kStateDim; ++c) EXPECT_NEAR(drift.noise_variance[c] / expected_var[c], 1.0, 0.15) << c;
}

TEST(BayesEstimator, ForgettingKeepsThePriorWeightAndFollowsAChange) {
  Rng rng(15);
  const auto bases = RandomBases(6);
  BayesPrior prior;
  prior.mean = Eigen::VectorXd::Zero(kK);
  prior.covariance = Eigen::MatrixXd::Identity(kK, kK);
  prior.noise_variance = Vector6d::Constant(1e-4);
  BayesEstimator forgetting("f", bases, prior, 0.9);
  BayesEstimator exact("e", bases, prior, 1.0);
  const Eigen::VectorXd first = RandomVector(rng, kK), second = RandomVector(rng, kK);
  for (int i = 0; i < 200; ++i) {
    const auto s = testing::RandomSample(rng, i < 100 ? first : second, 0.01);
    forgetting.UpdateSample(s.basis, s.target);
    exact.UpdateSample(s.basis, s.target);
  }
  // The forgetting posterior has forgotten the first terrain; the exact one averages both.
  EXPECT_LT((forgetting.coefficients() - second).norm(), 0.01);
  EXPECT_GT((exact.coefficients() - second).norm(), 0.1);
}

TEST(Calibration, CorrectlySpecifiedGaussianModelCoversAtTheNominalRates) {
  // α ~ N(α0, P0), y = Gα + N(0, Σ): the sequential Bayes predictive distributions are exact,
  // so each transition's joint check is an independent Bernoulli(p) trial.
  Rng rng(16);
  const auto bases = RandomBases(7);
  BayesPrior prior;
  prior.mean = RandomVector(rng, kK, 0.5);
  prior.covariance = 0.3 * Eigen::MatrixXd::Identity(kK, kK);
  prior.noise_variance << 0.01, 0.02, 0.005, 0.04, 0.01, 0.03;
  CalibrationCounter counter;
  const Eigen::LLT<Eigen::MatrixXd> p0(prior.covariance);
  for (int stream = 0; stream < 40; ++stream) {
    BayesEstimator bayes("fe-bayes", bases, prior, 1.0);
    const Eigen::VectorXd alpha = prior.mean + Eigen::MatrixXd(p0.matrixL()) * RandomVector(rng, kK);
    for (int i = 0; i < 50; ++i) {
      RegressionSample s = testing::RandomSample(rng, alpha, 0.0);
      for (int c = 0; c < kStateDim; ++c) s.target[c] += rng.Normal(0.0, std::sqrt(prior.noise_variance[c]));
      counter.Add(bayes.PredictSample(s.basis), s.target);
      bayes.UpdateSample(s.basis, s.target);
    }
  }
  ASSERT_EQ(counter.count(), 2000);
  EXPECT_EQ(counter.skipped(), 0);
  // 4 binomial standard deviations (n = 2000).
  const double n = 2000.0;
  EXPECT_NEAR(counter.joint50(), 0.5, 4.0 * std::sqrt(0.25 / n));
  EXPECT_NEAR(counter.joint90(), 0.9, 4.0 * std::sqrt(0.09 / n));
  // The marginal checks are nominal in expectation too (correlated within a transition: a looser bound).
  EXPECT_NEAR(counter.marginal50(), 0.5, 0.05);
  EXPECT_NEAR(counter.marginal90(), 0.9, 0.03);
  EXPECT_TRUE(std::isfinite(counter.nll()));
}

TEST(Calibration, OverconfidentModelUndercoversAndHasAHigherNll) {
  Rng rng(17);
  CalibrationCounter right, over;
  for (int i = 0; i < 1000; ++i) {
    Vector6d y;
    for (int c = 0; c < kStateDim; ++c) y[c] = rng.Normal(0.0, 1.0);
    IncrementPrediction p;
    p.has_covariance = true;
    p.covariance = Matrix6d::Identity();
    right.Add(p, y);
    p.covariance = 0.1 * Matrix6d::Identity();
    over.Add(p, y);
  }
  EXPECT_LT(over.joint90(), 0.5);
  EXPECT_GT(over.nll(), right.nll());
  // N(0, I) in 6-D: E[NLL] = 3 (1 + log 2π) = 8.5136.
  EXPECT_NEAR(right.nll(), 3.0 * (1.0 + std::log(2.0 * M_PI)), 0.15);
  IncrementPrediction none;
  EXPECT_THROW(right.Add(none, Vector6d::Zero()), std::invalid_argument);
}

TEST(ZeroChangeEstimator, HoldsTheBodyVelocitiesAndAdvancesThePose) {
  const StateArray x = {1.0, 2.0, 0.3, 1.5, -0.2, 0.4};
  const auto p = ZeroChangeEstimator().Predict(x, {0.0, 0.0}, 0.1);
  const StateArray next = ApplyBodyFrameDelta(x, {p.mean[0], p.mean[1], p.mean[2], p.mean[3], p.mean[4], p.mean[5]});
  EXPECT_NEAR(next[kVx], 1.5, 1e-12);
  EXPECT_NEAR(next[kVy], -0.2, 1e-12);
  EXPECT_NEAR(next[kWz], 0.4, 1e-12);
  EXPECT_NEAR(next[kPsi], 0.3 + 0.04, 1e-12);
  EXPECT_NEAR(p.mean[0], 0.15, 1e-12);
  EXPECT_NEAR(p.mean[1], -0.02, 1e-12);
  EXPECT_FALSE(p.has_covariance);
}

TEST(LinearFeatureRls, IdentifiesAnIncrementLinearInItsFeatures) {
  Rng rng(18);
  Eigen::VectorXd theta = LinearFeatureRls::ZeroChangeTheta();
  for (int i = 0; i < theta.size(); ++i) theta[i] += rng.Normal(0.0, 0.3);
  LinearFeatureRls rls("linear-rls", 1.0, 1e-8);
  for (int i = 0; i < 200; ++i) {
    auto t = RandomTransition(rng);
    const auto phi = HandFeatures(t.state, t.command, t.dt);
    for (int c = 0; c < kStateDim; ++c) t.delta[c] = theta.segment(c * kHandFeatures, kHandFeatures).dot(phi);
    rls.Update(t);
  }
  EXPECT_LT((rls.coefficients() - theta).norm(), 1e-4);
  rls.Reset();
  EXPECT_EQ(rls.coefficients(), LinearFeatureRls::ZeroChangeTheta());
}

TEST(AdapterEstimator, IsTheOnlineAdapterUnchanged) {
  Rng rng(19);
  const auto bases = RandomBases(8);
  const Eigen::VectorXd prior = RandomVector(rng, kK, 0.2), truth = RandomVector(rng, kK);
  AdaptationOptions o;
  o.forgetting = 0.95;
  OnlineAdapter adapter(bases, o, prior);
  AdapterEstimator estimator("fe-rls", bases, o, prior);
  FixedCoefficientsEstimator fe("fe", bases, truth);
  for (int i = 0; i < 30; ++i) {
    auto t = RandomTransition(rng);
    const auto p = fe.Predict(t.state, t.command, t.dt);
    for (int c = 0; c < kStateDim; ++c) t.delta[c] = p.mean[c];
    const auto before = estimator.Predict(t.state, t.command, t.dt);
    EXPECT_EQ(before.mean, adapter.estimator().Predict(EvaluateBases(*bases, t.state, t.command, t.dt)));
    adapter.Update(t);
    estimator.Update(t);
    EXPECT_EQ(estimator.coefficients(), adapter.coefficients());
  }
  EXPECT_LT((estimator.coefficients() - truth).norm(), 0.5 * (prior - truth).norm());
  estimator.Reset();
  EXPECT_EQ(estimator.coefficients(), prior);
}

TEST(OnlineEstimators, BadInputsAreClearErrors) {
  const auto bases = RandomBases(9);
  FixedCoefficientsEstimator fe("fe", bases, Eigen::VectorXd::Zero(kK));
  EXPECT_THROW(fe.Predict({0, 0, 0, 1, 0, 0}, {1, 0}, 0.0), std::invalid_argument);
  EXPECT_THROW(fe.Predict({0, 0, 0, NAN, 0, 0}, {1, 0}, 0.1), std::invalid_argument);
  EXPECT_THROW(FixedCoefficientsEstimator("fe", bases, Eigen::VectorXd::Zero(kK + 1)), std::invalid_argument);
  EXPECT_THROW(FixedCoefficientsEstimator("fe", nullptr, Eigen::VectorXd::Zero(kK)), std::invalid_argument);
  KalmanOptions bad;
  bad.forgetting = 1.5;
  EXPECT_THROW(KalmanEstimator("k", bases, bad, Eigen::VectorXd::Zero(kK), Eigen::MatrixXd::Identity(kK, kK),
                               Vector6d::Ones()),
               OptionsError);
  EXPECT_THROW(KalmanEstimator("k", bases, {}, Eigen::VectorXd::Zero(kK), -Eigen::MatrixXd::Identity(kK, kK),
                               Vector6d::Ones()),
               std::invalid_argument);
  EXPECT_THROW(NlmsEstimator("n", bases, {2.5, 1e-6}, Eigen::VectorXd::Zero(kK)), OptionsError);
  BayesPrior prior;
  prior.mean = Eigen::VectorXd::Zero(kK);
  prior.covariance = Eigen::MatrixXd::Identity(kK, kK);
  EXPECT_THROW(BayesEstimator("b", bases, prior, 0.0), std::invalid_argument);
  prior.noise_variance[2] = 0.0;
  EXPECT_THROW(BayesEstimator("b", bases, prior, 1.0), std::invalid_argument);
  // A wrong-size regression matrix names the method.
  BayesPrior ok;
  ok.mean = Eigen::VectorXd::Zero(kK);
  ok.covariance = Eigen::MatrixXd::Identity(kK, kK);
  BayesEstimator bayes("b", bases, ok, 1.0);
  EXPECT_THROW(bayes.UpdateSample(BasisMatrix::Zero(kStateDim, kK + 1), Vector6d::Zero()), std::invalid_argument);
  // A non-finite transition is ignored.
  data::Transition t;
  t.dt = 0.1;
  t.delta[0] = NAN;
  bayes.Update(t);
  EXPECT_EQ(bayes.coefficients(), ok.mean);
}

}  // namespace
}  // namespace terrafe::adapt
