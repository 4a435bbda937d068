#pragma once
// Function encoder (exported, LibTorch-free): prediction dx = Σ_j α_j G_j(s, u, dt)
// over k neural-ODE bases, with coefficients α identified from example transitions
// by the ridge least squares of the paper:
//   (G + λI) α = F,  G_jl = (1/n) Σ_i <G_j(x_i), G_l(x_i)>,  F_j = (1/n) Σ_i <dx_i, G_j(x_i)>,
// the inner product running over the 6 output components, in raw units.
// Also the neural-ODE baseline (one basis, coefficient 1).

#include <vector>

#include <Eigen/Core>

#include "terrafe/models/basis_set.h"
#include "terrafe/models/dynamics_model.h"

namespace terrafe::models {

// The normal equations of the ridge fit, accumulated in double.
struct CoefficientSystem {
  Eigen::MatrixXd gram;  // [k, k], already divided by n
  Eigen::VectorXd rhs;   // [k]
  long count = 0;        // n
};

// Builds the normal equations from basis increments (k × [n, 6]) and targets [n, 6].
CoefficientSystem BuildCoefficientSystem(const std::vector<StateBatch>& increments, const StateBatch& targets);

// Solves (gram + λI) α = rhs by a robust symmetric solve (LDLT); throws if non-finite.
Eigen::VectorXd SolveRidge(const CoefficientSystem& system, double lambda);

// The affine fit: the ridge objective αᵀ(G + λI)α − 2Fᵀα minimised subject to Σ_j α_j = 1
// (a weighted combination of the bases, no cancelling of one basis against another):
// α = A⁻¹F + A⁻¹1 (1 − 1ᵀA⁻¹F) / (1ᵀA⁻¹1), A = G + λI.
Eigen::VectorXd SolveAffineRidge(const CoefficientSystem& system, double lambda);

// Σ_j α_j G_j.
StateBatch Combine(const std::vector<StateBatch>& increments, const Eigen::VectorXd& coefficients);

// The one place that turns a batch into what the coefficient fits need: the k basis
// increments G_j and the residual g_res (zeros for a plain FE), so that every fit solves
// on targets − residual and every prediction is residual + Σ α_j G_j (FE + Res).
struct BasisEvaluation {
  std::vector<StateBatch> increments;  // k × [n, 6]
  StateBatch residual;                 // [n, 6]
};
BasisEvaluation EvaluateBases(const BasisSet& bases, const ModelBatch& batch);
// Ridge fit of α on targets − residual (FE + Res) or on the targets (FE).
CoefficientSystem BuildCoefficientSystem(const BasisEvaluation& evaluation, const StateBatch& targets);
// residual + Σ_j α_j G_j.
StateBatch Combine(const BasisEvaluation& evaluation, const Eigen::VectorXd& coefficients);

class FunctionEncoder final : public DynamicsModel {
 public:
  explicit FunctionEncoder(BasisSet bases);

  std::string kind() const override { return ModelName(bases_.config()); }  // "fe" or "fe-res"
  const BasisSet& bases() const { return bases_; }
  int num_bases() const { return bases_.num_bases(); }

  const Eigen::VectorXd& coefficients() const { return coefficients_; }
  void SetCoefficients(const Eigen::VectorXd& coefficients);

  // Identifies α from example transitions (batch inputs and their true dx) with
  // the configured λ, stores and returns it.
  Eigen::VectorXd FitCoefficients(const ModelBatch& examples, const StateBatch& targets);

 private:
  StateBatch DoPredict(const ModelBatch& batch) const override;

  BasisSet bases_;
  Eigen::VectorXd coefficients_;
};

class NeuralOde final : public DynamicsModel {
 public:
  explicit NeuralOde(BasisSet network);  // config.kind must be kNeuralOde, k = 1
  std::string kind() const override { return "node"; }
  const BasisSet& network() const { return network_; }

 private:
  StateBatch DoPredict(const ModelBatch& batch) const override;
  BasisSet network_;
};

}  // namespace terrafe::models
