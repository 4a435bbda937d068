#pragma once
// The multi-step training loss (TrainerOptions::loss, trainer.h): rollouts of the model
// along logged windows, differentiable in LibTorch. Internal header of train/ (and its
// tests).

#include <vector>

#include <torch/torch.h>

#include "terrafe/data/transition.h"
#include "terrafe/train/trainer.h"
#include "torch_networks.h"

namespace terrafe::train {

// The windows of one scene's train transitions, packed for the rollout loss:
// start_velocity [S, 3] (vx, vy, wz of x_0) and steps [S, H, 9] (command (2), dt, then the
// logged D_k = BodyFrameDelta(x_0, x_k) (6), k = 1..H), S = the chain windows
// (ChainWindowStarts) in their order.
struct PackedWindows {
  torch::Tensor start_velocity;
  torch::Tensor steps;
  long size() const { return start_velocity.defined() ? start_velocity.size(0) : 0; }
};
PackedWindows PackWindows(const std::vector<data::Transition>& transitions, int horizon);

// The loss of the protocol in trainer.h over the first `horizon` steps of the windows.
// alpha [F, k] (an FE's coefficients per function) or undefined (a neural ODE: α = 1);
// start_velocity [F, W, 3]; steps [F, W, ≥ horizon, 9]; weights [6]. Returns a scalar.
// `rollout` (optional) receives the predicted D̂_k as [F, W, horizon, 6].
torch::Tensor MultiStepLoss(const models::torch_impl::BasisNetwork& network, const torch::Tensor& alpha,
                            const torch::Tensor& start_velocity, const torch::Tensor& steps, int horizon,
                            int backprop_steps, const torch::Tensor& weights, torch::Tensor* rollout = nullptr);

// The one-step loss: mean of w_c (prediction − target)² over every element ([..., 6]);
// torch::mse_loss itself when every weight is 1 (the paper's loss, bit for bit).
torch::Tensor OneStepLoss(const torch::Tensor& prediction, const torch::Tensor& target, const LossOptions& loss);

// [6] float tensor of loss.component_weights.
torch::Tensor ComponentWeights(const LossOptions& loss);

}  // namespace terrafe::train
