#include "terrafe/adapt/least_squares.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

#include <Eigen/Eigenvalues>

namespace terrafe::adapt {
namespace {

Eigen::VectorXd CheckedPrior(const char* who, int k, Eigen::VectorXd prior) {
  if (prior.size() == 0) return Eigen::VectorXd::Zero(k);
  if (prior.size() != k) {
    throw std::invalid_argument(std::string(who) + ": prior has " + std::to_string(prior.size()) + " coefficients, " +
                                "expected k = " + std::to_string(k));
  }
  if (!prior.allFinite()) throw std::invalid_argument(std::string(who) + ": prior is not finite");
  return prior;
}

void CheckCommon(const char* who, int k, double lambda) {
  if (k < 1) throw std::invalid_argument(std::string(who) + ": num_bases = " + std::to_string(k) + ", must be >= 1");
  if (!(lambda > 0.0) || !std::isfinite(lambda)) {
    throw std::invalid_argument(std::string(who) + ": lambda = " + std::to_string(lambda) + ", must be > 0");
  }
}

// Solves the SPD system, falling back to LDLT when rounding made LLT fail.
void SolveSpd(const Eigen::MatrixXd& a, const Eigen::VectorXd& b, Eigen::LLT<Eigen::MatrixXd>& llt,
              Eigen::VectorXd& x) {
  llt.compute(a);
  if (llt.info() == Eigen::Success) {
    x = llt.solve(b);
  } else {
    x = a.ldlt().solve(b);
  }
}

}  // namespace

void CheckBasisColumns(const char* who, const BasisRef& g, int num_bases) {
  if (g.cols() != num_bases) {
    throw std::invalid_argument(std::string(who) + ": basis matrix has " + std::to_string(g.cols()) +
                                " columns, expected k = " + std::to_string(num_bases) +
                                " (one per basis function; rows are the 6 increment components)");
  }
}

GramDiagnostics DiagnoseGram(const Eigen::MatrixXd& normalised_gram, double effective_samples) {
  GramDiagnostics d;
  d.effective_samples = effective_samples;
  if (effective_samples <= 0.0 || normalised_gram.size() == 0) return d;
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(normalised_gram, Eigen::EigenvaluesOnly);
  if (eig.info() != Eigen::Success) {
    d.condition_number = std::numeric_limits<double>::infinity();
    return d;
  }
  const auto& ev = eig.eigenvalues();
  d.max_eigenvalue = std::max(0.0, ev.maxCoeff());
  // Eigenvalues below the rounding level of the largest are zero.
  const double floor = 64.0 * std::numeric_limits<double>::epsilon() * d.max_eigenvalue;
  d.min_eigenvalue = ev.minCoeff() > floor ? ev.minCoeff() : 0.0;
  d.condition_number = d.min_eigenvalue > 0.0 ? d.max_eigenvalue / d.min_eigenvalue
                                              : std::numeric_limits<double>::infinity();
  return d;
}

BatchFit BatchRidge(const std::vector<RegressionSample>& samples, double lambda, const Eigen::VectorXd& prior) {
  if (samples.empty()) throw std::invalid_argument("BatchRidge: no samples");
  if (!(lambda >= 0.0)) throw std::invalid_argument("BatchRidge: lambda = " + std::to_string(lambda) + ", must be >= 0");
  const int k = static_cast<int>(samples.front().basis.cols());
  if (k < 1) throw std::invalid_argument("BatchRidge: samples have no basis columns");
  const Eigen::VectorXd p = CheckedPrior("BatchRidge", k, prior);
  Eigen::MatrixXd gram = Eigen::MatrixXd::Zero(k, k);
  Eigen::VectorXd rhs = Eigen::VectorXd::Zero(k);
  for (const auto& s : samples) {
    CheckBasisColumns("BatchRidge", s.basis, k);
    gram.noalias() += s.basis.transpose() * s.basis;
    rhs.noalias() += s.basis.transpose() * s.target;
  }
  const double n = static_cast<double>(samples.size());
  gram /= n;
  rhs /= n;
  BatchFit fit;
  fit.diagnostics = DiagnoseGram(gram, n);
  const Eigen::MatrixXd a = gram + lambda * Eigen::MatrixXd::Identity(k, k);
  fit.coefficients = a.ldlt().solve(rhs + lambda * p);
  if (!fit.coefficients.allFinite()) throw std::runtime_error("BatchRidge: solution is not finite (singular system)");
  return fit;
}

// ---------------------------------------------------------------- SlidingWindowLs

SlidingWindowLs::SlidingWindowLs(int num_bases, int capacity, double lambda, Eigen::VectorXd prior,
                                 int refresh_interval)
    : k_(num_bases), capacity_(capacity), lambda_(lambda), llt_(std::max(num_bases, 1)) {
  CheckCommon("SlidingWindowLs", num_bases, lambda);
  if (capacity < 1) throw std::invalid_argument("SlidingWindowLs: capacity = " + std::to_string(capacity) + ", must be >= 1");
  if (refresh_interval < 0) {
    throw std::invalid_argument("SlidingWindowLs: refresh_interval = " + std::to_string(refresh_interval) +
                                ", must be >= 0 (0 = capacity)");
  }
  prior_ = CheckedPrior("SlidingWindowLs", k_, std::move(prior));
  refresh_interval_ = refresh_interval == 0 ? capacity : refresh_interval;
  g_ring_.assign(static_cast<std::size_t>(capacity), BasisMatrix::Zero(kStateDim, k_));
  y_ring_.assign(static_cast<std::size_t>(capacity), Vector6d::Zero());
  gram_sum_ = Eigen::MatrixXd::Zero(k_, k_);
  system_ = Eigen::MatrixXd::Zero(k_, k_);
  rhs_sum_ = Eigen::VectorXd::Zero(k_);
  rhs_ = Eigen::VectorXd::Zero(k_);
  solution_ = prior_;
}

void SlidingWindowLs::Add(const BasisRef& g, const TargetRef& y) {
  CheckBasisColumns("SlidingWindowLs::Add", g, k_);
  if (count_ == capacity_) {
    const auto& g_old = g_ring_[static_cast<std::size_t>(head_)];
    const auto& y_old = y_ring_[static_cast<std::size_t>(head_)];
    gram_sum_.noalias() -= g_old.transpose() * g_old;
    rhs_sum_.noalias() -= g_old.transpose() * y_old;
    head_ = (head_ + 1) % capacity_;
    --count_;
  }
  const int slot = (head_ + count_) % capacity_;
  g_ring_[static_cast<std::size_t>(slot)] = g;
  y_ring_[static_cast<std::size_t>(slot)] = y;
  gram_sum_.noalias() += g.transpose() * g;
  rhs_sum_.noalias() += g.transpose() * y;
  ++count_;
  if (++since_refresh_ >= refresh_interval_) Refresh();
}

void SlidingWindowLs::Shrink(int max_size) {
  if (max_size < 0) max_size = 0;
  if (count_ <= max_size) return;
  head_ = (head_ + (count_ - max_size)) % capacity_;
  count_ = max_size;
  Refresh();
}

void SlidingWindowLs::Clear() {
  head_ = 0;
  count_ = 0;
  Refresh();
}

void SlidingWindowLs::Refresh() {
  gram_sum_.setZero();
  rhs_sum_.setZero();
  for (int i = 0; i < count_; ++i) {
    const auto slot = static_cast<std::size_t>((head_ + i) % capacity_);
    gram_sum_.noalias() += g_ring_[slot].transpose() * g_ring_[slot];
    rhs_sum_.noalias() += g_ring_[slot].transpose() * y_ring_[slot];
  }
  since_refresh_ = 0;
}

const Eigen::VectorXd& SlidingWindowLs::Solve(double extra_ridge, const Eigen::VectorXd* anchor) {
  if (count_ == 0) {
    solution_ = prior_;
    return solution_;
  }
  // Multiplied through by n: (Σ GᵀG + n(λ + e) I) α = Σ Gᵀy + nλ α_prior + n e anchor.
  const double n = static_cast<double>(count_);
  system_ = gram_sum_;
  system_.diagonal().array() += n * (lambda_ + extra_ridge);
  rhs_ = rhs_sum_ + (n * lambda_) * prior_;
  if (extra_ridge > 0.0 && anchor != nullptr) rhs_.noalias() += (n * extra_ridge) * *anchor;
  SolveSpd(system_, rhs_, llt_, solution_);
  return solution_;
}

GramDiagnostics SlidingWindowLs::Diagnostics() const {
  if (count_ == 0) return {};
  return DiagnoseGram(gram_sum_ / static_cast<double>(count_), static_cast<double>(count_));
}

// ---------------------------------------------------------------- RecursiveLs

RecursiveLs::RecursiveLs(int num_bases, double forgetting, double lambda, Eigen::VectorXd prior)
    : k_(num_bases),
      lambda_(lambda),
      qr_(2 * std::max(num_bases, 1) + kStateDim, std::max(num_bases, 1) + 1),
      llt_(std::max(num_bases, 1)) {
  CheckCommon("RecursiveLs", num_bases, lambda);
  set_forgetting(forgetting);
  prior_ = CheckedPrior("RecursiveLs", k_, std::move(prior));
  r_ = Eigen::MatrixXd::Zero(k_, k_);
  z_ = Eigen::VectorXd::Zero(k_);
  stacked_ = Eigen::MatrixXd::Zero(2 * k_ + kStateDim, k_ + 1);
  system_ = Eigen::MatrixXd::Zero(k_, k_);
  rhs_ = Eigen::VectorXd::Zero(k_);
  solution_ = prior_;
}

void RecursiveLs::set_forgetting(double forgetting) {
  if (!(forgetting >= 0.0 && forgetting <= 1.0)) {
    throw std::invalid_argument("RecursiveLs: forgetting = " + std::to_string(forgetting) + ", must be in [0, 1]");
  }
  forgetting_ = forgetting;
}

void RecursiveLs::Add(const BasisRef& g, const TargetRef& y) {
  CheckBasisColumns("RecursiveLs::Add", g, k_);
  const double sr = std::sqrt(forgetting_);
  const double sl = std::sqrt(lambda_);
  stacked_.setZero();
  stacked_.topLeftCorner(k_, k_) = sr * r_;
  stacked_.block(0, k_, k_, 1) = sr * z_;
  stacked_.block(k_, 0, kStateDim, k_) = g;
  stacked_.block(k_, k_, kStateDim, 1) = y;
  stacked_.block(k_ + kStateDim, 0, k_, k_).diagonal().setConstant(sl);
  stacked_.block(k_ + kStateDim, k_, k_, 1) = sl * prior_;
  qr_.compute(stacked_);
  // [R z] is the top of the triangular factor of [A b]: RᵀR = AᵀA, Rᵀz = Aᵀb.
  r_ = qr_.matrixQR().topLeftCorner(k_, k_).triangularView<Eigen::Upper>();
  z_ = qr_.matrixQR().block(0, k_, k_, 1);
  data_weight_ = forgetting_ * data_weight_ + 1.0;
  reg_weight_ = forgetting_ * reg_weight_ + lambda_;
}

void RecursiveLs::Discount(double gamma) {
  if (!(gamma > 0.0 && gamma <= 1.0)) {
    throw std::invalid_argument("RecursiveLs::Discount: gamma = " + std::to_string(gamma) + ", must be in (0, 1]");
  }
  const double s = std::sqrt(gamma);
  r_ *= s;
  z_ *= s;
  data_weight_ *= gamma;
  reg_weight_ *= gamma;
}

void RecursiveLs::Clear() {
  r_.setZero();
  z_.setZero();
  data_weight_ = 0.0;
  reg_weight_ = 0.0;
  solution_ = prior_;
}

const Eigen::VectorXd& RecursiveLs::Solve(double extra_ridge, const Eigen::VectorXd* anchor) {
  if (data_weight_ == 0.0) {
    solution_ = prior_;
    return solution_;
  }
  if (extra_ridge <= 0.0) {
    solution_ = r_.triangularView<Eigen::Upper>().solve(z_);
    return solution_;
  }
  // (Λ + n e I) α = η + n e anchor, with Λ = RᵀR, η = Rᵀz.
  const double n = data_weight_;
  system_.noalias() = r_.transpose() * r_;
  system_.diagonal().array() += n * extra_ridge;
  rhs_.noalias() = r_.transpose() * z_;
  if (anchor != nullptr) rhs_.noalias() += (n * extra_ridge) * *anchor;
  SolveSpd(system_, rhs_, llt_, solution_);
  return solution_;
}

GramDiagnostics RecursiveLs::Diagnostics() const {
  if (data_weight_ == 0.0) return {};
  Eigen::MatrixXd gram = r_.transpose() * r_;
  gram.diagonal().array() -= reg_weight_;
  return DiagnoseGram(gram / data_weight_, data_weight_);
}

Eigen::MatrixXd RecursiveLs::Covariance() const {
  if (data_weight_ == 0.0) return Eigen::MatrixXd::Identity(k_, k_) / lambda_;
  const Eigen::MatrixXd r_inv = r_.triangularView<Eigen::Upper>().solve(Eigen::MatrixXd::Identity(k_, k_));
  return r_inv * r_inv.transpose();
}

}  // namespace terrafe::adapt
