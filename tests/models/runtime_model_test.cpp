// The LibTorch-free runtime model: write/load round trip, the paths LoadModel accepts,
// and hostile files (non-finite weights, tampering, absurd sizes, special files).
#include "terrafe/models/runtime_model.h"

#include <gtest/gtest.h>
#include <sys/stat.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>

#include "terrafe/core/file_io.h"
#include "terrafe/core/hash.h"
#include "terrafe/models/checkpoint.h"
#include "terrafe/models/function_encoder.h"
#include "terrafe/models/prior.h"
#include "terrafe/models/transition_batch.h"
#include "test_networks.h"
#include "test_support.h"

namespace terrafe::models {
namespace {

namespace fs = std::filesystem;

ModelConfig SmallFe(int k = 3) {
  ModelConfig config;
  config.num_bases = k;
  config.hidden = {16, 12};
  return config;
}

BasisSet RandomBases(const ModelConfig& config, std::uint64_t seed) {
  Rng rng(seed);
  std::vector<MlpWeights> bases;
  for (int j = 0; j < config.num_bases; ++j) bases.push_back(testing::RandomMlp(config, rng));
  return BasisSet(config, std::move(bases));
}

class RuntimeModelTest : public ::testing::Test {
 protected:
  void SetUp() override {
    run_ = terrafe::testing::TempRoot() /
           ("runtime_" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
    fs::remove_all(run_);
    dir_ = run_ / "checkpoint";
    fs::create_directories(dir_);
    WriteRuntimeModel(dir_, bases_, 42, prior_);
  }
  void TearDown() override { fs::remove_all(run_); }

  nlohmann::json Manifest() const { return nlohmann::json::parse(ReadFile(dir_ / kRuntimeManifestName)); }
  void SetManifest(const nlohmann::json& json) const { WriteFileAtomically(dir_ / kRuntimeManifestName, json.dump(2)); }
  fs::path WeightsPath() const { return dir_ / Manifest()["weights_file"].get<std::string>(); }

  std::string LoadError(const fs::path& path) const {
    try {
      LoadModel(path);
    } catch (const RuntimeModelError& e) {
      return e.what();
    }
    return "(loaded)";
  }
  std::string LoadError() const { return LoadError(dir_); }

  // Overwrites float `index` of the weights file and (optionally) re-hashes it, as a
  // careful attacker or a buggy trainer would.
  void PatchFloat(long index, float value, bool rehash) const {
    const fs::path path = WeightsPath();
    std::string bytes = ReadFile(path);
    std::memcpy(bytes.data() + 4 * index, &value, 4);
    WriteFileAtomically(path, bytes);
    if (rehash) {
      auto json = Manifest();
      json["weights_sha256"] = Sha256Hex(bytes);
      SetManifest(json);
    }
  }

  fs::path run_, dir_;
  BasisSet bases_ = RandomBases(SmallFe(), 11);
  ModelPrior prior_{{0.5, -0.25, 1.75}, {"scene0", "scene2", "scene7"}};
};

TEST_F(RuntimeModelTest, RoundTripIsBitIdenticalFromEveryAcceptedPath) {
  Rng rng(5);
  const ModelBatch batch = testing::RandomBatch(rng, 40);
  const auto expected = bases_.Increments(batch);
  for (const fs::path& path : {run_, dir_, dir_ / kRuntimeManifestName}) {
    const RuntimeModel model = LoadModel(path);
    EXPECT_EQ(model.dir, dir_) << path;
    EXPECT_EQ(model.manifest.model, SmallFe());
    EXPECT_EQ(model.manifest.step, 42);
    EXPECT_EQ(model.manifest.lambda(), SmallFe().ridge_lambda);
    EXPECT_EQ(model.manifest.prior.alpha, prior_.alpha);
    EXPECT_EQ(model.manifest.prior.scenes, prior_.scenes);
    for (int j = 0; j < bases_.num_bases(); ++j) {
      for (std::size_t l = 0; l < bases_.bases()[j].layers.size(); ++l) {
        EXPECT_EQ(model.bases.bases()[j].layers[l].weight, bases_.bases()[j].layers[l].weight);
        EXPECT_EQ(model.bases.bases()[j].layers[l].bias, bases_.bases()[j].layers[l].bias);
      }
    }
    const auto got = model.bases.Increments(batch);
    for (std::size_t j = 0; j < expected.size(); ++j) EXPECT_EQ(got[j], expected[j]) << "basis " << j;
  }
  // The file is exactly k * parameters float32 and its manifest says so.
  EXPECT_EQ(static_cast<long>(fs::file_size(WeightsPath())), SmallFe().NumParameters() * 4);
  EXPECT_EQ(Manifest()["weights_bytes"].get<long>(), SmallFe().NumParameters() * 4);
  EXPECT_EQ(Manifest()["weights_sha256"].get<std::string>(), Sha256HexOfFile(WeightsPath()));
}

TEST_F(RuntimeModelTest, LayoutIsFlatLittleEndianWeightThenBiasPerLayerPerBasis) {
  const std::string bytes = ReadFile(WeightsPath());
  auto at = [&](long index) {
    float v;
    std::memcpy(&v, bytes.data() + 4 * index, 4);  // this host is little-endian (x86-64)
    return v;
  };
  const auto& layers1 = bases_.bases()[1].layers;
  const long basis1 = SmallFe().ParametersPerBasis();
  EXPECT_EQ(at(basis1 + 0), layers1[0].weight(0, 0));
  EXPECT_EQ(at(basis1 + 1), layers1[0].weight(0, 1));  // row-major [out, in]
  EXPECT_EQ(at(basis1 + 8), layers1[0].weight(1, 0));
  EXPECT_EQ(at(basis1 + 16 * 8), layers1[0].bias[0]);
  EXPECT_EQ(at(basis1 + 16 * 8 + 16), layers1[1].weight(0, 0));
}

TEST_F(RuntimeModelTest, WritingAgainKeepsOneWeightsFile) {
  WriteRuntimeModel(dir_, bases_, 43, prior_);
  int bins = 0;
  for (const auto& e : fs::directory_iterator(dir_)) bins += e.path().extension() == ".bin";
  EXPECT_EQ(bins, 1);
  EXPECT_EQ(LoadModel(dir_).manifest.step, 43);
}

TEST_F(RuntimeModelTest, MakeDynamicsModelStartsAtThePrior) {
  const auto model = MakeDynamicsModel(LoadModel(dir_));
  const auto* fe = dynamic_cast<const FunctionEncoder*>(model.get());
  ASSERT_NE(fe, nullptr);
  EXPECT_EQ(fe->coefficients(), Eigen::Vector3d(0.5, -0.25, 1.75));
  WriteRuntimeModel(dir_, bases_, 44, ModelPrior{});
  const auto uniform = MakeDynamicsModel(LoadModel(dir_));
  EXPECT_EQ(dynamic_cast<const FunctionEncoder*>(uniform.get())->coefficients(), Eigen::Vector3d::Constant(1.0 / 3));
}

TEST_F(RuntimeModelTest, NonFiniteWeightIsRejectedNamingTheParameter) {
  // basis 1, layer 0, weight[out 2][in 3].
  PatchFloat(SmallFe().ParametersPerBasis() + 2 * 8 + 3, std::numeric_limits<float>::quiet_NaN(), true);
  EXPECT_NE(LoadError().find("non-finite weight nan at basis 1, layer 0 weight[2][3]"), std::string::npos)
      << LoadError();
  // basis 2, layer 2 (the output layer), bias[5].
  WriteRuntimeModel(dir_, bases_, 42, prior_);
  PatchFloat(3 * SmallFe().ParametersPerBasis() - 1, std::numeric_limits<float>::infinity(), true);
  EXPECT_NE(LoadError().find("basis 2, layer 2 bias[5]"), std::string::npos) << LoadError();
}

TEST_F(RuntimeModelTest, WriterRefusesNonFiniteWeights) {
  auto layers = bases_.bases();
  layers[0].layers[1].bias[3] = std::numeric_limits<float>::quiet_NaN();
  const BasisSet bad(SmallFe(), layers);
  try {
    WriteRuntimeModel(dir_, bad, 50, prior_);
    FAIL() << "wrote NaN weights";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("basis 0, layer 1 bias[3]"), std::string::npos) << e.what();
  }
  EXPECT_EQ(LoadModel(dir_).manifest.step, 42);  // the previous model is untouched
}

TEST_F(RuntimeModelTest, TamperedWeightsFailTheSha256) {
  PatchFloat(7, 0.123f, false);
  EXPECT_NE(LoadError().find("corrupted or tampered with (SHA-256"), std::string::npos) << LoadError();
}

TEST_F(RuntimeModelTest, HugeOrNonIntegerSizesAreRejectedBeforeAllocating) {
  const auto original = Manifest();
  struct Case {
    const char* field;
    nlohmann::json value;
    const char* expect;
  };
  const std::vector<Case> cases = {
      {"num_bases", 8.9e22, "field 'num_bases' = 8.9e+22: must be an integer in [1, 64]"},
      {"num_bases", 65, "must be an integer in [1, 64]"},
      {"num_bases", -3, "must be an integer in [1, 64]"},
      {"num_bases", 3.5, "must be an integer in [1, 64]"},
      {"num_bases", "3", "must be an integer"},
      {"num_bases", std::numeric_limits<std::uint64_t>::max(), "must be an integer in [1, 64]"},
      {"hidden", nlohmann::json::array({16, 100000}), "field 'hidden[1]' = 100000: must be an integer in [1, 4096]"},
      {"hidden", nlohmann::json::array({16, 5000}), "must be an integer in [1, 4096]"},
      {"hidden", nlohmann::json::array({1, 2, 3, 4, 5, 6, 7, 8, 9}), "must be an array of 1 to 8 widths"},
      {"hidden", 16, "must be an array"},
      {"activation", 3, "field 'activation' = 3: must be a string"},
  };
  for (const auto& c : cases) {
    auto json = original;
    json["model"][c.field] = c.value;
    SetManifest(json);
    const std::string error = LoadError();
    EXPECT_NE(error.find(c.expect), std::string::npos) << c.field << " = " << c.value.dump() << ": " << error;
    EXPECT_NE(error.find((dir_ / kRuntimeManifestName).string()), std::string::npos) << error;
    EXPECT_NE(error.find("field 'model'"), std::string::npos) << error;
  }
}

TEST_F(RuntimeModelTest, IllTypedTopLevelFieldsNameFileAndField) {
  const auto original = Manifest();
  const std::vector<std::pair<std::string, nlohmann::json>> cases = {
      {"step", "ten"},     {"step", 1e300},           {"weights_bytes", -4}, {"weights_bytes", 12},
      {"weights_file", 7}, {"weights_sha256", "abc"}, {"format_version", 3}, {"format_version", 1.5},
      {"prior", "none"},   {"surprise", 1},
  };
  for (const auto& [field, value] : cases) {
    auto json = original;
    json[field] = value;
    SetManifest(json);
    const std::string error = LoadError();
    EXPECT_NE(error.find((dir_ / kRuntimeManifestName).string() + ": field '" + field + "'"), std::string::npos)
        << field << " = " << value.dump() << ": " << error;
  }
  auto json = original;
  json["prior"]["alpha"] = {1.0, 2.0};
  SetManifest(json);
  EXPECT_NE(LoadError().find("field 'prior.alpha': has 2 values, the model has k = 3"), std::string::npos)
      << LoadError();
  json["prior"]["alpha"] = {1.0, nullptr, 2.0};
  SetManifest(json);
  EXPECT_NE(LoadError().find("field 'prior.alpha[1]'"), std::string::npos) << LoadError();
}

// The SHA-256 of the weights alone let an edited architecture load: the definition is
// hashed too (format version 2).
TEST_F(RuntimeModelTest, AnEditedDefinitionIsRefused) {
  const auto original = Manifest();
  EXPECT_EQ(original["format_version"], 2);
  EXPECT_EQ(original["definition_sha256"],
            DefinitionHash(nlohmann::json{{"model", original["model"]}, {"prior", original["prior"]}}));
  const std::vector<std::pair<std::string, nlohmann::json>> edits = {
      {"activation", "tanh"}, {"integrator", "euler"}, {"ridge_lambda", 0.5}};
  for (const auto& [field, value] : edits) {
    auto json = original;
    json["model"][field] = value;
    SetManifest(json);
    EXPECT_NE(LoadError().find("field 'definition_sha256': 'model' or 'prior' was edited"), std::string::npos)
        << field << ": " << LoadError();
  }
  auto json = original;
  json["prior"]["alpha"][1] = 9.0;
  SetManifest(json);
  EXPECT_NE(LoadError().find("was edited"), std::string::npos) << LoadError();
  json = original;
  json.erase("definition_sha256");
  SetManifest(json);
  EXPECT_NE(LoadError().find("field 'definition_sha256': missing"), std::string::npos) << LoadError();
  // Formatting is not an edit: the same JSON with other spacing loads.
  WriteFileAtomically(dir_ / kRuntimeManifestName, original.dump());
  EXPECT_EQ(LoadError(), "(loaded)");
}

// A version 1 model.json (no definition hash; every model written before) loads as before.
TEST_F(RuntimeModelTest, AVersionOneManifestLoadsAsBefore) {
  auto json = Manifest();
  json["format_version"] = 1;
  json.erase("definition_sha256");
  SetManifest(json);
  const RuntimeModel model = LoadModel(dir_);
  EXPECT_EQ(model.manifest.format_version, 1);
  EXPECT_EQ(ToJson(model.manifest), json);
  json["definition_sha256"] = std::string(64, '0');
  SetManifest(json);
  EXPECT_NE(LoadError().find("field 'definition_sha256': unknown field in format version 1"), std::string::npos)
      << LoadError();
  // The shipped models of docs/results are version 1.
  const fs::path shipped = fs::path(TERRAFE_SOURCE_DIR) / "docs/results/paper/models/fe-seed0/checkpoint";
  if (fs::exists(shipped / kRuntimeManifestName)) EXPECT_EQ(LoadModel(shipped).manifest.format_version, 1);
}

TEST_F(RuntimeModelTest, WeightsFileMustBeARegularFileInsideTheFolder) {
  const auto original = Manifest();
  auto with_file = [&](const std::string& name) {
    auto json = original;
    json["weights_file"] = name;
    SetManifest(json);
    return LoadError();
  };
  EXPECT_NE(with_file("../outside.bin").find("must be a plain file name inside the model folder"), std::string::npos);
  EXPECT_NE(with_file("/etc/passwd").find("must be a plain file name"), std::string::npos);
  EXPECT_NE(with_file("..").find("must be a plain file name"), std::string::npos);
  EXPECT_NE(with_file("").find("must be a plain file name"), std::string::npos);
  // A symlink to /dev/zero would read until memory runs out.
  fs::create_symlink("/dev/zero", dir_ / "zero.bin");
  EXPECT_NE(with_file("zero.bin").find("must be a regular file, not a symlink"), std::string::npos)
      << with_file("zero.bin");
  // A FIFO would block forever.
  ASSERT_EQ(::mkfifo((dir_ / "fifo.bin").c_str(), 0600), 0);
  EXPECT_NE(with_file("fifo.bin").find("must be a regular file"), std::string::npos) << with_file("fifo.bin");
  fs::create_directory(dir_ / "folder.bin");
  EXPECT_NE(with_file("folder.bin").find("must be a regular file"), std::string::npos) << with_file("folder.bin");
  EXPECT_NE(with_file("missing.bin").find("cannot open weights file: No such file or directory"), std::string::npos);
  // The manifest itself: no endless read either.
  fs::remove(dir_ / kRuntimeManifestName);
  fs::create_symlink("/dev/zero", dir_ / kRuntimeManifestName);
  EXPECT_NE(LoadError().find("must be a regular file of at most 1048576 bytes"), std::string::npos) << LoadError();
}

TEST_F(RuntimeModelTest, WeightsFileOfTheWrongSizeIsRejectedBeforeReading) {
  const std::string bytes = ReadFile(WeightsPath());
  WriteFileAtomically(WeightsPath(), bytes.substr(0, bytes.size() - 4));
  EXPECT_NE(LoadError().find("bytes, the manifest's architecture implies " + std::to_string(bytes.size())),
            std::string::npos)
      << LoadError();
  WriteFileAtomically(WeightsPath(), bytes + "xxxx");
  EXPECT_NE(LoadError().find("has " + std::to_string(bytes.size() + 4) + " bytes"), std::string::npos) << LoadError();
}

TEST_F(RuntimeModelTest, PathsThatAreNotRuntimeModelsAreExplained) {
  EXPECT_NE(LoadError(run_ / "nope").find("no such file or folder"), std::string::npos);
  fs::remove(dir_ / kRuntimeManifestName);
  EXPECT_NE(LoadError(run_).find("not a model folder"), std::string::npos) << LoadError(run_);
  // A LibTorch checkpoint without its runtime model: say how to make one.
  WriteFileAtomically(dir_ / "manifest.json", "{}");
  EXPECT_NE(LoadError(run_).find("has a LibTorch checkpoint but no runtime model"), std::string::npos);
  EXPECT_NE(LoadError(run_).find("terrafe export"), std::string::npos);
  EXPECT_NE(LoadError(dir_ / "manifest.json").find("not a runtime model"), std::string::npos);
  WriteFileAtomically(dir_ / kRuntimeManifestName, "{\"format\": ");
  EXPECT_NE(LoadError().find("malformed JSON"), std::string::npos);
  WriteFileAtomically(dir_ / kRuntimeManifestName, "{\"format\": \"terrafe-checkpoint\"}");
  EXPECT_NE(LoadError().find("not a terrafe runtime model"), std::string::npos);
}

TEST(MeanTerrainPrior, IsTheMeanOfPerTerrainFitsOverTheTerrainsWithEnoughData) {
  ModelConfig config = SmallFe(2);
  config.ridge_lambda = 1e-12;
  const BasisSet bases = RandomBases(config, 3);
  Rng rng(9);
  // Transitions that follow Σ α_j G_j exactly, for two terrains' α.
  auto terrain = [&](const Eigen::Vector2d& alpha, int n) {
    const ModelBatch batch = testing::RandomBatch(rng, n);
    const StateBatch dx = Combine(bases.Increments(batch), alpha);
    std::vector<data::Transition> out(static_cast<std::size_t>(n));
    for (int i = 0; i < n; ++i) {
      for (int c = 0; c < kStateDim; ++c) out[i].state[c] = batch.states(i, c), out[i].delta[c] = dx(i, c);
      out[i].command = {batch.commands(i, 0), batch.commands(i, 1)};
      out[i].dt = batch.dt[i];
    }
    return out;
  };
  const auto a = terrain({1.0, 0.5}, 300), b = terrain({0.2, 1.4}, 3000), tiny = terrain({9.0, 9.0}, 10);
  const ModelPrior prior = MeanTerrainPrior(bases, {{"ice", a}, {"short", tiny}, {"pavement", b}}, 20, 1000);
  EXPECT_EQ(prior.scenes, (std::vector<std::string>{"ice", "pavement"}));
  ASSERT_EQ(prior.alpha.size(), 2u);
  EXPECT_NEAR(prior.alpha[0], 0.6, 1e-6);
  EXPECT_NEAR(prior.alpha[1], 0.95, 1e-6);
  EXPECT_THROW(MeanTerrainPrior(bases, {{"short", tiny}}, 20, 1000), std::invalid_argument);
}

}  // namespace
// A manifest whose "format" is not a string (found by fuzz_manifest) is not a checkpoint:
// a CheckpointError naming the file, not nlohmann's type error escaping the loader.
TEST(CheckpointManifest, AFormatThatIsNotAStringIsACheckpointError) {
  const auto dir = std::filesystem::path(::testing::TempDir()) / "terrafe_manifest_format_number";
  std::filesystem::create_directories(dir);
  WriteFileAtomically(dir / "manifest.json",
                      "{\"format\": 0, \"weig\": 0, \"weights_file\": \"weights-0.pt\", \"weights_hash\": \"3274a36991a96639\"}\n");
  try {
    (void)ReadManifest(dir);
    ADD_FAILURE() << "a manifest with a numeric format was read";
  } catch (const CheckpointError& e) {
    EXPECT_NE(std::string(e.what()).find("not a terrafe checkpoint"), std::string::npos) << e.what();
  }
  std::filesystem::remove_all(dir);
}

}  // namespace terrafe::models
