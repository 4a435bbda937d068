#pragma once
// The batched rollout engine for learned models (function encoder, neural ODE):
// K samples × T steps × RK4 stages × k bases of MLP forwards as GEMM-shaped oneDNN
// matmuls with bias + activation fused as post-ops, weights packed once at
// construction, both cores busy, no allocation inside Rollout() after warm-up.
// fp32 or bf16 (AMX) matmuls; accumulation and state integration stay fp32.
// Rolls out in the model frame of DESIGN.md: each step predicts dx from
// [0,0,0,vx,vy,wz], u, dt and composes it onto the world pose.

#include <memory>
#include <span>
#include <string>

#include "terrafe/control/rollout_model.h"
#include "terrafe/models/basis_set.h"

namespace terrafe::control {

enum class Precision { kFp32, kBf16 };

struct RolloutEngineOptions {
  Precision precision = Precision::kFp32;
  int num_threads = 0;      // 0: all cores
  int max_samples = 1000;   // workspaces are sized for this many samples
  bool IsValid(std::string* error) const;
};

class NeuralRolloutEngine final : public RolloutModel {
 public:
  NeuralRolloutEngine(const models::BasisSet& bases, const RolloutEngineOptions& options);
  ~NeuralRolloutEngine() override;

  std::string name() const override;
  // FE coefficients α (k values); a neural ODE ignores them (its one basis has weight 1).
  void SetCoefficients(std::span<const double> coefficients);
  void Rollout(const StateArray& x0, std::span<const float> controls, int num_samples, int horizon, float dt,
               std::span<float> states) override;
  // oneDNN implementation of every primitive (e.g. "brg:avx512_core_amx"), for checks
  // that no primitive fell back to a reference implementation.
  std::string implementation_info() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace terrafe::control
