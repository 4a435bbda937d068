#include "terrafe/train/trainer.h"
#include "test_support.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <thread>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>

#include <fcntl.h>
#include <signal.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include "terrafe/core/body_frame.h"
#include "terrafe/core/error.h"
#include "terrafe/core/file_io.h"
#include "terrafe/core/rng.h"
#include "terrafe/models/checkpoint.h"
#include "terrafe/models/runtime_model.h"
#include "terrafe/models/transition_batch.h"
#include "terrafe/train/checkpoint_io.h"
#include "terrafe/train/evaluate.h"
#include "terrafe/train/metrics_csv.h"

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

// The mse_<set> column of metrics.csv as (step, value) rows.
std::vector<std::pair<long, double>> MetricsColumn(const fs::path& csv, const std::string& set) {
  std::ifstream in(csv);
  std::string line;
  std::getline(in, line);
  std::vector<std::string> header;
  for (std::size_t begin = 0, end; begin <= line.size(); begin = end + 1) {
    end = std::min(line.find(',', begin), line.size());
    header.push_back(line.substr(begin, end - begin));
  }
  const auto column = static_cast<std::size_t>(std::find(header.begin(), header.end(), "mse_" + set) - header.begin());
  EXPECT_LT(column, header.size()) << line;
  std::vector<std::pair<long, double>> rows;
  while (std::getline(in, line)) {
    std::vector<std::string> cells;
    for (std::size_t begin = 0, end; begin <= line.size(); begin = end + 1) {
      end = std::min(line.find(',', begin), line.size());
      cells.push_back(line.substr(begin, end - begin));
    }
    rows.emplace_back(std::stol(cells.at(0)), std::stod(cells.at(column)));
  }
  return rows;
}

// keep_best_on: best/ holds the evaluation with the lowest MSE on the named set, over a
// resume too, as a checkpoint (and a runtime model) that evaluates to exactly that MSE.
TEST_F(TrainerTest, KeepBestOnKeepsTheLowestEvaluationAsACheckpointThatEvaluatesToIt) {
  for (const TrainEngine engine : {TrainEngine::kLibTorch, TrainEngine::kNative}) {
    SCOPED_TRACE(ToString(engine));
    auto options = TinyOptions(models::ModelKind::kFunctionEncoder);
    options.engine = engine;
    options.steps = 60;
    options.eval_every = 5;
    options.checkpoint_every = 30;
    // A learning rate high enough for a noisy curve: here it is lowest at step 50 (about 15 %
    // below steps 55 and 60, both engines), and also rises after step 30, the resume point.
    options.learning_rate = 5e-2;
    options.keep_best_on = "heldout";
    const fs::path out = out_ / ToString(engine);
    auto first = options;
    first.steps = 30;
    Train(first, scenes_, eval_, out, false);
    const auto summary = Train(options, scenes_, eval_, out, false);
    ASSERT_EQ(summary.resumed_from_step, 30);
    const auto rows = MetricsColumn(out / "metrics.csv", "heldout");
    ASSERT_EQ(rows.size(), 12u);
    const auto lowest = *std::min_element(rows.begin(), rows.end(),
                                          [](const auto& a, const auto& b) { return a.second < b.second; });
    std::cout << ToString(engine) << ": lowest held-out MSE " << lowest.second << " at step " << lowest.first
              << " of 60 (final " << rows.back().second << ")\n";
    EXPECT_EQ(summary.best_step, lowest.first);
    EXPECT_LT(summary.best_step, 60) << "the kept model should not be the last one in this setup";
    EXPECT_NEAR(summary.best_mse, lowest.second, 1e-6 * lowest.second);  // metrics.csv rounds
    EXPECT_EQ(summary.best_dir, (out / "best").string());
    EXPECT_NE(summary.BriefReport().find("step " + std::to_string(lowest.first)), std::string::npos)
        << summary.BriefReport();
    const auto selection = nlohmann::json::parse(ReadFile(out / "best" / "selection.json"));
    EXPECT_EQ(selection.at("set"), "heldout");
    EXPECT_EQ(selection.at("step").get<long>(), summary.best_step);
    EXPECT_EQ(selection.at("mse").get<double>(), summary.best_mse);
    // The kept weights are the evaluated ones: the same evaluation gives the same MSE, bit for bit.
    const auto best = train::LoadCheckpoint(out / "best");
    EXPECT_EQ(best.manifest.step, summary.best_step);
    OneStepOptions eval_options;
    eval_options.num_examples = options.eval_examples;
    eval_options.max_queries = options.eval_max_queries;
    eval_options.seed = options.seed * 1000003ULL;  // the trainer's seed of evaluation set 0
    EXPECT_EQ(EvaluateOneStep(best.bases, eval_[0].transitions, eval_options).mse, summary.best_mse);
    EXPECT_EQ(models::LoadModel(out / "best").manifest.step, summary.best_step);
    // The checkpoint to resume from is untouched: it is at the last step.
    EXPECT_EQ(train::LoadCheckpoint(out / "checkpoint").manifest.step, 60);
  }
}

TEST_F(TrainerTest, KeepBestOnRefusesUnknownSetsChangedSetsAndForeignBestFolders) {
  auto options = TinyOptions(models::ModelKind::kFunctionEncoder);
  options.steps = 10;
  options.eval_every = 5;
  options.keep_best_on = "scene9";
  try {
    Train(options, scenes_, eval_, out_ / "unknown", false);
    FAIL() << "an unknown evaluation set was accepted";
  } catch (const TrainingError& e) {
    EXPECT_NE(std::string(e.what()).find("'scene9' is not an evaluation set"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("heldout"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(out_ / "unknown"));  // refused before anything was written
  options.keep_best_on = "heldout";
  const fs::path out = out_ / "run";
  Train(options, scenes_, eval_, out, false);
  ASSERT_TRUE(fs::exists(out / "best" / "selection.json"));
  // A selection made on another set (an edited or copied folder) is not mixed with this one.
  const std::string original = ReadFile(out / "best" / "selection.json");
  auto selection = nlohmann::json::parse(original);
  selection["set"] = "other";
  WriteFileAtomically(out / "best" / "selection.json", selection.dump());
  options.steps = 20;
  try {
    Train(options, scenes_, eval_, out, false);
    FAIL() << "a selection on another set was accepted";
  } catch (const TrainingError& e) {
    EXPECT_NE(std::string(e.what()).find("selected on 'other'"), std::string::npos) << e.what();
  }
  WriteFileAtomically(out / "best" / "selection.json", "{\"set\": \"heldout\", \"st");
  EXPECT_THROW(Train(options, scenes_, eval_, out, false), models::CheckpointError);
  EXPECT_EQ(train::LoadCheckpoint(out / "checkpoint").manifest.step, 10);  // nothing trained meanwhile
  WriteFileAtomically(out / "best" / "selection.json", original);
  // The set cannot change, appear or disappear on a resume.
  for (const std::string other : {"", "scene9"}) {
    auto changed = options;
    changed.keep_best_on = other;
    try {
      Train(changed, scenes_, eval_, out, false);
      FAIL() << "a resume with keep_best_on '" << other << "' was accepted";
    } catch (const Error& e) {  // the options' check: keep_best_on counts as off where it is absent
      EXPECT_NE(std::string(e.what()).find("keep_best_on"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("heldout"), std::string::npos) << e.what();
    }
  }
  // best/ without a checkpoint: this training killed before its first checkpoint starts again
  // and rebuilds it...
  fs::remove_all(out / "checkpoint");
  const auto again = Train(options, scenes_, eval_, out, false);
  EXPECT_EQ(again.resumed_from_step, 0);
  EXPECT_GT(again.best_step, 0);
  EXPECT_EQ(nlohmann::json::parse(ReadFile(out / "best" / "selection.json")).at("step").get<long>(), again.best_step);
  // ...but one left by another training (another seed) is refused.
  auto other = options;
  other.seed = 2;
  Train(other, scenes_, eval_, out_ / "other", false);
  fs::remove_all(out / "checkpoint");
  fs::remove_all(out / "best");
  fs::copy(out_ / "other" / "best", out / "best");
  try {
    Train(options, scenes_, eval_, out, false);
    FAIL() << "a best/ of another training was accepted";
  } catch (const TrainingError& e) {
    EXPECT_NE(std::string(e.what()).find("is left from another training"), std::string::npos) << e.what();
  }
  // The option is in the recorded configuration only when set.
  nlohmann::json j = options;
  EXPECT_EQ(j.at("keep_best_on"), "heldout");
  j = TinyOptions(models::ModelKind::kFunctionEncoder);
  EXPECT_FALSE(j.contains("keep_best_on"));
  j["keep_best_on"] = 3;
  TrainerOptions parsed;
  EXPECT_THROW(from_json(j, parsed), std::invalid_argument);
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

// A few steps, checkpoints every 5: for the resume and failure tests.
TrainerOptions FewSteps(int steps) {
  auto options = TinyOptions(models::ModelKind::kFunctionEncoder);
  options.steps = steps;
  options.checkpoint_every = 5;
  options.eval_every = 5;
  return options;
}

std::vector<std::string> FileNames(const fs::path& dir) {
  std::vector<std::string> names;
  for (const auto& entry : fs::directory_iterator(dir)) names.push_back(entry.path().filename().string());
  std::sort(names.begin(), names.end());
  return names;
}

std::string MessageOf(const std::function<void()>& run) {
  try {
    run();
  } catch (const std::exception& e) {
    return e.what();
  }
  return "";
}

TEST_F(TrainerTest, FeResTrainingLowersHeldOutLossAndExportsItsResidual) {
  auto options = TinyOptions(models::ModelKind::kFunctionEncoder);
  options.model.residual = true;
  options.steps = 150;
  const double initial = InitialMse(options);
  const auto summary = Train(options, scenes_, eval_, out_ / "feres", false);
  const double final_mse = summary.final_mse.at(0).second;
  std::cout << "fe-res held-out 1-step MSE: initial " << initial << ", after training " << final_mse << "\n";
  EXPECT_LT(final_mse, initial / 5.0);
  // Checkpoint and runtime model carry the residual; both predict the same (bit for bit).
  const models::LoadedModel loaded = train::LoadCheckpoint(out_ / "feres");
  EXPECT_TRUE(loaded.manifest.model.residual);
  const models::RuntimeModel runtime = models::LoadModel(out_ / "feres");
  EXPECT_EQ(runtime.manifest.model, options.model);
  ASSERT_TRUE(runtime.bases.has_residual());
  const auto batch = ToModelBatch(scenes_[2].test);
  EXPECT_EQ(runtime.bases.ResidualIncrement(batch), loaded.bases.ResidualIncrement(batch));
  EXPECT_EQ(models::MakeDynamicsModel(runtime)->kind(), "fe-res");
  EXPECT_EQ(runtime.manifest.prior.alpha.size(), 4u);
  // train_config.json records it; a plain FE's does not mention it.
  const auto config = nlohmann::json::parse(ReadFile(out_ / "feres" / "train_config.json"));
  EXPECT_EQ(config["model"]["residual"], true);
  // Resuming as a plain FE is refused, naming the kinds.
  auto plain = options;
  plain.model.residual = false;
  plain.steps = 160;
  const std::string message = MessageOf([&] { Train(plain, scenes_, eval_, out_ / "feres", false); });
  EXPECT_NE(message.find("kind: checkpoint fe-res, expected fe"), std::string::npos) << message;
}

TEST_F(TrainerTest, FeResIsRefusedByTheNativeEngineAndOnANeuralOde) {
  auto options = TinyOptions(models::ModelKind::kFunctionEncoder);
  options.model.residual = true;
  options.engine = TrainEngine::kNative;
  std::string error;
  EXPECT_FALSE(options.IsValid(&error));
  EXPECT_NE(error.find("--engine native"), std::string::npos) << error;
  EXPECT_NE(error.find("fe-res"), std::string::npos) << error;
  auto node = TinyOptions(models::ModelKind::kNeuralOde);
  node.model.residual = true;
  EXPECT_FALSE(node.IsValid(&error));
  EXPECT_NE(error.find("residual"), std::string::npos) << error;
  EXPECT_THROW(Train(node, scenes_, eval_, out_ / "node", false), OptionsError);
  EXPECT_FALSE(fs::exists(out_ / "node"));
}


TEST_F(TrainerTest, NonFiniteDataIsRefusedBeforeAnyStepNamingTheTransition) {
  auto scenes = scenes_;
  scenes[1].train[17].command[0] = 1e300;  // finite in double, +inf in float32
  try {
    Train(FewSteps(5), scenes, eval_, out_ / "run", false);
    FAIL() << "expected TrainingError";
  } catch (const TrainingError& e) {
    const std::string message = e.what();
    EXPECT_NE(message.find("scene '" + scenes[1].scene + "', transition 17: command v_cmd = 1e+300"),
              std::string::npos)
        << message;
    EXPECT_NE(message.find("before step 1"), std::string::npos) << message;
  }
  EXPECT_FALSE(fs::exists(out_ / "run"));  // nothing written
  auto eval = eval_;
  eval[0].transitions[3].delta[kVy] = std::nan("");
  const std::string message = MessageOf([&] { Train(FewSteps(5), scenes_, eval, out_ / "run", false); });
  EXPECT_NE(message.find("evaluation set 'heldout', transition 3: delta vy = nan"), std::string::npos) << message;
}

TEST_F(TrainerTest, OverflowingInputsFailWithTheStepAndTheTerrainNotALibTorchError) {
  // 1e30 is a float32, but the basis increments it drives overflow their Gram matrix.
  std::vector<SceneData> scenes{scenes_[2]};
  for (auto& t : scenes[0].train) t.command[0] = 1e30;
  try {
    Train(FewSteps(5), scenes, eval_, out_ / "fe", false);
    FAIL() << "expected TrainingError";
  } catch (const TrainingError& e) {
    const std::string message = e.what();
    EXPECT_NE(message.find("training step 1 of 5 (fe, batch from terrain " + scenes[0].scene + ")"),
              std::string::npos)
        << message;
    EXPECT_NE(message.find("terrain '" + scenes[0].scene + "'"), std::string::npos) << message;
    EXPECT_NE(message.find("Gram matrix"), std::string::npos) << message;
    EXPECT_NE(message.find("not finite"), std::string::npos) << message;
    EXPECT_EQ(message.find("Exception raised from"), std::string::npos) << message;  // no LibTorch backtrace
  }
  EXPECT_FALSE(fs::exists(out_ / "fe" / "checkpoint"));
  auto node = TinyOptions(models::ModelKind::kNeuralOde);
  node.steps = 5;
  const std::string message = MessageOf([&] { Train(node, scenes, eval_, out_ / "node", false); });
  EXPECT_NE(message.find("training step 1 of 5 (node"), std::string::npos) << message;
  EXPECT_NE(message.find("the training loss is"), std::string::npos) << message;
}

TEST_F(TrainerTest, FewerStepsThanTheCheckpointAreRefusedAndItsStepsAreANoOp) {
  const auto options = FewSteps(10);
  const auto first = Train(options, scenes_, eval_, out_ / "run", false);
  const std::string message = MessageOf([&] { Train(FewSteps(5), scenes_, eval_, out_ / "run", false); });
  EXPECT_NE(message.find("already at step 10, past the 5 steps requested"), std::string::npos) << message;
  // The config still describes the model that is there.
  EXPECT_EQ(nlohmann::json::parse(ReadFile(out_ / "run" / "train_config.json")).at("steps"), 10);
  EXPECT_EQ(models::ReadManifest(out_ / "run" / "checkpoint").step, 10);

  const auto again = Train(options, scenes_, eval_, out_ / "run", false);
  EXPECT_TRUE(again.already_complete);
  EXPECT_EQ(again.steps_done, 10);
  EXPECT_NE(first.final_train_loss, 0.0);
  EXPECT_EQ(again.final_train_loss, first.final_train_loss);
  EXPECT_EQ(again.final_mse, first.final_mse);
  EXPECT_NE(again.BriefReport().find("nothing to train: the checkpoint is already at the 10 steps requested"),
            std::string::npos)
      << again.BriefReport();
}

TEST_F(TrainerTest, ResumingWithOtherTrainingOptionsIsRefused) {
  Train(FewSteps(5), scenes_, eval_, out_ / "run", false);
  auto options = FewSteps(10);
  options.learning_rate = 1e-3;
  const std::string message = MessageOf([&] { Train(options, scenes_, eval_, out_ / "run", false); });
  EXPECT_NE(message.find("learning_rate: checkpoint 0.003, now 0.001"), std::string::npos) << message;
  options = FewSteps(10);
  options.num_threads = 2;  // a machine setting, not the training's
  EXPECT_EQ(Train(options, scenes_, eval_, out_ / "run", false).resumed_from_step, 5);
}

TEST_F(TrainerTest, CorruptedOptimizerStateIsRefusedUnlessReset) {
  Train(FewSteps(5), scenes_, eval_, out_ / "run", false);
  const fs::path checkpoint = out_ / "run" / "checkpoint";
  const fs::path state = checkpoint / "optimizer-5.pt";
  EXPECT_EQ(models::ReadManifest(checkpoint).resume.at("optimizer_hash"), models::WeightsHash(state));
  std::string bytes = ReadFile(state);
  bytes[bytes.size() / 2] ^= 0x10;
  std::ofstream(state, std::ios::binary | std::ios::trunc) << bytes;

  const std::string message = MessageOf([&] { Train(FewSteps(10), scenes_, eval_, out_ / "run", false); });
  EXPECT_NE(message.find("optimizer state " + state.string() + " is corrupted"), std::string::npos) << message;
  EXPECT_NE(message.find("--reset-optimizer"), std::string::npos) << message;
  EXPECT_EQ(models::ReadManifest(checkpoint).step, 5);

  const auto summary = Train(FewSteps(10), scenes_, eval_, out_ / "run", TrainRunOptions{false, true});
  EXPECT_EQ(summary.steps_done, 10);
  EXPECT_TRUE(summary.optimizer_reset);
  EXPECT_NE(summary.BriefReport().find("(resumed from step 5 with a fresh optimizer state)"), std::string::npos);
  EXPECT_EQ(models::ReadManifest(checkpoint).resume.at("optimizer_reset_at_steps"), nlohmann::json::array({5}));
}

TEST_F(TrainerTest, MissingOptimizerStateIsRefusedUnlessReset) {
  Train(FewSteps(5), scenes_, eval_, out_ / "run", false);
  const fs::path state = out_ / "run" / "checkpoint" / "optimizer-5.pt";
  fs::remove(state);
  const std::string message = MessageOf([&] { Train(FewSteps(10), scenes_, eval_, out_ / "run", false); });
  EXPECT_NE(message.find("optimizer state " + state.string() + " is missing"), std::string::npos) << message;
  const auto summary = Train(FewSteps(10), scenes_, eval_, out_ / "run", TrainRunOptions{false, true});
  EXPECT_EQ(summary.resumed_from_step, 5);
  EXPECT_TRUE(summary.optimizer_reset);
  EXPECT_EQ(FileNames(out_ / "run" / "checkpoint"),
            (std::vector<std::string>{"manifest.json", "model.json", "optimizer-10.pt", "weights-10.bin", "weights-10.pt"}));
}

// Run only as the child of DiskFullDuringCheckpointIsACleanErrorAndKeepsThePreviousCheckpoint,
// under its file-size limit; exits as the CLI does (1 on a terrafe error).
TEST_F(TrainerTest, DiskFullChild) {
  const char* out = std::getenv("TERRAFE_TEST_DISK_FULL_OUT");
  if (out == nullptr) GTEST_SKIP() << "runs only as a child process of the disk-full test";
  try {
    Train(FewSteps(10), scenes_, eval_, out, false);
  } catch (const Error& e) {
    std::fprintf(stderr, "terrafe: error: %s\n", e.what());
    std::fflush(stderr);
    std::_Exit(1);
  }
  std::_Exit(0);
}

TEST_F(TrainerTest, DiskFullDuringCheckpointIsACleanErrorAndKeepsThePreviousCheckpoint) {
  const fs::path run = out_ / "run";
  Train(FewSteps(5), scenes_, eval_, run, false);
  const fs::path child_stderr = out_ / "child-stderr.txt";
  // Everything for the child prepared before fork(): it only execs itself afresh
  // (no LibTorch threads), its files capped at 8 KiB as on a full disk (the
  // optimizer state is ~50 KB; EFBIG instead of SIGXFSZ).
  std::vector<std::string> environment{"TERRAFE_TEST_DISK_FULL_OUT=" + run.string()};
  for (char** e = environ; *e != nullptr; ++e) environment.emplace_back(*e);
  std::vector<char*> envp;
  for (auto& entry : environment) envp.push_back(entry.data());
  envp.push_back(nullptr);
  std::string filter = "--gtest_filter=TrainerTest.DiskFullChild";
  char* argv[] = {filter.data(), filter.data(), nullptr};
  const pid_t child = ::fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    const int err = ::open(child_stderr.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    const int null = ::open("/dev/null", O_WRONLY);
    ::dup2(null, 1);
    ::dup2(err, 2);
    std::signal(SIGXFSZ, SIG_IGN);
    const rlimit limit{8192, 8192};
    ::setrlimit(RLIMIT_FSIZE, &limit);
    ::execve("/proc/self/exe", argv, envp.data());
    ::_exit(127);
  }
  int status = 0;
  ASSERT_EQ(::waitpid(child, &status, 0), child);
  const std::string error = ReadFile(child_stderr);
  ASSERT_TRUE(WIFEXITED(status)) << "child ended by signal " << (WIFSIGNALED(status) ? WTERMSIG(status) : 0) << "\n"
                                 << error;
  EXPECT_EQ(WEXITSTATUS(status), 1) << error;
  EXPECT_NE(error.find("cannot write " + (run / "checkpoint" / "optimizer-10.pt").string()), std::string::npos)
      << error;
  EXPECT_NE(error.find("File too large"), std::string::npos) << error;
  // The step-5 checkpoint is whole, nothing partial or temporary is left, and it resumes.
  EXPECT_EQ(FileNames(run / "checkpoint"),
            (std::vector<std::string>{"manifest.json", "model.json", "optimizer-5.pt", "weights-5.bin", "weights-5.pt"}));
  EXPECT_EQ(train::LoadCheckpoint(run / "checkpoint").manifest.step, 5);
  const auto summary = Train(FewSteps(10), scenes_, eval_, run, false);
  EXPECT_EQ(summary.resumed_from_step, 5);
  EXPECT_FALSE(summary.optimizer_reset);
  EXPECT_EQ(summary.steps_done, 10);
}

// A resume on a metrics.csv that lacks evaluations the checkpoint made (truncated, or
// deleted) would leave a gap in the training curve: refused, naming the file and steps.
TEST_F(TrainerTest, ResumeRefusesAMetricsFileThatLacksEvaluations) {
  const fs::path run = out_ / "run";
  Train(FewSteps(10), scenes_, eval_, run, false);
  const std::string metrics = ReadFile(run / "metrics.csv");
  const std::string header_and_first = metrics.substr(0, metrics.find('\n', metrics.find('\n') + 1) + 1);
  WriteFileAtomically(run / "metrics.csv", header_and_first);
  std::string message = MessageOf([&] { Train(FewSteps(20), scenes_, eval_, run, false); });
  EXPECT_NE(message.find((run / "metrics.csv").string() + ": lacks the evaluation(s) of step(s) 10"),
            std::string::npos)
      << message;
  message = MessageOf([&] { Train(FewSteps(10), scenes_, eval_, run, false); });  // the finished run too
  EXPECT_NE(message.find("lacks the evaluation(s) of step(s) 10"), std::string::npos) << message;
  fs::remove(run / "metrics.csv");
  message = MessageOf([&] { Train(FewSteps(20), scenes_, eval_, run, false); });
  EXPECT_NE(message.find("is missing, with the evaluation(s) of step(s) 5, 10"), std::string::npos) << message;
  EXPECT_EQ(models::ReadManifest(run / "checkpoint").step, 10);
  WriteFileAtomically(run / "metrics.csv", metrics);
  EXPECT_EQ(Train(FewSteps(20), scenes_, eval_, run, false).resumed_from_step, 10);
}

// Without its manifest a checkpoint cannot be resumed; training from step 0 over it would
// replace its weights: refused, the files left as they are.
TEST_F(TrainerTest, ACheckpointWithoutItsManifestIsRefusedNotTrainedOver) {
  const fs::path run = out_ / "run";
  Train(FewSteps(5), scenes_, eval_, run, false);
  fs::remove(run / "checkpoint" / "manifest.json");
  const std::string message = MessageOf([&] { Train(FewSteps(10), scenes_, eval_, run, false); });
  EXPECT_NE(message.find("but no manifest.json"), std::string::npos) << message;
  EXPECT_NE(message.find("weights-5.bin"), std::string::npos) << message;
  EXPECT_EQ(FileNames(run / "checkpoint"),
            (std::vector<std::string>{"model.json", "optimizer-5.pt", "weights-5.bin", "weights-5.pt"}));
}

// Ctrl-C between two evaluations: the resumed run's metrics.csv is the uninterrupted run's
// (the train loss of the steps since the last evaluation is carried in the checkpoint).
TEST_F(TrainerTest, RunInterruptedBetweenEvaluationsResumesToTheSameMetrics) {
  const auto options = TinyOptions(models::ModelKind::kFunctionEncoder);  // 300 steps, evaluated every 100
  Train(options, scenes_, eval_, out_ / "straight", false);
  const fs::path run = out_ / "interrupted";
  std::atomic<bool> stop{false};
  std::thread interrupter([&] {
    // A little after the first evaluation and checkpoint (step 100), Ctrl-C: training stops a
    // few steps on.
    while (!stop && !fs::exists(run / "checkpoint" / models::kRuntimeManifestName)) {
      std::this_thread::sleep_for(std::chrono::microseconds(200));
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(40));
    if (!stop) ::kill(::getpid(), SIGINT);
  });
  const std::string message = MessageOf([&] { Train(options, scenes_, eval_, run, false); });
  stop = true;
  interrupter.join();
  EXPECT_NE(message.find("training interrupted at step"), std::string::npos) << message;
  const long at = models::ReadManifest(run / "checkpoint").step;
  EXPECT_GT(at, 100);
  EXPECT_LT(at, 200) << "interrupted too late to test the train loss of a part-way evaluation period";
  EXPECT_EQ(Train(options, scenes_, eval_, run, false).resumed_from_step, at);
  const auto straight = train::ReadMetricsCsv(out_ / "straight" / "metrics.csv");
  const auto resumed = train::ReadMetricsCsv(run / "metrics.csv");
  ASSERT_EQ(resumed.rows.size(), straight.rows.size());
  for (std::size_t r = 0; r < straight.rows.size(); ++r) {
    EXPECT_EQ(resumed.rows[r][0], straight.rows[r][0]);
    for (std::size_t c = 2; c < straight.rows[r].size(); ++c) {  // wall_s (column 1) aside
      EXPECT_NEAR(resumed.rows[r][c], straight.rows[r][c], 1e-5 * std::abs(straight.rows[r][c]))
          << straight.columns[c] << " at step " << straight.rows[r][0];
    }
  }
}

// The manifest says which engine trained which steps, so whoever adopts a checkpoint can tell.
TEST_F(TrainerTest, TheManifestRecordsWhichEngineTrainedWhichSteps) {
  const fs::path run = out_ / "run";
  Train(FewSteps(5), scenes_, eval_, run, false);
  auto options = FewSteps(10);
  options.engine = TrainEngine::kNative;
  Train(options, scenes_, eval_, run, false);
  EXPECT_EQ(models::ReadManifest(run / "checkpoint").resume.at("engines"),
            (nlohmann::json{{{"engine", "libtorch"}, {"from_step", 0}}, {{"engine", "native"}, {"from_step", 5}}}));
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

// A batch of 1e8 functions (or points) used to pass validation and end in std::bad_alloc.
TEST_F(TrainerTest, BatchSizesAreBounded) {
  auto options = TinyOptions(models::ModelKind::kFunctionEncoder);
  options.functions_per_batch = 100'000'000;
  std::string error;
  EXPECT_FALSE(options.IsValid(&error));
  EXPECT_NE(error.find("TrainerOptions.functions_per_batch = 100000000: must be in [1, 4096]"), std::string::npos)
      << error;
  options.functions_per_batch = 4096;
  options.example_points = 100;
  options.query_points = 100'000;
  EXPECT_FALSE(options.IsValid(&error));
  EXPECT_NE(error.find("functions_per_batch × (example_points + query_points) = 410009600"), std::string::npos)
      << error;
  EXPECT_THROW(Train(options, scenes_, eval_, out_ / "huge", false), OptionsError);
  EXPECT_FALSE(fs::exists(out_ / "huge"));
}

}  // namespace
}  // namespace terrafe::train
