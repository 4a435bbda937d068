// Exactness of the least-squares building blocks against explicit batch solutions.
#include <cmath>
#include <vector>

#include <Eigen/Eigenvalues>
#include <gtest/gtest.h>

#include "regression_samples.h"
#include "terrafe/adapt/least_squares.h"
#include "terrafe/core/rng.h"

namespace terrafe::adapt {
namespace {

constexpr int kK = 8;

using testing::RandomSample;

std::vector<RegressionSample> RandomSamples(Rng& rng, int n, const Eigen::VectorXd& alpha, double noise) {
  std::vector<RegressionSample> out;
  for (int i = 0; i < n; ++i) out.push_back(RandomSample(rng, alpha, noise));
  return out;
}

Eigen::VectorXd RandomAlpha(Rng& rng, int k = kK) {
  Eigen::VectorXd a(k);
  for (int j = 0; j < k; ++j) a[j] = rng.Normal(0.0, 1.0);
  return a;
}

double RelativeError(const Eigen::VectorXd& a, const Eigen::VectorXd& b) { return (a - b).norm() / b.norm(); }

// Weighted ridge, written out: (Σ w GᵀG / n + λI) α = Σ w Gᵀy / n + λ prior, n = Σ w.
Eigen::VectorXd WeightedRidge(const std::vector<RegressionSample>& samples, const std::vector<double>& w, double lambda,
                              const Eigen::VectorXd& prior) {
  const int k = static_cast<int>(prior.size());
  Eigen::MatrixXd a = Eigen::MatrixXd::Zero(k, k);
  Eigen::VectorXd b = Eigen::VectorXd::Zero(k);
  double n = 0.0;
  for (std::size_t i = 0; i < samples.size(); ++i) {
    a += w[i] * samples[i].basis.transpose() * samples[i].basis;
    b += w[i] * samples[i].basis.transpose() * samples[i].target;
    n += w[i];
  }
  return (a / n + lambda * Eigen::MatrixXd::Identity(k, k)).colPivHouseholderQr().solve(b / n + lambda * prior);
}

TEST(BatchRidge, MatchesThePapersNormalEquations) {
  Rng rng(1);
  const Eigen::VectorXd alpha = RandomAlpha(rng);
  const auto samples = RandomSamples(rng, 40, alpha, 0.01);
  const auto fit = BatchRidge(samples, 1e-3);
  const std::vector<double> ones(samples.size(), 1.0);
  EXPECT_LT(RelativeError(fit.coefficients, WeightedRidge(samples, ones, 1e-3, Eigen::VectorXd::Zero(kK))), 1e-10);
  EXPECT_LT(RelativeError(fit.coefficients, alpha), 0.05);
  EXPECT_EQ(fit.diagnostics.effective_samples, 40.0);
  EXPECT_GT(fit.diagnostics.min_eigenvalue, 0.0);
}

TEST(RecursiveLs, ForgettingOneEqualsBatchLeastSquares) {
  Rng rng(2);
  const Eigen::VectorXd alpha = RandomAlpha(rng);
  const Eigen::VectorXd prior = RandomAlpha(rng);
  for (double lambda : {1e-9, 1e-3, 1e-1}) {
    const auto samples = RandomSamples(rng, 200, alpha, 0.05);
    RecursiveLs rls(kK, 1.0, lambda, prior);
    for (std::size_t i = 0; i < samples.size(); ++i) {
      rls.Add(samples[i].basis, samples[i].target);
      if (i == 0 || i == 5 || i + 1 == samples.size()) {
        const std::vector<RegressionSample> seen(samples.begin(), samples.begin() + static_cast<long>(i) + 1);
        const auto batch = BatchRidge(seen, lambda, prior).coefficients;
        EXPECT_LT(RelativeError(rls.Solve(), batch), 1e-6) << "lambda " << lambda << " after " << i + 1;
      }
    }
    EXPECT_DOUBLE_EQ(rls.effective_samples(), 200.0);
  }
}

TEST(RecursiveLs, ForgettingEqualsExponentiallyWeightedBatch) {
  Rng rng(3);
  const Eigen::VectorXd alpha = RandomAlpha(rng);
  const auto samples = RandomSamples(rng, 300, alpha, 0.1);
  const double rho = 0.93, lambda = 1e-3;
  RecursiveLs rls(kK, rho, lambda);
  for (const auto& s : samples) rls.Add(s.basis, s.target);
  std::vector<double> w(samples.size());
  for (std::size_t i = 0; i < w.size(); ++i) w[i] = std::pow(rho, static_cast<double>(samples.size() - 1 - i));
  EXPECT_LT(RelativeError(rls.Solve(), WeightedRidge(samples, w, lambda, Eigen::VectorXd::Zero(kK))), 1e-8);
  EXPECT_NEAR(rls.effective_samples(), (1 - std::pow(rho, 300)) / (1 - rho), 1e-9);
}

TEST(RecursiveLs, InformationAndCovarianceStaySymmetricPositiveDefinite) {
  Rng rng(4);
  const Eigen::VectorXd alpha = RandomAlpha(rng);
  RecursiveLs rls(kK, 0.9, 1e-3);
  for (int i = 0; i < 5000; ++i) {
    auto s = RandomSample(rng, alpha, 0.1);
    if (i % 3 == 0) s.basis.rightCols(3).setZero();  // uneven excitation
    rls.Add(s.basis, s.target);
  }
  const Eigen::MatrixXd& r = rls.sqrt_information();
  EXPECT_TRUE(r.isUpperTriangular());
  const Eigen::MatrixXd p = rls.Covariance();
  EXPECT_LT((p - p.transpose()).norm(), 1e-12 * p.norm());
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(p);
  EXPECT_GT(eig.eigenvalues().minCoeff(), 0.0);
  // The information never drops below the forgotten-and-renewed regulariser λ/(1 − ρ).
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> info(r.transpose() * r);
  EXPECT_GE(info.eigenvalues().minCoeff(), 0.999 * 1e-3 / (1 - 0.9));
}

TEST(SlidingWindowLs, EqualsBatchLeastSquaresOverTheWindow) {
  Rng rng(5);
  const Eigen::VectorXd alpha = RandomAlpha(rng);
  const Eigen::VectorXd prior = RandomAlpha(rng);
  const auto samples = RandomSamples(rng, 500, alpha, 0.05);
  for (int refresh : {0, 7, 100000}) {  // default, frequent, never (pure add/subtract)
    for (int capacity : {1, 5, 37}) {
      SlidingWindowLs window(kK, capacity, 1e-3, prior, refresh);
      for (std::size_t i = 0; i < samples.size(); ++i) {
        window.Add(samples[i].basis, samples[i].target);
        if (i == 2 || i == 100 || i + 1 == samples.size()) {
          const std::size_t first = i + 1 >= static_cast<std::size_t>(capacity) ? i + 1 - capacity : 0;
          const std::vector<RegressionSample> last(samples.begin() + static_cast<long>(first),
                                                   samples.begin() + static_cast<long>(i) + 1);
          EXPECT_EQ(window.size(), static_cast<int>(last.size()));
          EXPECT_LT(RelativeError(window.Solve(), BatchRidge(last, 1e-3, prior).coefficients), 1e-6)
              << "capacity " << capacity << " refresh " << refresh << " after " << i + 1;
        }
      }
    }
  }
}

TEST(SlidingWindowLs, ShrinkKeepsTheNewestSamples) {
  Rng rng(6);
  const auto samples = RandomSamples(rng, 30, RandomAlpha(rng), 0.05);
  SlidingWindowLs window(kK, 20, 1e-3);
  for (const auto& s : samples) window.Add(s.basis, s.target);
  window.Shrink(4);
  ASSERT_EQ(window.size(), 4);
  const std::vector<RegressionSample> last(samples.end() - 4, samples.end());
  EXPECT_LT(RelativeError(window.Solve(), BatchRidge(last, 1e-3).coefficients), 1e-9);
  // Regrows to capacity.
  for (const auto& s : samples) window.Add(s.basis, s.target);
  EXPECT_EQ(window.size(), 20);
}

TEST(LeastSquares, RejectsDimensionMismatchesWithClearMessages) {
  Rng rng(7);
  const auto s = RandomSample(rng, RandomAlpha(rng, 5), 0.0);
  SlidingWindowLs window(kK, 10, 1e-3);
  RecursiveLs rls(kK, 0.95, 1e-3);
  try {
    window.Add(s.basis, s.target);
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("5 columns, expected k = 8"), std::string::npos) << e.what();
  }
  EXPECT_THROW(rls.Add(s.basis, s.target), std::invalid_argument);
  EXPECT_THROW(RecursiveLs(kK, 1.5, 1e-3), std::invalid_argument);
  EXPECT_THROW(RecursiveLs(kK, 0.9, 0.0), std::invalid_argument);
  EXPECT_THROW(SlidingWindowLs(kK, 0, 1e-3), std::invalid_argument);
  EXPECT_THROW(RecursiveLs(kK, 0.9, 1e-3, Eigen::VectorXd::Zero(3)), std::invalid_argument);
  std::vector<RegressionSample> mixed = {RandomSample(rng, RandomAlpha(rng), 0.0), s};
  EXPECT_THROW(BatchRidge(mixed, 1e-3), std::invalid_argument);
  EXPECT_THROW(BatchRidge({}, 1e-3), std::invalid_argument);
}

}  // namespace
}  // namespace terrafe::adapt
