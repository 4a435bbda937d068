// LibTorch side: parity with the exported models, gradients through the
// least-squares solve, the checkpoint format, and the runtime model written from it.
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>

#include "test_support.h"

#include <caffe2/serialize/inline_container.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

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

// FE + Res: the LibTorch prediction (α fitted on dx − g_res, then g_res + Σ α G) equals the
// exported runtime's to fp32 rounding; the checkpoint round-trips the residual.
TEST(TorchModels, FeResPredictionMatchesTheExportedRuntimeAndRoundTrips) {
  torch::manual_seed(11);
  ModelConfig config = SmallFe(3);
  config.residual = true;
  BasisNetwork net(config);
  EXPECT_EQ(net->weights[0].size(0), 4);  // k bases + the residual, in the same tensors
  const BasisSet exported = torch_impl::Export(net);
  ASSERT_TRUE(exported.has_residual());
  EXPECT_EQ(exported.num_bases(), 3);
  Rng rng(12);
  const ModelBatch ex = testing::RandomBatch(rng, 60), qu = testing::RandomBatch(rng, 40);
  StateBatch target(60, kStateDim);
  for (int i = 0; i < 60; ++i) {
    for (int c = 0; c < kStateDim; ++c) target(i, c) = 0.1 * std::sin(0.7 * i + c) + 0.05 * ex.states(i, kVx);
  }
  auto tensors = [](const ModelBatch& b) {
    return std::make_tuple(ToTensor(b.states).to(torch::kFloat32), ToTensor(b.commands).to(torch::kFloat32),
                           torch::from_blob(const_cast<double*>(b.dt.data()), {b.rows()}, torch::kFloat64)
                               .to(torch::kFloat32));
  };
  torch::NoGradGuard no_grad;
  auto [se, ue, dte] = tensors(ex);
  auto [sq, uq, dtq] = tensors(qu);
  const auto ge = torch_impl::SplitResidual(net->Increments(se, ue, dte).unsqueeze(1), config);
  const auto gq = torch_impl::SplitResidual(net->Increments(sq, uq, dtq).unsqueeze(1), config);
  const auto alpha = torch_impl::FitCoefficients(
      ge.bases, torch_impl::FitTargets(ToTensor(target).to(torch::kFloat32).unsqueeze(0), ge.residual), 1e-3);
  const auto theirs_t = (torch_impl::CombineBases(alpha, gq.bases) + gq.residual)[0].to(torch::kFloat64).contiguous();
  const Eigen::Map<const StateBatch> theirs(theirs_t.data_ptr<double>(), 40, kStateDim);
  FunctionEncoder fe(exported);
  const Eigen::VectorXd ours_alpha = fe.FitCoefficients(ex, target);
  const StateBatch ours = fe.Predict(qu);
  const auto alpha_d = alpha[0].to(torch::kFloat64).contiguous();
  const Eigen::Map<const Eigen::VectorXd> theirs_alpha(alpha_d.data_ptr<double>(), 3);
  EXPECT_LT((ours_alpha - theirs_alpha).norm(), 1e-4 * std::max(1.0, ours_alpha.norm()));
  EXPECT_LT((ours - theirs).norm(), 1e-5 * theirs.norm());
  // The residual really contributes: without it the prediction is elsewhere.
  EXPECT_GT((ours - Combine(exported.Increments(qu), ours_alpha)).norm(), 1e-3 * theirs.norm());

  // Checkpoint round trip: the residual network and the flag come back bit for bit.
  const fs::path dir = terrafe::testing::TempRoot() / "terrafe_ckpt_feres";
  fs::remove_all(dir);
  CheckpointManifest manifest;
  manifest.step = 5;
  manifest.data_fingerprint = "x";
  torch_impl::SaveCheckpoint(dir, net, manifest);
  const LoadedModel loaded = train::LoadCheckpoint(dir);
  EXPECT_TRUE(loaded.manifest.model.residual);
  EXPECT_EQ(loaded.bases.ResidualIncrement(qu), exported.ResidualIncrement(qu));
  const auto g_loaded = loaded.bases.Increments(qu), g_exported = exported.Increments(qu);
  for (std::size_t j = 0; j < g_loaded.size(); ++j) EXPECT_EQ(g_loaded[j], g_exported[j]) << j;
  // Import is Export's inverse, the residual included.
  torch::manual_seed(13);
  BasisNetwork other(config);
  torch_impl::Import(exported, other);
  for (std::size_t l = 0; l < other->weights.size(); ++l) EXPECT_TRUE(torch::equal(other->weights[l], net->weights[l]));
  // A plain FE checkpoint's manifest has no residual field.
  BasisNetwork plain(SmallFe(3));
  torch_impl::SaveCheckpoint(dir / "plain", plain, manifest);
  EXPECT_FALSE(nlohmann::json::parse(ReadFile(dir / "plain" / "manifest.json"))["model"].contains("residual"));
  fs::remove_all(dir);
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
  json["definition_sha256"] = DefinitionHash(json["model"]);  // past the definition check
  WriteFileAtomically(dir_ / "manifest.json", json.dump());
  EXPECT_NE(LoadError().find("has shape"), std::string::npos) << LoadError();
}

// The weights' hash alone let an edited architecture load (activation, integrator, λ
// change no tensor shape): format version 2 hashes the model definition too.
TEST_F(CheckpointTest, AnEditedModelDefinitionIsRefused) {
  const auto original = nlohmann::json::parse(ReadFile(dir_ / "manifest.json"));
  EXPECT_EQ(original["format_version"], 2);
  for (const auto& [field, value] : std::vector<std::pair<std::string, nlohmann::json>>{
           {"activation", "tanh"}, {"integrator", "euler"}, {"ridge_lambda", 0.5}, {"residual", false}}) {
    auto json = original;
    json["model"][field] = value;
    WriteFileAtomically(dir_ / "manifest.json", json.dump());
    EXPECT_NE(LoadError().find("field 'model' was edited after the checkpoint was written"), std::string::npos)
        << field << ": " << LoadError();
  }
  auto json = original;
  json.erase("definition_sha256");
  WriteFileAtomically(dir_ / "manifest.json", json.dump());
  EXPECT_NE(LoadError().find("field 'definition_sha256' is missing"), std::string::npos) << LoadError();
}

// A version 1 manifest (no definition hash) loads as before, and saving again writes version 2.
TEST_F(CheckpointTest, AVersionOneManifestLoadsAsBeforeAndIsRewrittenAsVersionTwo) {
  auto json = nlohmann::json::parse(ReadFile(dir_ / "manifest.json"));
  json["format_version"] = 1;
  json.erase("definition_sha256");
  json["model"]["activation"] = "tanh";  // not detectable in version 1, as before
  WriteFileAtomically(dir_ / "manifest.json", json.dump());
  const LoadedModel loaded = train::LoadCheckpoint(dir_);
  EXPECT_EQ(loaded.manifest.format_version, 1);
  EXPECT_EQ(loaded.manifest.model.activation, Activation::kTanh);
  torch_impl::SaveCheckpoint(dir_, BasisNetwork(loaded.manifest.model), loaded.manifest);
  const auto again = nlohmann::json::parse(ReadFile(dir_ / "manifest.json"));
  EXPECT_EQ(again["format_version"], 2);
  EXPECT_EQ(again["definition_sha256"], DefinitionHash(again["model"]));
  EXPECT_EQ(LoadError(), "");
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

// Rewrites one record of a LibTorch zip archive (data.pkl: the pickled tensors) and
// copies the others, as an attacker crafting a .pt would.
void RewriteRecord(const fs::path& path, const std::string& suffix, const std::function<void(std::string&)>& patch) {
  std::vector<std::pair<std::string, std::string>> records;
  {
    caffe2::serialize::PyTorchStreamReader reader(path.string());
    for (const auto& name : reader.getAllRecords()) {
      auto [data, size] = reader.getRecord(name);
      records.emplace_back(name, std::string(static_cast<const char*>(data.get()), size));
    }
  }
  caffe2::serialize::PyTorchStreamWriter writer(path.string());
  bool patched = false;
  for (auto& [name, bytes] : records) {
    if (name.size() >= suffix.size() && name.compare(name.size() - suffix.size(), suffix.size(), suffix) == 0) {
      patch(bytes);
      patched = true;
    }
    writer.writeRecord(name, bytes.data(), bytes.size());
  }
  writer.writeEndOfFile();
  ASSERT_TRUE(patched) << "no record " << suffix;
}

TEST_F(CheckpointTest, CraftedStridesBeyondTheStorageAreRejectedBeforeCopying) {
  auto json = nlohmann::json::parse(ReadFile(dir_ / "manifest.json"));
  const fs::path weights = dir_ / json["weights_file"].get<std::string>();
  // weight_0 is [3, 8, 16] with strides (128, 16, 1), pickled as MARK BININT1 128, 16, 1
  // TUPLE. Declare a first stride of 2^24 (BININT) instead: 2^25 elements past a
  // 384-element storage.
  const std::string contiguous("(K\x80K\x10K\x01t", 8);
  const std::string crafted("(J\x00\x00\x00\x01K\x10K\x01t", 11);
  RewriteRecord(weights, "data.pkl", [&](std::string& pickle) {
    const auto at = pickle.find(contiguous);
    ASSERT_NE(at, std::string::npos) << "stride tuple not found in data.pkl";
    pickle.replace(at, contiguous.size(), crafted);
  });
  json["weights_hash"] = WeightsHash(weights);  // the hash is no defence: the attacker rewrites it
  WriteFileAtomically(dir_ / "manifest.json", json.dump());
  const std::string error = LoadError();
  EXPECT_NE(error.find("parameter 'weight_0': sizes [3, 8, 16] and strides [16777216, 16, 1]"), std::string::npos)
      << error;
  EXPECT_NE(error.find("of a storage holding 384"), std::string::npos) << error;
}

// BINUNICODE: opcode 'X', the length (4 bytes, little-endian), the UTF-8 bytes.
std::string Binunicode(const std::string& text) {
  std::string op = "X" + std::string(4, '\0') + text;
  const auto size = static_cast<std::uint32_t>(text.size());
  std::memcpy(op.data() + 1, &size, 4);
  return op;
}

// Where the pickle names the storage of parameter `name`: the first of the storage keys
// (the record names data/<key>) written after the parameter's name, as its persistent id
// ('storage', <type>, key, location, numel) comes right after it. Sets *key.
std::size_t StorageKeyPosition(const std::string& pickle, const std::string& name, const std::vector<std::string>& keys,
                               std::string* key) {
  const std::size_t after = pickle.find(Binunicode(name));
  if (after == std::string::npos) return std::string::npos;
  std::size_t best = std::string::npos;
  for (const auto& k : keys) {
    const std::size_t at = pickle.find(Binunicode(k), after);
    if (at < best) best = at, *key = k;
  }
  return best;
}

TEST_F(CheckpointTest, AStoragePointedAtASmallerRecordIsRejectedBeforeAnyRead) {
  auto json = nlohmann::json::parse(ReadFile(dir_ / "manifest.json"));
  const fs::path weights = dir_ / json["weights_file"].get<std::string>();
  // The smallest storage record, and weight_1's ([3, 16, 16]: 768 floats).
  std::vector<std::string> keys;
  std::string small_key;
  std::size_t small_bytes = 0;
  {
    caffe2::serialize::PyTorchStreamReader reader(weights.string());
    for (const auto& name : reader.getAllRecords()) {
      if (name.rfind("data/", 0) != 0) continue;
      keys.push_back(name.substr(5));
      const std::size_t bytes = std::get<1>(reader.getRecord(name));
      if (small_key.empty() || bytes < small_bytes) small_key = keys.back(), small_bytes = bytes;
    }
  }
  ASSERT_FALSE(small_key.empty());
  ASSERT_LT(small_bytes, 768u * 4u);
  // The pickle still says 768 elements; only the record it names changes.
  RewriteRecord(weights, "data.pkl", [&](std::string& pickle) {
    std::string key;
    const std::size_t at = StorageKeyPosition(pickle, "weight_1", keys, &key);
    ASSERT_NE(at, std::string::npos) << "weight_1's storage key not found in data.pkl";
    ASSERT_NE(key, small_key);
    pickle.replace(at, Binunicode(key).size(), Binunicode(small_key));
  });
  json["weights_hash"] = WeightsHash(weights);  // the attacker rewrites the hash too
  WriteFileAtomically(dir_ / "manifest.json", json.dump());
  const std::string error = LoadError();
  EXPECT_NE(error.find("parameter 'weight_1': sizes [3, 16, 16] and strides [256, 16, 1]"), std::string::npos) << error;
  EXPECT_NE(error.find("of a storage holding " + std::to_string(small_bytes / 4) + " (its record in the file has " +
                       std::to_string(small_bytes) + " bytes)"),
            std::string::npos)
      << error;
}

TEST_F(CheckpointTest, NotACheckpointDirectory) {
  fs::remove(dir_ / "manifest.json");
  EXPECT_NE(LoadError().find("no manifest.json"), std::string::npos);
}

}  // namespace
}  // namespace terrafe::models
