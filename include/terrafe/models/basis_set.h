#pragma once
// Exported (LibTorch-free) neural-ODE basis functions, as the adaptation and
// control code see them. Basis j is an MLP vector field f_j(s, u) -> ds/dt on the
// model-frame state; G_j(s, u, dt) is the increment of one integrator step over dt
// with u held constant (RK4 by default). A neural ODE is a basis set with k = 1.
// An FE + Res set (config.residual) also holds the residual network g_res, integrated
// the same way and added with coefficient 1 (never fitted): dx = g_res + Σ_j α_j G_j.
//
// Evaluated in float like the LibTorch fp32 model, so the two agree to rounding.

#include <vector>

#include <Eigen/Core>

#include "terrafe/models/batch.h"
#include "terrafe/models/model_config.h"

namespace terrafe::models {

using RowMatrixXf = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

struct DenseLayer {
  RowMatrixXf weight;    // [out, in]
  Eigen::VectorXf bias;  // [out]
};

// One MLP: activation after every layer except the last.
struct MlpWeights {
  std::vector<DenseLayer> layers;
  Activation activation = Activation::kRelu;

  // x: [N, in] -> [N, out].
  RowMatrixXf Forward(const RowMatrixXf& x) const;
};

class BasisSet {
 public:
  // networks: config.NumNetworks() MLPs, the k bases and then the residual (if any).
  BasisSet(ModelConfig config, std::vector<MlpWeights> networks);

  const ModelConfig& config() const { return config_; }
  // k: the fitted bases (the residual is not one of them).
  int num_bases() const { return static_cast<int>(bases_.size()); }
  const std::vector<MlpWeights>& bases() const { return bases_; }
  bool has_residual() const { return !residual_.layers.empty(); }
  const MlpWeights& residual() const;  // throws std::logic_error without one

  // The vector field of network j (j = k: the residual): [N, 6] states, [N, 2] commands -> [N, 6] ds/dt.
  RowMatrixXf VectorField(int j, const RowMatrixXf& states, const RowMatrixXf& commands) const;

  // G_j for every basis: k matrices of [N, 6] model-frame increments. Validates the batch.
  std::vector<StateBatch> Increments(const ModelBatch& batch) const;
  // g_res(s, u, dt): [N, 6] model-frame increments; zeros without a residual.
  StateBatch ResidualIncrement(const ModelBatch& batch) const;

 private:
  StateBatch NetworkIncrement(const MlpWeights& network, const RowMatrixXf& s, const RowMatrixXf& u,
                              const Eigen::VectorXf& dt) const;

  ModelConfig config_;
  std::vector<MlpWeights> bases_;
  MlpWeights residual_;  // no layers without a residual
};

// The same networks as a plain function encoder of k + 1 bases, the residual first, so
// that coefficients [1, α_1..k] give g_res + Σ α_j G_j (how the rollout engine evaluates
// an FE + Res). A set without a residual is returned unchanged.
BasisSet ResidualAsBasis(const BasisSet& bases);

}  // namespace terrafe::models
