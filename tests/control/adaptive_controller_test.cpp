// AdaptiveController: construction checks, the coefficient default, the failure reason,
// equivalence with the hand-composed loop it replaced, adaptation, contact and Reset.
#include "terrafe/control/adaptive_controller.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <stdexcept>
#include <string>
#include <tuple>
#include <vector>

#include <gtest/gtest.h>

#include "rollout_engine_test_util.h"
#include "terrafe/adapt/estimators.h"
#include "terrafe/control/rollout_models.h"
#include "terrafe/core/body_frame.h"
#include "terrafe/core/error.h"
#include "terrafe/models/batch.h"

namespace terrafe::control {
namespace {

models::ModelConfig SmallFe(int k = 3) {
  models::ModelConfig c;
  c.kind = models::ModelKind::kFunctionEncoder;
  c.num_bases = k;
  c.hidden = {16, 16};
  return c;
}

std::shared_ptr<const models::BasisSet> SmallBases(std::uint64_t seed = 7, int k = 3) {
  return std::make_shared<const models::BasisSet>(test::RandomBasisSet(SmallFe(k), seed));
}

ControllerConfig SmallConfig() {
  ControllerConfig c;
  c.mppi.num_samples = 32;
  c.mppi.horizon = 10;
  c.mppi.seed = 11;
  c.engine.num_threads = 1;
  return c;
}

PlanningScene OneWaypoint() {
  PlanningScene scene;
  scene.waypoints = {{8.0, 2.0, 1.0}};
  scene.trees = {{4.0, 0.5, 0.3}};
  return scene;
}

// x_{t+1} of the function encoder with coefficients alpha (the "plant" is the model).
StateArray PlantStep(const models::BasisSet& bases, const std::vector<double>& alpha, const StateArray& x,
                     const CommandArray& u, double dt) {
  models::ModelBatch b;
  b.states.resize(1, 6);
  b.commands.resize(1, 2);
  b.dt = Eigen::VectorXd::Constant(1, dt);
  const StateArray s = ModelFrameState(x);
  for (int i = 0; i < 6; ++i) b.states(0, i) = s[i];
  b.commands(0, 0) = u[0];
  b.commands(0, 1) = u[1];
  const auto g = bases.Increments(b);
  StateArray d{};
  for (std::size_t j = 0; j < g.size(); ++j) {
    for (int i = 0; i < 6; ++i) d[i] += alpha[j] * g[j](0, i);
  }
  return ApplyBodyFrameDelta(x, d);
}

TEST(AdaptiveController, RejectsABatchLargerThanTheEngineHoldsNamingTheFields) {
  ControllerConfig c = SmallConfig();
  c.engine.max_samples = 16;
  try {
    AdaptiveController controller(SmallBases(), c);
    FAIL() << "no error";
  } catch (const OptionsError& e) {
    const std::string message = e.what();
    EXPECT_NE(message.find("engine.max_samples = 16"), std::string::npos) << message;
    EXPECT_NE(message.find("mppi.num_samples = 32"), std::string::npos) << message;
  }
}

TEST(AdaptiveController, RejectsAPriorOfTheWrongSizeOrNotFinite) {
  EXPECT_THROW(AdaptiveController(SmallBases(), SmallConfig(), Eigen::VectorXd::Zero(2)), OptionsError);
  Eigen::VectorXd prior = Eigen::VectorXd::Zero(3);
  prior[1] = std::nan("");
  EXPECT_THROW(AdaptiveController(SmallBases(), SmallConfig(), prior), OptionsError);
  EXPECT_THROW(AdaptiveController(std::shared_ptr<RolloutModel>(), SmallConfig()), OptionsError);
  ControllerConfig bad = SmallConfig();
  bad.mppi.horizon = 0;
  try {
    AdaptiveController controller(std::make_shared<UnicycleRollout>(), bad);
    FAIL() << "no error";
  } catch (const OptionsError& e) {
    EXPECT_NE(std::string(e.what()).find("horizon"), std::string::npos) << e.what();
  }
}

TEST(AdaptiveController, StartsFromThePriorOrOneOverK) {
  AdaptiveController uniform(SmallBases(), SmallConfig());
  ASSERT_EQ(uniform.coefficients().size(), 3u);
  for (double a : uniform.coefficients()) EXPECT_EQ(a, 1.0 / 3.0);
  const Eigen::Vector3d prior(0.5, -0.25, 2.0);
  AdaptiveController given(SmallBases(), SmallConfig(), prior);
  for (int j = 0; j < 3; ++j) EXPECT_EQ(given.coefficients()[static_cast<std::size_t>(j)], prior[j]);
}

// Forgetting SetCoefficients must not roll out a zero model: the engine starts at 1/k
// like the reference rollout (before the fix it started at 0).
TEST(AdaptiveController, EngineWithoutCoefficientsRollsOutTheMeanOfTheBases) {
  const auto bases = SmallBases();
  RolloutEngineOptions eo;
  eo.num_threads = 1;
  eo.max_samples = 8;
  NeuralRolloutEngine fresh(*bases, eo);
  NeuralRolloutEngine set(*bases, eo);
  set.SetCoefficients(std::vector<double>(3, 1.0 / 3.0));
  const auto controls = test::RandomControls(8, 5, 3);
  std::vector<float> a(8 * 6 * 6), b(a.size());
  const StateArray x0{0, 0, 0, 1.0, 0, 0.1};
  fresh.Rollout(x0, controls, 8, 5, 0.1f, a);
  set.Rollout(x0, controls, 8, 5, 0.1f, b);
  EXPECT_EQ(a, b);
  // The end state moved: not a zero model.
  EXPECT_GT(std::abs(a[5 * 6 + kPx] - x0[kPx]) + std::abs(a[5 * 6 + kPy]), 1e-3);
}

class ThrowingModel final : public RolloutModel {
 public:
  std::string name() const override { return "throwing"; }

 private:
  void DoRollout(const StateArray&, std::span<const float>, int, int, float, std::span<float>,
                 std::span<const double>) override {
    throw std::runtime_error("weights file truncated at byte 42");
  }
};

TEST(AdaptiveController, AFailingModelCommandsASafeStopCarryingItsMessage) {
  AdaptiveController controller(std::make_shared<ThrowingModel>(), SmallConfig());
  controller.SetScene(OneWaypoint());
  const auto& info = controller.Step({{0, 0, 0, 0, 0, 0}, 0}, 0.0);
  EXPECT_EQ(info.mode, ControllerMode::kSafeStop);
  EXPECT_EQ(info.reason, "rollout model failed: weights file truncated at byte 42");
  EXPECT_EQ(info.command[0], 0.0);
  EXPECT_EQ(info.command[1], 0.0);
  EXPECT_NE(info.BriefReport().find("weights file truncated"), std::string::npos);
}

// The controller is the loop RunNavigation used to spell out: OnlineAdapter + engine
// coefficients + ContactRecovery + Mppi, step for step, bit for bit.
// A controller that cannot plan (the model fails, or the odometry is not finite) brakes and
// stays stopped: standing still for stuck_time_s must not start the "stuck" back-off, which
// drives blind. Before, after 5 s of safe stop the recovery reversed at 0.6 m/s, every 5 s.
TEST(AdaptiveController, ASafeStopStaysStoppedAndNeverStartsTheStuckBackOff) {
  for (const bool nan_odometry : {false, true}) {
    const ControllerConfig config = SmallConfig();
    std::unique_ptr<AdaptiveController> controller =
        nan_odometry ? std::make_unique<AdaptiveController>(SmallBases(), config)
                     : std::make_unique<AdaptiveController>(std::make_shared<ThrowingModel>(), config);
    controller->SetScene(OneWaypoint());
    StateArray x{0, 0, 0, 0, 0, 0};
    if (nan_odometry) x[kPx] = std::nan("");
    const int steps = static_cast<int>(3 * config.recovery.stuck_time_s / config.mppi.dt_s);
    for (int step = 0; step < steps; ++step) {
      const ControllerStepInfo& info = controller->Step({x, 0}, 0.1 * step);
      ASSERT_EQ(info.mode, ControllerMode::kSafeStop) << "step " << step << " (nan odometry " << nan_odometry
                                                      << "): " << info.BriefReport();
      EXPECT_EQ(info.command[0], 0.0) << step;
    }
    EXPECT_EQ(controller->recovery().num_triggers(), 0) << nan_odometry;
  }
}

TEST(AdaptiveController, EqualsTheHandComposedLoop) {
  const auto bases = SmallBases(21);
  const std::vector<double> truth = {0.9, 0.2, -0.1};
  const Eigen::Vector3d prior(0.4, 0.3, 0.3);
  const ControllerConfig config = SmallConfig();
  AdaptiveController controller(bases, config, prior);
  controller.SetScene(OneWaypoint());

  RolloutEngineOptions eo = config.engine;
  eo.max_samples = config.mppi.num_samples;
  NeuralRolloutEngine engine(*bases, eo);
  adapt::OnlineAdapter adapter(bases, config.adaptation, prior);
  engine.SetCoefficients(std::vector<double>(prior.data(), prior.data() + 3));
  Mppi mppi(config.mppi, &engine, CriticSet::FromJson(config.critics));
  mppi.SetScene(OneWaypoint());
  ContactRecovery recovery(config.recovery, config.mppi.dt_s);

  StateArray x{0, 0, 0.2, 0, 0, 0}, previous = x;
  CommandArray previous_command{0, 0};
  double time = 0.0;
  for (int step = 0; step < 25; ++step) {
    const int contact = step == 12 ? 1 : 0;  // one bumper event: back-off and no adaptation
    if (step > 0 && contact == 0) {
      adapter.Update(previous, previous_command, config.mppi.dt_s, x);
      const auto& a = adapter.coefficients();
      engine.SetCoefficients(std::vector<double>(a.data(), a.data() + a.size()));
    }
    CommandArray expected{0, 0};
    const bool recovering = recovery.Update(x, contact, previous_command, &expected);
    if (recovering) {
      if (recovery.finished()) mppi.Reset(expected);
    } else {
      expected = mppi.Step(x).command;
    }
    const auto& info = controller.Step({x, contact}, time);
    ASSERT_EQ(info.command[0], expected[0]) << "step " << step;
    ASSERT_EQ(info.command[1], expected[1]) << "step " << step;
    EXPECT_EQ(info.adapted, step > 0 && contact == 0) << "step " << step;
    EXPECT_EQ(info.mode == ControllerMode::kRecovery, recovering) << "step " << step;
    for (int j = 0; j < 3; ++j) {
      EXPECT_EQ(info.coefficients[static_cast<std::size_t>(j)], adapter.coefficients()[j]) << "step " << step;
    }
    previous = x;
    previous_command = expected;
    x = PlantStep(*bases, truth, x, expected, config.mppi.dt_s);
    time += config.mppi.dt_s;  // accumulated: not exact multiples of 0.1, within 1 ns
  }
}

TEST(AdaptiveController, AdaptsTowardsTheTerrainItDrivesOn) {
  const auto bases = SmallBases(5);
  const std::vector<double> truth = {1.2, -0.3, 0.4};
  ControllerConfig config = SmallConfig();
  config.mppi.noise_std = {1.0, 1.0};
  config.adaptation.ridge_lambda = 1e-9;  // the paper's 1e-3 (raw units) dominates this small model's Gram
  config.adaptation.forgetting = 1.0;
  AdaptiveController controller(bases, config);
  PlanningScene scene;
  scene.waypoints = {{20.0, 5.0, 1.0}};
  controller.SetScene(scene);
  StateArray x{0, 0, 0, 0, 0, 0};
  for (int step = 0; step < 60; ++step) {
    const auto& info = controller.Step({x, 0}, 0.1 * step);
    x = PlantStep(*bases, truth, x, info.command, 0.1);
  }
  ASSERT_NE(controller.adapter(), nullptr);
  EXPECT_EQ(controller.adapter()->summary().status, adapt::AdaptStatus::kOk)
      << controller.adapter()->summary().BriefReport();
  // The plant is the model itself (no noise): the estimate reaches the truth.
  for (int j = 0; j < 3; ++j) EXPECT_NEAR(controller.coefficients()[static_cast<std::size_t>(j)], truth[j], 1e-3) << j;
}

// Across a gap in the odometry (a dropped message, a pause, a push by hand) the command
// that acted is unknown: such a transition, and a time stamp that does not advance, is
// skipped with its reason and α stays; the next regular transition is learned from again.
// Let through (adapt_max_gap_periods = 20), the same push drags α off the terrain.
TEST(AdaptiveController, GapsAndStampsThatDoNotAdvanceAreNotLearnedFrom) {
  const auto bases = SmallBases(5);
  const std::vector<double> truth = {1.2, -0.3, 0.4};
  const auto drive = [&](double max_gap_periods, std::vector<std::string>* reasons) {
    ControllerConfig config = SmallConfig();
    config.mppi.noise_std = {1.0, 1.0};
    config.adaptation.ridge_lambda = 1e-9;
    config.adaptation.forgetting = 1.0;
    config.adapt_max_gap_periods = max_gap_periods;
    AdaptiveController controller(bases, config);
    PlanningScene scene;
    scene.waypoints = {{20.0, 5.0, 1.0}};
    controller.SetScene(scene);
    StateArray x{0, 0, 0, 0, 0, 0};
    double t = 0.0;
    // One sample at time `t`, then the plant moves over `dt` under its command.
    const auto sample = [&](double dt) {
      const ControllerStepInfo& info = controller.Step({x, 0}, t);
      reasons->push_back(std::string(info.adaptation_error));
      const bool adapted = info.adapted;
      x = PlantStep(*bases, truth, x, info.command, dt);
      t += dt;
      return adapted;
    };
    for (int i = 0; i < 60; ++i) EXPECT_EQ(sample(0.1), i > 0) << i;
    EXPECT_TRUE(sample(0.15));
    EXPECT_TRUE(sample(1.0)) << "1.5 periods is still one transition (the default's edge): " << reasons->back();
    const std::vector<double> before(controller.coefficients().begin(), controller.coefficients().end());
    // That 1 s was a pause, and someone pushed the robot: 3 m forward, the heading turned by 1 rad.
    x[kPx] += 3.0;
    x[kPsi] += 1.0;
    const ControllerStepInfo& gap = controller.Step({x, 0}, t);
    reasons->push_back(std::string(gap.adaptation_error));
    const bool gap_adapted = gap.adapted;
    const std::vector<double> after(controller.coefficients().begin(), controller.coefficients().end());
    // The same time stamp again, then a NaN one: nothing to learn from either.
    const ControllerStepInfo& same = controller.Step({x, 0}, t);
    EXPECT_FALSE(same.adapted);
    EXPECT_NE(std::string(same.adaptation_error).find("transition skipped: time stamp"), std::string::npos)
        << same.adaptation_error;
    EXPECT_FALSE(controller.Step({x, 0}, std::nan("")).adapted);
    EXPECT_EQ(std::vector<double>(controller.coefficients().begin(), controller.coefficients().end()), after);
    // Regular transitions again (the first one's gap is from the NaN stamp).
    EXPECT_FALSE(sample(0.1));
    for (int i = 0; i < 3; ++i) EXPECT_TRUE(sample(0.1)) << i;
    return std::make_tuple(before, after, gap_adapted);
  };

  std::vector<std::string> reasons;
  const auto [before, after, gap_adapted] = drive(1.5, &reasons);
  EXPECT_FALSE(gap_adapted);
  EXPECT_EQ(after, before);  // bit for bit: the gap did not touch α
  const std::string& gap_reason = reasons[reasons.size() - 5];
  EXPECT_NE(gap_reason.find("transition skipped: odometry gap of 1 s > adapt_max_gap_periods 1.5 x 0.1 s"),
            std::string::npos)
      << gap_reason;
  for (int j = 0; j < 3; ++j) EXPECT_NEAR(after[static_cast<std::size_t>(j)], truth[j], 1e-3) << j;

  std::vector<std::string> lenient_reasons;
  const auto [lenient_before, lenient_after, lenient_adapted] = drive(20.0, &lenient_reasons);
  EXPECT_TRUE(lenient_adapted);
  EXPECT_EQ(lenient_before, before);  // the same drive up to the gap
  double moved = 0.0;
  for (int j = 0; j < 3; ++j) moved = std::max(moved, std::abs(lenient_after[static_cast<std::size_t>(j)] - truth[j]));
  EXPECT_GT(moved, 0.5) << "a push learned from must move α off the terrain";
}

TEST(ControllerConfigCheck, AdaptMaxGapPeriodsBelowOneOrNotFiniteIsRefusedNamingTheField) {
  for (double bad : {0.99, 0.0, -1.0, std::nan(""), std::numeric_limits<double>::infinity()}) {
    ControllerConfig config = SmallConfig();
    config.adapt_max_gap_periods = bad;
    std::string error;
    EXPECT_FALSE(config.IsValid(&error)) << bad;
    EXPECT_NE(error.find("adapt_max_gap_periods"), std::string::npos) << error;
  }
  ControllerConfig config = SmallConfig();
  config.adapt_max_gap_periods = 1.0;
  std::string error;
  EXPECT_TRUE(config.IsValid(&error)) << error;
}

// Any OnlineEstimator can replace the built-in one: here the Kalman filter of issue 14,
// which must track the terrain the robot drives on like the RLS does, and whose
// coefficients are the ones the controller plans with at every step.
TEST(AdaptiveController, PlansWithTheCoefficientsOfAnEstimatorItIsGiven) {
  const auto bases = SmallBases(5);
  const std::vector<double> truth = {1.2, -0.3, 0.4};
  ControllerConfig config = SmallConfig();
  config.mppi.noise_std = {1.0, 1.0};
  AdaptiveController controller(bases, config);
  adapt::KalmanOptions ko;
  ko.process_noise = 0.0;
  const Eigen::Vector3d prior(1.0 / 3, 1.0 / 3, 1.0 / 3);
  auto kalman = std::make_unique<adapt::KalmanEstimator>("fe-kalman", bases, ko, prior,
                                                         Eigen::Matrix3d::Identity() * 10.0,
                                                         adapt::Vector6d::Constant(1e-6));
  const adapt::KalmanEstimator* view = kalman.get();
  controller.SetEstimator(std::move(kalman));
  EXPECT_TRUE(controller.adapts());
  PlanningScene scene;
  scene.waypoints = {{20.0, 5.0, 1.0}};
  controller.SetScene(scene);
  StateArray x{0, 0, 0, 0, 0, 0};
  for (int step = 0; step < 60; ++step) {
    const auto& info = controller.Step({x, 0}, 0.1 * step);
    const Eigen::VectorXd a = view->coefficients();
    for (int j = 0; j < 3; ++j) ASSERT_EQ(info.coefficients[static_cast<std::size_t>(j)], a[j]) << "step " << step;
    EXPECT_EQ(info.adaptation, nullptr);
    x = PlantStep(*bases, truth, x, info.command, 0.1);
  }
  for (int j = 0; j < 3; ++j) EXPECT_NEAR(controller.coefficients()[static_cast<std::size_t>(j)], truth[j], 1e-2) << j;
  controller.Reset();
  for (int j = 0; j < 3; ++j) EXPECT_EQ(controller.coefficients()[static_cast<std::size_t>(j)], prior[j]) << j;

  // The wrong count, a null estimator, a model without coefficients: refused, named.
  const auto four = std::make_shared<const models::BasisSet>(test::RandomBasisSet(SmallFe(4), 9));
  auto wrong = std::make_unique<adapt::KalmanEstimator>("fe-kalman-4", four, ko, Eigen::Vector4d::Constant(0.25),
                                                        Eigen::Matrix4d::Identity(), adapt::Vector6d::Constant(1e-6));
  try {
    controller.SetEstimator(std::move(wrong));
    ADD_FAILURE() << "accepted 4 coefficients for k = 3";
  } catch (const OptionsError& e) {
    EXPECT_NE(std::string(e.what()).find("has 4 coefficients, the model has k = 3"), std::string::npos) << e.what();
  }
  EXPECT_THROW(controller.SetEstimator(nullptr), OptionsError);
  AdaptiveController unicycle(std::make_shared<UnicycleRollout>(), SmallConfig());
  EXPECT_THROW(unicycle.SetEstimator(std::make_unique<adapt::ZeroChangeEstimator>()), OptionsError);
}

TEST(AdaptiveController, ResetReplaysTheSameCommands) {
  AdaptiveController controller(SmallBases(), SmallConfig());
  controller.SetScene(OneWaypoint());
  const auto run = [&] {
    std::vector<double> out;
    StateArray x{0, 0, 0, 0, 0, 0};
    for (int step = 0; step < 8; ++step) {
      const auto& info = controller.Step({x, 0}, 0.1 * step);
      out.push_back(info.command[0]);
      out.push_back(info.command[1]);
      x[kPx] += 0.1 * info.command[0];
      x[kVx] = info.command[0] * 0.9;
    }
    return out;
  };
  const auto first = run();
  controller.Reset();
  for (double a : controller.coefficients()) EXPECT_EQ(a, 1.0 / 3.0);
  EXPECT_EQ(run(), first);
}

TEST(AdaptiveController, NeuralOdeHasNoCoefficientsAndRefusesAPrior) {
  models::ModelConfig c = SmallFe(1);
  c.kind = models::ModelKind::kNeuralOde;
  const auto node = std::make_shared<const models::BasisSet>(test::RandomBasisSet(c, 3));
  AdaptiveController controller(node, SmallConfig());
  EXPECT_FALSE(controller.adapts());
  EXPECT_TRUE(controller.coefficients().empty());
  EXPECT_THROW(AdaptiveController(node, SmallConfig(), Eigen::VectorXd::Ones(1)), OptionsError);
  controller.SetScene(OneWaypoint());
  const auto& info = controller.Step({{0, 0, 0, 0, 0, 0}, 0}, 0.0);
  EXPECT_EQ(info.mode, ControllerMode::kMppi);
  EXPECT_EQ(info.adaptation, nullptr);
}

// The case: K above the engine's capacity. The reason names the limit, not "threw".
TEST(AdaptiveController, MppiReportsWhyTheEngineRefusedABatch) {
  const auto bases = SmallBases();
  RolloutEngineOptions eo;
  eo.num_threads = 1;
  eo.max_samples = 16;
  NeuralRolloutEngine engine(*bases, eo);
  MppiOptions o = SmallConfig().mppi;  // K = 32
  Mppi mppi(o, &engine, CriticSet::FromJson(CriticSet::DefaultConfig()));
  mppi.SetScene(OneWaypoint());
  const MppiStepInfo info = mppi.Step({0, 0, 0, 0, 0, 0});
  EXPECT_EQ(info.status, MppiStatus::kSafeStop);
  EXPECT_NE(info.reason.find("num_samples = 32 exceeds max_samples = 16"), std::string_view::npos) << info.reason;
  EXPECT_NE(info.reason.find("fe-engine"), std::string_view::npos) << info.reason;
}

// Coefficients passed with a call are used for that call only, identically to set ones.
TEST(RolloutModel, CoefficientsPassedWithACallEqualSetOnesAndDoNotStick) {
  const auto bases = SmallBases(9);
  const std::vector<double> alpha = {0.7, -0.2, 0.4};
  const auto controls = test::RandomControls(6, 7, 5);
  const StateArray x0{1, 2, 0.3, 1.0, 0.1, 0.0};
  RolloutEngineOptions eo;
  eo.num_threads = 2;
  eo.max_samples = 6;
  NeuralRolloutEngine engine(*bases, eo);
  ReferenceNeuralRollout reference(*bases);
  for (RolloutModel* model : {static_cast<RolloutModel*>(&engine), static_cast<RolloutModel*>(&reference)}) {
    std::vector<float> passed(6 * 8 * 6), plain(passed.size()), set(passed.size());
    model->Rollout(x0, controls, 6, 7, 0.1f, passed, alpha);
    model->Rollout(x0, controls, 6, 7, 0.1f, plain);  // back to the model's own (1/k)
    if (model == &engine) engine.SetCoefficients(alpha); else reference.SetCoefficients(alpha);
    model->Rollout(x0, controls, 6, 7, 0.1f, set);
    EXPECT_EQ(passed, set) << model->name();
    EXPECT_NE(passed, plain) << model->name();
    EXPECT_EQ(model->num_coefficients(), 3);
    try {
      model->Rollout(x0, controls, 6, 7, 0.1f, set, std::vector<double>{1.0, 2.0});
      ADD_FAILURE() << "no error";
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find("2 coefficients given, the model takes 3"), std::string::npos) << e.what();
    }
  }
  // One checked entry point: every model names itself and the broken rule.
  UnicycleRollout unicycle;
  std::vector<float> states(6 * 8 * 6);
  try {
    unicycle.Rollout(x0, controls, 6, 7, 0.0f, states);
    FAIL() << "no error";
  } catch (const std::invalid_argument& e) {
    EXPECT_EQ(std::string(e.what()).rfind("unicycle: Rollout: dt = ", 0), 0u) << e.what();
  }
  EXPECT_THROW(unicycle.Rollout(x0, controls, 6, 7, 0.1f, states, alpha), std::invalid_argument);  // takes none
}

}  // namespace
}  // namespace terrafe::control
