#pragma once
// Coefficient fits that shrink α toward the training terrains' prior instead of toward zero.
//
// The ridge fit of the paper, (Γ + λI) α = b (Γ = (1/n) Σ G_iᵀG_i, b = (1/n) Σ G_iᵀy_i, raw
// units, models::CoefficientSystem), shrinks α toward 0. On a terrain outside the training
// line the bases' α then cancel (docs/multistep.md, diagnosis: ‖α‖₁/|Σα| ≈ 30 on ice). This
// adds a penalty toward the prior mean ᾱ:
//
//   α = argmin (1/n) Σ_i ||y_i − G_i α||² + λ ||α||² + w (α − ᾱ)ᵀ M (α − ᾱ)
//     ⇔ (Γ + λI + wM) α = b + wMᾱ,
//
// with two metrics M, both from adapt::FitBayesPrior on the model's training terrains:
//   kPrecision ("map")          M = (σ̄² / n) P0⁻¹, σ̄² the mean of the six per-component noise
//                               variances, P0 the terrains' α scatter: w = 1 is the Gaussian
//                               posterior mean with isotropic noise σ̄² (plus λ), w < 1 a
//                               weaker prior, w > 1 a stronger one;
//   kIdentity ("prior-ridge")   M = I: ridge toward ᾱ with its own weight w in λ's units
//                               (SlidingWindowLs / RecursiveLs with prior ᾱ and λ = w solve
//                               the same system with λ = 0 here).
// w = 0 is exactly the plain ridge fit (models::SolveRidge, the same solve); w = +inf returns
// ᾱ exactly; w → ∞ tends to ᾱ.
//
// One implementation for every caller (terrafe kstep's "map" / "prior-ridge" estimators).

#include <string>

#include <Eigen/Core>

#include "terrafe/adapt/estimators.h"
#include "terrafe/models/function_encoder.h"

namespace terrafe::adapt {

enum class ShrinkageMetric { kPrecision, kIdentity };
std::string ToString(ShrinkageMetric metric);  // "map", "prior-ridge"

struct PriorShrinkage {
  Eigen::VectorXd mean;    // ᾱ (k)
  Eigen::MatrixXd metric;  // k × k, symmetric positive semi-definite, finite
  bool per_sample = false;  // the penalty is w M / n (n = the system's count): kPrecision
  double weight = 0.0;      // w ≥ 0, +inf allowed (α = ᾱ)
};

// From a fitted prior (FitBayesPrior). Throws std::invalid_argument naming the field for
// a negative or NaN weight, or a prior whose covariance is not k × k SPD / noise not > 0.
PriorShrinkage MakePriorShrinkage(const BayesPrior& prior, ShrinkageMetric metric, double weight);

// Throws std::invalid_argument naming the field ("weight", "mean", "metric") when the
// shrinkage does not fit k coefficients or is not finite / non-negative.
void CheckPriorShrinkage(const PriorShrinkage& shrinkage, int k);

// Solves (Γ + λI + wM') α = b + wM'ᾱ with M' = M (or M / n when per_sample) by the same LDLT
// as models::SolveRidge; returns ᾱ for w = +inf. Throws std::invalid_argument (a bad
// shrinkage, λ < 0, n < 1 with per_sample) or what SolveRidge throws.
Eigen::VectorXd SolveTowardPrior(const models::CoefficientSystem& system, double lambda,
                                 const PriorShrinkage& shrinkage);

}  // namespace terrafe::adapt
