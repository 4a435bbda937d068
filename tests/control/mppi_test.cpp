#include "terrafe/control/mppi.h"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <stdexcept>
#include <vector>

#include <gtest/gtest.h>

#include "rollout_engine_test_util.h"
#include "terrafe/control/rollout_models.h"
#include "terrafe/core/error.h"
#include "terrafe/core/memory.h"
#include "terrafe/core/rng.h"

namespace terrafe::control {
namespace {

CriticSet GoalOnly(double weight = 5.0) {
  return CriticSet::FromJson(nlohmann::json{{"critics", {{{"name", "goal"}, {"weight", weight}},
                                                         {{"name", "waypoint_progress"}, {"weight", weight}}}}});
}

MppiOptions SmallOptions() {
  MppiOptions o;
  o.num_samples = 200;
  o.horizon = 30;
  o.seed = 3;
  return o;
}

// Applies one control period with the unicycle itself (the "plant" equals the model).
StateArray Advance(UnicycleRollout& model, const StateArray& x, const CommandArray& u, double dt) {
  std::vector<float> controls = {static_cast<float>(u[0]), static_cast<float>(u[1])};
  std::vector<float> states(12);
  model.Rollout(x, controls, 1, 1, static_cast<float>(dt), states);
  StateArray next;
  for (int i = 0; i < 6; ++i) next[i] = states[6 + i];
  return next;
}

TEST(Mppi, ConvergesToTheGoalOnTheUnicycle) {
  UnicycleRollout model;
  Mppi mppi(SmallOptions(), &model, GoalOnly());
  PlanningScene scene;
  scene.waypoints = {{6.0, 4.0, 0.5}};
  mppi.SetScene(scene);
  StateArray x{0, 0, 0, 0, 0, 0};
  double best = 1e9;
  for (int step = 0; step < 120; ++step) {
    const MppiStepInfo info = mppi.Step(x);
    ASSERT_EQ(info.status, MppiStatus::kOk) << info.reason;
    x = Advance(model, x, info.command, 0.1);
    if (std::getenv("TERRAFE_DEBUG")) std::printf("%d %.2f %.2f %.2f u %.2f %.2f %s\n", step, x[0], x[1], x[2], info.command[0], info.command[1], info.BriefReport(200).c_str());
    best = std::min(best, std::hypot(x[kPx] - 6.0, x[kPy] - 4.0));
    if (best < 0.5) break;
  }
  EXPECT_LT(best, 0.5);
}

// The caller's α (Step's coefficients) reaches every rollout of the step exactly as if it
// had been set on the model, and the model's own α is left untouched.
TEST(Mppi, CoefficientsPassedWithTheStepActLikeCoefficientsSetOnTheModel) {
  models::ModelConfig config = models::ModelConfig::PaperFunctionEncoder();
  config.hidden = {16};
  const models::BasisSet bases = test::RandomBasisSet(config, 11);
  const std::vector<double> alpha = test::RandomCoefficients(config.num_bases, 12);
  MppiOptions o = SmallOptions();
  o.num_samples = 32;
  o.horizon = 8;
  PlanningScene scene;
  scene.waypoints = {{4.0, 1.0, 0.5}};
  const StateArray x{0, 0, 0, 0.5, 0, 0};

  ReferenceNeuralRollout set_model(bases);
  set_model.SetCoefficients(alpha);
  Mppi with_set(o, &set_model, GoalOnly());
  with_set.SetScene(scene);
  ReferenceNeuralRollout passed_model(bases);
  const std::vector<double> own(passed_model.coefficients().begin(), passed_model.coefficients().end());
  Mppi with_passed(o, &passed_model, GoalOnly());
  with_passed.SetScene(scene);
  for (int step = 0; step < 3; ++step) {
    const MppiStepInfo a = with_set.Step(x);
    const MppiStepInfo b = with_passed.Step(x, alpha);
    ASSERT_EQ(a.status, MppiStatus::kOk) << a.reason;
    EXPECT_EQ(a.command, b.command) << "step " << step;
  }
  const std::vector<float> sa(with_set.sampled_states().begin(), with_set.sampled_states().end());
  const std::vector<float> sb(with_passed.sampled_states().begin(), with_passed.sampled_states().end());
  EXPECT_EQ(sa, sb);
  EXPECT_EQ(std::vector<double>(passed_model.coefficients().begin(), passed_model.coefficients().end()), own);
  // A wrong count is the model's error, carried into the step's reason.
  const MppiStepInfo bad = with_passed.Step(x, std::vector<double>{1.0});
  EXPECT_EQ(bad.status, MppiStatus::kSafeStop);
  EXPECT_NE(std::string(bad.reason).find("coefficients"), std::string::npos) << bad.reason;
}

TEST(Mppi, ConvergesThroughTheFullCriticSetAvoidingATree) {
  UnicycleRollout model;
  Mppi mppi(SmallOptions(), &model, CriticSet::FromJson(CriticSet::DefaultConfig()));
  PlanningScene scene;
  scene.waypoints = {{12.0, 0.0, 1.0}};
  scene.trees = {{6.0, 0.0, 0.4}};  // right on the straight line
  mppi.SetScene(scene);
  StateArray x{0, 0, 0, 0, 0, 0};
  bool reached = false;
  for (int step = 0; step < 200 && !reached; ++step) {
    const MppiStepInfo info = mppi.Step(x);
    ASSERT_EQ(info.status, MppiStatus::kOk) << info.reason;
    x = Advance(model, x, info.command, 0.1);
    EXPECT_FALSE(FootprintIntersectsCircle({x[kPx], x[kPy], x[kPsi]}, 1.52, 1.38, 6.0, 0.0, 0.4))
        << "step " << step << " at " << x[kPx] << ", " << x[kPy];
    reached = std::hypot(x[kPx] - 12.0, x[kPy]) < 1.0;
  }
  EXPECT_TRUE(reached);
}

// A critic with a fixed cost per sample index, for hand-checked weights.
class FixedCostCritic final : public Critic {
 public:
  explicit FixedCostCritic(std::vector<float> costs) : costs_(std::move(costs)) {}
  std::string name() const override { return "fixed"; }

 protected:
  void DoScore(const CriticData& d) const override {
    for (int k = 0; k < d.num_samples; ++k) d.costs[k] += costs_[k];
  }

 private:
  std::vector<float> costs_;
};

TEST(Mppi, ImportanceWeightsAndEffectiveSampleSizeOnAHandCase) {
  UnicycleRollout model;
  MppiOptions o;
  o.num_samples = 3;
  o.horizon = 4;
  o.temperature = 1.0;
  o.control_cost_gamma = 0.0;
  o.zero_mean_fraction = 0.0;
  o.savgol_window = 0;
  o.v_min_mps = -100;
  o.v_max_mps = 100;
  o.w_max_radps = 100;
  o.v_rate_max_mps2 = 1e6;
  o.w_rate_max_radps2 = 1e6;
  CriticSet critics;
  // exp(-(S - min)/λ) = 1, 1/2, 1/4 → w = 4/7, 2/7, 1/7.
  critics.Add(std::make_unique<FixedCostCritic>(std::vector<float>{5.0f, 5.0f + std::log(2.0f), 5.0f + std::log(4.0f)}));
  Mppi mppi(o, &model, std::move(critics));
  const MppiStepInfo info = mppi.Step({0, 0, 0, 0, 0, 0});
  ASSERT_EQ(info.status, MppiStatus::kOk);
  const auto w = mppi.weights();
  EXPECT_NEAR(w[0], 4.0 / 7.0, 1e-6);
  EXPECT_NEAR(w[1], 2.0 / 7.0, 1e-6);
  EXPECT_NEAR(w[2], 1.0 / 7.0, 1e-6);
  EXPECT_NEAR(info.effective_sample_size, 49.0 / 21.0, 1e-5);
  EXPECT_NEAR(info.cost_min, 5.0, 1e-6);
  EXPECT_NEAR(info.cost_mean, 5.0 + std::log(8.0) / 3.0, 1e-5);
  // U was 0 and sample 0 is U itself, so U ← Σ w_k v_k; the command is U_0 = Σ w_k v_k,0.
  const auto u = mppi.sampled_controls();
  const double v0 = (2.0 * u[4 * 2 + 0] + 1.0 * u[8 * 2 + 0]) / 7.0;
  const double w0 = (2.0 * u[4 * 2 + 1] + 1.0 * u[8 * 2 + 1]) / 7.0;
  EXPECT_NEAR(info.command[0], v0, 1e-6);
  EXPECT_NEAR(info.command[1], w0, 1e-6);
  // Sample 0 was the (zero) mean; warm start shifted U by one step.
  EXPECT_EQ(u[0], 0.0f);
  EXPECT_EQ(u[1], 0.0f);
  const auto mean = mppi.mean_controls();
  EXPECT_NEAR(mean[0], (2.0 * u[4 * 2 + 2] + u[8 * 2 + 2]) / 7.0, 1e-6);
}

TEST(Mppi, AffineControlCostTermIsApplied) {
  // With U = 0 the term vanishes; after one update it is γ Σ Uᵀ Σ⁻¹ ε per sample.
  UnicycleRollout model;
  MppiOptions o = SmallOptions();
  o.control_cost_gamma = 0.5;
  o.savgol_window = 0;
  CriticSet none;
  Mppi mppi(o, &model, std::move(none));
  mppi.Step({0, 0, 0, 0, 0, 0});
  for (float c : mppi.costs()) EXPECT_EQ(c, 0.0f);
  const std::vector<double> mean(mppi.mean_controls().begin(), mppi.mean_controls().end());
  mppi.Step({0, 0, 0, 0, 0, 0});
  const auto u = mppi.sampled_controls();
  const int k = 7;
  double expected = 0.0;
  for (int i = 0; i < o.horizon * 2; ++i) {
    const double sigma = o.noise_std[i % 2];
    expected += mean[i] * (u[k * o.horizon * 2 + i] - mean[i]) / (sigma * sigma);
  }
  EXPECT_NEAR(mppi.costs()[k], 0.5 * expected, 1e-3 * std::max(1.0, std::abs(expected)));
}

// A model that fills every state with NaN for the samples it is told to break.
class BrokenModel final : public RolloutModel {
 public:
  enum Mode { kAllNaN, kHalfNaN, kThrows, kInfinite };
  explicit BrokenModel(Mode mode) : mode_(mode) {}
  std::string name() const override { return "broken"; }

 private:
  void DoRollout(const StateArray& x0, std::span<const float> controls, int k, int t, float dt, std::span<float> states,
                 std::span<const double> /*coefficients*/) override {
    if (mode_ == kThrows) throw std::runtime_error("weights missing");
    good_.Rollout(x0, controls, k, t, dt, states);
    const std::size_t traj = static_cast<std::size_t>(t + 1) * 6;
    for (int i = 0; i < k; ++i) {
      if (mode_ == kHalfNaN && i % 2 == 0) continue;
      states[i * traj + traj - 3] =
          mode_ == kInfinite ? std::numeric_limits<float>::infinity() : std::numeric_limits<float>::quiet_NaN();
    }
  }

  Mode mode_;
  UnicycleRollout good_;
};

void ExpectSafeStop(BrokenModel::Mode mode, std::string_view reason) {
  BrokenModel model(mode);
  MppiOptions o = SmallOptions();
  Mppi mppi(o, &model, GoalOnly());
  PlanningScene scene;
  scene.waypoints = {{5.0, 0.0, 0.5}};
  mppi.SetScene(scene);
  mppi.Reset({2.0, 1.0});  // moving: the stop must respect the rate bounds
  const MppiStepInfo info = mppi.Step({0, 0, 0, 2.0, 0, 1.0});
  EXPECT_EQ(info.status, MppiStatus::kSafeStop);
  EXPECT_EQ(info.reason, reason);
  EXPECT_NEAR(info.command[0], 2.0 - o.v_rate_max_mps2 * o.dt_s, 1e-12);
  EXPECT_NEAR(info.command[1], 1.0 - o.w_rate_max_radps2 * o.dt_s, 1e-12);
  // Keeps braking to a standstill.
  CommandArray u = info.command;
  for (int i = 0; i < 20; ++i) u = mppi.Step({0, 0, 0, 0, 0, 0}).command;
  EXPECT_EQ(u[0], 0.0);
  EXPECT_EQ(u[1], 0.0);
}

TEST(Mppi, EveryRolloutNonFiniteCommandsASafeStopWithReason) {
  ExpectSafeStop(BrokenModel::kAllNaN, "every rollout is non-finite");
  ExpectSafeStop(BrokenModel::kInfinite, "every rollout is non-finite");
}

TEST(Mppi, ModelThatThrowsCommandsASafeStopWithReason) {
  ExpectSafeStop(BrokenModel::kThrows, "rollout model failed: weights missing");
}

TEST(Mppi, NonFiniteStateCommandsASafeStop) {
  UnicycleRollout model;
  Mppi mppi(SmallOptions(), &model, GoalOnly());
  const auto info = mppi.Step({0, 0, std::numeric_limits<double>::quiet_NaN(), 0, 0, 0});
  EXPECT_EQ(info.status, MppiStatus::kSafeStop);
  EXPECT_EQ(info.reason, "state is not finite");
  EXPECT_EQ(info.command[0], 0.0);
}

TEST(Mppi, NonFiniteRolloutsGetInfiniteCostAndZeroWeight) {
  BrokenModel model(BrokenModel::kHalfNaN);
  Mppi mppi(SmallOptions(), &model, GoalOnly());
  PlanningScene scene;
  scene.waypoints = {{5.0, 0.0, 0.5}};
  mppi.SetScene(scene);
  const auto info = mppi.Step({0, 0, 0, 0, 0, 0});
  EXPECT_EQ(info.status, MppiStatus::kOk);
  EXPECT_EQ(info.num_finite, 100);
  for (int k = 0; k < 200; ++k) {
    if (k % 2 == 1) {
      EXPECT_TRUE(std::isinf(mppi.costs()[k]));
      EXPECT_EQ(mppi.weights()[k], 0.0);
    } else {
      EXPECT_TRUE(std::isfinite(mppi.costs()[k]));
    }
  }
  EXPECT_TRUE(std::isfinite(info.command[0]) && std::isfinite(info.command[1]));
}

TEST(Mppi, CommandsAndSamplesAlwaysRespectControlAndRateBounds) {
  Rng rng(17);
  for (int trial = 0; trial < 6; ++trial) {
    MppiOptions o = SmallOptions();
    o.num_samples = 64;
    o.horizon = 20;
    o.seed = trial;
    o.noise_std = {rng.Uniform(0.1, 5.0), rng.Uniform(0.1, 5.0)};
    o.v_min_mps = -rng.Uniform(0.0, 1.0);
    o.v_max_mps = rng.Uniform(0.5, 4.0);
    o.w_max_radps = rng.Uniform(0.2, 2.0);
    o.v_rate_max_mps2 = rng.Uniform(0.5, 5.0);
    o.w_rate_max_radps2 = rng.Uniform(0.5, 5.0);
    BrokenModel half(BrokenModel::kHalfNaN);
    BrokenModel all(BrokenModel::kAllNaN);
    UnicycleRollout good;
    RolloutModel* models[] = {&good, &half, &all};
    Mppi mppi(o, models[trial % 3], CriticSet::FromJson(CriticSet::DefaultConfig()));
    PlanningScene scene;
    scene.waypoints = {{rng.Uniform(-10, 10), rng.Uniform(-10, 10), 1.0}};
    mppi.SetScene(scene);
    CommandArray last{0.0, 0.0};
    const double dv = o.v_rate_max_mps2 * o.dt_s + 1e-9, dw = o.w_rate_max_radps2 * o.dt_s + 1e-9;
    for (int step = 0; step < 30; ++step) {
      const StateArray x{rng.Uniform(-5, 5), rng.Uniform(-5, 5), rng.Uniform(-3, 3), rng.Uniform(-1, 3), 0, 0};
      const auto info = mppi.Step(x);
      const CommandArray u = info.command;
      ASSERT_TRUE(std::isfinite(u[0]) && std::isfinite(u[1]));
      EXPECT_GE(u[0], o.v_min_mps - 1e-12);
      EXPECT_LE(u[0], o.v_max_mps + 1e-12);
      EXPECT_LE(std::abs(u[1]), o.w_max_radps + 1e-12);
      EXPECT_LE(std::abs(u[0] - last[0]), dv);
      EXPECT_LE(std::abs(u[1] - last[1]), dw);
      // Every sampled sequence too (from the command applied before this step).
      const auto samples = mppi.sampled_controls();
      for (int k = 0; k < o.num_samples; ++k) {
        double pv = last[0], pw = last[1];
        for (int t = 0; t < o.horizon; ++t) {
          const double v = samples[(k * o.horizon + t) * 2], w = samples[(k * o.horizon + t) * 2 + 1];
          ASSERT_GE(v, o.v_min_mps - 1e-5);
          ASSERT_LE(v, o.v_max_mps + 1e-5);
          ASSERT_LE(std::abs(w), o.w_max_radps + 1e-5);
          ASSERT_LE(std::abs(v - pv), dv + 1e-5);
          ASSERT_LE(std::abs(w - pw), dw + 1e-5);
          pv = v;
          pw = w;
        }
      }
      last = u;
    }
  }
}

TEST(Mppi, InvalidOptionsAreRejectedWithFieldNames) {
  MppiOptions o;
  o.num_samples = 0;
  o.temperature = -1.0;
  o.savgol_window = 4;
  o.v_min_mps = 0.5;
  std::string error;
  EXPECT_FALSE(o.IsValid(&error));
  EXPECT_NE(error.find("MppiOptions.num_samples = 0: must be in [1, 10000000]"), std::string::npos) << error;
  EXPECT_NE(error.find("MppiOptions.temperature = -1"), std::string::npos) << error;
  EXPECT_NE(error.find("MppiOptions.savgol_window = 4"), std::string::npos) << error;
  EXPECT_NE(error.find("MppiOptions.v_min_mps = 0.5"), std::string::npos) << error;
  UnicycleRollout model;
  EXPECT_THROW(Mppi(o, &model, CriticSet{}), OptionsError);
  EXPECT_THROW(Mppi(MppiOptions{}, nullptr, CriticSet{}), OptionsError);
  EXPECT_TRUE(MppiOptions{}.IsValid(&error)) << error;
}

TEST(Mppi, OptionsRoundTripThroughJsonAndRejectUnknownKeys) {
  MppiOptions o;
  o.num_samples = 123;
  o.noise_std = {0.3, 0.7};
  const nlohmann::json j = o;
  const MppiOptions back = j.get<MppiOptions>();
  EXPECT_EQ(back.num_samples, 123);
  EXPECT_EQ(back.noise_std[1], 0.7);
  EXPECT_THROW(nlohmann::json({{"samples", 3}}).get<MppiOptions>(), OptionsError);
}

TEST(Mppi, SmoothingKeepsAPolynomialMeanAndDefaultsMatchThePaper) {
  const MppiOptions paper;
  EXPECT_EQ(paper.num_samples, 1000);
  EXPECT_EQ(paper.horizon, 100);
  EXPECT_DOUBLE_EQ(paper.dt_s, 0.1);
  UnicycleRollout model;
  Mppi mppi(paper, &model, CriticSet{});
  EXPECT_EQ(mppi.savgol_coefficients().size(), 9u);
}

// Like BrokenModel, but the poison sits in the position (px, py) of step T/2, where the
// path critics look it up in their distance fields, or every state is huge.
class PoisonedPositionModel final : public RolloutModel {
 public:
  enum Mode { kHalfNaN, kAllNaN, kAllInfinite, kAllHuge, kHalfTooFast };
  explicit PoisonedPositionModel(Mode mode) : mode_(mode) {}
  std::string name() const override { return "poisoned"; }

 private:
  void DoRollout(const StateArray& x0, std::span<const float> controls, int k, int t, float dt, std::span<float> states,
                 std::span<const double> /*coefficients*/) override {
    good_.Rollout(x0, controls, k, t, dt, states);
    const std::size_t traj = static_cast<std::size_t>(t + 1) * 6;
    for (int i = 0; i < k; ++i) {
      if ((mode_ == kHalfNaN || mode_ == kHalfTooFast) && i % 2 == 0) continue;
      float* s = states.data() + i * traj;
      if (mode_ == kAllHuge) {
        for (std::size_t j = 6; j < traj; ++j) s[j] = (j % 2 == 0 ? 1e30f : -1e30f);
        continue;
      }
      if (mode_ == kHalfTooFast) {
        // Finite, but faster than any ground robot from mid-horizon on: a diverged model.
        for (int step = t / 2; step <= t; ++step) s[step * 6 + kVx] = 1500.0f;
        continue;
      }
      const float bad =
          mode_ == kAllInfinite ? std::numeric_limits<float>::infinity() : std::numeric_limits<float>::quiet_NaN();
      s[(t / 2) * 6 + 0] = bad;
      s[(t / 2) * 6 + 1] = bad;
    }
  }

  Mode mode_;
  UnicycleRollout good_;
};

// navigate's critics (geodesic path fields, tree field) on a course with trees.
Mppi PoisonedMppi(PoisonedPositionModel* model) {
  Mppi mppi(SmallOptions(), model, CriticSet::FromJson(CriticSet::DefaultConfig()));
  PlanningScene scene;
  scene.waypoints = {{5.0, 0.0, 0.5}, {10.0, 3.0, 0.5}};
  scene.trees = {{3.0, 1.0, 0.3}, {7.0, -1.0, 0.4}};
  mppi.SetScene(scene);
  return mppi;
}

TEST(Mppi, NaNPositionsInSomeRolloutsCostInfinityAndGetNoWeight) {
  PoisonedPositionModel model(PoisonedPositionModel::kHalfNaN);
  Mppi mppi = PoisonedMppi(&model);
  for (int step = 0; step < 3; ++step) {
    const auto info = mppi.Step({0, 0, 0, 0.5, 0, 0});
    ASSERT_EQ(info.status, MppiStatus::kOk) << info.reason;
    EXPECT_EQ(info.num_finite, 100);
    EXPECT_EQ(info.num_diverged, 100);
    double weight_sum = 0.0;
    for (int k = 0; k < 200; ++k) {
      ASSERT_FALSE(std::isnan(mppi.weights()[k])) << k;
      weight_sum += mppi.weights()[k];
      if (k % 2 == 1) {
        EXPECT_TRUE(std::isinf(mppi.costs()[k]) && mppi.costs()[k] > 0) << k;
        EXPECT_EQ(mppi.weights()[k], 0.0) << k;
      } else {
        EXPECT_TRUE(std::isfinite(mppi.costs()[k])) << k;
      }
    }
    EXPECT_NEAR(weight_sum, 1.0, 1e-9);
    EXPECT_TRUE(std::isfinite(info.command[0]) && std::isfinite(info.command[1]));
  }
}

TEST(Mppi, NaNOrInfinitePositionsInEveryRolloutStopSafelyWithAReason) {
  for (auto mode : {PoisonedPositionModel::kAllNaN, PoisonedPositionModel::kAllInfinite}) {
    PoisonedPositionModel model(mode);
    Mppi mppi = PoisonedMppi(&model);
    const auto info = mppi.Step({0, 0, 0, 0, 0, 0});  // from rest: the safe stop is exactly zero
    EXPECT_EQ(info.status, MppiStatus::kSafeStop);
    EXPECT_EQ(info.reason, "every rollout is non-finite");
    EXPECT_EQ(info.command[0], 0.0);
    EXPECT_EQ(info.command[1], 0.0);
    EXPECT_EQ(info.num_finite, 0);
    for (int k = 0; k < 200; ++k) {
      EXPECT_TRUE(std::isinf(mppi.costs()[k])) << k;
      EXPECT_EQ(mppi.weights()[k], 0.0) << k;
    }
    for (double u : mppi.mean_controls()) EXPECT_EQ(u, 0.0);
  }
}

TEST(Mppi, FiniteRolloutsFasterThanTheDivergenceLimitCountAsDivergedAndGetNoWeight) {
  PoisonedPositionModel model(PoisonedPositionModel::kHalfTooFast);
  Mppi mppi = PoisonedMppi(&model);
  const auto info = mppi.Step({0, 0, 0, 0.5, 0, 0});
  ASSERT_EQ(info.status, MppiStatus::kOk) << info.reason;
  EXPECT_EQ(info.num_diverged, 100);
  EXPECT_EQ(info.num_finite, 100);
  for (int k = 0; k < 200; ++k) {
    if (k % 2 == 1) {
      EXPECT_TRUE(std::isinf(mppi.costs()[k])) << k;
      EXPECT_EQ(mppi.weights()[k], 0.0) << k;
    } else {
      EXPECT_TRUE(std::isfinite(mppi.costs()[k])) << k;
    }
  }
  EXPECT_NE(info.BriefReport(200).find("diverged 100"), std::string::npos) << info.BriefReport(200);
}

TEST(Mppi, HugeStatesInEveryRolloutNeverCrashNorGiveNaN) {
  PoisonedPositionModel model(PoisonedPositionModel::kAllHuge);
  Mppi mppi = PoisonedMppi(&model);
  const auto info = mppi.Step({0, 0, 0, 0, 0, 0});
  // The speed and limits terms of 1e30 m/s overflow float: every sample costs +∞.
  EXPECT_EQ(info.status, MppiStatus::kSafeStop);
  EXPECT_EQ(info.command[0], 0.0);
  EXPECT_EQ(info.command[1], 0.0);
  for (int k = 0; k < 200; ++k) {
    EXPECT_FALSE(std::isnan(mppi.costs()[k])) << k;
    EXPECT_FALSE(std::isnan(mppi.weights()[k])) << k;
  }
}

TEST(Mppi, BufferBytesAreExactForASmallConfig) {
  MppiOptions o;
  o.num_samples = 10;
  o.horizon = 5;
  o.savgol_window = 3;  // m = 1
  o.savgol_order = 1;
  // mean 5·2·8 = 80, noise 10·5·2·8 = 800, scratch 80, controls 10·5·2·4 = 400,
  // states 10·6·6·4 = 1440, costs 40, weights 80, Savitzky–Golay 3·8 = 24,
  // history 1·2·8 = 16, padded (5 + 2)·2·8 = 112.
  EXPECT_EQ(MppiBufferBytes(o), 3072u);
  // The controller's own arrays are the sizes counted.
  UnicycleRollout model;
  Mppi mppi(o, &model, CriticSet{});
  EXPECT_EQ(mppi.sampled_controls().size() * 4 + mppi.sampled_states().size() * 4 + mppi.costs().size() * 4 +
                mppi.weights().size() * 8 + mppi.mean_controls().size() * 8 + mppi.savgol_coefficients().size() * 8,
            400u + 1440 + 40 + 80 + 80 + 24);
}

TEST(Mppi, AConfigurationTooLargeForTheMachineIsRefusedWithTheNumbersBeforeAllocating) {
  MppiOptions o;
  o.num_samples = 5'000'000;
  o.horizon = 100;
  // noise 8e9 + controls 4e9 + states 5e6·101·24 = 12.12e9 + costs 2e7 + weights 4e7 + 5,064 (per-T arrays).
  EXPECT_EQ(MppiBufferBytes(o), 24'180'005'064u);
  try {
    RequireMemory(MppiBufferBytes(o), "MPPI", "K×T = 5000000×100", 23'500'000'000u);
    FAIL();
  } catch (const InsufficientMemoryError& e) {
    EXPECT_STREQ(e.what(), "MPPI needs 24.2 GB for K×T = 5000000×100, this machine has 23.5 GB available");
  }
  // The largest valid K and T need 48 TB: refused by the constructor, not std::bad_alloc.
  o.num_samples = MppiOptions::kMaxSamples;
  o.horizon = MppiOptions::kMaxHorizon;
  ASSERT_TRUE(o.IsValid(nullptr));
  UnicycleRollout model;
  try {
    Mppi mppi(o, &model, CriticSet{});
    FAIL() << "allocated " << MppiBufferBytes(o) << " bytes";
  } catch (const InsufficientMemoryError& e) {
    EXPECT_NE(std::string(e.what()).find("MPPI needs 48.0 TB for K×T = 10000000×100000"), std::string::npos)
        << e.what();
  }
}

TEST(Mppi, OptionRangesRejectOverflowingAndHangingValues) {
  const auto error_for = [](auto change) {
    MppiOptions o;
    change(o);
    std::string error;
    EXPECT_FALSE(o.IsValid(&error));
    return error;
  };
  EXPECT_NE(error_for([](MppiOptions& o) { o.dt_s = 1e-300; }).find("MppiOptions.dt_s = 1e-300: must be in [1e-4, 10] s"),
            std::string::npos);
  EXPECT_NE(error_for([](MppiOptions& o) { o.dt_s = 1e10; }).find("MppiOptions.dt_s = 1e+10"), std::string::npos);
  EXPECT_NE(error_for([](MppiOptions& o) { o.dt_s = std::numeric_limits<double>::quiet_NaN(); }).find("dt_s = nan"),
            std::string::npos);
  EXPECT_NE(error_for([](MppiOptions& o) { o.num_iterations = 100000; })
                .find("MppiOptions.num_iterations = 100000: must be in [1, 100]"),
            std::string::npos);
  EXPECT_NE(error_for([](MppiOptions& o) { o.num_samples = 10'000'001; }).find("MppiOptions.num_samples = 10000001"),
            std::string::npos);
  EXPECT_NE(error_for([](MppiOptions& o) { o.horizon = 100'001; }).find("MppiOptions.horizon = 100001"),
            std::string::npos);
  EXPECT_NE(error_for([](MppiOptions& o) { o.savgol_window = 1'000'001; }).find("MppiOptions.savgol_window = 1000001"),
            std::string::npos);
  MppiOptions edge;
  edge.dt_s = 1e-4;
  edge.num_iterations = 100;
  EXPECT_TRUE(edge.IsValid(nullptr));
}

}  // namespace
}  // namespace terrafe::control

namespace terrafe::control {
namespace {

// MppiOptions JSON (navigate --mppi FILE): every wrong type is an OptionsError naming the
// key and the expected type (not nlohmann's type_error), and an int is never truncated.
TEST(MppiOptionsJson, WrongTypesAreOptionsErrorsNamingTheKey) {
  const auto error_of = [](const char* text) -> std::string {
    MppiOptions o;
    try {
      from_json(nlohmann::json::parse(text), o);
    } catch (const OptionsError& e) {
      return e.what();
    }
    return "accepted";
  };
  EXPECT_NE(error_of(R"({"num_samples": 3.7})").find("'num_samples' must be an integer"), std::string::npos);
  EXPECT_NE(error_of(R"({"num_samples": "256"})").find("'num_samples'"), std::string::npos);
  EXPECT_NE(error_of(R"({"horizon": 1e12})").find("'horizon'"), std::string::npos);
  EXPECT_NE(error_of(R"({"horizon": 4294967296})").find("int range"), std::string::npos);
  EXPECT_NE(error_of(R"({"temperature": true})").find("'temperature' must be a number"), std::string::npos);
  EXPECT_NE(error_of(R"({"noise_std": [0.5]})").find("'noise_std' must be an array of 2"), std::string::npos);
  EXPECT_NE(error_of(R"({"noise_std": [0.5, "x"]})").find("'noise_std'"), std::string::npos);
  EXPECT_NE(error_of(R"({"seed": -1})").find("'seed' must be a non-negative integer"), std::string::npos);
  EXPECT_NE(error_of(R"([1, 2])").find("expected a JSON object, got array"), std::string::npos);
  EXPECT_EQ(error_of(R"({"num_samples": 64, "noise_std": [0.3, 0.4], "seed": 18446744073709551615})"), "accepted");
  MppiOptions o;
  from_json(nlohmann::json::parse(R"({"num_samples": 64, "noise_std": [0.3, 0.4], "dt_s": 0.05})"), o);
  EXPECT_EQ(o.num_samples, 64);
  EXPECT_EQ(o.noise_std[1], 0.4);
  EXPECT_EQ(o.dt_s, 0.05);
}

}  // namespace
}  // namespace terrafe::control
