#pragma once
// Information-theoretic MPPI (Williams et al. 2017, "Information Theoretic MPC for
// Model-Based Reinforcement Learning"), for a command u = [v, w] (DESIGN.md).
//
// One Step(x):
//   1. sample K control sequences v_k = clip(U + ε_k), ε_k ~ N(0, Σ), Σ = diag(noise_std²):
//      sample 0 is the current mean U itself (ε = 0); a fraction zero_mean_fraction are
//      drawn around zero instead of U (v_k = clip(ε_k), a "brake / do nothing" family);
//      "clip" enforces the control bounds and the rate (acceleration) bounds sequentially
//      from the last applied command, and ε_k is recomputed as v_k − U afterwards;
//   2. roll all K out through the RolloutModel; a rollout that diverged (models/rollout.h:
//      a state not finite, or a speed or yaw rate above models::kDivergenceLimit) costs +∞,
//      and MppiStepInfo::num_diverged counts them;
//   3. S_k = Σ critics + γ Σ_t U_tᵀ Σ⁻¹ ε_k,t (the affine control-cost term, γ =
//      control_cost_gamma; Williams uses γ = λ);
//   4. w_k = exp(−(S_k − ρ)/λ) / η with ρ = min_k S_k (the minimum-cost baseline) and η the
//      normaliser; effective sample size ESS = 1 / Σ w_k²;
//   5. U ← U + Σ_k w_k ε_k, then Savitzky–Golay smoothing over time (the window is padded
//      with the commands applied before and by repeating the last step), then clip;
//   6. emit u = U_0, shift U one step (warm start; the last step repeats).
// Steps 1–5 repeat num_iterations times.
//
// Safety: if the state is non-finite, the model throws, or every rollout diverged,
// Step() commands a safe stop — each channel moved towards 0 as fast as the rate bounds
// allow (0 itself when the last command is within one rate step of it) — reports why in
// MppiStepInfo::reason, sets every weight to 0 and resets U to zero. The critics never
// see a non-finite value as a grid index (critics.h), so NaN or ±∞ from a model costs +∞
// and nothing else. The emitted command is always finite and within the control and
// rate bounds.
//
// Uncertainty (uncertainty.h, SetUncertainty): with clearance_sigmas c > 0 and a
// coefficient covariance P passed to Step(), once per Step (before the first iteration)
// the nominal sequence clip(U) is rolled out k + 1 times (PositionSpread) and the critics
// see clearance_inflation[t] = min(c·σ_t, max_inflation_m). Without P, or with c = 0,
// nothing of this runs and Step() is the mean-only planner, bit for bit.
//
// Real-time: after the first Step() (which sizes the workspaces) Step() does not allocate
// (proved by a test with the unicycle model). Not thread-safe; one instance per robot.

#include <array>
#include <cstdint>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json_fwd.hpp>

#include "terrafe/control/critics.h"
#include "terrafe/control/rollout_model.h"
#include "terrafe/control/uncertainty.h"
#include "terrafe/core/rng.h"
#include "terrafe/core/types.h"

namespace terrafe::control {

struct MppiOptions {
  // Range limits (IsValid): beyond them a configuration is a typo or an effective hang.
  static constexpr int kMaxSamples = 10'000'000;
  static constexpr int kMaxHorizon = 100'000;
  static constexpr int kMaxIterations = 100;
  static constexpr double kMinDt = 1e-4;  // s
  static constexpr double kMaxDt = 10.0;  // s
  static constexpr int kMaxSavgolWindow = 1001;

  int num_samples = 1000;  // K (paper: 1000), in [1, kMaxSamples]
  int horizon = 100;       // T steps (paper: 100 = 10 s at 10 Hz), in [1, kMaxHorizon]
  double dt_s = 0.1;       // step of the plan = control period, s, in [kMinDt, kMaxDt]
  int num_iterations = 1;  // optimisation passes per Step(), in [1, kMaxIterations]
  double temperature = 0.3;         // λ > 0 (Nav2: 0.3)
  double control_cost_gamma = 0.015;  // γ >= 0 of the affine control-cost term (Nav2: 0.015)
  std::array<double, kCommandDim> noise_std = {0.5, 0.5};  // Σ^(1/2): m/s, rad/s
  double zero_mean_fraction = 0.02;  // [0, 0.5] of samples drawn around u = 0
  int savgol_window = 9;             // odd >= 3, or 0 to disable smoothing
  int savgol_order = 3;              // < savgol_window
  // Control bounds (v_min <= 0 <= v_max so that stopping is always feasible).
  double v_min_mps = -1.0;
  double v_max_mps = 3.0;
  double w_max_radps = 1.5;
  // Rate bounds |u_t − u_{t−1}| <= rate·dt.
  double v_rate_max_mps2 = 2.5;
  double w_rate_max_radps2 = 3.0;
  std::uint64_t seed = 0;

  bool IsValid(std::string* error) const;
};

// Bytes the Mppi buffers take for these options (the sampled noise, controls, states,
// costs, weights and the mean/smoothing arrays; not the critics' scene fields nor the
// rollout model's workspace), saturating instead of overflowing. The constructor refuses
// (InsufficientMemoryError, core/memory.h) a configuration needing more than is available.
std::uint64_t MppiBufferBytes(const MppiOptions& options);

void to_json(nlohmann::json& j, const MppiOptions& options);
// Missing keys keep their defaults; unknown keys throw OptionsError.
void from_json(const nlohmann::json& j, MppiOptions& options);

enum class MppiStatus {
  kOk,        // optimised normally
  kSafeStop,  // see reason
};

struct MppiTimings {  // wall time of the last Step(), ms
  double uncertainty_ms = 0.0;  // the sensitivity rollouts (PositionSpread), 0 when off
  double sample_ms = 0.0;
  double rollout_ms = 0.0;
  double cost_ms = 0.0;
  double update_ms = 0.0;
  double total_ms = 0.0;
};

struct MppiStepInfo {
  MppiStatus status = MppiStatus::kOk;
  std::string_view reason = "ok";  // static text or the Mppi's buffer: valid until its next Step()
  CommandArray command{};
  double cost_min = 0.0;   // over finite samples (last iteration)
  double cost_mean = 0.0;  // over finite samples
  int num_finite = 0;      // samples with a finite cost
  // Samples whose rollout diverged (models::HasDiverged on any state: not finite, or a speed
  // or yaw rate above models::kDivergenceLimit); they cost +inf. Of the last iteration.
  int num_diverged = 0;
  double effective_sample_size = 0.0;  // 1/Σw², in [1, K]
  // Uncertainty on: σ_T, the predicted position spread at the horizon's end (m), and the
  // largest clearance inflation of this step's plan (m); 0 when off.
  double position_sigma_end_m = 0.0;
  double max_clearance_inflation_m = 0.0;
  MppiTimings timings;

  // One line, e.g. "ok: cost min 12.3 mean 40.1, ESS 35.2/1000, 18.4 ms (rollout 15.0)".
  std::string BriefReport(int num_samples) const;
};

class Mppi {
 public:
  // `model` is not owned and must outlive the controller. Throws OptionsError.
  Mppi(const MppiOptions& options, RolloutModel* model, CriticSet critics);

  // Sets the world (trees, waypoints) the critics see. May allocate.
  void SetScene(const PlanningScene& scene);
  // The waypoint the robot heads for (from the simulator or the mission layer).
  void SetNextWaypoint(int index) { next_waypoint_ = index; }
  // Forgets the plan: U = 0 and the last applied command = `last_command` (clipped).
  void Reset(const CommandArray& last_command = {0.0, 0.0});

  // The uncertainty-aware clearance (uncertainty.h); throws OptionsError when invalid.
  // Tells the critics the largest inflation (they may rebuild their fields). May allocate.
  void SetUncertainty(const UncertaintyOptions& options);
  const UncertaintyOptions& uncertainty() const { return uncertainty_; }

  // Plans from `state` and returns the command to apply for the next dt_s. coefficients:
  // passed to every rollout of this step (a function encoder's α, held by the caller:
  // the model itself stays const and shareable); empty: the model's own.
  // coefficient_covariance: P of those coefficients (row-major k × k), used only when
  // uncertainty().enabled(); then it needs k = coefficients.size() = the model's
  // num_coefficients() and a symmetric PSD P, else OptionsError (a caller's bug, thrown
  // before anything is planned). Empty: the mean-only plan.
  MppiStepInfo Step(const StateArray& state, std::span<const double> coefficients = {},
                    std::span<const double> coefficient_covariance = {});

  const MppiOptions& options() const { return options_; }
  RolloutModel& model() { return *model_; }
  CriticSet& critics() { return critics_; }
  // Of the last iteration of the last Step(): the sampled controls [K][T][2], the states
  // [K][T+1][6], the costs [K] (+∞ for non-finite rollouts) and the weights [K] (all 0
  // after a safe stop).
  std::span<const float> sampled_controls() const { return controls_; }
  std::span<const float> sampled_states() const { return states_; }
  std::span<const float> costs() const { return costs_; }
  std::span<const double> weights() const { return weights_; }
  // The current mean sequence U [T][2] (after the warm-start shift).
  std::span<const double> mean_controls() const { return mean_; }
  // Of the last Step with uncertainty on: the clearance inflation [T+1] (m) the critics
  // saw, and σ_t [T+1] (m); empty when it was off.
  std::span<const double> clearance_inflation() const {
    return inflation_active_ ? std::span<const double>(inflation_) : std::span<const double>();
  }
  std::span<const double> position_sigma() const {
    return inflation_active_ ? spread_.sigma() : std::span<const double>();
  }
  const std::vector<double>& savgol_coefficients() const { return savgol_; }

 private:
  void Sample();
  // clip(U) rolled out with the perturbed coefficients: inflation_.
  void ComputeInflation(std::span<const double> coefficients, std::span<const double> covariance);
  void ClipSequence(std::span<double> sequence) const;
  bool Evaluate();  // rollout + costs; false when no sample is finite
  void UpdateMean();
  MppiStepInfo SafeStop(std::string_view reason, MppiStepInfo info);

  MppiOptions options_;
  RolloutModel* model_;
  CriticSet critics_;
  Rng rng_;
  int next_waypoint_ = 0;
  CommandArray last_command_{};
  std::vector<double> history_;  // last applied commands, oldest first [m][2] (SG padding)
  std::vector<double> mean_;     // U [T][2]
  std::vector<double> noise_;    // ε [K][T][2]
  std::vector<double> scratch_;  // [T][2] clipping / smoothing
  std::vector<double> padded_;   // [T + 2m][2]
  std::vector<float> controls_;  // [K][T][2]
  std::vector<float> states_;    // [K][T+1][6]
  std::vector<float> costs_;     // [K]
  std::vector<double> weights_;  // [K]
  std::vector<double> savgol_;   // 2m+1 coefficients
  std::array<double, kCommandDim> inv_variance_{};
  UncertaintyOptions uncertainty_;
  PositionSpread spread_;
  std::vector<double> nominal_;           // [T][2] clip(U)
  std::vector<float> nominal_controls_;   // [T][2]
  std::vector<double> inflation_;         // [T+1] the critics' clearance inflation
  bool inflation_active_ = false;         // this Step's critics saw inflation_
  StateArray state_{};
  int num_diverged_ = 0;  // of the last Evaluate()
  std::array<char, 512> failure_reason_{};  // MppiStepInfo::reason of a failed rollout
};

}  // namespace terrafe::control
