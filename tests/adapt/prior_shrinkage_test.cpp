// The coefficient fit shrunk toward the training terrains' prior (adapt/prior_shrinkage.h).
#include "terrafe/adapt/prior_shrinkage.h"

#include <cmath>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "../models/test_networks.h"
#include "regression_samples.h"
#include "terrafe/adapt/estimators.h"
#include "terrafe/adapt/least_squares.h"
#include "terrafe/core/rng.h"

namespace terrafe::adapt {
namespace {

constexpr int kK = 4;

Eigen::VectorXd RandomVector(Rng& rng, int k, double sd = 1.0) {
  Eigen::VectorXd a(k);
  for (int j = 0; j < k; ++j) a[j] = rng.Normal(0.0, sd);
  return a;
}

// The paper's normalised system from regression samples: Γ = (1/n) Σ GᵀG, b = (1/n) Σ Gᵀy.
models::CoefficientSystem SystemOf(const std::vector<RegressionSample>& samples) {
  models::CoefficientSystem s;
  const auto k = samples.front().basis.cols();
  s.gram = Eigen::MatrixXd::Zero(k, k);
  s.rhs = Eigen::VectorXd::Zero(k);
  for (const auto& x : samples) {
    s.gram += x.basis.transpose() * x.basis;
    s.rhs += x.basis.transpose() * x.target;
  }
  s.count = static_cast<long>(samples.size());
  s.gram /= static_cast<double>(s.count);
  s.rhs /= static_cast<double>(s.count);
  return s;
}

std::vector<RegressionSample> Samples(Rng& rng, const Eigen::VectorXd& truth, int n, double noise) {
  std::vector<RegressionSample> out;
  for (int i = 0; i < n; ++i) out.push_back(testing::RandomSample(rng, truth, noise));
  return out;
}

BayesPrior RandomPrior(Rng& rng, double noise_variance = -1.0) {
  BayesPrior prior;
  prior.mean = RandomVector(rng, kK, 0.5);
  Eigen::MatrixXd a = Eigen::MatrixXd::Random(kK, kK);
  prior.covariance = a * a.transpose() + 0.5 * Eigen::MatrixXd::Identity(kK, kK);
  if (noise_variance > 0) prior.noise_variance = Vector6d::Constant(noise_variance);
  else prior.noise_variance << 0.01, 0.02, 0.03, 0.04, 0.05, 0.06;
  return prior;
}

TEST(PriorShrinkage, ZeroWeightIsExactlyThePlainRidge) {
  Rng rng(1);
  const auto system = SystemOf(Samples(rng, RandomVector(rng, kK), 30, 0.05));
  const BayesPrior prior = RandomPrior(rng);
  const Eigen::VectorXd ridge = models::SolveRidge(system, 1e-3);
  for (const auto metric : {ShrinkageMetric::kPrecision, ShrinkageMetric::kIdentity}) {
    const Eigen::VectorXd shrunk = SolveTowardPrior(system, 1e-3, MakePriorShrinkage(prior, metric, 0.0));
    for (int j = 0; j < kK; ++j) EXPECT_EQ(shrunk[j], ridge[j]) << ToString(metric) << " coefficient " << j;
  }
}

TEST(PriorShrinkage, InfiniteWeightIsThePriorAndLargeWeightsTendToIt) {
  Rng rng(2);
  const auto system = SystemOf(Samples(rng, RandomVector(rng, kK), 30, 0.05));
  const BayesPrior prior = RandomPrior(rng);
  for (const auto metric : {ShrinkageMetric::kPrecision, ShrinkageMetric::kIdentity}) {
    const auto inf = std::numeric_limits<double>::infinity();
    const Eigen::VectorXd at_inf = SolveTowardPrior(system, 1e-3, MakePriorShrinkage(prior, metric, inf));
    for (int j = 0; j < kK; ++j) EXPECT_EQ(at_inf[j], prior.mean[j]) << ToString(metric);
    // The distance to the prior falls like 1/w.
    std::vector<double> d;
    for (double w : {1.0, 1e2, 1e4, 1e6, 1e8}) {
      d.push_back((SolveTowardPrior(system, 1e-3, MakePriorShrinkage(prior, metric, w)) - prior.mean).norm());
      if (d.size() > 1) {
        EXPECT_LT(d.back(), d[d.size() - 2]) << ToString(metric) << " w " << w;
      }
    }
    EXPECT_NEAR(d[4] / d[3], 1e-2, 1e-4) << ToString(metric);  // ∝ 1/w once the prior dominates
    EXPECT_LT(d[4], 1e-4) << ToString(metric);
  }
}

TEST(PriorShrinkage, RecoversAKnownAlphaFromNoiseFreeDataWhateverThePull) {
  // y = G α* exactly: with λ = 0 and the prior at α* the penalty and the residual vanish together;
  // with the prior elsewhere the normal equations have the closed form (Γ + wM) α = Γα* + wMᾱ.
  Rng rng(3);
  const Eigen::VectorXd truth = RandomVector(rng, kK);
  const auto system = SystemOf(Samples(rng, truth, 20, 0.0));
  BayesPrior prior = RandomPrior(rng);
  for (const auto metric : {ShrinkageMetric::kPrecision, ShrinkageMetric::kIdentity}) {
    prior.mean = truth;
    for (double w : {0.0, 0.3, 5.0, 1e3}) {
      const Eigen::VectorXd alpha = SolveTowardPrior(system, 0.0, MakePriorShrinkage(prior, metric, w));
      EXPECT_LT((alpha - truth).norm(), 1e-10) << ToString(metric) << " w " << w;
    }
    prior.mean = RandomVector(rng, kK);
    const auto s = MakePriorShrinkage(prior, metric, 2.0);
    const Eigen::MatrixXd m = s.per_sample ? Eigen::MatrixXd(s.metric / 20.0) : s.metric;
    const Eigen::VectorXd expected =
        (system.gram + 2.0 * m).ldlt().solve(Eigen::VectorXd(system.gram * truth + 2.0 * m * prior.mean));
    EXPECT_LT((SolveTowardPrior(system, 0.0, s) - expected).norm(), 1e-10) << ToString(metric);
  }
  // The map metric is σ̄² P0⁻¹ (per sample), σ̄² the mean noise variance (0.035 here).
  const auto map = MakePriorShrinkage(prior, ShrinkageMetric::kPrecision, 1.0);
  EXPECT_TRUE(map.per_sample);
  EXPECT_LT((map.metric * prior.covariance - 0.035 * Eigen::MatrixXd::Identity(kK, kK)).norm(), 1e-10);
}

TEST(PriorShrinkage, MapAtWeightOneIsTheGaussianPosteriorOfBayesEstimator) {
  // Isotropic noise σ² and λ = 0: (Γ + (σ²/n) P0⁻¹) α = b + (σ²/n) P0⁻¹ ᾱ is the posterior mean
  // that BayesEstimator (ρ = 1) accumulates sample by sample.
  Rng rng(4);
  models::ModelConfig config;
  config.num_bases = kK;
  config.hidden = {8};
  std::vector<models::MlpWeights> mlps;
  for (int j = 0; j < kK; ++j) mlps.push_back(models::testing::RandomMlp(config, rng, 1.0f));
  const auto bases = std::make_shared<const models::BasisSet>(config, std::move(mlps));
  const BayesPrior prior = RandomPrior(rng, 0.02);
  BayesEstimator bayes("fe-bayes", bases, prior, 1.0);
  const auto samples = Samples(rng, RandomVector(rng, kK), 40, 0.15);
  for (const auto& s : samples) bayes.UpdateSample(s.basis, s.target);
  const Eigen::VectorXd map =
      SolveTowardPrior(SystemOf(samples), 0.0, MakePriorShrinkage(prior, ShrinkageMetric::kPrecision, 1.0));
  EXPECT_LT((map - bayes.coefficients()).norm(), 1e-9 * (1.0 + map.norm()));
}

TEST(PriorShrinkage, PriorRidgeIsTheWindowLeastSquaresTowardThePrior) {
  // SlidingWindowLs(prior ᾱ, λ = w) solves (Γ + wI) α = b + wᾱ: prior-ridge with λ = 0.
  Rng rng(5);
  const auto samples = Samples(rng, RandomVector(rng, kK), 25, 0.1);
  const BayesPrior prior = RandomPrior(rng);
  SlidingWindowLs window(kK, 25, 0.07, prior.mean);
  for (const auto& s : samples) window.Add(s.basis, s.target);
  const Eigen::VectorXd alpha =
      SolveTowardPrior(SystemOf(samples), 0.0, MakePriorShrinkage(prior, ShrinkageMetric::kIdentity, 0.07));
  EXPECT_LT((alpha - window.Solve()).norm(), 1e-10);
}

TEST(PriorShrinkage, RefusesBadWeightsPriorsAndSizesNamingTheField) {
  Rng rng(6);
  const auto system = SystemOf(Samples(rng, RandomVector(rng, kK), 10, 0.1));
  const BayesPrior prior = RandomPrior(rng);
  auto message = [](auto&& f) {
    try {
      f();
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("no exception");
  };
  for (double bad : {-1e-3, std::nan("")}) {
    EXPECT_NE(message([&] { MakePriorShrinkage(prior, ShrinkageMetric::kPrecision, bad); }).find("weight"),
              std::string::npos);
    auto s = MakePriorShrinkage(prior, ShrinkageMetric::kIdentity, 1.0);
    s.weight = bad;
    EXPECT_NE(message([&] { SolveTowardPrior(system, 1e-3, s); }).find("weight"), std::string::npos);
  }
  BayesPrior short_prior = prior;
  short_prior.mean = Eigen::VectorXd::Zero(kK - 1);
  EXPECT_NE(message([&] {
              SolveTowardPrior(system, 1e-3, MakePriorShrinkage(short_prior, ShrinkageMetric::kIdentity, 1.0));
            }).find("mean"),
            std::string::npos);
  BayesPrior bad_covariance = prior;
  bad_covariance.covariance = Eigen::MatrixXd::Identity(kK + 1, kK + 1);
  EXPECT_NE(message([&] { MakePriorShrinkage(bad_covariance, ShrinkageMetric::kPrecision, 1.0); }).find("covariance"),
            std::string::npos);
  bad_covariance.covariance = -Eigen::MatrixXd::Identity(kK, kK);  // not positive definite
  EXPECT_NE(message([&] { MakePriorShrinkage(bad_covariance, ShrinkageMetric::kPrecision, 1.0); }).find("covariance"),
            std::string::npos);
  BayesPrior bad_noise = prior;
  bad_noise.noise_variance[2] = 0.0;
  EXPECT_NE(message([&] { MakePriorShrinkage(bad_noise, ShrinkageMetric::kPrecision, 1.0); }).find("noise"),
            std::string::npos);
  auto s = MakePriorShrinkage(prior, ShrinkageMetric::kIdentity, 1.0);
  s.metric = Eigen::MatrixXd::Identity(kK, kK - 1);
  EXPECT_NE(message([&] { SolveTowardPrior(system, 1e-3, s); }).find("metric"), std::string::npos);
  EXPECT_NE(message([&] {
              SolveTowardPrior(system, -1.0, MakePriorShrinkage(prior, ShrinkageMetric::kIdentity, 1.0));
            }).find("lambda"),
            std::string::npos);
}

}  // namespace
}  // namespace terrafe::adapt
