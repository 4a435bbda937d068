#include "terrafe/adapt/estimators.h"

#include <cmath>
#include <stdexcept>
#include <string>

#include <Eigen/Eigenvalues>

#include "terrafe/core/body_frame.h"
#include "terrafe/core/options.h"
#include "terrafe/models/batch.h"
#include "terrafe/models/unicycle.h"
#include "terrafe/models/zero_change.h"

namespace terrafe::adapt {
namespace {

bool AllFinite(const StateArray& a) {
  for (double v : a) {
    if (!std::isfinite(v)) return false;
  }
  return true;
}

Vector6d ToVector(const StateArray& a) { return Eigen::Map<const Vector6d>(a.data()); }

void CheckPrior(const char* who, const Eigen::VectorXd& prior, int k) {
  if (prior.size() != k) {
    throw std::invalid_argument(std::string(who) + ": prior has " + std::to_string(prior.size()) +
                                " values, the bases are " + std::to_string(k));
  }
  if (!prior.allFinite()) throw std::invalid_argument(std::string(who) + ": prior is not finite");
}

void CheckFe(const char* who, const std::shared_ptr<const models::BasisSet>& bases) {
  if (!bases) throw std::invalid_argument(std::string(who) + ": no basis set");
}

}  // namespace

void CheckPredictInputs(const char* who, const StateArray& state, const CommandArray& command, double dt) {
  if (!(dt > 0.0) || !std::isfinite(dt)) {
    throw std::invalid_argument(std::string(who) + ": dt = " + std::to_string(dt) + ", must be > 0 and finite");
  }
  if (!AllFinite(state) || !std::isfinite(command[0]) || !std::isfinite(command[1])) {
    throw std::invalid_argument(std::string(who) + ": the state or command is not finite");
  }
}

bool IsUsableTransition(const data::Transition& t) {
  return t.dt > 0.0 && std::isfinite(t.dt) && AllFinite(t.state) && AllFinite(t.delta) &&
         std::isfinite(t.command[0]) && std::isfinite(t.command[1]);
}

BasisMatrix EvaluateBases(const models::BasisSet& bases, const StateArray& state, const CommandArray& command,
                          double dt, Vector6d* residual) {
  models::ModelBatch batch;
  batch.states.resize(1, kStateDim);
  batch.commands.resize(1, kCommandDim);
  batch.dt.resize(1);
  const StateArray s = ModelFrameState(state);
  for (int c = 0; c < kStateDim; ++c) batch.states(0, c) = s[c];
  batch.commands(0, 0) = command[0];
  batch.commands(0, 1) = command[1];
  batch.dt(0) = dt;
  const auto increments = bases.Increments(batch);
  BasisMatrix g(kStateDim, bases.num_bases());
  for (int j = 0; j < bases.num_bases(); ++j) g.col(j) = increments[static_cast<std::size_t>(j)].row(0).transpose();
  if (residual != nullptr) {
    *residual = bases.has_residual() ? Vector6d(bases.ResidualIncrement(batch).row(0).transpose()) : Vector6d::Zero();
  }
  return g;
}

BasisCache::BasisCache(std::shared_ptr<const models::BasisSet> bases) : bases_(std::move(bases)) {
  if (!bases_) throw std::invalid_argument("BasisCache: no basis set");
}

const BasisMatrix& BasisCache::Get(const StateArray& state, const CommandArray& command, double dt) const {
  // Only the body velocities enter the bases (pose-invariant model frame).
  const bool same = valid_ && dt == dt_ && command == command_ && state[kVx] == state_[kVx] &&
                    state[kVy] == state_[kVy] && state[kWz] == state_[kWz];
  if (!same) {
    g_ = EvaluateBases(*bases_, state, command, dt, &r_);
    state_ = state;
    command_ = command;
    dt_ = dt;
    valid_ = true;
  }
  return g_;
}

const Vector6d& BasisCache::Residual(const StateArray& state, const CommandArray& command, double dt) const {
  Get(state, command, dt);
  return r_;
}

// ---------------------------------------------------------------- fixed coefficients

FixedCoefficientsEstimator::FixedCoefficientsEstimator(std::string name, std::shared_ptr<const models::BasisSet> bases,
                                                       Eigen::VectorXd coefficients)
    : name_(std::move(name)), cache_((CheckFe("FixedCoefficientsEstimator", bases), bases)), alpha_(std::move(coefficients)) {
  CheckPrior("FixedCoefficientsEstimator", alpha_, cache_.bases().num_bases());
}

IncrementPrediction FixedCoefficientsEstimator::Predict(const StateArray& state, const CommandArray& command,
                                                        double dt) const {
  CheckPredictInputs("FixedCoefficientsEstimator::Predict", state, command, dt);
  IncrementPrediction p;
  p.mean = cache_.Get(state, command, dt) * alpha_ + cache_.Residual(state, command, dt);
  return p;
}

// ---------------------------------------------------------------- window LS / RLS

AdapterEstimator::AdapterEstimator(std::string name, std::shared_ptr<const models::BasisSet> bases,
                                   AdaptationOptions options, Eigen::VectorXd prior)
    : name_(std::move(name)),
      cache_((CheckFe("AdapterEstimator", bases), bases)),
      estimator_(cache_.bases().num_bases(), std::move(options), std::move(prior)) {}

IncrementPrediction AdapterEstimator::Predict(const StateArray& state, const CommandArray& command, double dt) const {
  CheckPredictInputs("AdapterEstimator::Predict", state, command, dt);
  IncrementPrediction p;
  p.mean = estimator_.Predict(cache_.Get(state, command, dt)) + cache_.Residual(state, command, dt);
  return p;
}

void AdapterEstimator::Update(const data::Transition& t) {
  if (!IsUsableTransition(t)) return;
  estimator_.Update(cache_.Get(t.state, t.command, t.dt),
                    ToVector(t.delta) - cache_.Residual(t.state, t.command, t.dt));
}

long AdapterEstimator::StateSize() const {
  const auto& o = estimator_.options();
  const long k = estimator_.num_bases();
  // Output, last good and prior-free state; plus the method's own statistics.
  long size = 2 * k;
  if (o.method == EstimatorMethod::kSlidingWindow) {
    size += static_cast<long>(o.window_size) * (kStateDim * k + kStateDim) + k * k + k;
  } else {
    size += k * (k + 1) / 2 + k + 2;
  }
  if (o.change_detection.enabled) size += kStateDim + 3 + static_cast<long>(o.max_onset_samples) * (kStateDim * k + kStateDim);
  return size;
}

// ---------------------------------------------------------------- Kalman

bool KalmanOptions::IsValid(std::string* error) const {
  OptionsChecker check("KalmanOptions");
  check.Require(process_noise >= 0.0 && std::isfinite(process_noise), "process_noise", process_noise, "must be >= 0");
  check.Require(forgetting == 0.0 || (forgetting > 0.0 && forgetting <= 1.0), "forgetting", forgetting,
                "must be 0 (use process_noise) or in (0, 1]");
  check.Require(renew_lambda >= 0.0 && std::isfinite(renew_lambda), "renew_lambda", renew_lambda, "must be >= 0");
  return check.Finish(error);
}

KalmanEstimator::KalmanEstimator(std::string name, std::shared_ptr<const models::BasisSet> bases, KalmanOptions options,
                                 Eigen::VectorXd prior, Eigen::MatrixXd prior_covariance, Vector6d measurement_variance)
    : name_(std::move(name)),
      cache_((CheckFe("KalmanEstimator", bases), bases)),
      options_(options),
      k_(cache_.bases().num_bases()),
      prior_(std::move(prior)),
      prior_covariance_(std::move(prior_covariance)),
      r_(measurement_variance) {
  Validate(options_);
  CheckPrior("KalmanEstimator", prior_, k_);
  if (prior_covariance_.rows() != k_ || prior_covariance_.cols() != k_ || !prior_covariance_.allFinite() ||
      Eigen::LLT<Eigen::MatrixXd>(prior_covariance_).info() != Eigen::Success) {
    throw std::invalid_argument("KalmanEstimator: prior covariance must be " + std::to_string(k_) + " x " +
                                std::to_string(k_) + ", finite and positive definite");
  }
  if (!(r_.array() > 0.0).all() || !r_.allFinite()) {
    throw std::invalid_argument("KalmanEstimator: measurement variances must be > 0 and finite");
  }
  Reset();
}

void KalmanEstimator::Reset() {
  alpha_ = prior_;
  p_ = prior_covariance_;
  first_ = true;
}

Eigen::MatrixXd KalmanEstimator::PredictedCovariance() const {
  if (first_) return p_;
  if (options_.forgetting > 0.0) return p_ / options_.forgetting;
  return p_ + options_.process_noise * Eigen::MatrixXd::Identity(k_, k_);
}

IncrementPrediction KalmanEstimator::Predict(const StateArray& state, const CommandArray& command, double dt) const {
  CheckPredictInputs("KalmanEstimator::Predict", state, command, dt);
  const BasisMatrix& g = cache_.Get(state, command, dt);
  IncrementPrediction p;
  p.mean = g * alpha_ + cache_.Residual(state, command, dt);
  p.has_covariance = true;
  p.covariance = g * PredictedCovariance() * g.transpose();
  p.covariance.diagonal() += r_;
  return p;
}

void KalmanEstimator::UpdateSample(const BasisRef& g, const TargetRef& y) {
  CheckBasisColumns("KalmanEstimator::UpdateSample", g, k_);
  if (!g.allFinite() || !y.allFinite()) return;
  Eigen::MatrixXd p = PredictedCovariance();
  Eigen::VectorXd alpha = alpha_;
  // Measurement update, Joseph form (stays symmetric positive semi-definite).
  const Matrix6d s = g * p * g.transpose() + Matrix6d(r_.asDiagonal());
  const Eigen::LLT<Matrix6d> s_llt(s);
  if (s_llt.info() != Eigen::Success) return;
  const Eigen::MatrixXd gain = s_llt.solve(g * p).transpose();  // k × 6 = P Gᵀ S⁻¹
  alpha += gain * (y - g * alpha);
  const Eigen::MatrixXd ikg = Eigen::MatrixXd::Identity(k_, k_) - gain * g;
  p = ikg * p * ikg.transpose() + gain * r_.asDiagonal() * gain.transpose();
  if (options_.renew_lambda > 0.0 && !first_) {
    // Pseudo-observation α_prior = α + N(0, λ⁻¹ I): the RLS regulariser renewed each step.
    const Eigen::MatrixXd s2 = p + Eigen::MatrixXd::Identity(k_, k_) / options_.renew_lambda;
    const Eigen::LLT<Eigen::MatrixXd> s2_llt(s2);
    const Eigen::MatrixXd gain2 = s2_llt.solve(p).transpose();  // P (P + λ⁻¹I)⁻¹ (P symmetric)
    alpha += gain2 * (prior_ - alpha);
    const Eigen::MatrixXd i2 = Eigen::MatrixXd::Identity(k_, k_) - gain2;
    p = i2 * p * i2.transpose() + gain2 * gain2.transpose() / options_.renew_lambda;
  }
  p = 0.5 * (p + p.transpose());
  if (!alpha.allFinite() || !p.allFinite()) return;
  alpha_ = alpha;
  p_ = p;
  first_ = false;
}

void KalmanEstimator::Update(const data::Transition& t) {
  if (!IsUsableTransition(t)) return;
  UpdateSample(cache_.Get(t.state, t.command, t.dt),
                    ToVector(t.delta) - cache_.Residual(t.state, t.command, t.dt));
}

// ---------------------------------------------------------------- NLMS

bool NlmsOptions::IsValid(std::string* error) const {
  OptionsChecker check("NlmsOptions");
  check.Require(step > 0.0 && step < 2.0, "step", step, "must be in (0, 2)");
  check.Require(epsilon > 0.0 && std::isfinite(epsilon), "epsilon", epsilon, "must be > 0");
  return check.Finish(error);
}

NlmsEstimator::NlmsEstimator(std::string name, std::shared_ptr<const models::BasisSet> bases, NlmsOptions options,
                             Eigen::VectorXd prior, Vector6d weights)
    : name_(std::move(name)),
      cache_((CheckFe("NlmsEstimator", bases), bases)),
      options_(options),
      k_(cache_.bases().num_bases()),
      prior_(std::move(prior)),
      w2_(weights.array().square()) {
  Validate(options_);
  CheckPrior("NlmsEstimator", prior_, k_);
  if (!(weights.array() > 0.0).all() || !weights.allFinite()) {
    throw std::invalid_argument("NlmsEstimator: component weights must be > 0 and finite");
  }
  alpha_ = prior_;
}

IncrementPrediction NlmsEstimator::Predict(const StateArray& state, const CommandArray& command, double dt) const {
  CheckPredictInputs("NlmsEstimator::Predict", state, command, dt);
  IncrementPrediction p;
  p.mean = cache_.Get(state, command, dt) * alpha_ + cache_.Residual(state, command, dt);
  return p;
}

void NlmsEstimator::UpdateSample(const BasisRef& g, const TargetRef& y) {
  CheckBasisColumns("NlmsEstimator::UpdateSample", g, k_);
  if (!g.allFinite() || !y.allFinite()) return;
  const Vector6d e = y - g * alpha_;
  const double norm = (w2_.asDiagonal() * g.cwiseAbs2()).sum();
  const Eigen::VectorXd next = alpha_ + options_.step * g.transpose() * (w2_.asDiagonal() * e) / (options_.epsilon + norm);
  if (next.allFinite()) alpha_ = next;
}

void NlmsEstimator::Update(const data::Transition& t) {
  if (!IsUsableTransition(t)) return;
  UpdateSample(cache_.Get(t.state, t.command, t.dt),
                    ToVector(t.delta) - cache_.Residual(t.state, t.command, t.dt));
}

// ---------------------------------------------------------------- FE-Bayes

std::vector<double> BayesPrior::variances() const {
  // diagonal() is a strided view of the column-major matrix: copy it element by element.
  const Eigen::VectorXd d = covariance.diagonal();
  return {d.data(), d.data() + d.size()};
}

BayesPrior FitBayesPrior(const models::BasisSet& bases, const std::vector<data::TransitionSet>& sets, double lambda,
                         double shrink, std::size_t min_transitions, std::size_t max_per_set) {
  const int k = bases.num_bases();
  std::vector<Eigen::VectorXd> fits;
  Vector6d residual = Vector6d::Zero();
  long count = 0;
  for (const auto& set : sets) {
    if (set.size() < std::max<std::size_t>(min_transitions, 1)) continue;
    const std::vector<data::Transition> chosen = EvenlySpaced(set.transitions, max_per_set);
    const auto samples = MakeSamples(bases, chosen);
    const Eigen::VectorXd alpha = BatchRidge(samples, lambda).coefficients;
    // The noise is measured out of sample (2-fold, contiguous halves: each half predicted
    // with the other's fit), so it includes the drift of α within a terrain.
    const auto half = static_cast<long>(samples.size() / 2);
    const std::vector<RegressionSample> first(samples.begin(), samples.begin() + half);
    const std::vector<RegressionSample> second(samples.begin() + half, samples.end());
    const Eigen::VectorXd alpha_first = BatchRidge(first, lambda).coefficients;
    const Eigen::VectorXd alpha_second = BatchRidge(second, lambda).coefficients;
    for (std::size_t i = 0; i < samples.size(); ++i) {
      const auto& s = samples[i];
      const Vector6d e = s.target - s.basis * (static_cast<long>(i) < half ? alpha_second : alpha_first);
      if (!e.allFinite()) continue;
      residual += e.cwiseAbs2();
      ++count;
    }
    fits.push_back(alpha);
  }
  if (fits.empty() || count == 0) {
    throw std::invalid_argument("FitBayesPrior: no training set has at least " + std::to_string(min_transitions) +
                                " transitions");
  }
  BayesPrior prior;
  prior.sets = static_cast<int>(fits.size());
  prior.transitions = count;
  prior.mean = Eigen::VectorXd::Zero(k);
  for (const auto& a : fits) prior.mean += a;
  prior.mean /= static_cast<double>(fits.size());
  prior.covariance = Eigen::MatrixXd::Zero(k, k);
  for (const auto& a : fits) prior.covariance += (a - prior.mean) * (a - prior.mean).transpose();
  if (fits.size() > 1) prior.covariance /= static_cast<double>(fits.size() - 1);
  // Few terrains give a rank-deficient scatter: shrink toward its mean variance (floor 1e-4).
  const double scale = std::max(prior.covariance.trace() / k, 1e-4);
  prior.covariance += shrink * scale * Eigen::MatrixXd::Identity(k, k);
  prior.noise_variance = (residual / static_cast<double>(count)).cwiseMax(1e-12);
  return prior;
}

BayesEstimator::BayesEstimator(std::string name, std::shared_ptr<const models::BasisSet> bases, BayesPrior prior,
                               double forgetting)
    : name_(std::move(name)),
      cache_((CheckFe("BayesEstimator", bases), bases)),
      prior_(std::move(prior)),
      forgetting_(forgetting),
      k_(cache_.bases().num_bases()) {
  CheckPrior("BayesEstimator", prior_.mean, k_);
  if (!(forgetting_ > 0.0 && forgetting_ <= 1.0)) {
    throw std::invalid_argument("BayesEstimator: forgetting = " + std::to_string(forgetting_) + ", must be in (0, 1]");
  }
  const Eigen::LLT<Eigen::MatrixXd> p0(prior_.covariance);
  if (prior_.covariance.rows() != k_ || prior_.covariance.cols() != k_ || !prior_.covariance.allFinite() ||
      p0.info() != Eigen::Success) {
    throw std::invalid_argument("BayesEstimator: prior covariance must be " + std::to_string(k_) + " x " +
                                std::to_string(k_) + ", finite and positive definite");
  }
  if (!(prior_.noise_variance.array() > 0.0).all() || !prior_.noise_variance.allFinite()) {
    throw std::invalid_argument("BayesEstimator: noise variances must be > 0 and finite");
  }
  prior_information_ = p0.solve(Eigen::MatrixXd::Identity(k_, k_));
  prior_information_ = 0.5 * (prior_information_ + prior_information_.transpose());
  prior_eta_ = prior_information_ * prior_.mean;
  Reset();
}

void BayesEstimator::Reset() {
  lambda_ = prior_information_;
  eta_ = prior_eta_;
  alpha_ = prior_.mean;
  llt_.compute(lambda_);
}

Eigen::MatrixXd BayesEstimator::PosteriorCovariance() const { return llt_.solve(Eigen::MatrixXd::Identity(k_, k_)); }

IncrementPrediction BayesEstimator::PredictSample(const BasisRef& g) const {
  IncrementPrediction p;
  p.mean = g * alpha_;
  p.has_covariance = true;
  const Eigen::MatrixXd x = llt_.solve(g.transpose());  // Λ⁻¹ Gᵀ, k × 6
  p.covariance = g * x;
  p.covariance = 0.5 * (p.covariance + p.covariance.transpose());
  p.covariance.diagonal() += prior_.noise_variance;
  return p;
}

IncrementPrediction BayesEstimator::Predict(const StateArray& state, const CommandArray& command, double dt) const {
  CheckPredictInputs("BayesEstimator::Predict", state, command, dt);
  IncrementPrediction p = PredictSample(cache_.Get(state, command, dt));
  p.mean += cache_.Residual(state, command, dt);
  return p;
}

void BayesEstimator::UpdateSample(const BasisRef& g, const TargetRef& y) {
  CheckBasisColumns("BayesEstimator::UpdateSample", g, k_);
  if (!g.allFinite() || !y.allFinite()) return;
  const Vector6d inv_noise = prior_.noise_variance.cwiseInverse();
  const Eigen::MatrixXd gtw = g.transpose() * inv_noise.asDiagonal();  // Gᵀ Σ⁻¹
  const double rho = forgetting_;
  Eigen::MatrixXd lambda = rho * lambda_ + (1.0 - rho) * prior_information_ + gtw * g;
  Eigen::VectorXd eta = rho * eta_ + (1.0 - rho) * prior_eta_ + gtw * y;
  lambda = 0.5 * (lambda + lambda.transpose());
  Eigen::LLT<Eigen::MatrixXd> llt(lambda);
  if (llt.info() != Eigen::Success) return;
  const Eigen::VectorXd alpha = llt.solve(eta);
  if (!alpha.allFinite()) return;
  lambda_ = std::move(lambda);
  eta_ = std::move(eta);
  alpha_ = alpha;
  llt_ = std::move(llt);
}

void BayesEstimator::Update(const data::Transition& t) {
  if (!IsUsableTransition(t)) return;
  UpdateSample(cache_.Get(t.state, t.command, t.dt),
                    ToVector(t.delta) - cache_.Residual(t.state, t.command, t.dt));
}

// ---------------------------------------------------------------- linear RLS, hand features

Eigen::Matrix<double, kHandFeatures, 1> HandFeatures(const StateArray& x, const CommandArray& u, double dt) {
  Eigen::Matrix<double, kHandFeatures, 1> phi;
  phi << dt, x[kVx] * dt, x[kVy] * dt, x[kWz] * dt, u[0] * dt, u[1] * dt, x[kVx] * x[kWz] * dt, x[kVy] * x[kWz] * dt;
  return phi;
}

Eigen::VectorXd LinearFeatureRls::ZeroChangeTheta() {
  Eigen::VectorXd theta = Eigen::VectorXd::Zero(kStateDim * kHandFeatures);
  theta[0 * kHandFeatures + 1] = 1.0;  // dx_b = vx dt
  theta[1 * kHandFeatures + 2] = 1.0;  // dy_b = vy dt
  theta[2 * kHandFeatures + 3] = 1.0;  // dpsi = wz dt
  return theta;
}

LinearFeatureRls::LinearFeatureRls(std::string name, double forgetting, double lambda)
    : name_(std::move(name)), rls_(kStateDim * kHandFeatures, forgetting, lambda, ZeroChangeTheta()) {
  theta_ = ZeroChangeTheta();
}

BasisMatrix LinearFeatureRls::Regressor(const StateArray& x, const CommandArray& u, double dt) const {
  BasisMatrix g = BasisMatrix::Zero(kStateDim, kStateDim * kHandFeatures);
  const auto phi = HandFeatures(x, u, dt);
  for (int c = 0; c < kStateDim; ++c) g.block(c, c * kHandFeatures, 1, kHandFeatures) = phi.transpose();
  return g;
}

IncrementPrediction LinearFeatureRls::Predict(const StateArray& state, const CommandArray& command, double dt) const {
  CheckPredictInputs("LinearFeatureRls::Predict", state, command, dt);
  IncrementPrediction p;
  p.mean = Regressor(state, command, dt) * theta_;
  return p;
}

void LinearFeatureRls::Update(const data::Transition& t) {
  if (!IsUsableTransition(t)) return;
  rls_.Add(Regressor(t.state, t.command, t.dt), ToVector(t.delta));
  const Eigen::VectorXd& theta = rls_.Solve();
  if (theta.allFinite()) theta_ = theta;
}

void LinearFeatureRls::Reset() {
  rls_.Clear();
  theta_ = ZeroChangeTheta();
}

long LinearFeatureRls::StateSize() const {
  const long n = kStateDim * kHandFeatures;
  return n * (n + 1) / 2 + 2 * n + 2;
}

// ---------------------------------------------------------------- zero change, unicycle

namespace {

// One prediction of a fixed model (unicycle, zero change), in the model frame.
IncrementPrediction PredictWith(const models::DynamicsModel& model, const StateArray& x, const CommandArray& u,
                                double dt) {
  models::ModelBatch batch;
  batch.states.resize(1, kStateDim);
  batch.commands.resize(1, kCommandDim);
  batch.dt.resize(1);
  const StateArray s = ModelFrameState(x);
  for (int c = 0; c < kStateDim; ++c) batch.states(0, c) = s[c];
  batch.commands(0, 0) = u[0];
  batch.commands(0, 1) = u[1];
  batch.dt(0) = dt;
  IncrementPrediction p;
  p.mean = model.Predict(batch).row(0).transpose();
  return p;
}

}  // namespace

IncrementPrediction ZeroChangeEstimator::Predict(const StateArray& x, const CommandArray& u, double dt) const {
  CheckPredictInputs("ZeroChangeEstimator::Predict", x, u, dt);
  return PredictWith(models::ZeroChangeModel(), x, u, dt);
}

IncrementPrediction UnicycleEstimator::Predict(const StateArray& x, const CommandArray& u, double dt) const {
  CheckPredictInputs("UnicycleEstimator::Predict", x, u, dt);
  return PredictWith(models::UnicycleModel(), x, u, dt);
}

}  // namespace terrafe::adapt
