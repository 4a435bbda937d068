#pragma once
// The simulator as a control::RolloutModel (the "oracle": MPPI planning through the true
// dynamics). Each sample steps a copy of the robot's full VehicleState (wheel speeds, motor
// integrators) through sim::VehicleModel at the physics rate, with the terrain under each
// wheel looked up in the world; samples are split over a thread pool that starts once.
// ~K·T·(dt/physics_dt) physics steps per call: use fewer samples than a learned model.
// Trees are not collided with here (the critic handles them). It needs both sim and
// control, so it lives in experiments: the controller's libraries do not depend on sim.

#include <memory>
#include <span>
#include <string>

#include "terrafe/control/rollout_model.h"
#include "terrafe/core/thread_pool.h"
#include "terrafe/sim/simulator.h"

namespace terrafe::experiments {

class OracleRollout final : public control::RolloutModel {
 public:
  // num_threads >= 1. The simulator only provides the vehicle model, its physics step
  // and the world; the state rolled out from is set by SetVehicleState. physics_dt_s > 0
  // overrides the simulator's step (coarser is faster; the model is stable to 5 ms).
  OracleRollout(const sim::Simulator& simulator, int num_threads = 2, double physics_dt_s = 0.0);
  // The same on a pool shared with other users (e.g. the rollout engine), num_threads =
  // the pool's; throws std::invalid_argument for a null pool.
  OracleRollout(const sim::Simulator& simulator, std::shared_ptr<ThreadPool> pool, double physics_dt_s = 0.0);
  ~OracleRollout() override;

  std::string name() const override { return "oracle"; }
  // The full vehicle state to roll out from (its body part must equal x0 in Rollout).
  void SetVehicleState(const sim::VehicleState& state) { vehicle_state_ = state; have_state_ = true; }

 private:
  void DoRollout(const StateArray& x0, std::span<const float> controls, int num_samples, int horizon, float dt,
                 std::span<float> states, std::span<const double> coefficients) override;
  void RolloutRange(int begin, int end, const sim::VehicleState& start, std::span<const float> controls,
                    int horizon, float dt, std::span<float> states) const;

  sim::VehicleModel model_;
  std::shared_ptr<const sim::World> world_;
  double physics_dt_;
  int num_threads_;
  std::shared_ptr<ThreadPool> pool_;  // started once (or shared), reused by every Rollout()
  sim::VehicleState vehicle_state_;
  bool have_state_ = false;
};

}  // namespace terrafe::experiments
