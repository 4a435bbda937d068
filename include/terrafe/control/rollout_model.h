#pragma once
// The dynamics MPPI plans through: batched rollouts of K control sequences of T steps
// from one initial state. Data are flat, row-major float arrays (Nav2 MPPI style):
//   controls  [K][T][2]    (v_cmd, w_cmd) applied over step t
//   states    [K][T+1][6]  world-frame state (px, py, psi, vx, vy, wz); states[k][0] = x0
// Implementations: the simulator itself (oracle), the kinematic unicycle, the neural ODE
// and the function encoder (the latter two through the batched oneDNN rollout engine).
// Rollout() is the control hot path: after the first call for a given (K, T) it must not
// allocate. A non-finite state is left in the output; MPPI gives that sample infinite cost.

#include <span>
#include <string>

#include "terrafe/core/types.h"

namespace terrafe::control {

class RolloutModel {
 public:
  virtual ~RolloutModel() = default;

  virtual std::string name() const = 0;

  // controls.size() == K*T*2, states.size() == K*(T+1)*6, dt > 0 (s).
  virtual void Rollout(const StateArray& x0, std::span<const float> controls, int num_samples, int horizon, float dt,
                       std::span<float> states) = 0;
};

}  // namespace terrafe::control
