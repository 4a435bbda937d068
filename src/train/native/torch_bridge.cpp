// Copies between the native engine and the LibTorch network / Adam state (torch_bridge.h).
#include "torch_bridge.h"

#include <cstring>
#include <stdexcept>
#include <string>
#include <type_traits>

namespace terrafe::train {
namespace {

// The key of a parameter in Optimizer::state(): a string of the TensorImpl address in
// LibTorch 1.x, the address itself in 2.x.
template <typename Map>
typename Map::key_type StateKey(const torch::Tensor& p) {
  using Key = typename Map::key_type;
  if constexpr (std::is_same_v<Key, std::string>) {
    return c10::guts::to_string(p.unsafeGetTensorImpl());
  } else {
    return static_cast<Key>(p.unsafeGetTensorImpl());
  }
}

void CheckSizes(const torch::Tensor& tensor, const std::vector<long>& sizes, int index) {
  if (tensor.sizes().vec() != std::vector<int64_t>(sizes.begin(), sizes.end()) || tensor.scalar_type() != torch::kFloat32) {
    throw std::invalid_argument("native engine <-> LibTorch: parameter " + std::to_string(index) + " has shape " +
                                c10::str(tensor.sizes()) + ", the engine's is " + c10::str(sizes));
  }
}

void CopyOut(const torch::Tensor& source, std::vector<float>& target) {
  const auto contiguous = source.detach().contiguous();
  std::memcpy(target.data(), contiguous.data_ptr<float>(), target.size() * sizeof(float));
}

torch::Tensor TensorOf(const std::vector<float>& values, const torch::Tensor& like) {
  return torch::from_blob(const_cast<float*>(values.data()), like.sizes(), torch::kFloat32).clone();
}

}  // namespace

void CopyFromTorch(const models::torch_impl::BasisNetwork& network, const torch::optim::Adam* optimizer,
                   NativeEngine& engine) {
  const auto params = network->parameters();
  if (static_cast<int>(params.size()) != engine.num_tensors()) {
    throw std::invalid_argument("native engine <-> LibTorch: " + std::to_string(params.size()) +
                                " parameter tensors, the engine has " + std::to_string(engine.num_tensors()));
  }
  long step = 0;
  for (int i = 0; i < engine.num_tensors(); ++i) {
    const auto& p = params[static_cast<std::size_t>(i)];
    CheckSizes(p, engine.TensorSizes(i), i);
    CopyOut(p, engine.parameter(i));
    std::fill(engine.exp_avg(i).begin(), engine.exp_avg(i).end(), 0.0f);
    std::fill(engine.exp_avg_sq(i).begin(), engine.exp_avg_sq(i).end(), 0.0f);
    if (optimizer == nullptr) continue;
    const auto& state = optimizer->state();
    const auto found = state.find(StateKey<std::decay_t<decltype(state)>>(p));
    if (found == state.end()) continue;
    const auto& adam = static_cast<const torch::optim::AdamParamState&>(*found->second);
    CopyOut(adam.exp_avg(), engine.exp_avg(i));
    CopyOut(adam.exp_avg_sq(), engine.exp_avg_sq(i));
    step = adam.step();
  }
  engine.set_adam_step(step);
}

void CopyToTorch(const NativeEngine& engine, models::torch_impl::BasisNetwork& network, torch::optim::Adam& optimizer) {
  torch::NoGradGuard no_grad;
  auto params = network->parameters();
  auto& mutable_engine = const_cast<NativeEngine&>(engine);  // the moments are only read here
  auto& state = optimizer.state();
  for (int i = 0; i < engine.num_tensors(); ++i) {
    auto& p = params[static_cast<std::size_t>(i)];
    CheckSizes(p, engine.TensorSizes(i), i);
    p.copy_(TensorOf(engine.parameter(i), p));
    if (engine.adam_step() == 0) continue;  // no Adam step yet: LibTorch has no state either
    auto adam = std::make_unique<torch::optim::AdamParamState>();
    adam->step(engine.adam_step());
    adam->exp_avg(TensorOf(mutable_engine.exp_avg(i), p));
    adam->exp_avg_sq(TensorOf(mutable_engine.exp_avg_sq(i), p));
    state[StateKey<std::decay_t<decltype(state)>>(p)] = std::move(adam);
  }
}

}  // namespace terrafe::train
