#pragma once
// Least-squares identification of function-encoder coefficients α from regression
// samples y_i = G_i α (+ noise), the building blocks of online adaptation.
//
// A sample is one transition: G_i is 6 × k (column j = basis j's model-frame increment
// G_j(s_i, u_i, dt_i), rows in the order of DESIGN.md's dx), y_i (6) the true increment.
// Each transition contributes 6 scalar equations.
//
// All estimators solve the same regularised problem, in the paper's normalisation:
//   α = argmin (1/n) Σ_i w_i ||y_i − G_i α||² + λ ||α − α_prior||²,   n = Σ_i w_i,
//   i.e. (Γ + λI) α = b + λ α_prior with Γ = (1/n) Σ w_i G_iᵀG_i, b = (1/n) Σ w_i G_iᵀ y_i.
// With α_prior = 0 and w_i = 1 this is exactly the paper's (G + λI) α = F.
//   - BatchRidge:      w_i = 1 over a given set.
//   - SlidingWindowLs: w_i = 1 over the most recent `capacity` samples; sufficient
//                      statistics updated in O(6k²) per sample (add newest, subtract
//                      oldest), recomputed exactly every `refresh_interval` samples.
//   - RecursiveLs:     w_i = ρ^(t−i) (exponential forgetting ρ ∈ [0, 1]); square-root
//                      information form (QR updating), so the information matrix
//                      RᵀR stays symmetric positive definite (≥ λ I) by construction.
//
// Precision: double throughout. None of these classes allocates after construction
// (Update/Solve on fixed-size workspaces), except BatchRidge.

#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <Eigen/QR>

#include "terrafe/core/types.h"

namespace terrafe::adapt {

// G_i: 6 × k, column j = G_j(x_i). Target y_i: 6.
using BasisMatrix = Eigen::Matrix<double, kStateDim, Eigen::Dynamic>;
using Vector6d = Eigen::Matrix<double, kStateDim, 1>;
using BasisRef = Eigen::Ref<const BasisMatrix>;
using TargetRef = Eigen::Ref<const Vector6d>;

struct RegressionSample {
  BasisMatrix basis;  // 6 × k
  Vector6d target;    // dx, raw units
};

// Excitation of the data part of the (windowed / forgotten) normal equations:
// eigenvalues of Γ = (1/n) Σ w_i G_iᵀG_i (the regulariser excluded), raw units².
struct GramDiagnostics {
  double effective_samples = 0.0;  // n = Σ w_i (window: count; RLS: (1 − ρ^t)/(1 − ρ))
  double min_eigenvalue = 0.0;     // ≥ 0 (clamped against rounding)
  double max_eigenvalue = 0.0;
  double condition_number = 0.0;   // max/min; +inf when min is 0; 0 with no data
};

// Eigenvalues of a symmetric normalised Gram matrix.
GramDiagnostics DiagnoseGram(const Eigen::MatrixXd& normalised_gram, double effective_samples);

struct BatchFit {
  Eigen::VectorXd coefficients;
  GramDiagnostics diagnostics;
};

// Ridge LS over all samples (w_i = 1). prior may be empty (= 0). Throws
// std::invalid_argument for no samples, mixed k, a prior of the wrong size or λ < 0.
BatchFit BatchRidge(const std::vector<RegressionSample>& samples, double lambda,
                    const Eigen::VectorXd& prior = Eigen::VectorXd());

// Validation shared by the estimators: throws std::invalid_argument naming `who`
// when g has the wrong number of columns.
void CheckBasisColumns(const char* who, const BasisRef& g, int num_bases);

class SlidingWindowLs {
 public:
  // Throws std::invalid_argument for num_bases < 1, capacity < 1, refresh_interval < 1,
  // λ ≤ 0 or a prior whose size is not num_bases (an empty prior means 0).
  SlidingWindowLs(int num_bases, int capacity, double lambda, Eigen::VectorXd prior = Eigen::VectorXd(),
                  int refresh_interval = 0 /* 0: = capacity */);

  int num_bases() const { return k_; }
  int capacity() const { return capacity_; }
  int size() const { return count_; }  // samples in the window
  double lambda() const { return lambda_; }
  const Eigen::VectorXd& prior() const { return prior_; }

  // Adds the newest sample, dropping the oldest when full. O(6k²) (plus an O(n·6k²)
  // exact refresh every refresh_interval samples). Throws on a column-count mismatch.
  void Add(const BasisRef& g, const TargetRef& y);
  // Drops the oldest samples until at most `max_size` remain (terrain change: forget now).
  void Shrink(int max_size);
  void Clear();

  // (Γ + (λ + extra) I) α = b + λ α_prior + extra·anchor; the prior with no data.
  // extra = 0 is the plain fit. anchor must have k entries when extra > 0.
  const Eigen::VectorXd& Solve(double extra_ridge = 0.0, const Eigen::VectorXd* anchor = nullptr);
  GramDiagnostics Diagnostics() const;

  // Unnormalised sums (Σ GᵀG, Σ Gᵀy) over the window, for tests.
  const Eigen::MatrixXd& gram_sum() const { return gram_sum_; }
  const Eigen::VectorXd& rhs_sum() const { return rhs_sum_; }

 private:
  void Refresh();

  int k_;
  int capacity_;
  double lambda_;
  Eigen::VectorXd prior_;
  int refresh_interval_;
  std::vector<BasisMatrix> g_ring_;
  std::vector<Vector6d> y_ring_;
  int head_ = 0;   // index of the oldest sample
  int count_ = 0;
  int since_refresh_ = 0;
  Eigen::MatrixXd gram_sum_, system_;
  Eigen::VectorXd rhs_sum_, rhs_, solution_;
  Eigen::LLT<Eigen::MatrixXd> llt_;
};

class RecursiveLs {
 public:
  // Information starts at 0 data with the regulariser λ I toward the prior: the
  // estimate is the prior until data arrives. Throws std::invalid_argument for
  // num_bases < 1, ρ outside [0, 1], λ ≤ 0 or a wrong-size prior.
  RecursiveLs(int num_bases, double forgetting, double lambda, Eigen::VectorXd prior = Eigen::VectorXd());

  int num_bases() const { return k_; }
  double forgetting() const { return forgetting_; }
  void set_forgetting(double forgetting);  // ρ ∈ [0, 1], takes effect at the next Add
  double lambda() const { return lambda_; }
  const Eigen::VectorXd& prior() const { return prior_; }
  double effective_samples() const { return data_weight_; }

  // Information update Λ ← ρΛ + GᵀG + λI, η ← ρη + Gᵀy + λ α_prior, done as one
  // Householder QR of [√ρ R, √ρ z; G, y; √λ I, √λ α_prior] ((2k+6) × (k+1)).
  // The regulariser is forgotten and renewed like the data, so it stays λ·n relative to
  // the effective sample count n, as in the batch problem. O((2k+6)·k²).
  void Add(const BasisRef& g, const TargetRef& y);
  // Multiplies all information so far (data and regulariser) by γ ∈ (0, 1]: a one-off
  // burst of forgetting, e.g. on a detected terrain change.
  void Discount(double gamma);
  void Clear();

  // α = R⁻¹ z (back substitution, O(k²)) for extra = 0; otherwise solves
  // (Λ/n + extra I) α = η/n + extra·anchor by Cholesky.
  const Eigen::VectorXd& Solve(double extra_ridge = 0.0, const Eigen::VectorXd* anchor = nullptr);
  GramDiagnostics Diagnostics() const;

  // Square-root information factor (upper triangular, RᵀR = Λ) and covariance Λ⁻¹.
  const Eigen::MatrixXd& sqrt_information() const { return r_; }
  Eigen::MatrixXd Covariance() const;

 private:
  int k_;
  double forgetting_;
  double lambda_;
  Eigen::VectorXd prior_;
  Eigen::MatrixXd r_;   // k × k upper triangular
  Eigen::VectorXd z_;   // k
  double data_weight_ = 0.0;  // Σ ρ^(t−i)
  double reg_weight_ = 0.0;   // Σ ρ^(t−i) λ (the λ I part of RᵀR)
  Eigen::MatrixXd stacked_;   // (2k+6) × (k+1)
  Eigen::HouseholderQR<Eigen::MatrixXd> qr_;
  Eigen::MatrixXd system_;
  Eigen::VectorXd rhs_, solution_;
  Eigen::LLT<Eigen::MatrixXd> llt_;
};

}  // namespace terrafe::adapt
