#pragma once
// RolloutModel adapters (see rollout_model.h for the array layout):
//   UnicycleRollout         the kinematic unicycle (models::UnicycleModel's arc), in float,
//                           allocation-free; the "kinematic" baseline.
//   OracleRollout           the simulator's own vehicle model: each sample steps a copy of
//                           the robot's full VehicleState (wheel speeds, motor integrators)
//                           through sim::VehicleModel at the physics rate, with the terrain
//                           under each wheel looked up in the world; split over threads.
//                           ~K·T·(dt/physics_dt) physics steps per call: use fewer samples.
//                           Trees are not collided with here (the critic handles them).
//   ReferenceNeuralRollout  a learned model (FE or NODE) through models::BasisSet::Increments
//                           (Eigen, double composition): correct but slower and allocating;
//                           the parity reference for the oneDNN NeuralRolloutEngine.

#include <memory>
#include <span>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "terrafe/control/rollout_model.h"
#include "terrafe/core/thread_pool.h"
#include "terrafe/models/basis_set.h"
#include "terrafe/sim/simulator.h"

namespace terrafe::control {

class UnicycleRollout final : public RolloutModel {
 public:
  std::string name() const override { return "unicycle"; }

 private:
  void DoRollout(const StateArray& x0, std::span<const float> controls, int num_samples, int horizon, float dt,
                 std::span<float> states, std::span<const double> coefficients) override;
};

class OracleRollout final : public RolloutModel {
 public:
  // num_threads >= 1. The simulator only provides the vehicle model, its physics step
  // and the world; the state rolled out from is set by SetVehicleState. physics_dt_s > 0
  // overrides the simulator's step (coarser is faster; the model is stable to 5 ms).
  OracleRollout(const sim::Simulator& simulator, int num_threads = 2, double physics_dt_s = 0.0);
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
  std::unique_ptr<ThreadPool> pool_;  // started once, reused by every Rollout()
  sim::VehicleState vehicle_state_;
  bool have_state_ = false;
};

class ReferenceNeuralRollout final : public RolloutModel {
 public:
  // Keeps a copy of the bases. Coefficients start at 1/k each (a NODE's single one: 1).
  explicit ReferenceNeuralRollout(models::BasisSet bases);

  std::string name() const override;
  void SetCoefficients(std::span<const double> coefficients);
  std::span<const double> coefficients() const { return {coefficients_.data(), coefficients_.size()}; }
  // A function encoder's k; a neural ODE takes none (its one basis has weight 1).
  int num_coefficients() const override;

 private:
  void DoRollout(const StateArray& x0, std::span<const float> controls, int num_samples, int horizon, float dt,
                 std::span<float> states, std::span<const double> coefficients) override;
  models::BasisSet bases_;
  std::vector<double> coefficients_;
};

}  // namespace terrafe::control
