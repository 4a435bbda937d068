// The multi-step training loss (TrainerOptions::loss): chains, the H = 1 identity with the
// one-step loss, gradients, truncated back-propagation, training, determinism, resume and
// the recorded configuration.
#include <cmath>
#include <filesystem>

#include "test_support.h"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "multistep_loss.h"
#include "terrafe/adapt/rollout_fit.h"
#include "terrafe/core/body_frame.h"
#include "terrafe/core/file_io.h"
#include "terrafe/core/rng.h"
#include "terrafe/models/checkpoint.h"
#include "terrafe/train/checkpoint_io.h"
#include "terrafe/train/metrics_csv.h"
#include "terrafe/train/trainer.h"
#include "torch_networks.h"

namespace terrafe::train {
namespace {

namespace fs = std::filesystem;
using models::torch_impl::BasisNetwork;

// One chain of n transitions of a first-order vehicle (velocity lag with gain a toward
// slowly varying commands, lateral damping b), integrated finely in double, pose kept:
// transition i + 1 starts where i ended.
std::vector<data::Transition> Chain(double a, double b, int n, std::uint64_t seed, double t0 = 0.0) {
  Rng rng(seed);
  auto field = [&](const StateArray& x, const CommandArray& u) {
    StateArray d{};
    d[kPx] = std::cos(x[kPsi]) * x[kVx] - std::sin(x[kPsi]) * x[kVy];
    d[kPy] = std::sin(x[kPsi]) * x[kVx] + std::cos(x[kPsi]) * x[kVy];
    d[kPsi] = x[kWz];
    d[kVx] = a * (u[kVCmd] - x[kVx]) + x[kVy] * x[kWz];
    d[kVy] = -b * x[kVy] - x[kVx] * x[kWz] + 0.2 * x[kVx] * u[kWCmd];
    d[kWz] = a * (u[kWCmd] - x[kWz]);
    return d;
  };
  std::vector<data::Transition> out;
  StateArray x{1.0, -2.0, 0.3, 1.0, 0.0, 0.0};
  CommandArray u{1.5, 0.0};
  double time = t0;
  for (int i = 0; i < n; ++i) {
    u[kVCmd] = std::clamp(u[kVCmd] + rng.Uniform(-0.3, 0.3), 0.0, 3.0);
    u[kWCmd] = std::clamp(u[kWCmd] + rng.Uniform(-0.3, 0.3), -1.0, 1.0);
    const double dt = rng.Uniform(0.09, 0.11);
    StateArray y = x;
    const int substeps = 10;
    const double h = dt / substeps;
    auto add = [](const StateArray& p, const StateArray& q, double c) {
      StateArray r;
      for (int k = 0; k < kStateDim; ++k) r[k] = p[k] + c * q[k];
      return r;
    };
    for (int s = 0; s < substeps; ++s) {
      const auto k1 = field(y, u), k2 = field(add(y, k1, h / 2), u), k3 = field(add(y, k2, h / 2), u),
                 k4 = field(add(y, k3, h), u);
      for (int k = 0; k < kStateDim; ++k) y[k] += h / 6 * (k1[k] + 2 * k2[k] + 2 * k3[k] + k4[k]);
    }
    data::Transition t;
    t.time = time;
    t.state = x;
    t.command = u;
    t.dt = dt;
    t.delta = BodyFrameDelta(x, y);
    out.push_back(t);
    x = ApplyBodyFrameDelta(x, t.delta);  // exactly the chain condition
    time += dt;
  }
  return out;
}

TEST(MultiStepLoss, ChainWindowStartsStopAtBreaks) {
  auto transitions = Chain(1.5, 2.0, 12, 1);
  const auto second = Chain(1.5, 2.0, 6, 2, 100.0);  // a gap in time and state
  transitions.insert(transitions.end(), second.begin(), second.end());
  const auto starts = adapt::ChainWindowStarts(transitions, 5);
  std::vector<std::size_t> expected{0, 1, 2, 3, 4, 5, 6, 7, 12, 13};
  EXPECT_EQ(starts, expected);
  EXPECT_EQ(adapt::ChainWindowStarts(transitions, 1).size(), transitions.size());
  EXPECT_TRUE(adapt::ChainWindowStarts(transitions, 13).empty());
  EXPECT_EQ(adapt::ChainWindowStarts(transitions, 12), std::vector<std::size_t>{0});
  // A state off the chain by more than the tolerance breaks it on both sides (2 -> 3 and 3 -> 4).
  transitions[3].state[kVx] += 1e-3;
  EXPECT_EQ(adapt::ChainWindowStarts(transitions, 5), (std::vector<std::size_t>{4, 5, 6, 7, 12, 13}));
}

TEST(MultiStepLoss, HorizonScheduleGrowsLinearlyFromOneToH) {
  LossOptions loss;
  loss.horizon_steps = 10;
  EXPECT_EQ(loss.HorizonAt(1), 10);
  loss.horizon_schedule_steps = 90;
  EXPECT_EQ(loss.HorizonAt(1), 1);
  EXPECT_EQ(loss.HorizonAt(10), 2);
  EXPECT_EQ(loss.HorizonAt(45), 5);
  EXPECT_EQ(loss.HorizonAt(89), 9);
  EXPECT_EQ(loss.HorizonAt(90), 10);
  EXPECT_EQ(loss.HorizonAt(1000), 10);
}

// The packed windows and the one-step batch of the same transitions, for one function.
struct Fixture {
  models::ModelConfig config;
  std::vector<data::Transition> chain = Chain(1.5, 2.0, 40, 3);
  Fixture() {
    config.num_bases = 3;
    config.hidden = {16, 16};
  }
};

TEST(MultiStepLoss, OneStepHorizonEqualsTheOneStepLoss) {
  Fixture fx;
  torch::manual_seed(4);
  BasisNetwork net(fx.config);
  const auto windows = PackWindows(fx.chain, 1);
  ASSERT_EQ(windows.size(), 40);
  const auto alpha = torch::tensor({0.7f, -0.2f, 1.1f}).reshape({1, 3});
  LossOptions loss;
  for (const auto weights : {std::array<double, 6>{1, 1, 1, 1, 1, 1}, std::array<double, 6>{2, 0.5, 1, 0, 3, 1}}) {
    loss.component_weights = weights;
    const auto multi = MultiStepLoss(net, alpha, windows.start_velocity.unsqueeze(0), windows.steps.unsqueeze(0), 1, 0,
                                     ComponentWeights(loss));
    // The one-step loss on the same transitions: increments from [0, 0, 0, v], targets the logged deltas.
    auto s = torch::zeros({40, 6});
    s.slice(1, 3, 6).copy_(windows.start_velocity);
    const auto g = net->Increments(s, windows.steps.select(1, 0).slice(1, 0, 2), windows.steps.select(1, 0).select(1, 2));
    const auto prediction = models::torch_impl::CombineBases(alpha, g.unsqueeze(1)).squeeze(0);
    std::vector<float> delta;
    for (const auto& t : fx.chain) delta.insert(delta.end(), t.delta.begin(), t.delta.end());
    const auto target = torch::tensor(delta).reshape({40, 6});
    const auto one = OneStepLoss(prediction, target, loss);
    EXPECT_NEAR(multi.item<double>(), one.item<double>(), 1e-6 * one.item<double>()) << weights[0];
    EXPECT_GT(one.item<double>(), 1e-4);  // not trivially zero
  }
  // All-unit weights are torch::mse_loss itself.
  const auto x = torch::randn({5, 6}), y = torch::randn({5, 6});
  EXPECT_EQ(OneStepLoss(x, y, LossOptions{}).item<float>(), torch::mse_loss(x, y).item<float>());
}

TEST(MultiStepLoss, GradientsAreFiniteAndTruncationKeepsTheLossChangesTheGradient) {
  Fixture fx;
  torch::manual_seed(5);
  BasisNetwork net(fx.config);
  const auto windows = PackWindows(fx.chain, 20);
  ASSERT_EQ(windows.size(), 21);
  const auto v0 = windows.start_velocity.reshape({3, 7, 3});
  const auto steps = windows.steps.reshape({3, 7, 20, 9});
  const auto alpha = torch::tensor({0.5f, 0.3f, 0.2f, 1.0f, 0.0f, 0.0f, 0.2f, 0.2f, 0.6f}).reshape({3, 3});
  const auto weights = ComponentWeights(LossOptions{});
  auto gradient = [&](int backprop) {
    net->zero_grad();
    const auto loss = MultiStepLoss(net, alpha, v0, steps, 20, backprop, weights);
    loss.backward();
    std::vector<torch::Tensor> grads;
    for (const auto& p : net->parameters()) grads.push_back(p.grad().clone());
    return std::make_pair(loss.item<double>(), grads);
  };
  const auto [full_loss, full] = gradient(0);
  const auto [same_loss, same] = gradient(20);  // truncating every 20 steps of a 20-step window: no truncation
  const auto [cut_loss, cut] = gradient(5);
  EXPECT_TRUE(std::isfinite(full_loss));
  EXPECT_EQ(full_loss, same_loss);
  EXPECT_EQ(full_loss, cut_loss);  // truncation changes the gradient only
  double difference = 0.0, norm = 0.0;
  for (std::size_t i = 0; i < full.size(); ++i) {
    EXPECT_TRUE(torch::isfinite(full[i]).all().item<bool>());
    EXPECT_TRUE(torch::equal(full[i], same[i]));
    difference += (full[i] - cut[i]).square().sum().item<double>();
    norm += full[i].square().sum().item<double>();
  }
  EXPECT_GT(norm, 0.0);
  EXPECT_GT(difference, 1e-8 * norm);
  // A neural ODE: α undefined = the network itself.
  models::ModelConfig node_config = fx.config;
  node_config.kind = models::ModelKind::kNeuralOde;
  node_config.num_bases = 1;
  BasisNetwork node(node_config);
  torch::Tensor rollout;
  const auto node_loss = MultiStepLoss(node, torch::Tensor(), v0, steps, 20, 0, weights, &rollout);
  EXPECT_TRUE(std::isfinite(node_loss.item<double>()));
  EXPECT_EQ(rollout.sizes().vec(), (std::vector<int64_t>{3, 7, 20, 6}));
}

TEST(MultiStepLoss, ExactModelHasZeroLossOverTheHorizon) {
  // A chain generated by a neural ODE of the same architecture is reproduced exactly
  // (to float rounding) by that network, so the 15-step loss is ~0 and the rollout of a
  // perturbed network is not.
  models::ModelConfig config;
  config.kind = models::ModelKind::kNeuralOde;
  config.num_bases = 1;
  config.hidden = {16};
  torch::manual_seed(6);
  BasisNetwork net(config);
  const auto exported = models::torch_impl::Export(net);
  std::vector<data::Transition> chain;
  StateArray x{0.5, 0.2, 0.1, 1.0, 0.1, 0.2};
  for (int i = 0; i < 30; ++i) {
    data::Transition t;
    t.time = 0.1 * i;
    t.state = x;
    t.command = {1.0 + 0.3 * std::sin(0.2 * i), 0.4 * std::cos(0.3 * i)};
    t.dt = 0.1;
    models::ModelBatch batch;
    batch.states = models::StateBatch::Zero(1, kStateDim);
    const auto s = ModelFrameState(x);
    for (int c = 0; c < kStateDim; ++c) batch.states(0, c) = s[c];
    batch.commands.resize(1, kCommandDim);
    batch.commands << t.command[0], t.command[1];
    batch.dt = Eigen::VectorXd::Constant(1, t.dt);
    const auto dx = exported.Increments(batch)[0];
    for (int c = 0; c < kStateDim; ++c) t.delta[c] = dx(0, c);
    x = ApplyBodyFrameDelta(x, t.delta);
    chain.push_back(t);
  }
  const auto windows = PackWindows(chain, 15);
  ASSERT_EQ(windows.size(), 16);
  const auto v0 = windows.start_velocity.unsqueeze(0), steps = windows.steps.unsqueeze(0);
  const auto weights = ComponentWeights(LossOptions{});
  const double exact = MultiStepLoss(net, torch::Tensor(), v0, steps, 15, 0, weights).item<double>();
  EXPECT_LT(exact, 1e-9);
  {
    torch::NoGradGuard no_grad;
    net->biases.back().add_(0.05);
  }
  EXPECT_GT(MultiStepLoss(net, torch::Tensor(), v0, steps, 15, 0, weights).item<double>(), 1e3 * exact + 1e-6);
}

class MultiStepTraining : public ::testing::Test {
 protected:
  void SetUp() override {
    out_ = terrafe::testing::TempRoot() /
           ("terrafe_multistep_" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
    fs::remove_all(out_);
    int seed = 10;
    for (double a : {0.8, 2.5}) {
      for (double b : {1.0, 4.0}) {
        SceneData scene;
        scene.scene = "a" + std::to_string(a) + "_b" + std::to_string(b);
        scene.train = Chain(a, b, 300, ++seed);
        scene.test = Chain(a, b, 100, ++seed, 1000.0);
        scenes_.push_back(scene);
      }
    }
    eval_.push_back({"heldout", "interpolation", Chain(1.6, 2.5, 200, 99)});
  }
  void TearDown() override { fs::remove_all(out_); }

  TrainerOptions Options(models::ModelKind kind) const {
    TrainerOptions options;
    options.model.kind = kind;
    options.model.num_bases = kind == models::ModelKind::kFunctionEncoder ? 3 : 1;
    options.model.hidden = {24, 24};
    options.steps = 80;
    options.learning_rate = 3e-3;
    options.functions_per_batch = 4;
    options.example_points = 30;
    options.query_points = 100;
    options.eval_every = 20;
    options.checkpoint_every = 40;
    options.eval_examples = 30;
    options.eval_max_queries = 200;
    options.num_threads = 1;
    options.seed = 2;
    options.loss.horizon_steps = 10;
    options.loss.horizon_schedule_steps = 20;
    return options;
  }

  fs::path out_;
  std::vector<SceneData> scenes_;
  std::vector<EvalSet> eval_;
};

TEST_F(MultiStepTraining, TenStepLossDecreasesForBothModelsAndRunsAreDeterministic) {
  for (const auto kind : {models::ModelKind::kFunctionEncoder, models::ModelKind::kNeuralOde}) {
    auto options = Options(kind);
    options.loss.horizon_schedule_steps = 0;  // the full horizon throughout: comparable losses
    const fs::path dir = out_ / models::ToString(kind);
    const auto summary = Train(options, scenes_, eval_, dir, false);
    const auto metrics = ReadMetricsCsv(dir / "metrics.csv");
    ASSERT_EQ(metrics.rows.size(), 4u);
    const double first = metrics.rows.front()[2], last = metrics.rows.back()[2];
    std::cout << models::ToString(kind) << " 10-step train loss: steps 1-20 " << first << ", steps 61-80 " << last
              << "\n";
    EXPECT_TRUE(std::isfinite(last));
    EXPECT_LT(last, 0.5 * first);
    const auto again = Train(options, scenes_, eval_, out_ / (models::ToString(kind) + "_again"), false);
    EXPECT_EQ(summary.final_train_loss, again.final_train_loss);
    EXPECT_EQ(summary.final_mse, again.final_mse);
  }
}

TEST_F(MultiStepTraining, ResumedRunEqualsUninterruptedAndTheLossIsRecordedInTheCheckpoint) {
  auto options = Options(models::ModelKind::kFunctionEncoder);
  options.steps = 40;
  options.checkpoint_every = 20;
  options.loss.backprop_steps = 4;
  options.loss.component_weights = {1, 1, 2, 1, 1, 0.5};
  const auto straight = Train(options, scenes_, eval_, out_ / "straight", false);
  auto first = options;
  first.steps = 20;
  Train(first, scenes_, eval_, out_ / "resumed", false);
  const auto resumed = Train(options, scenes_, eval_, out_ / "resumed", false);
  EXPECT_EQ(resumed.resumed_from_step, 20);
  EXPECT_EQ(resumed.final_train_loss, straight.final_train_loss);
  const auto loaded = LoadCheckpoint(out_ / "resumed");
  const auto& recorded = loaded.manifest.training.at("loss");
  EXPECT_EQ(recorded.at("horizon_steps"), 10);
  EXPECT_EQ(recorded.at("horizon_schedule_steps"), 20);
  EXPECT_EQ(recorded.at("backprop_steps"), 4);
  EXPECT_EQ(recorded.at("component_weights").get<std::vector<double>>(), (std::vector<double>{1, 1, 2, 1, 1, 0.5}));
  // The recorded options read back to the same loss.
  EXPECT_EQ(loaded.manifest.training.get<TrainerOptions>().loss, options.loss);
  EXPECT_EQ(nlohmann::json::parse(ReadFile(out_ / "resumed" / "train_config.json")).at("loss"), recorded);
  // Another loss, or the one-step default, does not resume it.
  auto other = options;
  other.steps = 60;
  other.loss.horizon_steps = 5;
  try {
    Train(other, scenes_, eval_, out_ / "resumed", false);
    FAIL() << "a different loss resumed";
  } catch (const models::CheckpointError& e) {
    EXPECT_NE(std::string(e.what()).find("loss: checkpoint {"), std::string::npos) << e.what();
  }
  other.loss = LossOptions{};
  try {
    Train(other, scenes_, eval_, out_ / "resumed", false);
    FAIL() << "the one-step loss resumed a multi-step checkpoint";
  } catch (const models::CheckpointError& e) {
    EXPECT_NE(std::string(e.what()).find("now one-step (default)"), std::string::npos) << e.what();
  }
}

TEST_F(MultiStepTraining, OneStepTrainingsKeepTheirConfigAndOldCheckpointsResume) {
  auto options = Options(models::ModelKind::kFunctionEncoder);
  options.loss = LossOptions{};
  options.steps = 20;
  // A one-step config has no "loss" key: exactly what trainings before it wrote.
  const nlohmann::json json = options;
  EXPECT_FALSE(json.contains("loss"));
  EXPECT_EQ(json.get<TrainerOptions>().loss, LossOptions{});
  Train(options, scenes_, eval_, out_ / "one", false);
  EXPECT_FALSE(LoadCheckpoint(out_ / "one").manifest.training.contains("loss"));
  options.steps = 40;
  EXPECT_EQ(Train(options, scenes_, eval_, out_ / "one", false).resumed_from_step, 20);
  // ... and a multi-step request does not resume it.
  options.steps = 60;
  options.loss.horizon_steps = 4;
  EXPECT_THROW(Train(options, scenes_, eval_, out_ / "one", false), models::CheckpointError);
}

TEST_F(MultiStepTraining, BadLossOptionsAndChainlessScenesAreRefusedNamingTheField) {
  auto options = Options(models::ModelKind::kNeuralOde);
  options.loss.horizon_steps = 0;
  options.loss.backprop_steps = -1;
  options.loss.component_weights = {0, 0, 0, 0, 0, 0};
  std::string error;
  EXPECT_FALSE(options.IsValid(&error));
  for (const char* field : {"loss.horizon_steps", "loss.backprop_steps", "loss.component_weights"}) {
    EXPECT_NE(error.find(field), std::string::npos) << error;
  }
  nlohmann::json json = Options(models::ModelKind::kNeuralOde);
  json["loss"]["horizon"] = 3;
  try {
    json.get<TrainerOptions>();
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("'loss.horizon'"), std::string::npos) << e.what();
  }
  json = Options(models::ModelKind::kNeuralOde);
  json["loss"]["component_weights"] = {1, 2};
  EXPECT_THROW(json.get<TrainerOptions>(), std::invalid_argument);
  // Every other transition of a scene: no two chained, so no 10-step window.
  auto broken = scenes_;
  std::vector<data::Transition> every_other;
  for (std::size_t i = 0; i < broken[1].train.size(); i += 2) every_other.push_back(broken[1].train[i]);
  broken[1].train = every_other;
  try {
    Train(Options(models::ModelKind::kNeuralOde), broken, eval_, out_ / "broken", false);
    FAIL() << "trained without windows";
  } catch (const TrainingError& e) {
    EXPECT_NE(std::string(e.what()).find("scene '" + broken[1].scene + "'"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("longest chain has 1"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(out_ / "broken"));  // nothing written
}

}  // namespace
}  // namespace terrafe::train
