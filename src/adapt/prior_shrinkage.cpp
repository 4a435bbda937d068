#include "terrafe/adapt/prior_shrinkage.h"

#include <cmath>
#include <stdexcept>

#include <Eigen/Cholesky>
#include <fmt/format.h>

namespace terrafe::adapt {

std::string ToString(ShrinkageMetric metric) { return metric == ShrinkageMetric::kPrecision ? "map" : "prior-ridge"; }

namespace {

void CheckWeight(double weight) {
  if (std::isnan(weight) || weight < 0.0) {
    throw std::invalid_argument(fmt::format("prior shrinkage: weight = {}, must be >= 0 (or +inf: the prior itself)", weight));
  }
}

}  // namespace

void CheckPriorShrinkage(const PriorShrinkage& s, int k) {
  CheckWeight(s.weight);
  if (s.mean.size() != k || !s.mean.allFinite()) {
    throw std::invalid_argument(
        fmt::format("prior shrinkage: mean has {} entries, the fit {} coefficients (must match, finite)", s.mean.size(), k));
  }
  if (s.metric.rows() != k || s.metric.cols() != k || !s.metric.allFinite()) {
    throw std::invalid_argument(fmt::format("prior shrinkage: metric is {} x {}, must be {} x {} and finite",
                                            s.metric.rows(), s.metric.cols(), k, k));
  }
}

PriorShrinkage MakePriorShrinkage(const BayesPrior& prior, ShrinkageMetric metric, double weight) {
  CheckWeight(weight);
  const auto k = prior.mean.size();
  if (k < 1 || !prior.mean.allFinite()) {
    throw std::invalid_argument("prior shrinkage: prior mean must have >= 1 finite entries");
  }
  PriorShrinkage s;
  s.mean = prior.mean;
  s.weight = weight;
  if (metric == ShrinkageMetric::kIdentity) {
    s.metric = Eigen::MatrixXd::Identity(k, k);
    return s;
  }
  const Eigen::LLT<Eigen::MatrixXd> p0(prior.covariance);
  if (prior.covariance.rows() != k || prior.covariance.cols() != k || !prior.covariance.allFinite() ||
      p0.info() != Eigen::Success) {
    throw std::invalid_argument(fmt::format("prior shrinkage: prior covariance must be {} x {}, finite and positive "
                                            "definite (is {} x {})",
                                            k, k, prior.covariance.rows(), prior.covariance.cols()));
  }
  if (!(prior.noise_variance.array() > 0.0).all() || !prior.noise_variance.allFinite()) {
    throw std::invalid_argument("prior shrinkage: prior noise variances must be > 0 and finite");
  }
  const double sigma2 = prior.noise_variance.mean();
  Eigen::MatrixXd information = p0.solve(Eigen::MatrixXd::Identity(k, k));
  s.metric = sigma2 * 0.5 * (information + information.transpose());
  s.per_sample = true;
  return s;
}

Eigen::VectorXd SolveTowardPrior(const models::CoefficientSystem& system, double lambda, const PriorShrinkage& s) {
  const auto k = static_cast<int>(system.gram.rows());
  CheckPriorShrinkage(s, k);
  if (std::isnan(lambda) || lambda < 0.0) {
    throw std::invalid_argument(fmt::format("prior shrinkage: lambda = {}, must be >= 0", lambda));
  }
  if (std::isinf(s.weight)) return s.mean;
  double w = s.weight;
  if (s.per_sample) {
    if (system.count < 1) {
      throw std::invalid_argument("prior shrinkage: the per-sample (map) penalty needs a system of >= 1 samples");
    }
    w /= static_cast<double>(system.count);
  }
  models::CoefficientSystem shrunk = system;
  shrunk.gram += w * s.metric;
  shrunk.rhs += w * (s.metric * s.mean);
  return models::SolveRidge(shrunk, lambda);
}

}  // namespace terrafe::adapt
