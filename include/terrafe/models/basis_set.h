#pragma once
// Exported (LibTorch-free) neural-ODE basis functions, as the adaptation and
// control code see them. Basis j is an MLP vector field f_j(s, u) -> ds/dt on the
// model-frame state; G_j(s, u, dt) is the increment of one integrator step over dt
// with u held constant (RK4 by default). A neural ODE is a basis set with k = 1.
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
  BasisSet(ModelConfig config, std::vector<MlpWeights> bases);

  const ModelConfig& config() const { return config_; }
  int num_bases() const { return static_cast<int>(bases_.size()); }
  const std::vector<MlpWeights>& bases() const { return bases_; }

  // The vector field of basis j: [N, 6] states, [N, 2] commands -> [N, 6] ds/dt.
  RowMatrixXf VectorField(int j, const RowMatrixXf& states, const RowMatrixXf& commands) const;

  // G_j for every basis: k matrices of [N, 6] model-frame increments. Validates the batch.
  std::vector<StateBatch> Increments(const ModelBatch& batch) const;

 private:
  ModelConfig config_;
  std::vector<MlpWeights> bases_;
};

}  // namespace terrafe::models
