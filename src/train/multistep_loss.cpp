// The multi-step training loss: differentiable rollouts along logged windows.
#include "multistep_loss.h"

#include <cmath>

#include "terrafe/adapt/rollout_fit.h"
#include "terrafe/core/body_frame.h"

namespace terrafe::train {

PackedWindows PackWindows(const std::vector<data::Transition>& transitions, int horizon) {
  const auto starts = adapt::ChainWindowStarts(transitions, horizon);
  const auto s = static_cast<long>(starts.size());
  PackedWindows packed;
  packed.start_velocity = torch::empty({s, 3}, torch::kFloat32);
  packed.steps = torch::empty({s, horizon, 9}, torch::kFloat32);
  auto v0 = packed.start_velocity.accessor<float, 2>();
  auto steps = packed.steps.accessor<float, 3>();
  for (long w = 0; w < s; ++w) {
    const std::size_t start = starts[static_cast<std::size_t>(w)];
    const StateArray& x0 = transitions[start].state;
    v0[w][0] = static_cast<float>(x0[kVx]);
    v0[w][1] = static_cast<float>(x0[kVy]);
    v0[w][2] = static_cast<float>(x0[kWz]);
    for (int k = 0; k < horizon; ++k) {
      const auto& t = transitions[start + static_cast<std::size_t>(k)];
      // x_{k+1} from transition k of the chain (equal to the next one's state within the chain tolerance).
      const StateArray d = BodyFrameDelta(x0, ApplyBodyFrameDelta(t.state, t.delta));
      steps[w][k][0] = static_cast<float>(t.command[kVCmd]);
      steps[w][k][1] = static_cast<float>(t.command[kWCmd]);
      steps[w][k][2] = static_cast<float>(t.dt);
      for (int c = 0; c < kStateDim; ++c) steps[w][k][3 + c] = static_cast<float>(d[c]);
    }
  }
  return packed;
}

torch::Tensor ComponentWeights(const LossOptions& loss) {
  std::vector<float> w(loss.component_weights.begin(), loss.component_weights.end());
  return torch::tensor(w, torch::kFloat32);
}

torch::Tensor OneStepLoss(const torch::Tensor& prediction, const torch::Tensor& target, const LossOptions& loss) {
  bool unit = true;
  for (double w : loss.component_weights) unit = unit && w == 1.0;
  if (unit) return torch::mse_loss(prediction, target);
  return (ComponentWeights(loss).to(prediction.options()) * (prediction - target).square()).mean();
}

torch::Tensor MultiStepLoss(const models::torch_impl::BasisNetwork& network, const torch::Tensor& alpha,
                            const torch::Tensor& start_velocity, const torch::Tensor& steps, int horizon,
                            int backprop_steps, const torch::Tensor& weights, torch::Tensor* rollout) {
  const long f = start_velocity.size(0), w = start_velocity.size(1);
  const long n = f * w;
  const auto v0 = start_velocity.reshape({n, 3});
  // The state in the start frame: pose (0, 0, 0) at k = 0, body velocities.
  auto px = torch::zeros({n}, v0.options());
  auto py = torch::zeros({n}, v0.options());
  auto psi = torch::zeros({n}, v0.options());
  auto vx = v0.select(1, 0), vy = v0.select(1, 1), wz = v0.select(1, 2);
  const auto zeros3 = torch::zeros({n, 3}, v0.options());
  const auto flat_steps = steps.reshape({n, steps.size(2), 9});
  std::vector<torch::Tensor> predicted;
  predicted.reserve(static_cast<std::size_t>(horizon));
  for (int k = 0; k < horizon; ++k) {
    if (backprop_steps > 0 && k > 0 && k % backprop_steps == 0) {
      px = px.detach(), py = py.detach(), psi = psi.detach();
      vx = vx.detach(), vy = vy.detach(), wz = wz.detach();
    }
    const auto step = flat_steps.select(1, k);  // [n, 9]
    const auto s = torch::cat({zeros3, torch::stack({vx, vy, wz}, 1)}, 1);
    const auto all = network->Increments(s, step.slice(1, 0, 2), step.select(1, 2));  // [k (+1), n, 6]
    const auto split = models::torch_impl::SplitResidual(all, network->config());
    const auto& g = split.bases;
    torch::Tensor dx;
    if (alpha.defined()) {
      dx = torch::einsum("fj,jfwd->fwd", {alpha, g.reshape({g.size(0), f, w, kStateDim})}).reshape({n, kStateDim});
      if (split.residual.defined()) dx = dx + split.residual;  // FE + Res
    } else {
      dx = g[0];
    }
    // ApplyBodyFrameDelta, in the start frame.
    const auto c = torch::cos(psi), sn = torch::sin(psi);
    const auto d0 = dx.select(1, 0), d1 = dx.select(1, 1), d2 = dx.select(1, 2);
    px = px + c * d0 - sn * d1;
    py = py + sn * d0 + c * d1;
    psi = psi + d2;
    const auto a = vx + dx.select(1, 3), b = vy + dx.select(1, 4);
    const auto cd = torch::cos(d2), sd = torch::sin(d2);
    vx = cd * a + sd * b;
    vy = cd * b - sd * a;
    wz = wz + dx.select(1, 5);
    // D̂_k: pose in the start frame, velocities rotated into it minus v_0.
    const auto cp = torch::cos(psi), sp = torch::sin(psi);
    predicted.push_back(torch::stack({px, py, psi, cp * vx - sp * vy - v0.select(1, 0),
                                      sp * vx + cp * vy - v0.select(1, 1), wz - v0.select(1, 2)},
                                     1));
  }
  const auto d_hat = torch::stack(predicted, 1);                       // [n, H, 6]
  const auto d_log = flat_steps.slice(1, 0, horizon).slice(2, 3, 9);  // [n, H, 6]
  if (rollout != nullptr) *rollout = d_hat.reshape({f, w, horizon, kStateDim});
  return (weights.to(d_hat.options()) * (d_hat - d_log).square()).mean();
}

}  // namespace terrafe::train
