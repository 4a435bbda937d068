#pragma once
// Calibration of predictive distributions of increments (FE-Bayes, the Kalman filter):
// how often the true increment falls inside the nominal intervals, and the negative
// log-likelihood.
//
//  - marginal coverage: for each of the 6 components, |y_c − μ_c| ≤ z_p σ_c with
//    σ_c² = Σ_cc and z_0.5 = 0.6745, z_0.9 = 1.6449 (central Gaussian intervals); the
//    fraction over all components and transitions;
//  - joint coverage: the Mahalanobis distance (y − μ)ᵀ Σ⁻¹ (y − μ) ≤ χ²_6 quantile
//    (5.3481 for 50 %, 10.6446 for 90 %): one check per transition. Under a correctly
//    specified sequential model these checks are independent Bernoulli(p) trials;
//  - NLL: the mean over transitions of −log N(y; μ, Σ) (6-dimensional, raw units, nats).
// Transitions whose covariance is not positive definite are counted in `skipped`.

#include "terrafe/adapt/online_estimator.h"

namespace terrafe::adapt {

inline constexpr double kGaussianZ50 = 0.674489750196082;
inline constexpr double kGaussianZ90 = 1.644853626951472;
inline constexpr double kChiSquare6Q50 = 5.348120627447122;
inline constexpr double kChiSquare6Q90 = 10.64464067566842;

class CalibrationCounter {
 public:
  // Throws std::invalid_argument when the prediction has no covariance.
  void Add(const IncrementPrediction& prediction, const Vector6d& truth);

  long count() const { return count_; }
  long skipped() const { return skipped_; }
  double marginal50() const;  // fraction, NaN with no data
  double marginal90() const;
  double joint50() const;
  double joint90() const;
  double nll() const;  // mean, nats

 private:
  long count_ = 0, skipped_ = 0;
  long marginal50_ = 0, marginal90_ = 0, joint50_ = 0, joint90_ = 0;
  double nll_sum_ = 0.0;
};

}  // namespace terrafe::adapt
