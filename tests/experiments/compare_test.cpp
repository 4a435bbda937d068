// `terrafe compare` (issue 14) end to end on tiny generated streams with known answers,
// and its bad inputs.
#include "terrafe/experiments/compare.h"
#include "rollout_test_support.h"
#include "test_support.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <memory>

#include <gtest/gtest.h>

#include "terrafe/core/error.h"
#include "terrafe/core/file_io.h"
#include "terrafe/core/rng.h"
#include "terrafe/models/node_gradient.h"

namespace terrafe::experiments {
namespace {

namespace fs = std::filesystem;

std::shared_ptr<const models::BasisSet> Shared(models::BasisSet b) {
  return std::make_shared<const models::BasisSet>(std::move(b));
}

// One run: `first` steps of terrain "a" (vehicle gain 2) then `second` of "b" (gain 0.6),
// one unbroken chain, as a log split at a trigger.
std::vector<data::TransitionSet> SwitchingRun(int first, int second) {
  const auto a = testing::GeneratedLog(testing::VehicleNode(2.0f), {first + second}, "a").front();
  const auto gen_b = testing::VehicleNode(0.6f);
  data::TransitionSet sa, sb;
  sa.source = sb.source = "run";
  sa.scene = "a";
  sb.scene = "b";
  StateArray x = a.transitions.front().state;
  for (int i = 0; i < first + second; ++i) {
    data::Transition t = a.transitions[static_cast<std::size_t>(i)];
    t.state = x;
    const auto& gen = i < first ? testing::VehicleNode(2.0f) : gen_b;
    const auto dx = gen.Increments(models::ToModelBatch({t}))[0];
    for (int c = 0; c < kStateDim; ++c) t.delta[c] = dx(0, c);
    x = ApplyBodyFrameDelta(x, t.delta);
    (i < first ? sa : sb).transitions.push_back(t);
  }
  sa.start_time = sa.transitions.front().time;
  sa.end_time = sb.start_time = sb.transitions.front().time;
  sb.end_time = sb.transitions.back().time + sb.transitions.back().dt;
  return {sa, sb};
}

CompareOptions SmallOptions() {
  CompareOptions o;
  o.ridge_lambda = 1e-9;  // the generators are in the FE's span: no shrinkage wanted
  o.horizons_s = {1.0, 2.0};
  o.kstep_every_s = 3.0;
  o.recovery.settle_s = 3.0;
  o.after_switch_s = 2.0;
  return o;
}

CompareModels Models() {
  return {"0", Shared(testing::VehicleFe(2.0f)), Shared(testing::VehicleNode(2.0f)), Shared(testing::VehicleFe(2.0f))};
}

TEST(Compare, TheGeneratingModelHasZeroErrorOneStepAndKStep) {
  const auto sets = testing::GeneratedLog(testing::VehicleNode(2.0f), {150}, "a");
  auto options = SmallOptions();
  options.methods = {"node", "fe-offline", "zero-change"};
  const auto streams = MakeCompareStreams(sets);
  ASSERT_EQ(streams.size(), 1u);
  EXPECT_EQ(streams[0].name, "a");
  const auto result = RunCompare({Models()}, streams, sets, options);
  ASSERT_EQ(result.rows.size(), 3u);
  const auto& node = result.rows[0];
  EXPECT_EQ(node.method, "node");
  EXPECT_EQ(node.transitions, 150);
  EXPECT_EQ(node.one_step_mse, 0.0);  // the same network on the same inputs
  EXPECT_GT(node.origins, 0);
  EXPECT_EQ(node.position_m[1], 0.0);
  EXPECT_EQ(node.heading_rad[1], 0.0);
  EXPECT_EQ(node.accumulated[1], 0.0);
  EXPECT_EQ(node.state_size, 0);
  // The offline solve finds α = (1, 0) (the generator is basis 0).
  EXPECT_LT(result.rows[1].one_step_mse, 1e-12);
  // Zero change is wrong while the vehicle accelerates.
  EXPECT_GT(result.rows[2].one_step_mse, 1e-4);
  EXPECT_GT(result.rows[2].position_m[1], result.rows[2].position_m[0]);
}

TEST(Compare, AdaptiveMethodsTrackASwitchAndTheBayesianOnesAreCalibrated) {
  const auto sets = SwitchingRun(150, 150);
  auto options = SmallOptions();
  const auto streams = MakeCompareStreams(sets);
  ASSERT_EQ(streams.size(), 1u);
  EXPECT_EQ(streams[0].name, "run");  // two scenes: named by the run
  CompareModels second = Models();
  second.seed = "1";
  const auto result = RunCompare({Models(), second}, streams, sets, options);
  // 3 seedless methods once, the 10 others once per seed.
  ASSERT_EQ(result.rows.size(), 3u + 10u * 2u);
  ASSERT_EQ(result.switch_times.size(), 1u);
  ASSERT_EQ(result.switch_times[0].size(), 1u);
  EXPECT_NEAR(result.switch_times[0][0], sets[1].start_time, 1e-12);
  auto row = [&](const std::string& m) -> const CompareRow& {
    for (const auto& r : result.rows) {
      if (r.method == m) return r;
    }
    throw std::runtime_error("no row " + m);
  };
  // The offline fit is the best fixed α in-sample (ridge toward the prior): never worse.
  EXPECT_LE(row("fe-offline").one_step_mse, row("fe-prior").one_step_mse);
  // Adaptation follows the switch: far below the fixed prior, and it recovers.
  for (const std::string m : {"fe-rls", "fe-window", "fe-bayes", "fe-kalman", "fe-rls+cd", "nf-rls"}) {
    EXPECT_LT(row(m).one_step_mse, 0.5 * row("fe-prior").one_step_mse) << m;
    EXPECT_EQ(row(m).switches, 1) << m;
    EXPECT_EQ(row(m).never_recovered, 0) << m;
    EXPECT_TRUE(std::isfinite(row(m).mean_recovery_s)) << m;
    EXPECT_GT(row(m).state_size, 0) << m;
  }
  for (const auto& r : result.rows) {
    for (std::size_t h = 1; h < r.accumulated.size(); ++h) EXPECT_GE(r.accumulated[h], r.accumulated[h - 1]) << r.method;
  }
  // Calibration rows: fe-kalman and fe-bayes, per seed, all and after the switch.
  EXPECT_EQ(result.calibration.size(), 2u * 2u * 2u);
  for (const auto& c : result.calibration) {
    EXPECT_TRUE(c.method == "fe-bayes" || c.method == "fe-kalman") << c.method;
    EXPECT_GT(c.transitions, 0);
    EXPECT_GE(c.joint90, c.joint50);
    EXPECT_GE(c.marginal90, c.marginal50);
  }

  const fs::path dir = terrafe::testing::TempRoot() / "compare-results";
  fs::remove_all(dir);
  WriteCompareResults(dir, result);
  const std::string csv = ReadFile(dir / "compare.csv");
  EXPECT_EQ(std::count(csv.begin(), csv.end(), '\n'), 1 + static_cast<long>(result.rows.size()));
  EXPECT_EQ(csv.rfind("stream,method,seed,transitions,one_step_mse,pos_m_1s,heading_rad_1s,acc_mse_1s", 0), 0u);
  const std::string md = ReadFile(dir / "compare.md");
  EXPECT_NE(md.find("| fe-bayes | 2 |"), std::string::npos) << md;
  EXPECT_NE(md.find("| zero-change | 1 |"), std::string::npos) << md;
  EXPECT_TRUE(fs::exists(dir / "calibration.csv"));
  EXPECT_TRUE(fs::exists(dir / "trace.csv"));
}

TEST(Compare, RolloutRefitTracksASwitchAndIsRecordedOnlyWhenItRuns) {
  const auto sets = SwitchingRun(150, 150);
  auto options = SmallOptions();
  options.methods = {"fe-prior", "fe-window", "fe-rollout"};
  options.rollout.horizon_steps = 10;
  const auto result = RunCompare({Models()}, MakeCompareStreams(sets), sets, options);
  ASSERT_EQ(result.rows.size(), 3u);
  const auto& prior = result.rows[0];
  const auto& rollout = result.rows[2];
  EXPECT_EQ(rollout.method, "fe-rollout");
  EXPECT_EQ(rollout.transitions, result.rows[1].transitions);
  EXPECT_LT(rollout.one_step_mse, 0.5 * prior.one_step_mse);
  EXPECT_EQ(rollout.switches, 1);
  EXPECT_EQ(rollout.never_recovered, 0);
  EXPECT_GT(rollout.state_size, result.rows[1].state_size);  // the window LS and its transitions
  for (double a : rollout.accumulated) EXPECT_TRUE(std::isfinite(a));
  // The default set leaves it out, and its options enter the record only when it runs, so
  // earlier compare and reproduce records keep their hashes.
  EXPECT_EQ(std::count(DefaultCompareMethods().begin(), DefaultCompareMethods().end(), "fe-rollout"), 0);
  EXPECT_FALSE(CompareOptionsJson(CompareOptions{}).contains("rollout"));
  EXPECT_EQ(CompareOptionsJson(options).at("rollout").at("horizon_steps"), 10);
  options.rollout.refit_every = 0;
  EXPECT_THROW(RunCompare({Models()}, MakeCompareStreams(sets), sets, options), OptionsError);
}

TEST(Compare, KalmanWithoutProcessNoiseIsExactlyTheBayesPosteriorWithoutForgetting) {
  // Same prior (α0, P0) and noise model: the Kalman filter with Q = 0 is the exact posterior.
  const auto sets = SwitchingRun(80, 80);
  auto options = SmallOptions();
  options.ridge_lambda = 1e-3;
  options.methods = {"fe-bayes", "fe-kalman"};
  options.bayes_forgetting = 1.0;
  options.kalman_process_fraction = 0.0;
  const auto result = RunCompare({Models()}, MakeCompareStreams(sets), sets, options);
  ASSERT_EQ(result.rows.size(), 2u);
  const auto& bayes = result.rows[0];
  const auto& kalman = result.rows[1];
  EXPECT_NEAR(kalman.one_step_mse, bayes.one_step_mse, 1e-9 * bayes.one_step_mse);
  EXPECT_NEAR(kalman.position_m.back(), bayes.position_m.back(), 1e-6 * (1.0 + bayes.position_m.back()));
  ASSERT_EQ(result.calibration.size(), 4u);
  EXPECT_EQ(result.calibration[0].joint90, result.calibration[2].joint90);
  EXPECT_NEAR(result.calibration[0].nll, result.calibration[2].nll, 1e-6 * std::abs(result.calibration[0].nll));
}

// A small ALPaCA model (random features, m = 4) for the plumbing tests.
std::shared_ptr<const models::AlpacaModel> SmallAlpaca() {
  Rng rng(5);
  models::AlpacaModel m;
  m.hidden = {8};
  m.feature_dim = 4;
  m.features.activation = m.activation;
  int in = 8;
  for (int width : {8, 4}) {
    models::DenseLayer layer;
    layer.weight = models::RowMatrixXf::Zero(width, in);
    layer.bias = Eigen::VectorXf::Zero(width);
    for (int r = 0; r < width; ++r) {
      for (int c = 0; c < in; ++c) layer.weight(r, c) = static_cast<float>(rng.Normal(0.0, 0.5));
    }
    m.features.layers.push_back(layer);
    in = width;
  }
  m.prior_mean = Eigen::MatrixXd::Zero(4, 6);
  m.prior_precision = Eigen::MatrixXd::Identity(4, 4);
  m.noise_variance = adapt::Vector6d::Constant(1e-4);
  return std::make_shared<const models::AlpacaModel>(m);
}

TEST(Compare, AlpacaIsCalibratedAndMamlReportsItsUpdateCostAndState) {
  const auto sets = SwitchingRun(120, 120);
  auto options = SmallOptions();
  options.methods = {"zero-change", "alpaca", "maml"};
  options.alpaca_forgetting = 1.0;
  CompareModels models = Models();
  models.alpaca = SmallAlpaca();
  models::MamlSettings settings;
  settings.inner_steps = 2;
  settings.inner_lr = 1e-3;
  settings.window = 10;
  models.maml = std::make_shared<const models::MamlModel>(
      models::MamlModel{models::RuntimeModel{{}, {}, testing::VehicleNode(2.0f)}, settings});
  const auto streams = MakeCompareStreams(sets);
  const auto result = RunCompare({models}, streams, sets, options);
  ASSERT_EQ(result.rows.size(), 3u);
  const auto& alpaca = result.rows[1];
  const auto& maml = result.rows[2];
  EXPECT_EQ(alpaca.method, "alpaca");
  EXPECT_EQ(alpaca.state_size, 4 * 5 / 2 + 6 * 4);
  EXPECT_TRUE(std::isfinite(alpaca.one_step_mse));
  EXPECT_EQ(maml.method, "maml");
  EXPECT_GT(maml.update_us_median, 0.0);
  EXPECT_GE(maml.update_us_p99, maml.update_us_median);
  const long params = models::FlattenMlp(testing::VehicleNode(2.0f).bases()[0]).size();
  EXPECT_EQ(maml.state_size, params + 10 * 15);
  // Calibration rows for alpaca only (all, after the switch), none for maml.
  int alpaca_rows = 0;
  for (const auto& c : result.calibration) {
    EXPECT_EQ(c.method, "alpaca");
    ++alpaca_rows;
    EXPECT_GT(c.transitions, 0);
    EXPECT_GE(c.marginal90, c.marginal50);
  }
  EXPECT_EQ(alpaca_rows, 2);
  // --maml-steps / --maml-window override what the model was trained with.
  options.methods = {"maml"};
  options.maml_window = 3;
  const auto small = RunCompare({models}, streams, sets, options);
  EXPECT_EQ(small.rows[0].state_size, params + 3 * 15);
  // --maml-steps 0: the initialisation itself, here the generator of the first terrain.
  options.maml_inner_steps = 0;
  options.score_from_s = sets[1].start_time;  // score the second terrain only
  CompareOptions node_options = options;
  node_options.methods = {"node"};
  // (MAML evaluates θ0 in double, the static NODE in float.)
  const double maml0 = RunCompare({models}, streams, sets, options).rows[0].one_step_mse;
  const double node = RunCompare({models}, streams, sets, node_options).rows[0].one_step_mse;
  EXPECT_GT(node, 0.0);
  EXPECT_NEAR(maml0, node, 1e-4 * node);
  // Without the models: a clear error naming the flag.
  CompareModels none = Models();
  for (const std::string m : {"alpaca", "maml"}) {
    try {
      MakeCompareEstimator(m, none, sets, streams[0], options);
      ADD_FAILURE() << m << " ran without its model";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("--" + m), std::string::npos) << e.what();
    }
  }
  // The default methods leave the meta-learned ones out (they need models of their own).
  EXPECT_EQ(std::count(DefaultCompareMethods().begin(), DefaultCompareMethods().end(), "alpaca"), 0);
}

TEST(Compare, BadInputsAreClearErrors) {
  const auto sets = testing::GeneratedLog(testing::VehicleNode(2.0f), {60}, "a");
  const auto streams = MakeCompareStreams(sets);
  auto options = SmallOptions();
  options.methods = {"fe-rls", "bogus"};
  try {
    RunCompare({Models()}, streams, sets, options);
    FAIL() << "no error";
  } catch (const OptionsError& e) {
    EXPECT_NE(std::string(e.what()).find("unknown method 'bogus' (known: zero-change, unicycle"), std::string::npos)
        << e.what();
  }
  options.methods = {"fe-rls"};
  EXPECT_THROW(RunCompare({Models()}, {}, sets, options), Error);  // no stream
  // A method without its models names the method and what it needs.
  CompareModels none{"0", nullptr, nullptr, nullptr};
  try {
    RunCompare({none}, streams, sets, options);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("method 'fe-rls' needs fe bases"), std::string::npos) << e.what();
  }
  // A NODE given where an FE is needed.
  CompareModels swapped = Models();
  swapped.fe = swapped.node;
  EXPECT_THROW(RunCompare({swapped}, streams, sets, options), Error);
  // No prior data for an FE method.
  EXPECT_THROW(RunCompare({Models()}, streams, {}, options), Error);
  // Nothing to score.
  options.score_from_s = 1e6;
  try {
    RunCompare({Models()}, streams, sets, options);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("stream 'a' has no transition at or after"), std::string::npos) << e.what();
  }
}

// Fixed methods (fe-prior, unicycle, fe-offline) have nothing to recover: "does not adapt",
// not a recovery of 0.00 s. Without prior data the model's stored prior serves the methods
// that need only its mean; those that need its spread and noise model are refused.
TEST(Compare, FixedMethodsDoNotAdaptAndAStoredPriorServesTheMeanOnlyMethods) {
  const auto sets = SwitchingRun(150, 150);
  const auto streams = MakeCompareStreams(sets);
  auto options = SmallOptions();
  options.methods = {"unicycle", "fe-prior", "fe-offline", "fe-rls"};
  CompareModels models = Models();
  models.fe_prior = Eigen::VectorXd::Ones(models.fe->num_bases());
  const auto result = RunCompare({models}, streams, {}, options);
  ASSERT_EQ(result.rows.size(), 4u);
  for (const auto& r : result.rows) {
    EXPECT_EQ(r.switches, 1) << r.method;
    EXPECT_EQ(r.adapts, r.method == "fe-rls") << r.method;
    EXPECT_EQ(std::isnan(r.mean_recovery_s), r.method != "fe-rls") << r.method;
    EXPECT_EQ(r.never_recovered, 0) << r.method;
  }
  const std::string md = FormatCompareTables(result);
  for (const std::string m : {"unicycle", "fe-prior", "fe-offline"}) {
    const auto line = md.substr(md.find("| " + m + " |"));
    EXPECT_NE(line.substr(0, line.find('\n')).find("| does not adapt | - |"), std::string::npos) << line;
  }
  const auto rls = md.substr(md.find("| fe-rls |"));
  EXPECT_EQ(rls.substr(0, rls.find('\n')).find("does not adapt"), std::string::npos);
  options.methods = {"fe-bayes"};
  try {
    RunCompare({models}, streams, {}, options);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("needs the prior's spread and noise model"), std::string::npos) << e.what();
  }
  options.methods = {"fe-prior"};
  try {
    RunCompare({Models()}, streams, {}, options);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("method 'fe-prior' needs a prior"), std::string::npos) << e.what();
  }
}

// fe-rollout is asked for by name only: never among the default methods, models or not.
TEST(Compare, RolloutRefitIsNeverADefaultMethod) {
  CompareCommand command;
  command.fe = {"fe"};
  command.node = {"node"};
  const auto methods = CompareMethodsWithModels(command, nullptr);
  EXPECT_EQ(std::count(methods.begin(), methods.end(), "fe-rollout"), 0);
  EXPECT_EQ(std::count(methods.begin(), methods.end(), "fe-rls"), 1);
}

}  // namespace
}  // namespace terrafe::experiments
