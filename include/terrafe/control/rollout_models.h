#pragma once
// RolloutModel adapters (see rollout_model.h for the array layout):
//   UnicycleRollout         the kinematic unicycle (models::UnicycleModel's arc), in float,
//                           allocation-free; the "kinematic" baseline.
//   ReferenceNeuralRollout  a learned model (FE or NODE) through models::BasisSet::Increments
//                           (Eigen, double composition): correct but slower and allocating;
//                           the parity reference for the oneDNN NeuralRolloutEngine.

#include <span>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "terrafe/control/rollout_model.h"
#include "terrafe/models/basis_set.h"

namespace terrafe::control {

class UnicycleRollout final : public RolloutModel {
 public:
  std::string name() const override { return "unicycle"; }

 private:
  void DoRollout(const StateArray& x0, std::span<const float> controls, int num_samples, int horizon, float dt,
                 std::span<float> states, std::span<const double> coefficients) override;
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
