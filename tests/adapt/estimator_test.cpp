// CoefficientEstimator / OnlineAdapter: excitation safety, tracking, change detection,
// bad input. Synthetic bases (random small MLPs through BasisSet) or synthetic G.
#include <cmath>
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "../models/test_networks.h"
#include "regression_samples.h"
#include "terrafe/adapt/coefficient_estimator.h"
#include "terrafe/core/body_frame.h"
#include "terrafe/core/error.h"
#include "terrafe/core/rng.h"
#include "terrafe/models/function_encoder.h"

namespace terrafe::adapt {
namespace {

constexpr int kK = 8;

Eigen::VectorXd RandomAlpha(Rng& rng, int k = kK) {
  Eigen::VectorXd a(k);
  for (int j = 0; j < k; ++j) a[j] = rng.Normal(0.0, 1.0);
  return a;
}

using testing::RandomSample;

std::shared_ptr<const models::BasisSet> RandomBases(std::uint64_t seed, int k = kK) {
  models::ModelConfig config;
  config.num_bases = k;
  config.hidden = {16, 16};
  Rng rng(seed);
  std::vector<models::MlpWeights> mlps;
  for (int j = 0; j < k; ++j) mlps.push_back(models::testing::RandomMlp(config, rng, 1.0f));
  return std::make_shared<const models::BasisSet>(config, std::move(mlps));
}

// Transitions whose true increment is the FE with coefficients alpha (+ noise).
std::vector<data::Transition> MakeTransitions(const models::BasisSet& bases, const models::ModelBatch& batch,
                                              const Eigen::VectorXd& alpha, double noise, Rng& rng) {
  models::FunctionEncoder fe(bases);
  fe.SetCoefficients(alpha);
  const models::StateBatch dx = fe.Predict(batch);
  std::vector<data::Transition> out(static_cast<std::size_t>(batch.rows()));
  for (Eigen::Index i = 0; i < batch.rows(); ++i) {
    auto& t = out[static_cast<std::size_t>(i)];
    t.time = 0.1 * static_cast<double>(i);
    for (int c = 0; c < kStateDim; ++c) {
      t.state[c] = batch.states(i, c);
      t.delta[c] = dx(i, c) + rng.Normal(0.0, noise);
    }
    t.state[kPx] = rng.Uniform(-50, 50);  // pose must not matter
    t.state[kPsi] = rng.Uniform(-3, 3);
    t.command = {batch.commands(i, kVCmd), batch.commands(i, kWCmd)};
    t.dt = batch.dt[i];
  }
  return out;
}

// Constant-speed straight driving: every transition has the same model input.
models::ModelBatch StraightBatch(int n) {
  models::ModelBatch batch;
  batch.states = models::StateBatch::Zero(n, kStateDim);
  batch.states.col(kVx).setConstant(2.0);
  batch.commands = models::CommandBatch::Zero(n, kCommandDim);
  batch.commands.col(kVCmd).setConstant(2.0);
  batch.dt = models::TimeBatch::Constant(n, 0.1);
  return batch;
}

AdaptationOptions Options(EstimatorMethod method, LowExcitationPolicy policy) {
  AdaptationOptions o;
  o.method = method;
  o.low_excitation = policy;
  o.window_size = 50;
  o.forgetting = 0.95;
  o.ridge_lambda = 1e-6;
  // Excitation threshold for these bases' scale and the 1e-4 noise: a direction excited
  // below 1e-5 would carry a coefficient error ~ sigma / sqrt(n * 1e-5) ~ 0.007.
  o.min_eigenvalue = 1e-5;
  return o;
}

TEST(CoefficientEstimator, ConstantSpeedStraightDrivingIsFlaggedAndStaysFinite) {
  const auto bases = RandomBases(11);
  Rng rng(12);
  const Eigen::VectorXd alpha = RandomAlpha(rng);
  const auto excited = MakeTransitions(*bases, models::testing::RandomBatch(rng, 300), alpha, 1e-4, rng);
  const auto straight = MakeTransitions(*bases, StraightBatch(1000), alpha, 1e-4, rng);
  const auto probe = MakeSamples(*bases, MakeTransitions(*bases, models::testing::RandomBatch(rng, 200), alpha, 0, rng));
  const auto excited_samples = MakeSamples(*bases, excited);
  const auto straight_samples = MakeSamples(*bases, straight);

  for (auto method : {EstimatorMethod::kSlidingWindow, EstimatorMethod::kRecursive}) {
    double plain_error = 0.0;  // policy kNone, which runs first
    for (auto policy : {LowExcitationPolicy::kNone, LowExcitationPolicy::kHoldLastGood,
                        LowExcitationPolicy::kShrinkToPrior, LowExcitationPolicy::kShrinkToLastGood}) {
      SCOPED_TRACE(ToString(method) + " / " + ToString(policy));
      // Straight driving from the start: flagged, finite, never far from the prior.
      CoefficientEstimator cold(kK, Options(method, policy));
      for (const auto& s : straight_samples) {
        const auto& summary = cold.Update(s.basis, s.target);
        ASSERT_TRUE(cold.coefficients().allFinite());
        ASSERT_EQ(summary.status, AdaptStatus::kLowExcitation);
      }
      EXPECT_NE(cold.summary().message.find("eigenvalue"), std::string::npos) << cold.summary().message;
      EXPECT_EQ(cold.summary().diagnostics.min_eigenvalue, 0.0);
      EXPECT_LT(cold.coefficients().norm(), 1e3);
      if (policy == LowExcitationPolicy::kHoldLastGood) {
        EXPECT_EQ(cold.coefficients().norm(), 0.0);
      }

      // Identified while excited, then a long straight stretch that forgets the excitation.
      CoefficientEstimator warm(kK, Options(method, policy));
      for (const auto& s : excited_samples) warm.Update(s.basis, s.target);
      ASSERT_EQ(warm.summary().status, AdaptStatus::kOk) << warm.summary().BriefReport();
      auto probe_error = [&] {
        double err = 0.0, ref = 0.0;
        for (const auto& p : probe) {
          err += (warm.Predict(p.basis) - p.target).squaredNorm();
          ref += p.target.squaredNorm();
        }
        return err / ref;
      };
      const double identified_error = probe_error();
      EXPECT_LT(identified_error, 1e-3);
      for (const auto& s : straight_samples) {
        warm.Update(s.basis, s.target);
        ASSERT_TRUE(warm.coefficients().allFinite());
      }
      EXPECT_EQ(warm.summary().status, AdaptStatus::kLowExcitation);
      std::printf("  %s / %s: probe error identified %.2e, after straight driving %.2e\n", ToString(method).c_str(),
                  ToString(policy).c_str(), identified_error, probe_error());
      // Predictions on the straight line itself stay right under every policy...
      EXPECT_LT((warm.Predict(straight_samples.back().basis) - straight_samples.back().target).norm(),
                0.05 * straight_samples.back().target.norm());
      // ...and the safe policies keep the identified dynamics elsewhere.
      if (policy == LowExcitationPolicy::kHoldLastGood || policy == LowExcitationPolicy::kShrinkToLastGood) {
        // The low-excitation flag trails the window filling with straight driving, so the
        // last good estimate has already absorbed some of it: measured 4e-6 to 7.5e-3 with
        // the portable sampler's data (plain policy: 0.26). Bound: under 1 % relative error.
        EXPECT_LT(probe_error(), 1e-2) << "identified dynamics lost off the straight line";
        EXPECT_LT(probe_error(), 0.1 * plain_error);
      }
      if (policy == LowExcitationPolicy::kNone) plain_error = probe_error();
    }
  }
}

TEST(CoefficientEstimator, StepChangeTrackedWithinTheForgettingHorizon) {
  Rng rng(21);
  const Eigen::VectorXd a1 = RandomAlpha(rng), a2 = RandomAlpha(rng);
  const double rho = 0.9;
  AdaptationOptions o;
  o.method = EstimatorMethod::kRecursive;
  o.forgetting = rho;
  o.ridge_lambda = 1e-6;
  CoefficientEstimator est(kK, o);
  for (int i = 0; i < 300; ++i) {
    const auto s = RandomSample(rng, a1, 0.01);
    est.Update(s.basis, s.target);
  }
  EXPECT_LT((est.coefficients() - a1).norm(), 0.02 * a1.norm());
  // Old data keeps weight rho^m after m new samples: 5 % at m95 = ln 0.05 / ln rho.
  const int m95 = static_cast<int>(std::ceil(std::log(0.05) / std::log(rho)));  // 29
  const double jump = (a1 - a2).norm();
  for (int m = 1; m <= m95; ++m) {
    const auto s = RandomSample(rng, a2, 0.01);
    est.Update(s.basis, s.target);
    const double err = (est.coefficients() - a2).norm();
    if (m == m95 / 4) {
      EXPECT_GT(err, 0.25 * jump) << "tracked too early: forgetting not in effect?";
    }
  }
  EXPECT_LT((est.coefficients() - a2).norm(), 0.1 * jump) << "not tracked within " << m95 << " samples";
  EXPECT_EQ(est.summary().status, AdaptStatus::kOk);
}

TEST(CoefficientEstimator, ChangeDetectionShortensRecovery) {
  for (auto method : {EstimatorMethod::kRecursive, EstimatorMethod::kSlidingWindow}) {
    SCOPED_TRACE(ToString(method));
    double err_plain = 0.0, err_detect = 0.0;
    for (bool detect : {false, true}) {
      Rng rng(31);
      const Eigen::VectorXd a1 = RandomAlpha(rng), a2 = RandomAlpha(rng);
      AdaptationOptions o;
      o.method = method;
      o.forgetting = 0.99;  // memory 100 samples
      o.window_size = 100;
      o.ridge_lambda = 1e-6;
      o.change_detection.enabled = detect;
      CoefficientEstimator est(kK, o);
      for (int i = 0; i < 400; ++i) {
        const auto s = RandomSample(rng, a1, 0.01);
        est.Update(s.basis, s.target);
      }
      EXPECT_EQ(est.summary().changes_detected, 0) << "false alarm on stationary data";
      for (int m = 0; m < 15; ++m) {
        const auto s = RandomSample(rng, a2, 0.01);
        est.Update(s.basis, s.target);
      }
      (detect ? err_detect : err_plain) = (est.coefficients() - a2).norm() / (a1 - a2).norm();
      if (detect) {
        EXPECT_GE(est.summary().changes_detected, 1);
      }
    }
    EXPECT_GT(err_plain, 0.5);   // ~0.99^15 of the old terrain remains
    EXPECT_LT(err_detect, 0.1);
  }
}

TEST(ChangeDetector, QuietOnStationaryNoiseAndFastOnAJump) {
  ChangeDetectorOptions o;
  o.enabled = true;
  ChangeDetector detector(o);
  Rng rng(41);
  const Vector6d sigma = (Vector6d() << 0.3, 0.05, 0.02, 0.1, 0.01, 0.004).finished();
  for (int i = 0; i < 5000; ++i) {
    Vector6d e;
    for (int c = 0; c < kStateDim; ++c) e[c] = rng.Normal(0.0, sigma[c]);
    EXPECT_FALSE(detector.Update(e)) << "false alarm at sample " << i;
  }
  int delay = 0;
  for (; delay < 10; ++delay) {
    Vector6d e;
    for (int c = 0; c < kStateDim; ++c) e[c] = rng.Normal(0.0, sigma[c]) + 5 * sigma[c];
    if (detector.Update(e)) break;
  }
  EXPECT_LE(delay + 1, 3) << "samples to detect a 5-sigma shift";
  Vector6d nan = Vector6d::Constant(std::nan(""));
  EXPECT_FALSE(detector.Update(nan));
}

TEST(CoefficientEstimator, BadInputIsRejectedWithClearMessages) {
  AdaptationOptions bad;
  bad.forgetting = 1.5;
  bad.window_size = 0;
  std::string error;
  EXPECT_FALSE(bad.IsValid(&error));
  EXPECT_NE(error.find("AdaptationOptions.forgetting = 1.5"), std::string::npos) << error;
  EXPECT_NE(error.find("AdaptationOptions.window_size = 0"), std::string::npos) << error;
  EXPECT_THROW(CoefficientEstimator(kK, bad), OptionsError);
  AdaptationOptions bad_detector;
  bad_detector.change_detection.variance_forgetting = 1.0;
  EXPECT_FALSE(bad_detector.IsValid(&error));
  EXPECT_NE(error.find("ChangeDetectorOptions.variance_forgetting = 1"), std::string::npos) << error;

  try {
    CoefficientEstimator(kK, AdaptationOptions{}, Eigen::VectorXd::Zero(3));
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("prior has 3 coefficients, expected k = 8"), std::string::npos) << e.what();
  }

  Rng rng(51);
  CoefficientEstimator est(kK, AdaptationOptions{});
  const auto narrow = RandomSample(rng, RandomAlpha(rng, 4), 0.0);
  try {
    est.Update(narrow.basis, narrow.target);
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("4 columns, expected k = 8"), std::string::npos) << e.what();
  }

  const Eigen::VectorXd alpha = RandomAlpha(rng);
  for (int i = 0; i < 50; ++i) {
    const auto s = RandomSample(rng, alpha, 0.01);
    est.Update(s.basis, s.target);
  }
  const Eigen::VectorXd before = est.coefficients();
  auto s = RandomSample(rng, alpha, 0.01);
  s.target[2] = std::nan("");
  EXPECT_EQ(est.Update(s.basis, s.target).status, AdaptStatus::kBadSample);
  EXPECT_EQ(est.coefficients(), before);
  EXPECT_EQ(est.summary().bad_samples, 1);

  // A wild target pushes the fit beyond the guard: rejected, last good kept.
  AdaptationOptions guarded;
  guarded.forgetting = 0.8;
  guarded.max_coefficient_deviation = 100.0;
  CoefficientEstimator g(kK, guarded);
  for (int i = 0; i < 20; ++i) {
    const auto t = RandomSample(rng, alpha, 0.01);
    g.Update(t.basis, t.target);
  }
  const Eigen::VectorXd good = g.coefficients();
  auto wild = RandomSample(rng, alpha, 0.0);
  wild.target *= 1e9;
  EXPECT_EQ(g.Update(wild.basis, wild.target).status, AdaptStatus::kRejected);
  EXPECT_EQ(g.coefficients(), good);
}

TEST(OnlineAdapter, IdentifiesCoefficientsFromTransitions) {
  const auto bases = RandomBases(61);
  Rng rng(62);
  const Eigen::VectorXd alpha = RandomAlpha(rng);
  const auto transitions = MakeTransitions(*bases, models::testing::RandomBatch(rng, 200), alpha, 0.0, rng);
  AdaptationOptions o;
  o.forgetting = 1.0;
  o.ridge_lambda = 1e-9;
  o.min_eigenvalue = 0.0;
  OnlineAdapter adapter(bases, o);
  for (const auto& t : transitions) adapter.Update(t);
  EXPECT_EQ(adapter.summary().status, AdaptStatus::kOk) << adapter.summary().BriefReport();
  EXPECT_LT((adapter.coefficients() - alpha).norm() / alpha.norm(), 1e-3);

  // The raw-odometry overload is the same update.
  OnlineAdapter raw(bases, o);
  for (const auto& t : transitions) raw.Update(t.state, t.command, t.dt, ApplyBodyFrameDelta(t.state, t.delta));
  EXPECT_LT((raw.coefficients() - adapter.coefficients()).norm() / alpha.norm(), 1e-6);
  EXPECT_THROW(raw.Update(transitions[0].state, transitions[0].command, 0.0, transitions[0].state), std::invalid_argument);

  // The mean of two terrains' fits is the mean of their coefficients.
  const Eigen::VectorXd beta = RandomAlpha(rng);
  data::TransitionSet s1, s2;
  s1.transitions = transitions;
  s2.transitions = MakeTransitions(*bases, models::testing::RandomBatch(rng, 200), beta, 0.0, rng);
  const Eigen::VectorXd mean = MeanTerrainCoefficients(*bases, {s1, s2}, 1e-9);
  EXPECT_LT((mean - 0.5 * (alpha + beta)).norm() / alpha.norm(), 1e-3);

  models::ModelConfig node = models::ModelConfig::PaperNeuralOde();
  node.hidden = {4};
  Rng r2(63);
  auto node_bases = std::make_shared<const models::BasisSet>(
      node, std::vector<models::MlpWeights>{models::testing::RandomMlp(node, r2)});
  EXPECT_THROW(OnlineAdapter(node_bases, o), std::invalid_argument);
}

// A window of 2e9 transitions used to pass validation and end in std::bad_alloc.
TEST(CoefficientEstimator, WindowSizeIsBounded) {
  AdaptationOptions o;
  o.window_size = 2'000'000'000;
  std::string error;
  EXPECT_FALSE(o.IsValid(&error));
  EXPECT_NE(error.find("AdaptationOptions.window_size = 2000000000: must be in [1, 100000]"), std::string::npos)
      << error;
  o.window_size = AdaptationOptions::kMaxWindowSize;
  EXPECT_TRUE(o.IsValid(&error)) << error;
}

}  // namespace
}  // namespace terrafe::adapt
