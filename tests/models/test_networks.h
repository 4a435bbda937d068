#pragma once
// Hand-built networks with known behaviour, for exact tests.

#include "terrafe/core/rng.h"
#include "terrafe/models/basis_set.h"

namespace terrafe::models::testing {

// A ReLU MLP [8, H, 6] whose hidden pre-activations stay positive on |x| < 20, so it
// is exactly the linear field f(x, u) = A x + B u.
inline MlpWeights LinearFieldMlp(const Eigen::Matrix<float, 6, 6>& a, const Eigen::Matrix<float, 6, 2>& b) {
  MlpWeights mlp;
  mlp.activation = Activation::kRelu;
  DenseLayer hidden;
  hidden.weight = RowMatrixXf::Identity(8, 8);
  hidden.bias = Eigen::VectorXf::Constant(8, 20.0f);
  DenseLayer out;
  out.weight.resize(6, 8);
  out.weight.leftCols(6) = a;
  out.weight.rightCols(2) = b;
  out.bias = -out.weight * hidden.bias;
  mlp.layers = {hidden, out};
  return mlp;
}

inline MlpWeights RandomMlp(const ModelConfig& config, Rng& rng, float scale = 0.5f) {
  MlpWeights mlp;
  mlp.activation = config.activation;
  int in = ModelConfig::kInputDim;
  std::vector<int> widths = config.hidden;
  widths.push_back(ModelConfig::kOutputDim);
  for (int width : widths) {
    DenseLayer layer;
    layer.weight.resize(width, in);
    layer.bias.resize(width);
    for (int r = 0; r < width; ++r) {
      for (int c = 0; c < in; ++c) layer.weight(r, c) = static_cast<float>(rng.Normal(0.0, scale / std::sqrt(in)));
      layer.bias[r] = static_cast<float>(rng.Normal(0.0, 0.1));
    }
    mlp.layers.push_back(std::move(layer));
    in = width;
  }
  return mlp;
}

inline ModelBatch RandomBatch(Rng& rng, int n, double dt = 0.1) {
  ModelBatch batch;
  batch.states = StateBatch::Zero(n, kStateDim);
  batch.commands.resize(n, kCommandDim);
  batch.dt = TimeBatch::Constant(n, dt);
  for (int i = 0; i < n; ++i) {
    batch.states(i, kVx) = rng.Uniform(-1, 5);
    batch.states(i, kVy) = rng.Uniform(-1, 1);
    batch.states(i, kWz) = rng.Uniform(-1.5, 1.5);
    batch.commands(i, kVCmd) = rng.Uniform(0, 5);
    batch.commands(i, kWCmd) = rng.Uniform(-1.1, 1.1);
    batch.dt[i] = dt * rng.Uniform(0.8, 1.2);
  }
  return batch;
}

}  // namespace terrafe::models::testing
