#include "terrafe/control/online_adaptation.h"

#include <cmath>
#include <stdexcept>

#include <Eigen/Dense>

#include "terrafe/core/body_frame.h"
#include "terrafe/core/options.h"
#include "terrafe/models/batch.h"

namespace terrafe::control {

bool WindowEstimatorOptions::IsValid(std::string* error) const {
  OptionsChecker check("WindowEstimatorOptions");
  check.Require(window >= 1, "window", window, "must be >= 1");
  check.Require(min_transitions >= 1 && min_transitions <= window, "min_transitions", min_transitions,
                "must be in [1, window]");
  check.Require(std::isfinite(ridge_lambda) && ridge_lambda > 0, "ridge_lambda", ridge_lambda, "must be > 0");
  check.Require(std::isfinite(min_speed_mps) && min_speed_mps >= 0, "min_speed_mps", min_speed_mps, "must be >= 0");
  return check.Finish(error);
}

WindowCoefficientEstimator::WindowCoefficientEstimator(const models::BasisSet& bases,
                                                       const WindowEstimatorOptions& options, Eigen::VectorXd prior)
    : bases_(&bases), options_(options), prior_(std::move(prior)), coefficients_(prior_) {
  Validate(options_);
  if (prior_.size() != bases.num_bases()) {
    throw std::invalid_argument("WindowCoefficientEstimator: prior has " + std::to_string(prior_.size()) +
                                " values, k = " + std::to_string(bases.num_bases()));
  }
}

void WindowCoefficientEstimator::Reset() {
  window_.clear();
  coefficients_ = prior_;
  min_eigenvalue_ = 0.0;
}

const Eigen::VectorXd& WindowCoefficientEstimator::Update(const StateArray& x, const CommandArray& u, double dt,
                                                          const StateArray& x_next) {
  const bool moving = std::hypot(x[kVx], x[kVy]) >= options_.min_speed_mps ||
                      std::hypot(x_next[kVx], x_next[kVy]) >= options_.min_speed_mps ||
                      std::abs(u[kVCmd]) >= options_.min_speed_mps;
  bool finite = std::isfinite(dt) && dt > 0;
  for (int i = 0; i < kStateDim; ++i) finite = finite && std::isfinite(x[i]) && std::isfinite(x_next[i]);
  if (!moving || !finite) return coefficients_;
  models::ModelBatch batch;
  batch.states.resize(1, kStateDim);
  batch.commands.resize(1, kCommandDim);
  batch.dt = Eigen::VectorXd::Constant(1, dt);
  const StateArray s = ModelFrameState(x);
  for (int i = 0; i < kStateDim; ++i) batch.states(0, i) = s[i];
  batch.commands(0, kVCmd) = u[kVCmd];
  batch.commands(0, kWCmd) = u[kWCmd];
  const auto g = bases_->Increments(batch);
  Sample sample;
  sample.increments.resize(static_cast<Eigen::Index>(g.size()), kStateDim);
  for (std::size_t j = 0; j < g.size(); ++j) sample.increments.row(static_cast<Eigen::Index>(j)) = g[j].row(0);
  const StateArray delta = BodyFrameDelta(x, x_next);
  for (int i = 0; i < kStateDim; ++i) sample.target(i) = delta[i];
  window_.push_back(std::move(sample));
  while (static_cast<int>(window_.size()) > options_.window) window_.pop_front();
  Solve();
  return coefficients_;
}

void WindowCoefficientEstimator::Solve() {
  const Eigen::Index k = prior_.size();
  Eigen::MatrixXd gram = Eigen::MatrixXd::Zero(k, k);
  Eigen::VectorXd rhs = Eigen::VectorXd::Zero(k);
  for (const Sample& s : window_) {
    gram.noalias() += s.increments * s.increments.transpose();
    rhs.noalias() += s.increments * s.target.transpose();
  }
  const double n = static_cast<double>(window_.size());
  gram /= n;
  rhs /= n;
  min_eigenvalue_ = Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(gram, Eigen::EigenvaluesOnly).eigenvalues()(0);
  if (static_cast<int>(window_.size()) < options_.min_transitions) {
    coefficients_ = prior_;
    return;
  }
  const Eigen::MatrixXd a = gram + options_.ridge_lambda * Eigen::MatrixXd::Identity(k, k);
  const Eigen::VectorXd alpha = a.ldlt().solve(rhs + options_.ridge_lambda * prior_);
  if (alpha.allFinite()) coefficients_ = alpha;
}

}  // namespace terrafe::control
