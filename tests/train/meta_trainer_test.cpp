// Meta-training of ALPaCA and MAML (issue 14) on a synthetic terrain family, the hand NODE
// gradient of the run-time MAML inner loop against LibTorch autograd, and the refusals of
// mismatched folders.
#include <cmath>
#include <filesystem>

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "terrafe/adapt/meta_estimators.h"
#include "terrafe/core/body_frame.h"
#include "terrafe/core/file_io.h"
#include "terrafe/core/rng.h"
#include "terrafe/models/checkpoint.h"
#include "terrafe/train/meta_trainer.h"
#include "test_support.h"

namespace terrafe::train {
namespace {
namespace fs = std::filesystem;

// Transitions of a terrain with gain a: velocities relax to the commands at rate a.
// One exact Euler step of the body-frame model (the increments are what ALPaCA and the
// NODE predict), plus a little noise.
std::vector<data::Transition> Terrain(double a, int n, std::uint64_t seed) {
  Rng rng(seed);
  std::vector<data::Transition> out;
  for (int i = 0; i < n; ++i) {
    data::Transition t;
    t.state = {0, 0, 0, rng.Uniform(0, 3), rng.Uniform(-0.3, 0.3), rng.Uniform(-1, 1)};
    t.command = {rng.Uniform(0, 3), rng.Uniform(-1, 1)};
    t.dt = 0.1;
    t.time = 0.1 * i;
    const double dt = t.dt;
    t.delta = {t.state[kVx] * dt,
               t.state[kVy] * dt,
               t.state[kWz] * dt,
               a * (t.command[0] - t.state[kVx]) * dt,
               -1.5 * t.state[kVy] * dt,
               a * (t.command[1] - t.state[kWz]) * dt};
    for (auto& d : t.delta) d += rng.Normal(0.0, 1e-3);
    out.push_back(t);
  }
  return out;
}

class MetaTrainerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    out_ = terrafe::testing::TempRoot() /
           ("terrafe_meta_" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
    fs::remove_all(out_);
    int seed = 0;
    for (double a : {0.5, 1.0, 2.0, 3.0, 4.0}) {
      SceneData s;
      s.scene = "a" + std::to_string(a);
      s.train = Terrain(a, 400, ++seed);
      scenes_.push_back(s);
    }
  }
  void TearDown() override { fs::remove_all(out_); }
  fs::path out_;
  std::vector<SceneData> scenes_;
};

double Mse(const adapt::OnlineEstimator& e, const std::vector<data::Transition>& ts) {
  double sum = 0.0;
  for (const auto& t : ts) {
    const auto p = e.Predict(t.state, t.command, t.dt);
    sum += (p.mean - Eigen::Map<const adapt::Vector6d>(t.delta.data())).squaredNorm() / 6.0;
  }
  return sum / static_cast<double>(ts.size());
}

TEST_F(MetaTrainerTest, TrainedAlpacaBeatsItsPriorOnAnUnseenTerrainOfTheFamily) {
  AlpacaTrainerOptions o;
  o.hidden = {16};
  o.feature_dim = 8;
  o.steps = 400;
  o.learning_rate = 3e-3;
  o.functions_per_batch = 8;
  o.max_context = 20;
  o.query_points = 40;
  o.num_threads = 1;
  o.seed = 3;
  const auto summary = TrainAlpaca(o, scenes_, out_, false);
  EXPECT_FALSE(summary.already_complete);
  EXPECT_LT(summary.final_loss, summary.first_loss);  // the posterior-predictive NLL fell
  const auto model = std::make_shared<const models::AlpacaModel>(models::LoadAlpacaModel(out_));
  EXPECT_EQ(model->feature_dim, 8);
  // An unseen gain between the training ones: 30 transitions, then 300 held-out ones.
  const auto context = Terrain(1.5, 30, 100), held_out = Terrain(1.5, 300, 101);
  adapt::AlpacaEstimator alpaca("alpaca", model, 1.0);
  const double prior_mse = Mse(alpaca, held_out);
  double prior_nll = 0.0, posterior_nll = 0.0;
  auto nll = [&](const data::Transition& t) {
    const auto p = alpaca.Predict(t.state, t.command, t.dt);
    double v = 0.0;
    for (int c = 0; c < 6; ++c) {
      const double s = p.covariance(c, c), e = p.mean[c] - t.delta[c];
      v += 0.5 * (std::log(2 * M_PI * s) + e * e / s);
    }
    return v;
  };
  for (const auto& t : held_out) prior_nll += nll(t);
  for (const auto& t : context) alpaca.Update(t);
  const double posterior_mse = Mse(alpaca, held_out);
  for (const auto& t : held_out) posterior_nll += nll(t);
  EXPECT_LT(posterior_mse, 0.5 * prior_mse) << prior_mse << " -> " << posterior_mse;
  EXPECT_LT(posterior_nll, prior_nll);
  // The same training again is a no-op; another one into the same folder is refused.
  EXPECT_TRUE(TrainAlpaca(o, scenes_, out_, false).already_complete);
  auto other = o;
  other.feature_dim = 4;
  EXPECT_THROW(TrainAlpaca(other, scenes_, out_, false), models::CheckpointError);
  EXPECT_THROW(TrainMaml(MamlTrainerOptions{}, scenes_, out_, false), models::CheckpointError);
  try {
    models::LoadMamlModel(out_);
    ADD_FAILURE() << "an ALPaCA folder loaded as MAML";
  } catch (const models::RuntimeModelError& e) {
    EXPECT_NE(std::string(e.what()).find("not a MAML model"), std::string::npos) << e.what();
  }
}

TEST_F(MetaTrainerTest, MamlWritesALoadableNodeWhoseInnerStepsLowerTheWindowLoss) {
  MamlTrainerOptions o;
  o.hidden = {16};
  o.steps = 40;
  o.functions_per_batch = 4;
  o.window = 20;
  o.query_points = 20;
  o.inner_steps = 2;
  o.inner_lr = 0.02;
  o.learning_rate = 3e-3;
  o.num_threads = 1;
  o.seed = 4;
  o.log_every = 10;
  const auto summary = TrainMaml(o, scenes_, out_, false);
  EXPECT_LT(summary.final_loss, summary.first_loss) << "the post-adaptation query loss should fall";
  const auto maml = models::LoadMamlModel(out_);
  EXPECT_EQ(maml.settings.inner_steps, 2);
  EXPECT_EQ(maml.settings.window, 20);
  EXPECT_EQ(maml.node.manifest.model.kind, models::ModelKind::kNeuralOde);
  auto node = std::make_shared<const models::BasisSet>(maml.node.bases);
  adapt::MamlEstimator estimator("maml", node, {maml.settings.inner_steps, maml.settings.inner_lr, maml.settings.window},
                                 maml.settings.loss_weights);
  for (const auto& t : Terrain(1.5, 25, 200)) estimator.Update(t);
  EXPECT_LT(estimator.WindowLoss(estimator.parameters()), estimator.WindowLoss(estimator.initial_parameters()));
  // maml.json is pinned to the weights beside it; an ALPaCA loader is told what this is.
  EXPECT_THROW(models::LoadAlpacaModel(out_), models::AlpacaModelError);
  const fs::path manifest = out_ / "checkpoint" / "maml.json";
  auto json = nlohmann::json::parse(ReadFile(manifest));
  json["weights_sha256"] = std::string(64, '0');
  WriteFileAtomically(manifest, json.dump());
  try {
    models::LoadMamlModel(out_);
    ADD_FAILURE() << "a maml.json of other weights loaded";
  } catch (const models::RuntimeModelError& e) {
    EXPECT_NE(std::string(e.what()).find("weights_sha256"), std::string::npos) << e.what();
  }
  // First-order MAML trains too.
  o.first_order = true;
  o.steps = 10;
  EXPECT_GT(TrainMaml(o, scenes_, out_ / "fo", false).steps_done, 0);
}

// The loss of models/node_gradient.h in LibTorch float64, differentiated by autograd.
torch::Tensor TorchNodeLoss(const std::vector<torch::Tensor>& p, models::Activation act, models::Integrator integrator,
                            const models::NodeBatch& b, const adapt::Vector6d& w) {
  auto to = [](const Eigen::MatrixXd& m) {
    auto t = torch::empty({m.rows(), m.cols()}, torch::kFloat64);
    for (long r = 0; r < m.rows(); ++r) {
      for (long c = 0; c < m.cols(); ++c) t[r][c] = m(r, c);
    }
    return t;
  };
  auto s0 = to(b.states);
  s0.slice(1, 0, 3).zero_();
  const auto u = to(b.commands), y = to(b.targets), dt = to(b.dt);
  const auto weights = to(w.transpose());
  auto f = [&](const torch::Tensor& x) {
    torch::Tensor h = torch::cat({x, u}, 1);
    for (std::size_t l = 0; l < p.size() / 2; ++l) {
      h = torch::matmul(h, p[2 * l].t()) + p[2 * l + 1];
      if (l + 1 < p.size() / 2) h = act == models::Activation::kTanh ? torch::tanh(h) : torch::relu(h);
    }
    return h;
  };
  torch::Tensor g;
  if (integrator == models::Integrator::kEuler) {
    g = dt * f(s0);
  } else {
    const auto k1 = f(s0), k2 = f(s0 + 0.5 * dt * k1), k3 = f(s0 + 0.5 * dt * k2), k4 = f(s0 + dt * k3);
    g = dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
  }
  return ((g - y).pow(2) * weights).sum() / (6.0 * static_cast<double>(b.states.rows()));
}

TEST(NodeGradient, HandBackwardMatchesLibTorchAutograd) {
  for (const auto act : {models::Activation::kTanh, models::Activation::kRelu}) {
    for (const auto integrator : {models::Integrator::kRk4, models::Integrator::kEuler}) {
      models::MlpShape shape{{8, 24, 24, 6}, act};
      Rng rng(21);
      Eigen::VectorXd theta(shape.NumParameters());
      for (long i = 0; i < theta.size(); ++i) theta[i] = rng.Normal(0.0, 0.3);
      models::NodeBatch b;
      const auto ts = Terrain(2.0, 17, 22);
      b.states.resize(17, 6);
      b.commands.resize(17, 2);
      b.targets.resize(17, 6);
      b.dt.resize(17);
      for (int i = 0; i < 17; ++i) {
        for (int c = 0; c < 6; ++c) {
          b.states(i, c) = ts[static_cast<std::size_t>(i)].state[c] + (c < 3 ? 5.0 : 0.0);  // the pose is ignored
          b.targets(i, c) = ts[static_cast<std::size_t>(i)].delta[c];
        }
        b.commands(i, 0) = ts[static_cast<std::size_t>(i)].command[0];
        b.commands(i, 1) = ts[static_cast<std::size_t>(i)].command[1];
        b.dt(i) = 0.08 + 0.002 * i;
      }
      adapt::Vector6d w;
      w << 3, 1, 2, 5, 4, 0.5;
      Eigen::VectorXd grad;
      const double loss = models::NodeOneStepLoss(shape, theta, integrator, b, w, &grad);
      // The same θ as torch tensors, weight [out, in] then bias per layer.
      std::vector<torch::Tensor> p;
      long o = 0;
      for (std::size_t l = 0; l + 1 < shape.widths.size(); ++l) {
        const int in = shape.widths[l], out = shape.widths[l + 1];
        auto wt = torch::empty({out, in}, torch::kFloat64);
        for (int r = 0; r < out; ++r) {
          for (int c = 0; c < in; ++c) wt[r][c] = theta[o++];
        }
        auto bt = torch::empty({out}, torch::kFloat64);
        for (int r = 0; r < out; ++r) bt[r] = theta[o++];
        p.push_back(wt.requires_grad_());
        p.push_back(bt.requires_grad_());
      }
      const auto torch_loss = TorchNodeLoss(p, act, integrator, b, w);
      EXPECT_NEAR(loss, torch_loss.item<double>(), 1e-12 * std::abs(loss));
      const auto grads = torch::autograd::grad({torch_loss}, p);
      Eigen::VectorXd reference(theta.size());
      o = 0;
      for (const auto& g : grads) {
        const auto flat = g.contiguous().reshape({-1});
        for (long i = 0; i < flat.size(0); ++i) reference[o++] = flat[i].item<double>();
      }
      const double rel = (grad - reference).norm() / reference.norm();
      EXPECT_LT(rel, 1e-4) << models::ToString(act) << " " << models::ToString(integrator);
      EXPECT_LT((grad - reference).cwiseAbs().maxCoeff(), 1e-4 * reference.cwiseAbs().maxCoeff());
    }
  }
}

}  // namespace
}  // namespace terrafe::train
