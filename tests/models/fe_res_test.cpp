// FE + Res (the paper's FE+Res variant): dx = g_res + Σ α_j G_j, α fitted by the ridge
// least squares on dx − g_res. The runtime side: the model, its file, the coefficient fit.
#include <filesystem>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "test_networks.h"
#include "test_support.h"
#include "terrafe/core/file_io.h"
#include "terrafe/models/function_encoder.h"
#include "terrafe/models/prior.h"
#include "terrafe/models/rk4.h"
#include "terrafe/models/runtime_model.h"

namespace terrafe::models {
namespace {

namespace fs = std::filesystem;

ModelConfig SmallFeRes(int k = 4) {
  ModelConfig config;
  config.num_bases = k;
  config.hidden = {16, 16};
  config.residual = true;
  return config;
}

BasisSet RandomSet(const ModelConfig& config, std::uint64_t seed) {
  Rng rng(seed);
  std::vector<MlpWeights> networks;
  for (int j = 0; j < config.NumNetworks(); ++j) networks.push_back(testing::RandomMlp(config, rng));
  return BasisSet(config, std::move(networks));
}

// One RK4 step of one network, written out here (not through BasisSet), in float like the runtime.
StateBatch DirectIncrement(const MlpWeights& mlp, const ModelBatch& batch) {
  RowMatrixXf s = batch.states.cast<float>();
  s.leftCols(3).setZero();
  const RowMatrixXf u = batch.commands.cast<float>();
  auto field = [&](const RowMatrixXf& x) {
    RowMatrixXf in(x.rows(), ModelConfig::kInputDim);
    in.leftCols(kStateDim) = x;
    in.rightCols(kCommandDim) = u;
    return mlp.Forward(in);
  };
  const RowMatrixXf d = Rk4Increment(s, Eigen::VectorXf(batch.dt.cast<float>()), field);
  return d.cast<double>();
}

TEST(FeRes, ConfigCarriesTheFlagOnlyWhenSetAndRefusesItOnANeuralOde) {
  ModelConfig fe;
  const nlohmann::json plain = fe;
  EXPECT_FALSE(plain.contains("residual"));  // plain FE records (and their hashes) unchanged
  EXPECT_EQ(plain.size(), 6u);
  const nlohmann::json with = SmallFeRes();
  EXPECT_EQ(with.at("residual"), true);
  EXPECT_EQ(with.get<ModelConfig>(), SmallFeRes());
  EXPECT_EQ(ModelName(SmallFeRes()), "fe-res");
  EXPECT_EQ(ModelName(fe), "fe");
  EXPECT_EQ(SmallFeRes().NumParameters(), 5 * SmallFeRes().ParametersPerBasis());

  ModelConfig node = ModelConfig::PaperNeuralOde();
  node.residual = true;
  std::string error;
  EXPECT_FALSE(node.IsValid(&error));
  EXPECT_NE(error.find("residual"), std::string::npos) << error;
  nlohmann::json bad = with;
  bad["residual"] = "yes";
  try {
    (void)bad.get<ModelConfig>();
    ADD_FAILURE() << "a non-boolean residual was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("residual"), std::string::npos) << e.what();
  }
}

TEST(FeRes, BasisSetSplitsTheResidualAndResidualAsBasisPutsItFirst) {
  const ModelConfig config = SmallFeRes(3);
  const BasisSet set = RandomSet(config, 1);
  EXPECT_EQ(set.num_bases(), 3);
  ASSERT_TRUE(set.has_residual());
  Rng rng(2);
  const ModelBatch batch = testing::RandomBatch(rng, 50);
  const auto g = set.Increments(batch);
  ASSERT_EQ(g.size(), 3u);
  const StateBatch r = set.ResidualIncrement(batch);
  EXPECT_EQ(r, DirectIncrement(set.residual(), batch));
  for (int j = 0; j < 3; ++j) EXPECT_EQ(g[j], DirectIncrement(set.bases()[j], batch));
  // As a plain FE of k + 1 bases: [g_res, G_1..k], so [1, α] is g_res + Σ α G.
  const BasisSet plain = ResidualAsBasis(set);
  EXPECT_FALSE(plain.config().residual);
  EXPECT_FALSE(plain.has_residual());
  const auto gp = plain.Increments(batch);
  ASSERT_EQ(gp.size(), 4u);
  EXPECT_EQ(gp[0], r);
  for (int j = 0; j < 3; ++j) EXPECT_EQ(gp[j + 1], g[j]);
  // A plain FE has no residual: zeros, and the accessor refuses.
  ModelConfig fe = config;
  fe.residual = false;
  const BasisSet no_res = RandomSet(fe, 3);
  EXPECT_EQ(no_res.ResidualIncrement(batch), StateBatch::Zero(50, kStateDim));
  EXPECT_THROW((void)no_res.residual(), std::logic_error);
  // The wrong number of networks is refused, naming the residual.
  std::vector<MlpWeights> three(set.bases().begin(), set.bases().end());
  try {
    BasisSet(config, three);
    ADD_FAILURE() << "k networks accepted for k bases and a residual";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("residual"), std::string::npos) << e.what();
  }
}

TEST(FeRes, LeastSquaresRecoversAlphaExactlyAndNeverFitsTheResidual) {
  ModelConfig config = SmallFeRes(4);
  config.ridge_lambda = 0.0;  // exact recovery
  FunctionEncoder fe(RandomSet(config, 5));
  EXPECT_EQ(fe.kind(), "fe-res");
  Rng rng(6);
  const ModelBatch examples = testing::RandomBatch(rng, 200);
  const Eigen::Vector4d truth(0.7, -1.3, 0.25, 2.0);
  const BasisEvaluation at_examples = EvaluateBases(fe.bases(), examples);
  const StateBatch targets = at_examples.residual + Combine(at_examples.increments, truth);
  const Eigen::VectorXd alpha = fe.FitCoefficients(examples, targets);
  EXPECT_LT((alpha - truth).cwiseAbs().maxCoeff(), 1e-9) << alpha.transpose();
  // Predictions elsewhere: residual + Σ α G.
  const ModelBatch queries = testing::RandomBatch(rng, 80);
  const BasisEvaluation at_queries = EvaluateBases(fe.bases(), queries);
  const StateBatch expected = at_queries.residual + Combine(at_queries.increments, truth);
  EXPECT_LT((fe.Predict(queries) - expected).cwiseAbs().maxCoeff(), 1e-9 * expected.cwiseAbs().maxCoeff());
  // A target that is the residual alone: targets − residual is exactly 0, so α is exactly 0.
  const Eigen::VectorXd zero = fe.FitCoefficients(examples, at_examples.residual);
  EXPECT_EQ(zero, Eigen::VectorXd::Zero(4));
  EXPECT_EQ(fe.Predict(queries), at_queries.residual);
  // The mean-terrain prior (training's) fits on the same targets.
  std::vector<data::Transition> transitions;
  for (int i = 0; i < examples.rows(); ++i) {
    data::Transition t;
    for (int c = 0; c < kStateDim; ++c) {
      t.state[c] = examples.states(i, c);
      t.delta[c] = targets(i, c);
    }
    t.command = {examples.commands(i, 0), examples.commands(i, 1)};
    t.dt = examples.dt[i];
    transitions.push_back(t);
  }
  const ModelPrior prior = MeanTerrainPrior(fe.bases(), {TerrainTransitions{"scene0", transitions}});
  ASSERT_EQ(prior.alpha.size(), 4u);
  for (int j = 0; j < 4; ++j) EXPECT_NEAR(prior.alpha[static_cast<std::size_t>(j)], truth[j], 1e-6);
}

class FeResFileTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = terrafe::testing::TempRoot() /
           ("terrafe_feres_" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  fs::path dir_;
};

TEST_F(FeResFileTest, RuntimeModelRoundTripsTheResidual) {
  const BasisSet set = RandomSet(SmallFeRes(3), 7);
  ModelPrior prior{{0.5, -0.25, 1.0}, {"scene0"}};
  WriteRuntimeModel(dir_, set, 12, prior);
  const auto manifest = nlohmann::json::parse(ReadFile(dir_ / kRuntimeManifestName));
  EXPECT_EQ(manifest["model"]["residual"], true);
  EXPECT_EQ(manifest["weights_bytes"].get<long>(), 4 * 4 * SmallFeRes().ParametersPerBasis());
  const RuntimeModel loaded = LoadModel(dir_);
  ASSERT_TRUE(loaded.bases.has_residual());
  EXPECT_EQ(loaded.bases.num_bases(), 3);
  for (std::size_t l = 0; l < set.residual().layers.size(); ++l) {
    EXPECT_EQ(loaded.bases.residual().layers[l].weight, set.residual().layers[l].weight);
    EXPECT_EQ(loaded.bases.residual().layers[l].bias, set.residual().layers[l].bias);
  }
  // The loaded model predicts g_res + Σ prior_j G_j, bit for bit the same as the written one.
  const auto model = MakeDynamicsModel(loaded);
  EXPECT_EQ(model->kind(), "fe-res");
  Rng rng(8);
  const ModelBatch batch = testing::RandomBatch(rng, 40);
  const Eigen::Vector3d alpha(0.5, -0.25, 1.0);
  EXPECT_EQ(model->Predict(batch), Combine(EvaluateBases(set, batch), alpha));
}

TEST_F(FeResFileTest, PlainFeFileHasNoFlagAndPredictsAsTheDirectSum) {
  ModelConfig config = SmallFeRes(3);
  config.residual = false;
  const BasisSet set = RandomSet(config, 9);
  WriteRuntimeModel(dir_, set, 3, ModelPrior{{0.2, 0.3, 0.5}, {"scene0"}});
  const auto manifest = nlohmann::json::parse(ReadFile(dir_ / kRuntimeManifestName));
  EXPECT_FALSE(manifest["model"].contains("residual"));
  const auto model = MakeDynamicsModel(LoadModel(dir_));
  Rng rng(10);
  const ModelBatch batch = testing::RandomBatch(rng, 40);
  // Bit-identical to the pre-FE+Res sum: 0 + α_1 G_1 + α_2 G_2 + α_3 G_3 of the directly integrated networks.
  StateBatch expected = StateBatch::Zero(40, kStateDim);
  const double alpha[3] = {0.2, 0.3, 0.5};
  for (int j = 0; j < 3; ++j) expected += alpha[j] * DirectIncrement(set.bases()[j], batch);
  EXPECT_EQ(model->Predict(batch), expected);
}

TEST_F(FeResFileTest, MismatchedFilesAreRefusedByName) {
  // An FE's weights under a manifest that says fe-res: the size does not match.
  ModelConfig config = SmallFeRes(3);
  config.residual = false;
  WriteRuntimeModel(dir_, RandomSet(config, 11), 1, ModelPrior{});
  auto manifest = nlohmann::json::parse(ReadFile(dir_ / kRuntimeManifestName));
  manifest["model"]["residual"] = true;
  WriteFileAtomically(dir_ / kRuntimeManifestName, manifest.dump(2));
  try {
    LoadModel(dir_);
    ADD_FAILURE() << "loaded an FE's weights as an FE + Res";
  } catch (const RuntimeModelError& e) {
    EXPECT_NE(std::string(e.what()).find("weights_bytes"), std::string::npos) << e.what();
  }
  // A NODE manifest with the flag.
  manifest["model"]["kind"] = "node";
  manifest["model"]["num_bases"] = 1;
  WriteFileAtomically(dir_ / kRuntimeManifestName, manifest.dump(2));
  try {
    LoadModel(dir_);
    ADD_FAILURE() << "loaded a NODE with a residual";
  } catch (const RuntimeModelError& e) {
    EXPECT_NE(std::string(e.what()).find("residual"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace terrafe::models
