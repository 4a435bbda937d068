// The uncertainty-aware planner (control/uncertainty.h): the position spread σ_t of the
// sensitivity rollouts against J_t P J_tᵀ known in closed form, its growth along the
// horizon, the tree-clearance inflation c·σ_t the critics see, bit-identity with the
// mean-only planner when it is off or P = 0, the refusals, the config and the controller.
#include "terrafe/control/uncertainty.h"

#include <cmath>
#include <cstring>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Eigenvalues>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "allocation_counter.h"
#include "critic_test_util.h"
#include "rollout_engine_test_util.h"
#include "terrafe/adapt/estimators.h"
#include "terrafe/control/adaptive_controller.h"
#include "terrafe/control/controller_config.h"
#include "terrafe/control/mppi.h"
#include "terrafe/control/rollout_engine.h"
#include "terrafe/control/rollout_models.h"
#include "terrafe/core/error.h"

namespace terrafe::control {
namespace {

// A model whose positions are linear in α, so J_t = ∂p_t/∂α is known exactly:
//   kPosition:     p_t = p_0 + Σ_{s<t} dt·(v_s, w_s) + t·dt·M α          J_t = t·dt·M
//   kAcceleration: velocity offset t·dt·M α, integrated into the position
//                  p_t = ... + Σ_{s=1..t} dt·(s·dt·M α)                  J_t = dt²·t(t+1)/2·M
// The commands move the robot (v along x, w along y) so that the critics rank samples.
// Without coefficients α = 1 for each column. Allocation-free.
class LinearModel final : public RolloutModel {
 public:
  enum Kind { kPosition, kAcceleration };
  LinearModel(Eigen::MatrixXd m, Kind kind) : m_(std::move(m)), kind_(kind) {}
  std::string name() const override { return "linear"; }
  int num_coefficients() const override { return static_cast<int>(m_.cols()); }

 private:
  void DoRollout(const StateArray& x0, std::span<const float> controls, int num_samples, int horizon, float dt,
                 std::span<float> states, std::span<const double> coefficients) override {
    double drift[2] = {0.0, 0.0};
    for (int r = 0; r < 2; ++r) {
      for (Eigen::Index j = 0; j < m_.cols(); ++j) {
        drift[r] += m_(r, j) * (coefficients.empty() ? 1.0 : coefficients[static_cast<std::size_t>(j)]);
      }
    }
    for (int k = 0; k < num_samples; ++k) {
      double px = x0[kPx], py = x0[kPy];
      for (int t = 1; t <= horizon; ++t) {
        const float* u = controls.data() + (static_cast<std::size_t>(k) * horizon + (t - 1)) * kCommandDim;
        const double scale = kind_ == kPosition ? dt : dt * dt * t;
        px += dt * u[0] + scale * drift[0];
        py += dt * u[1] + scale * drift[1];
        float* s = states.data() + (static_cast<std::size_t>(k) * (horizon + 1) + t) * kStateDim;
        s[kPx] = static_cast<float>(px);
        s[kPy] = static_cast<float>(py);
        s[kPsi] = 0.0f;
        s[kVx] = u[0];
        s[kVy] = 0.0f;
        s[kWz] = 0.0f;
      }
    }
  }
  Eigen::MatrixXd m_;
  Kind kind_;
};

Eigen::MatrixXd TestM() {
  Eigen::MatrixXd m(2, 3);
  m << 0.8, -0.3, 0.2,  //
      0.1, 0.5, -0.4;
  return m;
}

Eigen::MatrixXd TestP() {
  Eigen::MatrixXd a(3, 3);
  a << 0.3, 0.1, 0.0,  //
      -0.2, 0.4, 0.1,  //
      0.1, 0.0, 0.2;
  return a * a.transpose();  // SPD
}

std::vector<double> RowMajor(const Eigen::MatrixXd& p) {
  std::vector<double> out(static_cast<std::size_t>(p.size()));
  for (Eigen::Index i = 0; i < p.rows(); ++i) {
    for (Eigen::Index j = 0; j < p.cols(); ++j) out[static_cast<std::size_t>(i * p.cols() + j)] = p(i, j);
  }
  return out;
}

// √λ_max(J P Jᵀ) by Eigen's solver, for a 2 × k J.
double HandSigma(const Eigen::MatrixXd& j, const Eigen::MatrixXd& p) {
  const Eigen::Matrix2d s = j * p * j.transpose();
  return std::sqrt(Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d>(s).eigenvalues().maxCoeff());
}

std::vector<float> Controls(int horizon, float v = 0.5f, float w = 0.1f) {
  std::vector<float> u(static_cast<std::size_t>(horizon) * kCommandDim);
  for (int t = 0; t < horizon; ++t) {
    u[2 * t] = v;
    u[2 * t + 1] = w;
  }
  return u;
}

TEST(PositionSpread, EqualsTheClosedFormForAModelLinearInTheCoefficientsAtAnyStep) {
  const int horizon = 30;
  const float dt = 0.1f;
  const StateArray x0{1.0, 2.0, 0.0, 0.0, 0.0, 0.0};
  const std::vector<double> alpha = {0.7, -0.2, 1.1};
  const std::vector<float> u = Controls(horizon);
  const Eigen::MatrixXd p = TestP();
  for (const auto kind : {LinearModel::kPosition, LinearModel::kAcceleration}) {
    LinearModel model(TestM(), kind);
    for (const double h : {0.1, 1.0, 3.0}) {
      PositionSpread spread;
      const auto sigma = spread.Compute(model, x0, u, horizon, dt, alpha, RowMajor(p), h);
      ASSERT_EQ(sigma.size(), static_cast<std::size_t>(horizon + 1));
      EXPECT_EQ(spread.rollouts(), 4);  // nominal + k = 3
      EXPECT_EQ(spread.calls(), 1);     // in one batch
      EXPECT_EQ(sigma[0], 0.0);
      for (int t = 1; t <= horizon; ++t) {
        const double jt = kind == LinearModel::kPosition ? t * dt : dt * dt * t * (t + 1) / 2.0;
        const double expected = HandSigma(jt * TestM(), p);
        // Float positions (~1e-7 relative) over h: a few 1e-6 m at h = 0.1.
        EXPECT_NEAR(sigma[t], expected, 2e-5 + 1e-5 / h) << "kind " << kind << " h " << h << " t " << t;
      }
    }
  }
}

// Positions integrate what the uncertain coefficients change, so the spread must grow:
// linearly for an uncertain velocity, quadratically for an uncertain acceleration.
TEST(PositionSpread, GrowsAlongTheHorizonWhereTheUncertaintyIntegrates) {
  const int horizon = 40;
  const StateArray x0{};
  const std::vector<double> alpha = {1.0, 1.0, 1.0};
  const std::vector<float> u = Controls(horizon);
  for (const auto kind : {LinearModel::kPosition, LinearModel::kAcceleration}) {
    LinearModel model(TestM(), kind);
    PositionSpread spread;
    const auto sigma = spread.Compute(model, x0, u, horizon, 0.1f, alpha, RowMajor(TestP()), 1.0);
    for (int t = 1; t <= horizon; ++t) EXPECT_GT(sigma[t], sigma[t - 1]) << "kind " << kind << " t " << t;
    const double ratio = kind == LinearModel::kPosition ? horizon : horizon * (horizon + 1) / 2.0;
    EXPECT_NEAR(sigma[horizon] / sigma[1], ratio, 1e-3 * ratio) << "kind " << kind;
  }
  // A real (random) function encoder through the reference rollout: the spread of 6 s of
  // driving exceeds that of the first step, and stays finite.
  models::ModelConfig c;
  c.kind = models::ModelKind::kFunctionEncoder;
  c.num_bases = 3;
  c.hidden = {16, 16};
  ReferenceNeuralRollout fe(test::RandomBasisSet(c, 7));
  PositionSpread spread;
  const std::vector<float> drive = Controls(60, 1.0f, 0.2f);
  const auto sigma = spread.Compute(fe, x0, drive, 60, 0.1f, std::vector<double>{0.4, 0.3, 0.3},
                                    RowMajor(Eigen::MatrixXd::Identity(3, 3) * 0.01), 1.0);
  EXPECT_GT(sigma[1], 0.0);
  EXPECT_GT(sigma[60], 10.0 * sigma[1]);
  EXPECT_TRUE(std::isfinite(sigma[60]));
}

// The engine's batched per-sample path equals one engine rollout per sample with that α,
// and the reference rollout's default path (K calls of one sample).
TEST(PositionSpread, PerSampleCoefficientsInOneEngineCallMatchOneCallPerSample) {
  models::ModelConfig c;
  c.kind = models::ModelKind::kFunctionEncoder;
  c.num_bases = 3;
  c.hidden = {16, 16};
  const models::BasisSet bases = test::RandomBasisSet(c, 11);
  RolloutEngineOptions eo;
  eo.max_samples = 8;
  eo.num_threads = 2;
  NeuralRolloutEngine engine(bases, eo);
  ReferenceNeuralRollout reference(bases);
  const int samples = 5, horizon = 30;
  std::vector<float> u(static_cast<std::size_t>(samples) * horizon * 2);
  for (std::size_t i = 0; i < u.size(); ++i) u[i] = static_cast<float>(0.8 * std::sin(0.37 * i));
  std::vector<double> alpha(static_cast<std::size_t>(samples) * 3);
  for (std::size_t i = 0; i < alpha.size(); ++i) alpha[i] = 0.3 + 0.1 * std::cos(1.3 * i);
  const StateArray x0{1.0, -2.0, 0.3, 0.5, 0.0, 0.1};
  const std::size_t traj = static_cast<std::size_t>(horizon + 1) * 6, seq = static_cast<std::size_t>(horizon) * 2;
  std::vector<float> batched(samples * traj), via_reference(samples * traj), one(traj);
  engine.RolloutPerSampleCoefficients(x0, u, samples, horizon, 0.1f, batched, alpha);
  reference.RolloutPerSampleCoefficients(x0, u, samples, horizon, 0.1f, via_reference, alpha);
  for (int s = 0; s < samples; ++s) {
    const auto i = static_cast<std::size_t>(s);
    engine.Rollout(x0, std::span<const float>(u).subspan(i * seq, seq), 1, horizon, 0.1f, one,
                   std::span<const double>(alpha).subspan(i * 3, 3));
    for (std::size_t m = 0; m < traj; ++m) {
      ASSERT_NEAR(batched[i * traj + m], one[m], 1e-5 * (1.0 + std::abs(one[m]))) << "sample " << s << " value " << m;
      ASSERT_NEAR(via_reference[i * traj + m], one[m], 1e-3 * (1.0 + std::abs(one[m]))) << "sample " << s;
    }
  }
  // Sizes are checked.
  EXPECT_THROW(engine.RolloutPerSampleCoefficients(x0, u, samples, horizon, 0.1f, batched,
                                                   std::span<const double>(alpha).subspan(0, 3)),
               std::invalid_argument);
  UnicycleRollout unicycle;
  EXPECT_THROW(unicycle.RolloutPerSampleCoefficients(x0, u, samples, horizon, 0.1f, batched, alpha),
               std::invalid_argument);
}

TEST(PositionSpread, ZeroOrSingularCovarianceSkipsTheDirectionsWithoutSpread) {
  LinearModel model(TestM(), LinearModel::kPosition);
  const std::vector<float> u = Controls(10);
  const std::vector<double> alpha = {1.0, 1.0, 1.0};
  PositionSpread spread;
  const auto zero = spread.Compute(model, {}, u, 10, 0.1f, alpha, std::vector<double>(9, 0.0), 1.0);
  EXPECT_EQ(spread.rollouts(), 0);
  for (double s : zero) EXPECT_EQ(s, 0.0);
  // Rank one: P = v vᵀ. One direction, so nominal + 1 rollout; σ_t = t·dt·|M v|.
  const Eigen::Vector3d v(0.3, -0.1, 0.2);
  const Eigen::MatrixXd p = v * v.transpose();
  const auto sigma = spread.Compute(model, {}, u, 10, 0.1f, alpha, RowMajor(p), 1.0);
  EXPECT_EQ(spread.rollouts(), 2);
  for (int t = 1; t <= 10; ++t) EXPECT_NEAR(sigma[t], t * 0.1 * (TestM() * v).norm(), 1e-6) << t;
}

TEST(PositionSpread, RefusesAWrongSizedOrInvalidCovarianceNamingIt) {
  LinearModel model(TestM(), LinearModel::kPosition);
  const std::vector<float> u = Controls(5);
  const std::vector<double> alpha = {1.0, 1.0, 1.0};
  PositionSpread spread;
  const auto message = [&](std::vector<double> p, std::vector<double> a) {
    try {
      spread.Compute(model, {}, u, 5, 0.1f, a, p, 1.0);
    } catch (const OptionsError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_NE(message(std::vector<double>(4, 0.0), alpha).find("has 4 values, expected k × k = 3 × 3 = 9"),
            std::string::npos);
  EXPECT_NE(message(std::vector<double>(9, 0.0), {1.0, 1.0}).find("takes 3 coefficients, 2 given"), std::string::npos);
  std::vector<double> p = RowMajor(TestP());
  p[1] += 0.5;  // (0, 1) != (1, 0)
  EXPECT_NE(message(p, alpha).find("not symmetric"), std::string::npos);
  p = RowMajor(TestP());
  p[4] = -1.0;
  EXPECT_NE(message(p, alpha).find("(1, 1) = -1 is negative"), std::string::npos);
  p = RowMajor(TestP());
  p[8] = std::nan("");
  EXPECT_NE(message(p, alpha).find("(2, 2) = nan is not finite"), std::string::npos);
  // Symmetric, positive diagonal, indefinite: eigenvalues 3 and −1.
  p = {1.0, 2.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 1.0};
  EXPECT_NE(message(p, alpha).find("not positive semi-definite"), std::string::npos);
}

// --- the tree_clearance critic --------------------------------------------------------

using test::OneSample;

TEST(TreeClearanceUncertainty, TheInflationAddsToTheMarginUpToItsCap) {
  PlanningScene scene;
  scene.trees = {{2.0, 0.0, 0.3}};  // facing it at rest: clearance 2 − 0.76 − 0.3 = 0.94
  const auto cost = [&](std::vector<double> inflation, double cap, bool cap_after_scene) {
    CriticSet set = CriticSet::FromJson(
        {{"critics",
          {{{"name", "tree_clearance"}, {"weight", 1.0}, {"margin_m", 1.0}, {"margin_per_speed_s", 0.5}}}}});
    if (!cap_after_scene) set.SetMaxClearanceInflation(cap);
    set.SetScene(scene);
    if (cap_after_scene) set.SetMaxClearanceInflation(cap);
    OneSample s(4, {0, 0, 0, 0, 0, 0});
    s.data.clearance_inflation = inflation;
    set.Score(s.data);
    return static_cast<double>(s.costs[0]);
  };
  EXPECT_NEAR(cost({}, 1.0, false), 0.06 * 0.06, 1e-6);
  // margin(t) = 1.0 + e_t at rest; the mean over t = 1..4 of (1.0 + e_t − 0.94)².
  const std::vector<double> e = {0.0, 0.1, 0.2, 0.3, 0.4};
  double expected = 0.0;
  for (int t = 1; t <= 4; ++t) expected += (1.0 + e[t] - 0.94) * (1.0 + e[t] - 0.94) / 4.0;
  EXPECT_NEAR(cost(e, 1.0, false), expected, 1e-6);
  EXPECT_NEAR(cost(e, 1.0, true), expected, 1e-6);
  // Capped at 0.25: steps 3 and 4 get 0.25.
  double capped = 0.0;
  for (int t = 1; t <= 4; ++t) capped += std::pow(1.0 + std::min(e[t], 0.25) - 0.94, 2) / 4.0;
  EXPECT_NEAR(cost(e, 0.25, false), capped, 1e-6);
  // Without a cap (0: the mean-only planner's field) nothing is inflated.
  EXPECT_NEAR(cost(e, 0.0, false), 0.06 * 0.06, 1e-6);
  // A wrong length is refused.
  EXPECT_THROW(cost({0.1, 0.1}, 1.0, false), std::invalid_argument);
}

// The distance field reaches as far as the largest inflation: a robot 1.0 m from a tree
// with a 0.2 m margin costs nothing, and 0.16 with an inflation of 1.2 m.
TEST(TreeClearanceUncertainty, TheDistanceFieldReachesTheInflatedMargin) {
  PlanningScene scene;
  scene.trees = {{0.76 + 0.3 + 1.0, 0.0, 0.3}};
  CriticSet set = CriticSet::FromJson(
      {{"critics", {{{"name", "tree_clearance"}, {"weight", 1.0}, {"margin_m", 0.2}, {"margin_per_speed_s", 0.0}}}}});
  set.SetScene(scene);
  OneSample s(2, {0, 0, 0, 0, 0, 0});
  const std::vector<double> inflation = {1.2, 1.2, 1.2};
  s.data.clearance_inflation = inflation;
  set.Score(s.data);
  EXPECT_FLOAT_EQ(s.costs[0], 0.0f);  // cap 0
  set.SetMaxClearanceInflation(1.5);
  s.costs[0] = 0.0f;
  set.Score(s.data);
  EXPECT_NEAR(s.costs[0], 0.4 * 0.4, 1e-5);
}

// --- Mppi --------------------------------------------------------------------------------

nlohmann::json ForestCritics() {
  nlohmann::json c = CriticSet::DefaultConfig();
  return c;
}

PlanningScene ForestScene() {
  PlanningScene scene;
  scene.waypoints = {{8.0, 0.5, 1.0}};
  scene.trees = {{3.0, 0.4, 0.3}, {4.5, -1.2, 0.3}, {6.0, 1.5, 0.4}};
  return scene;
}

MppiOptions SmallMppi() {
  MppiOptions o;
  o.num_samples = 64;
  o.horizon = 20;
  o.seed = 5;
  return o;
}

// A record of what the critics were given.
class InflationRecorder final : public Critic {
 public:
  std::string name() const override { return "recorder"; }
  mutable std::vector<double> seen;
  mutable bool called = false;

 protected:
  void DoScore(const CriticData& d) const override {
    called = true;
    seen.assign(d.clearance_inflation.begin(), d.clearance_inflation.end());
  }
};

TEST(MppiUncertainty, OffOrWithZeroCovarianceIsTheMeanOnlyPlannerBitForBit) {
  LinearModel model(TestM(), LinearModel::kPosition);
  const std::vector<double> alpha = {0.1, -0.1, 0.05};
  const std::vector<double> zero(9, 0.0);
  const std::vector<double> p = RowMajor(TestP());
  UncertaintyOptions on;
  on.clearance_sigmas = 2.0;
  UncertaintyOptions off;  // c = 0
  // reference; on with P = 0; on without P; off with P > 0.
  std::vector<std::unique_ptr<Mppi>> planners;
  for (int i = 0; i < 4; ++i) {
    planners.push_back(std::make_unique<Mppi>(SmallMppi(), &model, CriticSet::FromJson(ForestCritics())));
    if (i == 1 || i == 2) planners.back()->SetUncertainty(on);
    if (i == 3) planners.back()->SetUncertainty(off);
    planners.back()->SetScene(ForestScene());
  }
  const std::span<const double> covariance[4] = {{}, zero, {}, p};
  StateArray x{0, 0, 0, 0, 0, 0};
  for (int step = 0; step < 15; ++step) {
    MppiStepInfo info[4];
    for (int i = 0; i < 4; ++i) info[i] = planners[i]->Step(x, alpha, covariance[i]);
    for (int i = 1; i < 4; ++i) {
      ASSERT_EQ(info[i].command, info[0].command) << "planner " << i << " step " << step;
      ASSERT_EQ(std::memcmp(planners[i]->costs().data(), planners[0]->costs().data(),
                            planners[0]->costs().size() * sizeof(float)),
                0)
          << "planner " << i << " step " << step;
      ASSERT_EQ(std::memcmp(planners[i]->mean_controls().data(), planners[0]->mean_controls().data(),
                            planners[0]->mean_controls().size() * sizeof(double)),
                0);
      EXPECT_EQ(info[i].max_clearance_inflation_m, 0.0);
    }
    EXPECT_TRUE(planners[0]->clearance_inflation().empty());
    ASSERT_EQ(planners[1]->clearance_inflation().size(), 21u);  // on, P = 0: zeros
    for (double e : planners[1]->clearance_inflation()) EXPECT_EQ(e, 0.0);
    x[kPx] += 0.1 * info[0].command[kVCmd];
    x[kPy] += 0.1 * info[0].command[kWCmd];
  }
}

TEST(MppiUncertainty, TheCriticsSeeCTimesTheHandComputedSpreadCapped) {
  LinearModel model(TestM(), LinearModel::kPosition);
  CriticSet critics = CriticSet::FromJson(ForestCritics());
  auto recorder = std::make_unique<InflationRecorder>();
  const InflationRecorder* view = recorder.get();
  critics.Add(std::move(recorder));
  MppiOptions o = SmallMppi();
  o.num_iterations = 2;
  Mppi mppi(o, &model, std::move(critics));
  UncertaintyOptions u;
  u.clearance_sigmas = 1.5;
  u.max_inflation_m = 0.4;
  mppi.SetUncertainty(u);
  mppi.SetScene(ForestScene());
  const Eigen::MatrixXd p = TestP();
  const MppiStepInfo info = mppi.Step({0, 0, 0, 0, 0, 0}, std::vector<double>{0.2, 0.1, -0.1}, RowMajor(p));
  ASSERT_TRUE(view->called);
  ASSERT_EQ(view->seen.size(), 21u);
  const double per_step = HandSigma(0.1 * TestM(), p);  // σ_t = t·dt·√λ_max(M P Mᵀ)
  bool capped = false;
  for (int t = 0; t <= 20; ++t) {
    const double expected = std::min(1.5 * t * per_step, 0.4);
    capped = capped || 1.5 * t * per_step > 0.4;
    EXPECT_NEAR(view->seen[t], expected, 1e-5) << t;
    EXPECT_EQ(mppi.clearance_inflation()[t], view->seen[t]);
    EXPECT_NEAR(mppi.position_sigma()[t], t * per_step, 1e-5) << t;
  }
  EXPECT_TRUE(capped);  // the test covers the cap
  EXPECT_NEAR(info.position_sigma_end_m, 20 * per_step, 1e-5);
  EXPECT_NEAR(info.max_clearance_inflation_m, 0.4, 1e-12);
  EXPECT_EQ(info.status, MppiStatus::kOk);
}

TEST(MppiUncertainty, AWrongSizedCovarianceIsAClearError) {
  LinearModel model(TestM(), LinearModel::kPosition);
  Mppi mppi(SmallMppi(), &model, CriticSet::FromJson(ForestCritics()));
  UncertaintyOptions u;
  u.clearance_sigmas = 1.0;
  mppi.SetUncertainty(u);
  mppi.SetScene(ForestScene());
  try {
    mppi.Step({}, std::vector<double>{1.0, 1.0, 1.0}, std::vector<double>(4, 0.0));
    FAIL() << "accepted a 2 × 2 covariance for k = 3";
  } catch (const OptionsError& e) {
    EXPECT_NE(std::string(e.what()).find("Mppi::Step: coefficient covariance has 4 values, expected k × k = 3 × 3"),
              std::string::npos)
        << e.what();
  }
  // Covariance without coefficients.
  EXPECT_THROW(mppi.Step({}, {}, std::vector<double>(9, 0.0)), OptionsError);
  // Invalid options are refused by name.
  u.clearance_sigmas = -1.0;
  try {
    mppi.SetUncertainty(u);
    FAIL() << "accepted c = -1";
  } catch (const OptionsError& e) {
    EXPECT_NE(std::string(e.what()).find("UncertaintyOptions.clearance_sigmas = -1"), std::string::npos) << e.what();
  }
}

TEST(MppiUncertainty, StepDoesNotAllocateAfterWarmUp) {
  LinearModel model(TestM(), LinearModel::kAcceleration);
  Mppi mppi(SmallMppi(), &model, CriticSet::FromJson(ForestCritics()));
  UncertaintyOptions u;
  u.clearance_sigmas = 2.0;
  mppi.SetUncertainty(u);
  mppi.SetScene(ForestScene());
  const std::vector<double> alpha = {0.1, 0.0, 0.1};
  const std::vector<double> p = RowMajor(TestP());
  StateArray x{};
  mppi.Step(x, alpha, p);
  terrafe::testing::StartCountingAllocations();
  for (int i = 0; i < 10; ++i) {
    const MppiStepInfo info = mppi.Step(x, alpha, p);
    x[kPx] += 0.1 * info.command[kVCmd];
  }
  const auto counts = terrafe::testing::StopCountingAllocations();
  EXPECT_EQ(counts.total, 0) << "Mppi::Step with the sensitivity rollouts allocated " << counts.total << " times";
}

// --- configuration ---------------------------------------------------------------------

TEST(UncertaintyConfig, ParsesWritesAndRefusesByFileLineAndKey) {
  const ControllerConfig c = ParseControllerConfig(
      "uncertainty:\n  clearance_sigmas: 2.5\n  perturbation: 0.5\n  max_inflation_m: 1.0\n", "<string>");
  EXPECT_EQ(c.uncertainty.clearance_sigmas, 2.5);
  EXPECT_EQ(c.uncertainty.perturbation, 0.5);
  EXPECT_EQ(c.uncertainty.max_inflation_m, 1.0);
  EXPECT_EQ(ControllerConfig().uncertainty.clearance_sigmas, 0.0);  // off by default
  const ControllerConfig back = ParseControllerConfig(ToYaml(c), "<yaml>");
  EXPECT_EQ(back.uncertainty.clearance_sigmas, 2.5);
  EXPECT_EQ(back.uncertainty.perturbation, 0.5);
  EXPECT_EQ(back.uncertainty.max_inflation_m, 1.0);
  EXPECT_EQ(ToJson(c)["uncertainty"]["clearance_sigmas"], 2.5);
  const auto error = [](const std::string& yaml) {
    try {
      ParseControllerConfig(yaml, "u.yaml");
    } catch (const OptionsError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_NE(error("uncertainty:\n  sigmas: 1\n").find("u.yaml:2: unknown key 'uncertainty.sigmas'"), std::string::npos)
      << error("uncertainty:\n  sigmas: 1\n");
  EXPECT_NE(error("uncertainty:\n  clearance_sigmas: two\n").find("u.yaml:2: key 'uncertainty.clearance_sigmas': 'two' is not a number"),
            std::string::npos);
  EXPECT_NE(error("uncertainty:\n  clearance_sigmas: -1\n").find("u.yaml: ControllerConfig.uncertainty = UncertaintyOptions.clearance_sigmas = -1"),
            std::string::npos)
      << error("uncertainty:\n  clearance_sigmas: -1\n");
  EXPECT_NE(error("uncertainty:\n  perturbation: 0\n").find("UncertaintyOptions.perturbation = 0"), std::string::npos);
  EXPECT_NE(error("uncertainty: 3\n").find("must be a mapping"), std::string::npos);
  // JSON form.
  UncertaintyOptions u;
  from_json(nlohmann::json{{"clearance_sigmas", 1.0}}, u);
  EXPECT_EQ(u.clearance_sigmas, 1.0);
  EXPECT_THROW(from_json(nlohmann::json{{"clearance", 1.0}}, u), OptionsError);
  EXPECT_THROW(from_json(nlohmann::json{{"clearance_sigmas", "1"}}, u), OptionsError);
  EXPECT_THROW(from_json(nlohmann::json{{"max_inflation_m", 0.0}}, u), OptionsError);
}

// --- the controller --------------------------------------------------------------------

std::shared_ptr<const models::BasisSet> SmallFe() {
  models::ModelConfig c;
  c.kind = models::ModelKind::kFunctionEncoder;
  c.num_bases = 3;
  c.hidden = {16, 16};
  return std::make_shared<const models::BasisSet>(test::RandomBasisSet(c, 7));
}

ControllerConfig SmallController(double sigmas) {
  ControllerConfig c;
  c.mppi.num_samples = 32;
  c.mppi.horizon = 10;
  c.mppi.seed = 11;
  c.engine.num_threads = 1;
  c.uncertainty.clearance_sigmas = sigmas;
  return c;
}

TEST(AdaptiveControllerUncertainty, NeedsAnEstimatorWithACovarianceAndPlansWithIt) {
  const auto bases = SmallFe();
  // No coefficients at all.
  EXPECT_THROW(AdaptiveController(std::make_shared<UnicycleRollout>(), SmallController(1.0)), OptionsError);
  // The built-in RLS keeps no calibrated covariance: the first Step says so.
  AdaptiveController builtin(bases, SmallController(1.0));
  builtin.SetScene(ForestScene());
  try {
    builtin.Step({{0, 0, 0, 0, 0, 0}, 0}, 0.0);
    ADD_FAILURE() << "planned with uncertainty and no covariance";
  } catch (const OptionsError& e) {
    EXPECT_NE(std::string(e.what()).find("needs an estimator with a coefficient covariance"), std::string::npos)
        << e.what();
  }
  const Eigen::Vector3d prior(0.4, 0.3, 0.3);
  AdaptiveController controller(bases, SmallController(1.0));
  try {
    controller.SetEstimator(std::make_unique<adapt::NlmsEstimator>("fe-nlms", bases, adapt::NlmsOptions{}, prior));
    ADD_FAILURE() << "accepted an estimator without a covariance";
  } catch (const OptionsError& e) {
    EXPECT_NE(std::string(e.what()).find("estimator 'fe-nlms' gives 0 × 0"), std::string::npos) << e.what();
  }
  adapt::KalmanOptions ko;
  ko.process_noise = 0.0;
  const Eigen::Matrix3d p0 = Eigen::Matrix3d::Identity() * 0.05;
  controller.SetEstimator(std::make_unique<adapt::KalmanEstimator>("fe-kalman", bases, ko, prior, p0,
                                                                   adapt::Vector6d::Constant(1e-4)));
  controller.SetScene(ForestScene());
  const auto& info = controller.Step({{0, 0, 0, 0, 0, 0}, 0}, 0.0);
  EXPECT_EQ(info.mode, ControllerMode::kMppi);
  EXPECT_GT(info.mppi.position_sigma_end_m, 0.0);
  EXPECT_TRUE(std::isfinite(info.mppi.position_sigma_end_m));
  ASSERT_EQ(controller.mppi().position_sigma().size(), 11u);
  EXPECT_EQ(controller.mppi().position_sigma().back(), info.mppi.position_sigma_end_m);
  EXPECT_NEAR(controller.mppi().clearance_inflation().back(),
              std::min(1.0 * info.mppi.position_sigma_end_m, controller.config().uncertainty.max_inflation_m), 1e-12);
}

}  // namespace
}  // namespace terrafe::control
