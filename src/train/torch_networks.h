#pragma once
// LibTorch side of the learned models, for training. Internal header: included only
// by .cpp files of models/ and train/ (each such file costs ~17 s to compile).
// Everything the rest of terrafe needs is exported to torch-free types (BasisSet).

#include <filesystem>
#include <vector>

#include <torch/torch.h>

#include "terrafe/models/basis_set.h"
#include "terrafe/models/checkpoint.h"
#include "terrafe/models/model_config.h"

namespace terrafe::models::torch_impl {

// k MLP vector fields evaluated together as batched matmuls. Parameters:
// weight_l [k, in_l, out_l] and bias_l [k, 1, out_l] for every layer l. An FE + Res
// (config.residual) holds k + 1 networks, the residual last (index k), in the same tensors.
class BasisNetworkImpl : public torch::nn::Module {
 public:
  explicit BasisNetworkImpl(const ModelConfig& config);

  const ModelConfig& config() const { return config_; }
  int num_bases() const { return config_.num_bases; }

  // [k, N, 8] -> [k, N, 6].
  torch::Tensor VectorField(const torch::Tensor& input) const;

  // One integrator step of every network: s [N, 6] (pose columns are zeroed),
  // u [N, 2], dt [N] -> increments G [k (+1 residual), N, 6].
  torch::Tensor Increments(const torch::Tensor& s, const torch::Tensor& u, const torch::Tensor& dt) const;

  // bf16 matmuls (AMX on this CPU) with fp32 weights, activations stored fp32.
  void set_bf16_matmuls(bool enabled) { bf16_matmuls_ = enabled; }

  std::vector<torch::Tensor> weights;
  std::vector<torch::Tensor> biases;

 private:
  ModelConfig config_;
  bool bf16_matmuls_ = false;
};
TORCH_MODULE(BasisNetwork);

// Splits Increments()' output (reshaped to [k (+1), ...]) into the k bases and the FE + Res
// residual (undefined for a plain FE or a NODE).
struct SplitIncrements {
  torch::Tensor bases;     // [k, ...]
  torch::Tensor residual;  // [...] or undefined
};
SplitIncrements SplitResidual(const torch::Tensor& g, const ModelConfig& config);
// dx − residual (dx when residual is undefined): what α is fitted on.
torch::Tensor FitTargets(const torch::Tensor& dx, const torch::Tensor& residual);

// Differentiable ridge least squares, batched over B functions:
// g [k, B, n, 6], dx [B, n, 6] -> α [B, k].
torch::Tensor FitCoefficients(const torch::Tensor& g, const torch::Tensor& dx, double lambda);

// α [B, k], g [k, B, m, 6] -> Σ_j α_bj g_j [B, m, 6].
torch::Tensor CombineBases(const torch::Tensor& alpha, const torch::Tensor& g);

// Weights to the torch-free form and back (copies).
BasisSet Export(const BasisNetwork& network);
void Import(const BasisSet& bases, BasisNetwork& network);

// Writes weights-<step>.pt, then the manifest (atomically, last), then removes
// older weights files; a crash at any point leaves a loadable checkpoint.
// The manifest's weights_file and weights_hash are filled in here.
void SaveCheckpoint(const std::filesystem::path& dir, const BasisNetwork& network, CheckpointManifest manifest);

// Loads the network of a validated checkpoint.
BasisNetwork LoadNetwork(const std::filesystem::path& dir, const CheckpointManifest& manifest);

}  // namespace terrafe::models::torch_impl
