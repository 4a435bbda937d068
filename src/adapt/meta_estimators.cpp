#include "terrafe/adapt/meta_estimators.h"

#include <cmath>
#include <limits>
#include <stdexcept>

#include "terrafe/core/options.h"

namespace terrafe::adapt {

// ---------------------------------------------------------------- ALPaCA

AlpacaEstimator::AlpacaEstimator(std::string name, std::shared_ptr<const models::AlpacaModel> model,
                                 double forgetting)
    : name_(std::move(name)), model_(std::move(model)), forgetting_(forgetting) {
  if (!model_) throw std::invalid_argument("AlpacaEstimator: no model");
  model_->Check();
  if (!(forgetting_ > 0.0 && forgetting_ <= 1.0)) {
    throw std::invalid_argument("AlpacaEstimator: forgetting " + std::to_string(forgetting_) + " not in (0, 1]");
  }
  prior_info_mean_ = model_->prior_precision * model_->prior_mean;
  Reset();
}

void AlpacaEstimator::Reset() {
  k_ = model_->prior_mean;
  llt_.compute(model_->prior_precision);
}

Eigen::MatrixXd AlpacaEstimator::information() const { return llt_.reconstructedMatrix(); }

long AlpacaEstimator::StateSize() const {
  const long m = model_->feature_dim;
  return m * (m + 1) / 2 + m * kStateDim;
}

IncrementPrediction AlpacaEstimator::PredictSample(const Eigen::VectorXd& psi) const {
  IncrementPrediction p;
  p.mean = k_.transpose() * psi;
  const double v = 1.0 + psi.dot(llt_.solve(psi));
  p.has_covariance = true;
  p.covariance = (v * model_->noise_variance).asDiagonal();
  return p;
}

IncrementPrediction AlpacaEstimator::Predict(const StateArray& state, const CommandArray& command, double dt) const {
  CheckPredictInputs("AlpacaEstimator::Predict", state, command, dt);
  return PredictSample(model_->Features(state, command, dt));
}

void AlpacaEstimator::UpdateSample(const Eigen::VectorXd& psi, const Vector6d& y) {
  if (psi.size() != model_->feature_dim || !psi.allFinite() || !y.allFinite()) {
    throw std::invalid_argument("AlpacaEstimator::UpdateSample: psi must hold " + std::to_string(model_->feature_dim) +
                                " finite values and y 6");
  }
  if (forgetting_ == 1.0) {
    llt_.rankUpdate(psi, 1.0);
    const Eigen::RowVectorXd innovation = y.transpose() - psi.transpose() * k_;
    k_ += llt_.solve(psi) * innovation;
    return;
  }
  const double rho = forgetting_;
  const Eigen::MatrixXd lambda = llt_.reconstructedMatrix();
  const Eigen::MatrixXd eta = rho * (lambda * k_) + (1.0 - rho) * prior_info_mean_ + psi * y.transpose();
  const Eigen::MatrixXd next = rho * lambda + (1.0 - rho) * model_->prior_precision + psi * psi.transpose();
  llt_.compute(next);
  k_ = llt_.solve(eta);
}

void AlpacaEstimator::Update(const data::Transition& t) {
  if (!IsUsableTransition(t)) return;
  UpdateSample(model_->Features(t.state, t.command, t.dt), Eigen::Map<const Vector6d>(t.delta.data()));
}

// ---------------------------------------------------------------- MAML

bool MamlRunOptions::IsValid(std::string* error) const {
  OptionsChecker check("MamlRunOptions");
  check.Require(inner_steps >= 0 && inner_steps <= 1000, "inner_steps", inner_steps, "must be in [0, 1000]");
  check.Require(inner_lr > 0.0 && std::isfinite(inner_lr), "inner_lr", inner_lr, "must be > 0");
  check.Require(window >= 1 && window <= 100000, "window", window, "must be in [1, 100000]");
  return check.Finish(error);
}

MamlEstimator::MamlEstimator(std::string name, std::shared_ptr<const models::BasisSet> node, MamlRunOptions options,
                             Vector6d loss_weights)
    : name_(std::move(name)), options_(options), weights_(loss_weights) {
  if (!node) throw std::invalid_argument("MamlEstimator: no model");
  if (node->config().kind != models::ModelKind::kNeuralOde || node->num_bases() != 1) {
    throw std::invalid_argument("MamlEstimator: needs a neural ODE (k = 1), got a '" +
                                models::ToString(node->config().kind) + "'");
  }
  std::string error;
  if (!options_.IsValid(&error)) throw std::invalid_argument(error);
  if (!weights_.allFinite() || (weights_.array() <= 0.0).any()) {
    throw std::invalid_argument("MamlEstimator: loss weights must be finite and > 0");
  }
  shape_ = models::ShapeOf(node->bases()[0]);
  integrator_ = node->config().integrator;
  theta0_ = models::FlattenMlp(node->bases()[0]);
  theta_ = theta0_;
}

void MamlEstimator::Reset() {
  theta_ = theta0_;
  window_.clear();
  rejected_ = 0;
}

IncrementPrediction MamlEstimator::Predict(const StateArray& state, const CommandArray& command, double dt) const {
  CheckPredictInputs("MamlEstimator::Predict", state, command, dt);
  IncrementPrediction p;
  p.mean = models::NodeIncrement(shape_, theta_, integrator_, state, command, dt);
  return p;
}

models::NodeBatch MamlEstimator::WindowBatch() const {
  const long n = static_cast<long>(window_.size());
  models::NodeBatch b;
  b.states.resize(n, kStateDim);
  b.commands.resize(n, kCommandDim);
  b.targets.resize(n, kStateDim);
  b.dt.resize(n);
  for (long i = 0; i < n; ++i) {
    const auto& t = window_[static_cast<std::size_t>(i)];
    for (int c = 0; c < kStateDim; ++c) {
      b.states(i, c) = t.state[c];
      b.targets(i, c) = t.delta[c];
    }
    b.commands(i, 0) = t.command[0];
    b.commands(i, 1) = t.command[1];
    b.dt(i) = t.dt;
  }
  return b;
}

double MamlEstimator::WindowLoss(const Eigen::VectorXd& theta) const {
  return models::NodeOneStepLoss(shape_, theta, integrator_, WindowBatch(), weights_, nullptr);
}

void MamlEstimator::Update(const data::Transition& t) {
  if (!IsUsableTransition(t)) return;
  window_.push_back(t);
  while (static_cast<int>(window_.size()) > options_.window) window_.pop_front();
  const models::NodeBatch batch = WindowBatch();
  Eigen::VectorXd theta = theta0_, gradient;
  double initial_loss = 0.0;
  for (int s = 0; s < options_.inner_steps; ++s) {
    const double loss = models::NodeOneStepLoss(shape_, theta, integrator_, batch, weights_, &gradient);
    if (s == 0) initial_loss = loss;
    theta -= options_.inner_lr * gradient;
  }
  if (options_.safeguard && options_.inner_steps > 0) {
    const double adapted = theta.allFinite() ? models::NodeOneStepLoss(shape_, theta, integrator_, batch, weights_, nullptr)
                                             : std::numeric_limits<double>::infinity();
    if (!(adapted < initial_loss)) {
      ++rejected_;
      theta_ = theta0_;
      return;
    }
  }
  // A step that diverged keeps the last finite parameters.
  if (theta.allFinite()) theta_ = std::move(theta);
}

}  // namespace terrafe::adapt
