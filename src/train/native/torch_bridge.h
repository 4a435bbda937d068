#pragma once
// Between the native engine and the LibTorch network and optimizer (internal to train/):
// the parameters and Adam state are the same tensors in the same layout, so a checkpoint
// is written and read through the LibTorch path (SaveCheckpoint, torch::save of Adam) and
// a run resumes with either engine. Used when a run starts, resumes or saves; never per step.

#include <torch/torch.h>

#include "terrafe/train/native_engine.h"
#include "../torch_networks.h"

namespace terrafe::train {

// network (and the optimizer's state, when it has one) -> engine.
void CopyFromTorch(const models::torch_impl::BasisNetwork& network, const torch::optim::Adam* optimizer,
                   NativeEngine& engine);
// engine -> network and the optimizer's state (created when missing).
void CopyToTorch(const NativeEngine& engine, models::torch_impl::BasisNetwork& network, torch::optim::Adam& optimizer);

}  // namespace terrafe::train
