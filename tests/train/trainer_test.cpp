#include "terrafe/train/trainer.h"
#include "test_support.h"

#include <algorithm>
#include <filesystem>

#include <gtest/gtest.h>

#include "terrafe/core/body_frame.h"
#include "terrafe/core/error.h"
#include "terrafe/core/rng.h"
#include "terrafe/models/checkpoint.h"
#include "terrafe/models/runtime_model.h"
#include "terrafe/models/transition_batch.h"
#include "terrafe/train/checkpoint_io.h"
#include "terrafe/train/evaluate.h"

namespace terrafe::train {
namespace {

namespace fs = std::filesystem;

// A synthetic family of "terrains": first-order velocity lags toward the command with
// a per-terrain gain a (grip), lateral damping b and a cross-coupling, integrated
// exactly enough (fine RK4) in double. Different a, b = different functions.
std::vector<data::Transition> SyntheticTerrain(double a, double b, int n, std::uint64_t seed) {
  Rng rng(seed);
  auto field = [&](const StateArray& x, const CommandArray& u) {
    StateArray d{};
    d[kPx] = std::cos(x[kPsi]) * x[kVx] - std::sin(x[kPsi]) * x[kVy];
    d[kPy] = std::sin(x[kPsi]) * x[kVx] + std::cos(x[kPsi]) * x[kVy];
    d[kPsi] = x[kWz];
    d[kVx] = a * (u[kVCmd] - x[kVx]) + x[kVy] * x[kWz];
    d[kVy] = -b * x[kVy] - x[kVx] * x[kWz] + 0.3 * (1.0 - a / 3.0) * x[kVx] * u[kWCmd];
    d[kWz] = a * (u[kWCmd] - x[kWz]);
    return d;
  };
  std::vector<data::Transition> out;
  for (int i = 0; i < n; ++i) {
    StateArray x{0, 0, 0, rng.Uniform(0, 4), rng.Uniform(-0.5, 0.5), rng.Uniform(-1, 1)};
    const CommandArray u{rng.Uniform(0, 5), rng.Uniform(-1.1, 1.1)};
    const double dt = rng.Uniform(0.09, 0.11);
    StateArray y = x;
    const int substeps = 20;
    const double h = dt / substeps;
    for (int s = 0; s < substeps; ++s) {
      auto add = [](const StateArray& p, const StateArray& q, double c) {
        StateArray r;
        for (int k = 0; k < kStateDim; ++k) r[k] = p[k] + c * q[k];
        return r;
      };
      const auto k1 = field(y, u), k2 = field(add(y, k1, h / 2), u), k3 = field(add(y, k2, h / 2), u),
                 k4 = field(add(y, k3, h), u);
      for (int k = 0; k < kStateDim; ++k) y[k] += h / 6 * (k1[k] + 2 * k2[k] + 2 * k3[k] + k4[k]);
    }
    data::Transition t;
    t.state = x;
    t.command = u;
    t.dt = dt;
    t.delta = BodyFrameDelta(x, y);
    out.push_back(t);
  }
  return out;
}

TrainerOptions TinyOptions(models::ModelKind kind) {
  TrainerOptions options;
  options.model.kind = kind;
  options.model.num_bases = kind == models::ModelKind::kFunctionEncoder ? 4 : 1;
  options.model.hidden = {32, 32};
  options.steps = 300;
  options.learning_rate = 3e-3;
  options.functions_per_batch = 8;
  options.example_points = 30;
  options.query_points = 100;
  options.eval_every = 100;
  options.checkpoint_every = 100;
  options.eval_examples = 30;
  options.eval_max_queries = 400;
  options.num_threads = 1;  // ctest runs tests in parallel
  options.seed = 1;
  return options;
}

class TrainerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    out_ = terrafe::testing::TempRoot() /
           ("terrafe_train_" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
    fs::remove_all(out_);
    int seed = 0;
    for (double a : {0.8, 1.5, 2.5}) {
      for (double b : {1.0, 4.0}) {
        SceneData scene;
        scene.scene = "a" + std::to_string(a) + "_b" + std::to_string(b);
        scene.train = SyntheticTerrain(a, b, 600, ++seed);
        scene.test = SyntheticTerrain(a, b, 200, ++seed);
        scenes_.push_back(scene);
      }
    }
    // Unseen terrain between the training ones.
    eval_.push_back({"heldout", "interpolation", SyntheticTerrain(2.0, 2.5, 500, 99)});
  }
  void TearDown() override { fs::remove_all(out_); }

  double InitialMse(const TrainerOptions& options) {
    TrainerOptions zero = options;
    zero.steps = 1;
    zero.learning_rate = 1e-9;
    const auto summary = Train(zero, scenes_, eval_, out_ / "initial", false);
    return summary.final_mse.at(0).second;
  }

  fs::path out_;
  std::vector<SceneData> scenes_;
  std::vector<EvalSet> eval_;
};

TEST_F(TrainerTest, FunctionEncoderTrainingLowersHeldOutLossTenfold) {
  const auto options = TinyOptions(models::ModelKind::kFunctionEncoder);
  const double initial = InitialMse(options);
  const auto summary = Train(options, scenes_, eval_, out_ / "fe", false);
  ASSERT_EQ(summary.steps_done, 300);
  const double final_mse = summary.final_mse.at(0).second;
  std::cout << "held-out 1-step MSE: initial " << initial << ", after training " << final_mse << "\n";
  EXPECT_LT(final_mse, initial / 10.0);
  EXPECT_TRUE(fs::exists(out_ / "fe" / "metrics.csv"));
  EXPECT_TRUE(fs::exists(out_ / "fe" / "train_config.json"));
  const auto loaded = train::LoadCheckpoint(out_ / "fe" / "checkpoint");
  EXPECT_EQ(loaded.manifest.step, 300);
}

TEST_F(TrainerTest, NeuralOdeTrainingLowersLoss) {
  const auto options = TinyOptions(models::ModelKind::kNeuralOde);
  const double initial = InitialMse(options);
  const auto summary = Train(options, scenes_, eval_, out_ / "node", false);
  EXPECT_LT(summary.final_mse.at(0).second, initial / 3.0);
}

TEST_F(TrainerTest, ResumedRunEqualsUninterruptedRun) {
  auto options = TinyOptions(models::ModelKind::kFunctionEncoder);
  options.steps = 60;
  options.checkpoint_every = 20;
  options.eval_every = 20;
  Train(options, scenes_, eval_, out_ / "straight", false);
  // An interrupted run: 40 steps, then the same command asked for 60.
  auto first = options;
  first.steps = 40;
  Train(first, scenes_, eval_, out_ / "resumed", false);
  const auto summary = Train(options, scenes_, eval_, out_ / "resumed", false);
  EXPECT_EQ(summary.resumed_from_step, 40);
  Rng rng(3);
  const auto batch = ToModelBatch(scenes_[0].test);
  const auto a = train::LoadCheckpoint(out_ / "straight" / "checkpoint").bases.Increments(batch);
  const auto b = train::LoadCheckpoint(out_ / "resumed" / "checkpoint").bases.Increments(batch);
  for (std::size_t j = 0; j < a.size(); ++j) EXPECT_LT((a[j] - b[j]).norm(), 1e-4 * a[j].norm()) << j;
}

TEST_F(TrainerTest, TrainingWritesARuntimeModelThatPredictsBitIdenticallyWithItsPrior) {
  auto options = TinyOptions(models::ModelKind::kFunctionEncoder);
  options.steps = 20;
  options.checkpoint_every = 10;
  Train(options, scenes_, eval_, out_ / "run", false);
  // LoadModel takes the run folder the CLI takes; no LibTorch on that path.
  const models::RuntimeModel runtime = models::LoadModel(out_ / "run");
  const models::LoadedModel torch_loaded = train::LoadCheckpoint(out_ / "run");
  EXPECT_EQ(runtime.manifest.step, 20);
  EXPECT_EQ(runtime.manifest.model, options.model);
  const auto batch = ToModelBatch(scenes_[1].test);
  const auto a = runtime.bases.Increments(batch);
  const auto b = torch_loaded.bases.Increments(batch);
  for (std::size_t j = 0; j < a.size(); ++j) EXPECT_EQ(a[j], b[j]) << "basis " << j;
  // The prior: the mean fit over the six training scenes, recorded with their names.
  const models::ModelPrior expected = TrainingPrior(torch_loaded.bases, scenes_);
  EXPECT_EQ(runtime.manifest.prior.alpha, expected.alpha);
  ASSERT_EQ(runtime.manifest.prior.scenes.size(), scenes_.size());
  for (std::size_t i = 0; i < scenes_.size(); ++i) EXPECT_EQ(runtime.manifest.prior.scenes[i], scenes_[i].scene);
  // A finished checkpoint without its runtime model (trained before they existed) gets
  // one from a rerun of the same command, with no training step.
  fs::remove(out_ / "run" / "checkpoint" / models::kRuntimeManifestName);
  const auto again = Train(options, scenes_, eval_, out_ / "run", false);
  EXPECT_EQ(again.resumed_from_step, 20);
  EXPECT_EQ(models::LoadModel(out_ / "run").manifest.prior.alpha, expected.alpha);
}

TEST_F(TrainerTest, NeuralOdeRuntimeModelHasNoPrior) {
  auto options = TinyOptions(models::ModelKind::kNeuralOde);
  options.steps = 5;
  Train(options, scenes_, eval_, out_ / "node", false);
  const auto runtime = models::LoadModel(out_ / "node" / "checkpoint");
  EXPECT_TRUE(runtime.manifest.prior.alpha.empty());
  EXPECT_EQ(models::MakeDynamicsModel(runtime)->kind(), "node");
}

TEST_F(TrainerTest, ResumingWithAnotherArchitectureFails) {
  auto options = TinyOptions(models::ModelKind::kFunctionEncoder);
  options.steps = 5;
  Train(options, scenes_, eval_, out_ / "run", false);
  options.model.num_bases = 6;
  try {
    Train(options, scenes_, eval_, out_ / "run", false);
    FAIL();
  } catch (const models::CheckpointError& e) {
    EXPECT_NE(std::string(e.what()).find("k: checkpoint 4, expected 6"), std::string::npos) << e.what();
  }
}

TEST_F(TrainerTest, InvalidOptionsAndTinyDataAreRejected) {
  auto options = TinyOptions(models::ModelKind::kFunctionEncoder);
  options.learning_rate = -1;
  EXPECT_THROW(Train(options, scenes_, eval_, out_ / "bad", false), OptionsError);
  options = TinyOptions(models::ModelKind::kFunctionEncoder);
  std::vector<SceneData> tiny{{"x", {scenes_[0].train[0]}, {}}};
  EXPECT_THROW(Train(options, tiny, eval_, out_ / "tiny", false), std::invalid_argument);
  EXPECT_THROW(Train(options, {}, eval_, out_ / "none", false), std::invalid_argument);
}

}  // namespace
}  // namespace terrafe::train

namespace terrafe::train {
namespace {

TEST(EvaluateOneStep, ConsecutiveExamplesAreOneStretchAndQueriesTheRest) {
  OneStepOptions options;
  options.num_examples = 10;
  options.consecutive_examples = true;
  for (std::uint64_t seed = 0; seed < 20; ++seed) {
    options.seed = seed;
    const auto draw = DrawExamplesAndQueries(50, options);
    ASSERT_EQ(draw.examples.size(), 10u);
    ASSERT_EQ(draw.queries.size(), 40u);
    for (std::size_t i = 1; i < draw.examples.size(); ++i) EXPECT_EQ(draw.examples[i], draw.examples[i - 1] + 1);
    std::vector<bool> seen(50, false);
    for (auto i : draw.examples) seen[i] = true;
    for (auto i : draw.queries) {
      EXPECT_FALSE(seen[i]) << "index " << i << " is both example and query";
      seen[i] = true;
    }
    EXPECT_EQ(std::count(seen.begin(), seen.end(), true), 50);
  }
  options.consecutive_examples = false;
  options.max_queries = 5;
  const auto draw = DrawExamplesAndQueries(50, options);
  EXPECT_EQ(draw.queries.size(), 5u);
  EXPECT_EQ(draw, DrawExamplesAndQueries(50, options));  // seeded
  options.num_examples = 50;
  EXPECT_THROW(DrawExamplesAndQueries(50, options), std::invalid_argument);
}

}  // namespace
}  // namespace terrafe::train
