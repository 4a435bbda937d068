#include "terrafe/adapt/calibration.h"

#include <cmath>
#include <limits>
#include <numbers>
#include <stdexcept>

#include <Eigen/Cholesky>

namespace terrafe::adapt {
namespace {
double Fraction(long hits, long count) {
  return count > 0 ? static_cast<double>(hits) / static_cast<double>(count) : std::numeric_limits<double>::quiet_NaN();
}
}  // namespace

void CalibrationCounter::Add(const IncrementPrediction& prediction, const Vector6d& truth) {
  if (!prediction.has_covariance) throw std::invalid_argument("CalibrationCounter::Add: the prediction has no covariance");
  const Eigen::LLT<Matrix6d> llt(prediction.covariance);
  if (llt.info() != Eigen::Success || !prediction.mean.allFinite() || !truth.allFinite()) {
    ++skipped_;
    return;
  }
  const Vector6d e = truth - prediction.mean;
  for (int c = 0; c < kStateDim; ++c) {
    const double sigma = std::sqrt(prediction.covariance(c, c));
    marginal50_ += std::abs(e[c]) <= kGaussianZ50 * sigma;
    marginal90_ += std::abs(e[c]) <= kGaussianZ90 * sigma;
  }
  const Vector6d w = llt.matrixL().solve(e);
  const double d2 = w.squaredNorm();
  joint50_ += d2 <= kChiSquare6Q50;
  joint90_ += d2 <= kChiSquare6Q90;
  const double log_det = 2.0 * llt.matrixL().toDenseMatrix().diagonal().array().log().sum();
  nll_sum_ += 0.5 * (d2 + log_det + kStateDim * std::log(2.0 * std::numbers::pi));
  ++count_;
}

double CalibrationCounter::marginal50() const { return Fraction(marginal50_, count_ * kStateDim); }
double CalibrationCounter::marginal90() const { return Fraction(marginal90_, count_ * kStateDim); }
double CalibrationCounter::joint50() const { return Fraction(joint50_, count_); }
double CalibrationCounter::joint90() const { return Fraction(joint90_, count_); }
double CalibrationCounter::nll() const {
  return count_ > 0 ? nll_sum_ / static_cast<double>(count_) : std::numeric_limits<double>::quiet_NaN();
}

}  // namespace terrafe::adapt
