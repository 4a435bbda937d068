// LibTorch side: parity with the exported models, gradients through the
// least-squares solve, the checkpoint format, and the runtime model written from it.
#include <filesystem>
#include <fstream>
#include <limits>

#include "test_support.h"

#include <gtest/gtest.h>

#include "terrafe/core/file_io.h"
#include "terrafe/models/function_encoder.h"
#include "terrafe/models/runtime_model.h"
#include "models/test_networks.h"
#include "terrafe/train/checkpoint_io.h"
#include "torch_networks.h"

namespace terrafe::models {
namespace {

namespace fs = std::filesystem;
using torch_impl::BasisNetwork;

ModelConfig SmallFe(int k = 3) {
  ModelConfig config;
  config.num_bases = k;
  config.hidden = {16, 16};
  return config;
}

torch::Tensor ToTensor(const Eigen::Ref<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>& m) {
  return torch::from_blob(const_cast<double*>(m.data()), {m.rows(), m.cols()}, torch::kFloat64).clone();
}

TEST(TorchModels, ExportedIncrementsMatchLibTorch) {
  torch::manual_seed(1);
  const ModelConfig config = ModelConfig::PaperFunctionEncoder();
  BasisNetwork net(config);
  const BasisSet exported = torch_impl::Export(net);
  Rng rng(3);
  const ModelBatch batch = testing::RandomBatch(rng, 64);
  const auto s = ToTensor(batch.states).to(torch::kFloat32);
  const auto u = ToTensor(batch.commands).to(torch::kFloat32);
  const auto dt = torch::from_blob(const_cast<double*>(batch.dt.data()), {64}, torch::kFloat64).to(torch::kFloat32);
  torch::NoGradGuard no_grad;
  const auto g = net->Increments(s, u, dt);
  const auto ours = exported.Increments(batch);
  double max_rel = 0;
  for (int j = 0; j < config.num_bases; ++j) {
    const auto gj = g[j].to(torch::kFloat64).contiguous();
    const Eigen::Map<const StateBatch> theirs(gj.data_ptr<double>(), 64, kStateDim);
    max_rel = std::max(max_rel, (theirs - ours[j]).norm() / theirs.norm());
  }
  EXPECT_LT(max_rel, 1e-5);
  // Import is Export's inverse.
  torch::manual_seed(2);
  BasisNetwork other(config);
  torch_impl::Import(exported, other);
  EXPECT_TRUE(torch::equal(other->weights[1], net->weights[1]));
}

TEST(TorchModels, GradientThroughLeastSquaresMatchesFiniteDifferences) {
  torch::manual_seed(4);
  BasisNetwork net(SmallFe(3));
  net->to(torch::kFloat64);
  Rng rng(5);
  const ModelBatch ex = testing::RandomBatch(rng, 20), qu = testing::RandomBatch(rng, 30);
  auto tensors = [](const ModelBatch& b) {
    return std::make_tuple(ToTensor(b.states), ToTensor(b.commands),
                           torch::from_blob(const_cast<double*>(b.dt.data()), {b.rows()}, torch::kFloat64).clone());
  };
  auto [se, ue, dte] = tensors(ex);
  auto [sq, uq, dtq] = tensors(qu);
  const auto target_e = torch::randn({1, 20, 6}, torch::kFloat64) * 0.1;
  const auto target_q = torch::randn({1, 30, 6}, torch::kFloat64) * 0.1;
  auto loss_fn = [&]() {
    const auto ge = net->Increments(se, ue, dte).unsqueeze(1);
    const auto alpha = torch_impl::FitCoefficients(ge, target_e, 1e-3);
    const auto pred = torch_impl::CombineBases(alpha, net->Increments(sq, uq, dtq).unsqueeze(1));
    return torch::mse_loss(pred, target_q);
  };
  auto loss = loss_fn();
  loss.backward();
  torch::NoGradGuard no_grad;
  auto& param = net->weights[1];
  const auto grad = param.grad().clone();
  const double h = 1e-6;
  int checked = 0;
  for (long idx : {0L, 7L, 100L, 255L, 511L}) {
    auto flat = param.view({-1});
    const double original = flat[idx].item<double>();
    flat[idx] = original + h;
    const double up = loss_fn().item<double>();
    flat[idx] = original - h;
    const double down = loss_fn().item<double>();
    flat[idx] = original;
    const double numeric = (up - down) / (2 * h);
    const double analytic = grad.view({-1})[idx].item<double>();
    EXPECT_NEAR(analytic, numeric, 1e-6 + 1e-4 * std::abs(numeric)) << "element " << idx;
    ++checked;
  }
  EXPECT_EQ(checked, 5);
}

class CheckpointTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = terrafe::testing::TempRoot() /
           ("terrafe_ckpt_" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
    fs::remove_all(dir_);
    torch::manual_seed(7);
    net_ = BasisNetwork(SmallFe());
    CheckpointManifest manifest;
    manifest.step = 42;
    manifest.training = {{"learning_rate", 1e-3}};
    manifest.data_fingerprint = "abc";
    torch_impl::SaveCheckpoint(dir_, net_, manifest);
  }
  void TearDown() override { fs::remove_all(dir_); }

  std::string LoadError() {
    try {
      train::LoadCheckpoint(dir_);
    } catch (const CheckpointError& e) {
      return e.what();
    }
    return "";
  }

  fs::path dir_;
  BasisNetwork net_{nullptr};
};

TEST_F(CheckpointTest, SaveThenLoadGivesBitIdenticalPredictions) {
  const LoadedModel loaded = train::LoadCheckpoint(dir_);
  EXPECT_EQ(loaded.manifest.step, 42);
  EXPECT_EQ(loaded.manifest.model, SmallFe());
  Rng rng(8);
  const ModelBatch batch = testing::RandomBatch(rng, 32);
  const auto before = torch_impl::Export(net_).Increments(batch);
  const auto after = loaded.bases.Increments(batch);
  for (std::size_t j = 0; j < before.size(); ++j) EXPECT_EQ(before[j], after[j]) << "basis " << j;
  // Saving again at a later step replaces the weights file and keeps one.
  CheckpointManifest manifest = loaded.manifest;
  manifest.step = 43;
  torch_impl::SaveCheckpoint(dir_, net_, manifest);
  int weights_files = 0;
  for (const auto& e : fs::directory_iterator(dir_)) weights_files += e.path().extension() == ".pt";
  EXPECT_EQ(weights_files, 1);
  EXPECT_EQ(train::LoadCheckpoint(dir_).manifest.step, 43);
}

TEST_F(CheckpointTest, CorruptedWeightsAreRejected) {
  const auto manifest = ReadManifest(dir_);
  std::fstream f(dir_ / manifest.weights_file, std::ios::in | std::ios::out | std::ios::binary);
  f.seekp(200);
  f.put('\x7f');
  f.close();
  EXPECT_NE(LoadError().find("corrupted"), std::string::npos) << LoadError();
}

TEST_F(CheckpointTest, TruncatedManifestIsRejected) {
  const std::string text = ReadFile(dir_ / "manifest.json");
  WriteFileAtomically(dir_ / "manifest.json", text.substr(0, text.size() / 2));
  EXPECT_NE(LoadError().find("malformed JSON"), std::string::npos) << LoadError();
}

TEST_F(CheckpointTest, OtherFormatVersionIsRejected) {
  auto json = nlohmann::json::parse(ReadFile(dir_ / "manifest.json"));
  json["format_version"] = 99;
  WriteFileAtomically(dir_ / "manifest.json", json.dump());
  EXPECT_NE(LoadError().find("format version 99 is not supported"), std::string::npos) << LoadError();
}

TEST_F(CheckpointTest, ManifestSizeMismatchingWeightsIsRejected) {
  auto json = nlohmann::json::parse(ReadFile(dir_ / "manifest.json"));
  json["model"]["hidden"] = {16, 24};
  WriteFileAtomically(dir_ / "manifest.json", json.dump());
  EXPECT_NE(LoadError().find("has shape"), std::string::npos) << LoadError();
}

TEST_F(CheckpointTest, MismatchedConfigurationIsNamed) {
  const auto manifest = ReadManifest(dir_);
  ModelConfig expected = SmallFe(8);
  expected.activation = Activation::kTanh;
  try {
    CheckCompatible(manifest, expected);
    FAIL();
  } catch (const CheckpointError& e) {
    EXPECT_NE(std::string(e.what()).find("k: checkpoint 3, expected 8"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("activation: checkpoint relu, expected tanh"), std::string::npos);
  }
  EXPECT_NO_THROW(CheckCompatible(manifest, SmallFe()));
}

TEST_F(CheckpointTest, ExportedRuntimeModelPredictsBitIdenticallyToTheLibTorchLoad) {
  // An "old" checkpoint: .pt weights only. Export writes model.json + weights-42.bin.
  EXPECT_THROW(LoadModel(dir_), RuntimeModelError);
  train::ExportRuntimeModel(dir_, ModelPrior{{0.25, 0.5, 0.25}, {"a", "b"}});
  const RuntimeModel runtime = LoadModel(dir_);
  const LoadedModel torch_loaded = train::LoadCheckpoint(dir_);
  EXPECT_EQ(runtime.manifest.step, 42);
  EXPECT_EQ(runtime.manifest.prior.scenes, (std::vector<std::string>{"a", "b"}));
  Rng rng(12);
  const ModelBatch batch = testing::RandomBatch(rng, 50);
  const auto a = runtime.bases.Increments(batch);
  const auto b = torch_loaded.bases.Increments(batch);
  for (std::size_t j = 0; j < a.size(); ++j) EXPECT_EQ(a[j], b[j]) << "basis " << j;
  const auto fe = MakeDynamicsModel(runtime);
  EXPECT_EQ(fe->Predict(batch), Combine(b, Eigen::Vector3d(0.25, 0.5, 0.25)));
}

TEST_F(CheckpointTest, NonFiniteParameterIsRejectedNamingLayerBasisAndIndex) {
  {
    torch::NoGradGuard no_grad;
    net_->weights[1][2][5][7] = std::numeric_limits<float>::quiet_NaN();  // [k, in, out]
  }
  CheckpointManifest manifest;
  manifest.step = 42;
  torch_impl::SaveCheckpoint(dir_, net_, manifest);
  EXPECT_NE(LoadError().find("parameter 'weight_1' has a non-finite value nan at layer 1, basis 2, weight[out 7][in 5]"),
            std::string::npos)
      << LoadError();
  {
    torch::NoGradGuard no_grad;
    net_->weights[1][2][5][7] = 0.0f;
    net_->biases[2][1][0][4] = -std::numeric_limits<float>::infinity();
  }
  torch_impl::SaveCheckpoint(dir_, net_, manifest);
  EXPECT_NE(LoadError().find("'bias_2' has a non-finite value -inf at layer 2, basis 1, bias[4]"), std::string::npos)
      << LoadError();
}

TEST_F(CheckpointTest, ManifestsWithTheLegacyFnvHashStillLoadAndStillDetectCorruption) {
  auto json = nlohmann::json::parse(ReadFile(dir_ / "manifest.json"));
  EXPECT_EQ(json["weights_hash"].get<std::string>().rfind("sha256:", 0), 0u) << json["weights_hash"];
  const fs::path weights = dir_ / json["weights_file"].get<std::string>();
  std::string bytes = ReadFile(weights);
  json["weights_hash"] = HashBytes(bytes.data(), bytes.size());
  WriteFileAtomically(dir_ / "manifest.json", json.dump());
  EXPECT_EQ(LoadError(), "");
  bytes[300] = static_cast<char>(bytes[300] ^ 0x5a);
  WriteFileAtomically(weights, bytes);
  EXPECT_NE(LoadError().find("corrupted"), std::string::npos) << LoadError();
}

TEST_F(CheckpointTest, NotACheckpointDirectory) {
  fs::remove(dir_ / "manifest.json");
  EXPECT_NE(LoadError().find("no manifest.json"), std::string::npos);
}

}  // namespace
}  // namespace terrafe::models
