#pragma once
// The dynamics MPPI plans through: batched rollouts of K control sequences of T steps
// from one initial state. Data are flat, row-major float arrays (Nav2 MPPI style):
//   controls  [K][T][2]    (v_cmd, w_cmd) applied over step t
//   states    [K][T+1][6]  world-frame state (px, py, psi, vx, vy, wz); states[k][0] = x0
// Implementations: the simulator itself (oracle), the kinematic unicycle, the neural ODE
// and the function encoder (the latter two through the batched oneDNN rollout engine).
// Rollout() is the control hot path: after the first call for a given (K, T) it must not
// allocate. A non-finite state is left in the output; MPPI gives that sample infinite cost.
//
// Non-virtual interface (as models::DynamicsModel): Rollout() checks every argument in
// one place — throwing std::invalid_argument that names the model, the argument and the
// rule — and then calls the implementation's DoRollout() with valid arguments only.

#include <limits>
#include <span>
#include <string>

#include "terrafe/core/types.h"

namespace terrafe::control {

// Checks the spans of a Rollout call; throws std::invalid_argument naming the mismatch.
// num_samples >= 1, horizon >= 0, dt finite and > 0, controls K*T*2, states K*(T+1)*6.
void CheckRolloutArgs(std::span<const float> controls, int num_samples, int horizon, float dt,
                      std::span<float> states);

class RolloutModel {
 public:
  virtual ~RolloutModel() = default;

  virtual std::string name() const = 0;
  // The most samples one call takes (e.g. the engine's workspaces); unlimited by default.
  virtual int max_samples() const { return std::numeric_limits<int>::max(); }
  // Coefficients a call may pass (a function encoder's k); 0: the model takes none.
  virtual int num_coefficients() const { return 0; }

  // controls.size() == K*T*2, states.size() == K*(T+1)*6, dt > 0 (s), K <= max_samples().
  // coefficients: empty (the model's own, e.g. those last set) or num_coefficients()
  // finite values used for this call only. Writes states[k][0] = x0 for every k.
  void Rollout(const StateArray& x0, std::span<const float> controls, int num_samples, int horizon, float dt,
               std::span<float> states, std::span<const double> coefficients = {});
  // As Rollout, each sample k with its own coefficients: row-major [K][num_coefficients()]
  // finite values (num_coefficients() >= 1). One batched call where the model supports it
  // (the oneDNN engine); otherwise K calls of one sample. For the planner's sensitivity
  // rollouts (uncertainty.h).
  void RolloutPerSampleCoefficients(const StateArray& x0, std::span<const float> controls, int num_samples,
                                    int horizon, float dt, std::span<float> states,
                                    std::span<const double> coefficients);

 private:
  // Default: one DoRollout per sample (arguments checked; states[k][0] hold x0).
  virtual void DoRolloutPerSampleCoefficients(const StateArray& x0, std::span<const float> controls, int num_samples,
                                              int horizon, float dt, std::span<float> states,
                                              std::span<const double> coefficients);
  // Arguments already checked; states[k][0] already holds x0; horizon >= 1.
  virtual void DoRollout(const StateArray& x0, std::span<const float> controls, int num_samples, int horizon,
                         float dt, std::span<float> states, std::span<const double> coefficients) = 0;
};

}  // namespace terrafe::control
