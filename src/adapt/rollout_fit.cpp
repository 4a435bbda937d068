#include "terrafe/adapt/rollout_fit.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

#include <Eigen/Cholesky>
#include <nlohmann/json.hpp>

#include "terrafe/core/body_frame.h"
#include "terrafe/core/options.h"
#include "terrafe/models/rollout.h"

namespace terrafe::adapt {

std::vector<std::size_t> ChainWindowStarts(const std::vector<data::Transition>& transitions, int horizon) {
  std::vector<std::size_t> starts;
  if (horizon < 1 || transitions.size() < static_cast<std::size_t>(horizon)) return starts;
  // run: how many consecutive transitions, j included, end at j as one chain.
  std::size_t run = 0;
  for (std::size_t j = 0; j < transitions.size(); ++j) {
    bool follows = j > 0;
    if (follows) {
      const auto& a = transitions[j - 1];
      const auto& b = transitions[j];
      follows = std::abs(a.time + a.dt - b.time) <= 1e-6;
      const StateArray next = ApplyBodyFrameDelta(a.state, a.delta);
      for (int c = 0; c < kStateDim && follows; ++c) {
        follows = std::abs(next[c] - b.state[c]) <= 1e-6 * (1.0 + std::abs(b.state[c]));
      }
    }
    run = follows ? run + 1 : 1;
    if (run >= static_cast<std::size_t>(horizon)) starts.push_back(j + 1 - static_cast<std::size_t>(horizon));
  }
  return starts;
}

bool RolloutFitOptions::IsValid(std::string* error) const {
  OptionsChecker check("RolloutFitOptions");
  check.Require(horizon_steps >= 1, "horizon_steps", horizon_steps, "must be >= 1");
  check.Require(iterations >= 0, "iterations", iterations, "must be >= 0");
  check.Require(std::isfinite(initial_damping) && initial_damping > 0, "initial_damping", initial_damping, "must be > 0");
  check.Require(max_rejections >= 0, "max_rejections", max_rejections, "must be >= 0");
  check.Require(std::isfinite(fd_step) && fd_step > 0 && fd_step < 1, "fd_step", fd_step, "must be in (0, 1)");
  check.Require(std::isfinite(prior_weight) && prior_weight >= 0, "prior_weight", prior_weight, "must be >= 0");
  return check.Finish(error);
}

namespace {

// A piece: transitions [start, start + length) of the window, one chain.
struct Piece {
  std::size_t start = 0;
  std::size_t length = 0;
};

std::vector<Piece> CutIntoPieces(const std::vector<data::Transition>& window, int horizon) {
  // Chain boundaries: j starts a new chain unless it follows j − 1.
  std::vector<Piece> pieces;
  const auto follows = ChainWindowStarts(window, 2);  // i: i + 1 follows i
  std::vector<char> continues(window.size(), 0);
  for (const auto i : follows) continues[i + 1] = 1;
  std::size_t start = 0;
  for (std::size_t j = 1; j <= window.size(); ++j) {
    const bool boundary = j == window.size() || !continues[j] || j - start == static_cast<std::size_t>(horizon);
    if (boundary) {
      pieces.push_back({start, j - start});
      start = j;
    }
  }
  return pieces;
}

// The logged states x_1 … x_L of a piece (x_k from transition k − 1 and its delta).
StateArray LoggedNext(const data::Transition& t) { return ApplyBodyFrameDelta(t.state, t.delta); }

class Rollouts {
 public:
  Rollouts(const models::BasisSet& bases, const std::vector<data::Transition>& window, int horizon)
      : bases_(bases), window_(window), pieces_(CutIntoPieces(window, horizon)) {
    for (const auto& p : pieces_) {
      steps_ += p.length;
      longest_ = std::max(longest_, p.length);
    }
  }

  std::size_t pieces() const { return pieces_.size(); }
  std::size_t steps() const { return steps_; }
  long rollouts = 0;
  long basis_evaluations = 0;

  // Residuals (6 per covered step, pieces in order) of every candidate α (columns of
  // `alphas`, [k, C]) in one batch; a diverged rollout gives +inf residuals from the step
  // it diverged on.
  std::vector<Eigen::VectorXd> Residuals(const Eigen::MatrixXd& alphas) {
    const auto k = alphas.rows();
    const auto candidates = static_cast<std::size_t>(alphas.cols());
    const std::size_t p = pieces_.size();
    const std::size_t n = candidates * p;
    // Row c·p + i: candidate c on piece i.
    std::vector<StateArray> start(n);
    std::vector<int> lengths(n);
    Eigen::MatrixXd coefficients(static_cast<Eigen::Index>(n), k);
    for (std::size_t c = 0; c < candidates; ++c) {
      for (std::size_t i = 0; i < p; ++i) {
        start[c * p + i] = window_[pieces_[i].start].state;
        lengths[c * p + i] = static_cast<int>(pieces_[i].length);
        coefficients.row(static_cast<Eigen::Index>(c * p + i)) = alphas.col(static_cast<Eigen::Index>(c)).transpose();
      }
    }
    const models::RolloutPaths paths = models::Rollout(bases_, start, coefficients, lengths, [&](std::size_t r, int step) {
      const auto& t = window_[pieces_[r % p].start + static_cast<std::size_t>(step)];
      return models::RolloutStepInput{t.command, t.dt};
    });
    basis_evaluations += static_cast<long>(n) * static_cast<long>(k) * static_cast<long>(longest_);
    rollouts += static_cast<long>(n);

    std::vector<Eigen::VectorXd> residuals(candidates, Eigen::VectorXd::Zero(static_cast<Eigen::Index>(6 * steps_)));
    std::vector<std::size_t> offset(p, 0);
    for (std::size_t i = 1; i < p; ++i) offset[i] = offset[i - 1] + 6 * pieces_[i - 1].length;
    for (std::size_t r = 0; r < n; ++r) {
      const auto c = r / p, i = r % p;
      const auto& piece = pieces_[i];
      auto& out = residuals[c];
      for (std::size_t step = 0; step < piece.length; ++step) {
        const auto at = static_cast<Eigen::Index>(offset[i] + 6 * step);
        const StateArray& x = paths.states[r][step + 1];
        if (models::HasDiverged(x)) {
          out.segment(at, 6).setConstant(std::numeric_limits<double>::infinity());
          continue;
        }
        const StateArray logged = LoggedNext(window_[piece.start + step]);
        out[at + 0] = x[kPx] - logged[kPx];
        out[at + 1] = x[kPy] - logged[kPy];
        out[at + 2] = std::remainder(x[kPsi] - logged[kPsi], 2.0 * M_PI);
        out[at + 3] = x[kVx] - logged[kVx];
        out[at + 4] = x[kVy] - logged[kVy];
        out[at + 5] = x[kWz] - logged[kWz];
      }
    }
    return residuals;
  }

 private:
  const models::BasisSet& bases_;
  const std::vector<data::Transition>& window_;
  std::vector<Piece> pieces_;
  std::size_t steps_ = 0;
  std::size_t longest_ = 0;
};

double Cost(const Eigen::VectorXd& residual, const Eigen::VectorXd& alpha, const Eigen::VectorXd& start,
            double prior_weight) {
  if (!residual.allFinite()) return std::numeric_limits<double>::infinity();
  double cost = residual.squaredNorm() / static_cast<double>(residual.size());
  if (prior_weight > 0) cost += prior_weight * (alpha - start).squaredNorm() / static_cast<double>(alpha.size());
  return cost;
}

void CheckInputs(const models::BasisSet& bases, const std::vector<data::Transition>& window,
                 const Eigen::VectorXd& coefficients) {
  if (window.empty()) throw std::invalid_argument("rollout fit: the window has no transitions");
  if (coefficients.size() != bases.num_bases()) {
    throw std::invalid_argument("rollout fit: " + std::to_string(coefficients.size()) + " coefficients for a model of " +
                                std::to_string(bases.num_bases()) + " bases");
  }
  if (!coefficients.allFinite()) throw std::invalid_argument("rollout fit: the start coefficients are not finite");
}

}  // namespace

double RolloutCost(const models::BasisSet& bases, const std::vector<data::Transition>& window,
                   const Eigen::VectorXd& coefficients, int horizon_steps) {
  CheckInputs(bases, window, coefficients);
  if (horizon_steps < 1) throw std::invalid_argument("rollout fit: horizon_steps must be >= 1");
  Rollouts rollouts(bases, window, horizon_steps);
  return Cost(rollouts.Residuals(coefficients)[0], coefficients, coefficients, 0.0);
}

RolloutFitResult FitRolloutCoefficients(const models::BasisSet& bases, const std::vector<data::Transition>& window,
                                        const Eigen::VectorXd& start, const RolloutFitOptions& options) {
  Validate(options);
  CheckInputs(bases, window, start);
  Rollouts rollouts(bases, window, options.horizon_steps);
  const Eigen::Index k = start.size();
  RolloutFitResult result;
  result.pieces = rollouts.pieces();
  result.steps = rollouts.steps();
  Eigen::VectorXd alpha = start;
  Eigen::VectorXd r = rollouts.Residuals(alpha)[0];
  double cost = Cost(r, alpha, start, options.prior_weight);
  result.initial_cost = cost;
  double damping = options.initial_damping;
  const double prior = options.prior_weight / static_cast<double>(k);
  const double scale = 1.0 / static_cast<double>(r.size());
  for (int it = 0; it < options.iterations && std::isfinite(cost); ++it) {
    // Forward differences: column j perturbs α_j; the base and the k perturbations in one batch.
    Eigen::MatrixXd candidates(k, k);
    Eigen::VectorXd h(k);
    for (Eigen::Index j = 0; j < k; ++j) {
      h[j] = options.fd_step * std::max(1.0, std::abs(alpha[j]));
      candidates.col(j) = alpha;
      candidates(j, j) += h[j];
    }
    const auto perturbed = rollouts.Residuals(candidates);
    Eigen::MatrixXd jacobian(r.size(), k);
    for (Eigen::Index j = 0; j < k; ++j) jacobian.col(j) = (perturbed[static_cast<std::size_t>(j)] - r) / h[j];
    if (!jacobian.allFinite()) break;
    // Normal equations of C = scale ‖r‖² + prior ‖α − α_0‖².
    const Eigen::MatrixXd jtj = scale * jacobian.transpose() * jacobian + prior * Eigen::MatrixXd::Identity(k, k);
    const Eigen::VectorXd gradient = scale * jacobian.transpose() * r + prior * (alpha - start);
    bool accepted = false;
    for (int attempt = 0; attempt <= options.max_rejections && !accepted; ++attempt) {
      Eigen::MatrixXd system = jtj;
      system.diagonal() += damping * jtj.diagonal().cwiseMax(1e-12 * std::max(1.0, jtj.diagonal().maxCoeff()));
      const Eigen::VectorXd delta = system.ldlt().solve(-gradient);
      if (!delta.allFinite()) {
        damping *= 4.0;
        continue;
      }
      const Eigen::VectorXd trial = alpha + delta;
      const Eigen::VectorXd trial_r = rollouts.Residuals(trial)[0];
      const double trial_cost = Cost(trial_r, trial, start, options.prior_weight);
      if (trial_cost < cost) {
        alpha = trial;
        r = trial_r;
        cost = trial_cost;
        damping = std::max(damping / 3.0, 1e-12);
        accepted = true;
      } else {
        damping *= 4.0;
      }
    }
    if (!accepted) break;
    ++result.iterations;
  }
  result.coefficients = alpha;
  result.final_cost = cost;
  result.rollouts = rollouts.rollouts;
  result.basis_evaluations = rollouts.basis_evaluations;
  return result;
}

// ---------------------------------------------------------------- streamed

bool RolloutRefitOptions::IsValid(std::string* error) const {
  OptionsChecker check("RolloutRefitOptions");
  std::string nested;
  check.Require(window.IsValid(&nested), "window", "{...}", nested);
  check.Require(window.method == EstimatorMethod::kSlidingWindow, "window.method", ToString(window.method),
                "must be window (the fit rolls out the window's transitions)");
  check.Require(refit_every >= 1, "refit_every", refit_every, "must be >= 1");
  check.Require(min_transitions >= 1 && min_transitions <= window.window_size, "min_transitions", min_transitions,
                "must be in [1, window.window_size]");
  nested.clear();
  check.Require(fit.IsValid(&nested), "fit", "{...}", nested);
  return check.Finish(error);
}

bool RolloutRefitSchedule::IsValid(std::string* error) const {
  OptionsChecker check("RolloutRefitSchedule");
  check.Require(refit_every >= 1, "refit_every", refit_every, "must be >= 1");
  check.Require(horizon_steps >= 1, "horizon_steps", horizon_steps, "must be >= 1");
  check.Require(iterations >= 0, "iterations", iterations, "must be >= 0");
  return check.Finish(error);
}

void to_json(nlohmann::json& j, const RolloutRefitSchedule& s) {
  j = {{"refit_every", s.refit_every}, {"horizon_steps", s.horizon_steps}, {"iterations", s.iterations}};
}

RolloutRefitOptions RolloutRefitSchedule::With(const AdaptationOptions& window) const {
  RolloutRefitOptions r;
  r.window = window;
  r.window.method = EstimatorMethod::kSlidingWindow;
  r.refit_every = refit_every;
  r.min_transitions = std::min(window.window_size, horizon_steps);
  r.fit.horizon_steps = horizon_steps;
  r.fit.iterations = iterations;
  return r;
}

RolloutFitEstimator::RolloutFitEstimator(std::string name, std::shared_ptr<const models::BasisSet> bases,
                                         RolloutRefitOptions options, Eigen::VectorXd prior)
    : name_(std::move(name)),
      cache_(std::move(bases)),
      options_((Validate(options), std::move(options))),
      prior_(prior.size() == 0 ? Eigen::VectorXd::Zero(cache_.bases().num_bases()) : std::move(prior)),
      window_ls_(cache_.bases().num_bases(), options_.window, prior_),
      alpha_(prior_) {}

IncrementPrediction RolloutFitEstimator::Predict(const StateArray& state, const CommandArray& command, double dt) const {
  CheckPredictInputs("RolloutFitEstimator::Predict", state, command, dt);
  IncrementPrediction p;
  p.mean = cache_.Get(state, command, dt) * alpha_ + cache_.Residual(state, command, dt);
  return p;
}

void RolloutFitEstimator::Update(const data::Transition& t) {
  if (!IsUsableTransition(t)) return;
  const Vector6d y = Eigen::Map<const Vector6d>(t.delta.data());
  window_ls_.Update(cache_.Get(t.state, t.command, t.dt), y - cache_.Residual(t.state, t.command, t.dt));
  window_.push_back(t);
  while (window_.size() > static_cast<std::size_t>(options_.window.window_size)) window_.pop_front();
  ++since_refit_;
  if (window_.size() < static_cast<std::size_t>(options_.min_transitions) || since_refit_ < options_.refit_every) {
    if (refits_ == 0) alpha_ = window_ls_.coefficients();
    return;
  }
  const std::vector<data::Transition> window(window_.begin(), window_.end());
  const Eigen::VectorXd& ls = window_ls_.coefficients();
  const int horizon = options_.fit.horizon_steps;
  const bool keep = refits_ > 0 && RolloutCost(cache_.bases(), window, alpha_, horizon) <
                                       RolloutCost(cache_.bases(), window, ls, horizon);
  const Eigen::VectorXd start = keep ? alpha_ : ls;
  last_fit_ = FitRolloutCoefficients(cache_.bases(), window, start, options_.fit);
  alpha_ = last_fit_.coefficients;
  since_refit_ = 0;
  ++refits_;
}

void RolloutFitEstimator::Reset() {
  window_ls_.Reset();
  window_.clear();
  alpha_ = prior_;
  since_refit_ = 0;
  refits_ = 0;
  last_fit_ = RolloutFitResult();
}

long RolloutFitEstimator::StateSize() const {
  const long k = cache_.bases().num_bases();
  // The window LS (as AdapterEstimator's), the transitions (state, command, dt, time,
  // delta) and α.
  const long w = options_.window.window_size;
  return 2 * k + w * (kStateDim * k + kStateDim) + k * k + k + w * (2 * kStateDim + kCommandDim + 2) + k;
}

}  // namespace terrafe::adapt
