// ALPaCA and MAML behind OnlineEstimator (issue 14), torch-free: the streaming posterior
// against a batch solve, the hand NODE gradient against finite differences, the inner loop,
// and the ALPaCA model file's refusals.
#include <cmath>
#include <filesystem>
#include <fstream>
#include <memory>
#include <vector>

#include <Eigen/Cholesky>
#include <gtest/gtest.h>

#include "../models/test_networks.h"
#include "terrafe/adapt/estimators.h"
#include "terrafe/adapt/meta_estimators.h"
#include "terrafe/core/body_frame.h"
#include "terrafe/core/error.h"
#include "terrafe/core/file_io.h"
#include "terrafe/core/rng.h"
#include "test_support.h"

namespace terrafe::adapt {
namespace {
namespace fs = std::filesystem;

models::AlpacaModel RandomAlpaca(std::uint64_t seed, int m = 5) {
  Rng rng(seed);
  models::AlpacaModel model;
  model.hidden = {12};
  model.activation = models::Activation::kTanh;
  model.feature_dim = m;
  model.features.activation = model.activation;
  int in = 8;
  for (int width : {12, m}) {
    models::DenseLayer layer;
    layer.weight.resize(width, in);
    layer.bias.resize(width);
    for (int r = 0; r < width; ++r) {
      for (int c = 0; c < in; ++c) layer.weight(r, c) = static_cast<float>(rng.Normal(0.0, 1.0 / std::sqrt(in)));
      layer.bias[r] = static_cast<float>(rng.Normal(0.0, 0.1));
    }
    model.features.layers.push_back(std::move(layer));
    in = width;
  }
  model.prior_mean.resize(m, 6);
  for (int r = 0; r < m; ++r) {
    for (int c = 0; c < 6; ++c) model.prior_mean(r, c) = rng.Normal(0.0, 0.5);
  }
  Eigen::MatrixXd a(m, m);
  for (int r = 0; r < m; ++r) {
    for (int c = 0; c < m; ++c) a(r, c) = rng.Normal(0.0, 0.3);
  }
  model.prior_precision = a * a.transpose() + 0.2 * Eigen::MatrixXd::Identity(m, m);
  for (int c = 0; c < 6; ++c) model.noise_variance(c) = 1e-3 * (c + 1);
  return model;
}

data::Transition RandomTransition(Rng& rng) {
  data::Transition t;
  t.state = {rng.Uniform(-10, 10), rng.Uniform(-10, 10), rng.Uniform(-3, 3),
             rng.Uniform(0, 3),    rng.Uniform(-0.5, 0.5), rng.Uniform(-1, 1)};
  t.command = {rng.Uniform(0, 3), rng.Uniform(-1, 1)};
  t.dt = rng.Uniform(0.08, 0.12);
  for (auto& d : t.delta) d = rng.Normal(0.0, 0.1);
  return t;
}

Vector6d Delta(const data::Transition& t) { return Eigen::Map<const Vector6d>(t.delta.data()); }

TEST(AlpacaEstimator, StreamingPosteriorIsTheBatchBayesianLinearRegression) {
  const auto model = std::make_shared<const models::AlpacaModel>(RandomAlpaca(1));
  const int m = model->feature_dim;
  AlpacaEstimator alpaca("alpaca", model, 1.0);
  Rng rng(2);
  std::vector<data::Transition> seen;
  for (int i = 0; i < 60; ++i) {
    seen.push_back(RandomTransition(rng));
    alpaca.Update(seen.back());
  }
  // Solved directly: Λn = Λ0 + ΨᵀΨ, Kn = Λn⁻¹ (ΨᵀY + Λ0 K̄).
  Eigen::MatrixXd psi(static_cast<long>(seen.size()), m), y(static_cast<long>(seen.size()), 6);
  for (std::size_t i = 0; i < seen.size(); ++i) {
    psi.row(static_cast<long>(i)) = model->Features(seen[i].state, seen[i].command, seen[i].dt).transpose();
    y.row(static_cast<long>(i)) = Delta(seen[i]).transpose();
  }
  const Eigen::MatrixXd lambda = model->prior_precision + psi.transpose() * psi;
  const Eigen::MatrixXd k = lambda.ldlt().solve(psi.transpose() * y + model->prior_precision * model->prior_mean);
  EXPECT_LT((alpaca.information() - lambda).cwiseAbs().maxCoeff(), 1e-10 * lambda.cwiseAbs().maxCoeff());
  EXPECT_LT((alpaca.mean() - k).cwiseAbs().maxCoeff(), 1e-9 * std::max(1.0, k.cwiseAbs().maxCoeff()));
  // Predictive: N(Knᵀψ, (1 + ψᵀΛn⁻¹ψ) Σε).
  const auto x = RandomTransition(rng);
  const Eigen::VectorXd q = model->Features(x.state, x.command, x.dt);
  const auto p = alpaca.Predict(x.state, x.command, x.dt);
  ASSERT_TRUE(p.has_covariance);
  EXPECT_LT((p.mean - k.transpose() * q).cwiseAbs().maxCoeff(), 1e-9);
  const double v = 1.0 + q.dot(lambda.ldlt().solve(q));
  const Matrix6d expected = (v * model->noise_variance).asDiagonal();
  EXPECT_LT((p.covariance - expected).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_EQ(alpaca.StateSize(), m * (m + 1) / 2 + 6 * m);
}

TEST(AlpacaEstimator, ForgettingIsTheDiscountedPosteriorWithThePriorHeld) {
  const auto model = std::make_shared<const models::AlpacaModel>(RandomAlpaca(3));
  const double rho = 0.9;
  AlpacaEstimator alpaca("alpaca", model, rho);
  Rng rng(4);
  const int n = 40;
  // Λn = Λ0 + Σ ρ^{n−i} ψψᵀ,  ΛnKn = Λ0K̄ + Σ ρ^{n−i} ψ yᵀ.
  Eigen::MatrixXd lambda = model->prior_precision, eta = model->prior_precision * model->prior_mean;
  std::vector<data::Transition> seen;
  for (int i = 0; i < n; ++i) seen.push_back(RandomTransition(rng));
  for (int i = 0; i < n; ++i) {
    alpaca.Update(seen[static_cast<std::size_t>(i)]);
    const auto& t = seen[static_cast<std::size_t>(i)];
    const Eigen::VectorXd psi = model->Features(t.state, t.command, t.dt);
    const double w = std::pow(rho, n - 1 - i);
    lambda += w * psi * psi.transpose();
    eta += w * psi * Delta(t).transpose();
  }
  EXPECT_LT((alpaca.information() - lambda).cwiseAbs().maxCoeff(), 1e-10);
  EXPECT_LT((alpaca.mean() - lambda.ldlt().solve(eta)).cwiseAbs().maxCoeff(), 1e-8);
}

TEST(AlpacaEstimator, PredictiveVarianceShrinksWithDataAndResetRestoresThePrior) {
  const auto model = std::make_shared<const models::AlpacaModel>(RandomAlpaca(5));
  AlpacaEstimator alpaca("alpaca", model, 1.0);
  Rng rng(6);
  const auto probe = RandomTransition(rng);
  const auto prior = alpaca.Predict(probe.state, probe.command, probe.dt);
  // Σε is the floor: the predictive variance is (1 + ψᵀΛ⁻¹ψ) Σε ≥ Σε.
  EXPECT_GT(prior.covariance(0, 0), model->noise_variance(0));
  double last = prior.covariance(0, 0);
  for (int i = 0; i < 30; ++i) {
    alpaca.Update(RandomTransition(rng));
    const double v = alpaca.Predict(probe.state, probe.command, probe.dt).covariance(0, 0);
    EXPECT_LE(v, last * (1.0 + 1e-12)) << "update " << i;  // Λ only grows
    EXPECT_GE(v, model->noise_variance(0));
    last = v;
  }
  EXPECT_LT(last, prior.covariance(0, 0));
  // An update the same as before it: the same ψ again shrinks it further.
  alpaca.Update(probe);
  EXPECT_LT(alpaca.Predict(probe.state, probe.command, probe.dt).covariance(0, 0), last);
  alpaca.Reset();
  EXPECT_EQ(alpaca.mean(), model->prior_mean);
  EXPECT_LT((alpaca.information() - model->prior_precision).cwiseAbs().maxCoeff(), 1e-12);
  const auto again = alpaca.Predict(probe.state, probe.command, probe.dt);
  EXPECT_LT((again.mean - prior.mean).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_NEAR(again.covariance(0, 0), prior.covariance(0, 0), 1e-15);
  // Non-finite transitions are ignored.
  auto bad = RandomTransition(rng);
  bad.delta[2] = std::nan("");
  alpaca.Update(bad);
  EXPECT_EQ(alpaca.mean(), model->prior_mean);
}

TEST(AlpacaModel, WriteLoadRoundTripAndBadFilesAreClearErrors) {
  const fs::path root = terrafe::testing::TempRoot() / "alpaca_model";
  fs::remove_all(root);
  const auto model = RandomAlpaca(7);
  const fs::path dir = root / "checkpoint";
  models::WriteAlpacaModel(dir, model);
  const auto loaded = models::LoadAlpacaModel(root);  // a run folder: its checkpoint/
  EXPECT_EQ(loaded.prior_mean, model.prior_mean);
  EXPECT_EQ(loaded.prior_precision, model.prior_precision);
  EXPECT_EQ(loaded.noise_variance, model.noise_variance);
  Rng rng(8);
  const auto t = RandomTransition(rng);
  EXPECT_EQ(loaded.Features(t.state, t.command, t.dt), model.Features(t.state, t.command, t.dt));

  const fs::path weights = dir / "alpaca-0.bin";
  const std::string original = ReadFile(weights);
  auto expect_error = [&](const std::string& needle) {
    try {
      models::LoadAlpacaModel(dir);
      ADD_FAILURE() << "no error, expected one containing '" << needle << "'";
    } catch (const models::AlpacaModelError& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  };
  std::string flipped = original;
  flipped[100] = static_cast<char>(flipped[100] ^ 0x40);
  WriteFileAtomically(weights, flipped);
  expect_error("corrupted or tampered with");
  WriteFileAtomically(weights, original.substr(0, original.size() - 8));
  expect_error("bytes");
  WriteFileAtomically(weights, original);
  // A manifest whose dimensions do not match its weights.
  const std::string manifest = ReadFile(dir / "alpaca.json");
  auto json = nlohmann::json::parse(manifest);
  json["feature_dim"] = 6;
  WriteFileAtomically(dir / "alpaca.json", json.dump());
  expect_error("field 'weights_bytes'");
  json = nlohmann::json::parse(manifest);
  json["format_version"] = 9;
  WriteFileAtomically(dir / "alpaca.json", json.dump());
  expect_error("field 'format_version'");
  WriteFileAtomically(dir / "alpaca.json", manifest);
  EXPECT_NO_THROW(models::LoadAlpacaModel(dir));
  // Another kind of model folder is told so.
  const fs::path fe = root / "fe";
  fs::create_directories(fe);
  WriteFileAtomically(fe / "model.json", "{}");
  try {
    models::LoadAlpacaModel(fe);
    ADD_FAILURE() << "an FE folder loaded as ALPaCA";
  } catch (const models::AlpacaModelError& e) {
    EXPECT_NE(std::string(e.what()).find("not an ALPaCA one"), std::string::npos) << e.what();
  }
  // A prior precision that is not positive definite cannot be written.
  auto bad = model;
  bad.prior_precision(0, 0) = -1.0;
  EXPECT_THROW(models::WriteAlpacaModel(root / "bad", bad), std::invalid_argument);
  // Nor can an estimator be made with a bad forgetting factor.
  EXPECT_THROW(AlpacaEstimator("a", std::make_shared<const models::AlpacaModel>(model), 0.0), std::invalid_argument);
}

// ------------------------------------------------------------------ MAML

std::shared_ptr<const models::BasisSet> RandomNode(std::uint64_t seed, models::Integrator integrator) {
  models::ModelConfig config;
  config.kind = models::ModelKind::kNeuralOde;
  config.num_bases = 1;
  config.hidden = {16, 16};
  config.activation = models::Activation::kTanh;
  config.integrator = integrator;
  Rng rng(seed);
  return std::make_shared<const models::BasisSet>(config,
                                                  std::vector<models::MlpWeights>{models::testing::RandomMlp(config, rng, 1.0f)});
}

models::NodeBatch RandomBatch(Rng& rng, int n) {
  models::NodeBatch b;
  b.states.resize(n, 6);
  b.commands.resize(n, 2);
  b.targets.resize(n, 6);
  b.dt.resize(n);
  for (int i = 0; i < n; ++i) {
    const auto t = RandomTransition(rng);
    for (int c = 0; c < 6; ++c) {
      b.states(i, c) = t.state[c];
      b.targets(i, c) = t.delta[c];
    }
    b.commands(i, 0) = t.command[0];
    b.commands(i, 1) = t.command[1];
    b.dt(i) = t.dt;
  }
  return b;
}

TEST(NodeGradient, MatchesCentralFiniteDifferencesAndTheBasisSetIncrement) {
  for (const auto integrator : {models::Integrator::kRk4, models::Integrator::kEuler}) {
    const auto node = RandomNode(9, integrator);
    const auto shape = models::ShapeOf(node->bases()[0]);
    const Eigen::VectorXd theta = models::FlattenMlp(node->bases()[0]);
    Rng rng(10);
    const auto batch = RandomBatch(rng, 7);
    Vector6d w;
    w << 1, 2, 3, 4, 5, 6;
    Eigen::VectorXd grad;
    models::NodeOneStepLoss(shape, theta, integrator, batch, w, &grad);
    ASSERT_EQ(grad.size(), theta.size());
    const double h = 1e-6;
    double worst = 0.0;
    for (long i = 0; i < theta.size(); i += 7) {
      Eigen::VectorXd plus = theta, minus = theta;
      plus[i] += h;
      minus[i] -= h;
      const double fd = (models::NodeOneStepLoss(shape, plus, integrator, batch, w, nullptr) -
                         models::NodeOneStepLoss(shape, minus, integrator, batch, w, nullptr)) /
                        (2 * h);
      worst = std::max(worst, std::abs(fd - grad[i]) / std::max(1e-3, std::abs(grad[i])));
    }
    EXPECT_LT(worst, 1e-5) << models::ToString(integrator);
    // The double-precision increment is the float BasisSet's, to float rounding.
    const auto t = RandomTransition(rng);
    const Vector6d g = models::NodeIncrement(shape, theta, integrator, t.state, t.command, t.dt);
    const auto ref = EvaluateBases(*node, t.state, t.command, t.dt);
    EXPECT_LT((g - ref.col(0)).cwiseAbs().maxCoeff(), 1e-5);
  }
}

TEST(MamlEstimator, AnInnerStepLowersTheWindowLossAndResetRestoresTheInitialisation) {
  const auto node = RandomNode(11, models::Integrator::kRk4);
  MamlRunOptions o;
  o.inner_steps = 1;
  o.inner_lr = 1e-3;
  o.window = 20;
  MamlEstimator maml("maml", node, o, Vector6d::Ones());
  Rng rng(12);
  const auto probe = RandomTransition(rng);
  const Vector6d before = maml.Predict(probe.state, probe.command, probe.dt).mean;
  EXPECT_LT((before - EvaluateBases(*node, probe.state, probe.command, probe.dt).col(0)).cwiseAbs().maxCoeff(), 1e-5);
  for (int i = 0; i < 25; ++i) maml.Update(RandomTransition(rng));
  EXPECT_EQ(maml.StateSize(), maml.parameters().size() + 20 * 15);
  // One small gradient step from θ0 lowers the loss on the window it was taken on.
  EXPECT_LT(maml.WindowLoss(maml.parameters()), maml.WindowLoss(maml.initial_parameters()));
  EXPECT_NE(maml.Predict(probe.state, probe.command, probe.dt).mean, before);
  maml.Reset();
  EXPECT_EQ(maml.parameters(), maml.initial_parameters());
  EXPECT_EQ(maml.Predict(probe.state, probe.command, probe.dt).mean, before);
  // A function encoder is not a NODE.
  models::ModelConfig fe;
  fe.num_bases = 2;
  fe.hidden = {8};
  Rng r2(13);
  auto bases = std::make_shared<const models::BasisSet>(
      fe, std::vector<models::MlpWeights>{models::testing::RandomMlp(fe, r2), models::testing::RandomMlp(fe, r2)});
  EXPECT_THROW(MamlEstimator("maml", bases, o, Vector6d::Ones()), std::invalid_argument);
  o.window = 0;
  EXPECT_THROW(MamlEstimator("maml", node, o, Vector6d::Ones()), std::invalid_argument);
}

TEST(MamlEstimator, SafeguardKeepsTheInitialisationWhenTheInnerLoopDiverges) {
  const auto node = RandomNode(14, models::Integrator::kRk4);
  MamlRunOptions o;
  o.inner_steps = 3;
  o.inner_lr = 1e4;  // far too large: the inner loop overshoots
  o.window = 10;
  MamlEstimator plain("maml", node, o, Vector6d::Ones());
  o.safeguard = true;
  MamlEstimator guarded("maml", node, o, Vector6d::Ones());
  Rng rng(15);
  for (int i = 0; i < 12; ++i) {
    const auto t = RandomTransition(rng);
    plain.Update(t);
    guarded.Update(t);
  }
  EXPECT_GT(plain.WindowLoss(plain.parameters()), plain.WindowLoss(plain.initial_parameters()));
  EXPECT_EQ(guarded.parameters(), guarded.initial_parameters());
  EXPECT_EQ(guarded.rejected_updates(), 12);
  // A sensible step is kept.
  o.inner_lr = 1e-3;
  MamlEstimator sensible("maml", node, o, Vector6d::Ones());
  for (int i = 0; i < 12; ++i) sensible.Update(RandomTransition(rng));
  EXPECT_EQ(sensible.rejected_updates(), 0);
  EXPECT_LT(sensible.WindowLoss(sensible.parameters()), sensible.WindowLoss(sensible.initial_parameters()));
}

}  // namespace
}  // namespace terrafe::adapt
