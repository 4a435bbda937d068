#pragma once
// Uncertainty in the planner: how far the robot's predicted position
// may be off because its adapted coefficients α are uncertain, and a tree-clearance margin
// grown by it.
//
// An estimator with a Gaussian belief over the coefficients, α ~ N(ᾱ, P) (FE-Bayes's
// posterior, the Kalman filter's predicted covariance: adapt::OnlineEstimator::
// coefficient_covariance), gives each planned position p_t a spread. With the Jacobian
// J_t = ∂p_t/∂α (2 × k) of the rollout of the nominal control sequence,
//     Σ_t = J_t P J_tᵀ,   σ_t = √λ_max(Σ_t)   (m; the semi-major axis of the 1-σ ellipse).
// PositionSpread computes it with k + 1 rollouts through the planner's own RolloutModel,
// in one batched call (RolloutModel::RolloutPerSampleCoefficients): the nominal one with ᾱ and one per column l_j of a Cholesky factor
// P = L Lᵀ with α = ᾱ + h·l_j, so that d_j = (p_t(ᾱ + h l_j) − p_t(ᾱ)) / h ≈ J_t l_j and
// Σ_t = Σ_j d_j d_jᵀ (exact for a model whose positions are linear in α, for any h).
// h is in posterior standard deviations: h = 1 perturbs by one σ along each direction of
// P (a one-sided sigma point, which sees the model's curvature at the scale of the actual
// uncertainty); small h is the tangent. Zero columns of L (P = 0, a singular P) cost no
// rollout and add nothing, so with P = 0 every σ_t is exactly 0.
//
// The tree_clearance critic (critics.h) then wants, at step t, margin(t) + c·σ_t instead
// of margin(t), c = clearance_sigmas, the inflation capped at max_inflation_m (which also
// bounds the critic's distance field). c = 0 (the default) computes nothing: the planner
// is the mean-only one, bit for bit.
//
// Sampling α per rollout is not offered: a RolloutModel takes one coefficient vector per
// call (rollout_model.h), and K calls of one sample would cost the planner its batching.

#include <span>
#include <string>
#include <vector>

#include <nlohmann/json_fwd.hpp>

#include "terrafe/control/rollout_model.h"
#include "terrafe/core/types.h"

namespace terrafe::control {

struct UncertaintyOptions {
  static constexpr double kMaxSigmas = 100.0;
  double clearance_sigmas = 0.0;  // c >= 0 (0: off, the mean-only planner), in [0, kMaxSigmas]
  double perturbation = 1.0;      // h > 0, posterior standard deviations per direction, <= 10
  double max_inflation_m = 1.5;   // cap of c·σ_t, m, > 0 and <= 10

  bool enabled() const { return clearance_sigmas > 0.0; }
  bool IsValid(std::string* error) const;
};

void to_json(nlohmann::json& j, const UncertaintyOptions& options);
// Missing keys keep their defaults; unknown keys and bad values throw OptionsError.
void from_json(const nlohmann::json& j, UncertaintyOptions& options);

// Checks a coefficient covariance for k coefficients (row-major k × k): size k², finite,
// symmetric to 1e-9 of its largest diagonal entry. Throws OptionsError naming `who`, the
// sizes or the entry.
void CheckCoefficientCovariance(const char* who, std::span<const double> covariance, int k);

// The position spread σ_t of one nominal control sequence (see above). Workspace object:
// the first Compute for a given (k, T) sizes its buffers, later ones do not allocate
// (apart from what the model's own Rollout does; the oneDNN engine and the unicycle do not).
class PositionSpread {
 public:
  // controls: [T][2] (the nominal sequence); alpha: k values (k = model.num_coefficients()
  // >= 1); covariance: row-major k × k, symmetric positive semi-definite (a negative pivot
  // beyond round-off throws OptionsError). Fills sigma() [T+1] (σ_0 = 0) and returns it.
  // A non-finite perturbed rollout makes the σ of its steps +∞.
  std::span<const double> Compute(RolloutModel& model, const StateArray& x0, std::span<const float> controls,
                                  int horizon, float dt, std::span<const double> alpha,
                                  std::span<const double> covariance, double perturbation);

  std::span<const double> sigma() const { return sigma_; }
  // L of the last Compute (row-major k × k, lower triangular).
  std::span<const double> cholesky() const { return chol_; }
  // Sampled trajectories of the last Compute (1 + the non-zero columns of L; 0 when P = 0)
  // and the model calls they took (1 unless they exceed the model's max_samples).
  int rollouts() const { return rollouts_; }
  int calls() const { return calls_; }

 private:
  std::vector<double> chol_;            // [k][k]
  std::vector<int> columns_;            // the non-zero columns of L
  std::vector<float> batch_controls_;   // [m][T][2]: the nominal sequence m times
  std::vector<double> batch_alpha_;     // [m][k]: ᾱ, then ᾱ + h·l_j
  std::vector<float> batch_states_;     // [m][T+1][6]
  std::vector<double> spread_;          // [T+1][3]: Σ_t's (xx, xy, yy)
  std::vector<double> sigma_;           // [T+1]
  int rollouts_ = 0;
  int calls_ = 0;
};

}  // namespace terrafe::control
