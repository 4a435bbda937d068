#pragma once
// Where open-loop rollouts go wrong (`terrafe kstep --diagnose`): on the k-step windows
// (draw 0 of each scene, KStepOptions), per model:
//  - the median absolute error of each state component at 1, 5 and 10 s (position
//    world frame m, heading rad, vx, vy m/s, wz rad/s: velocities in each state's own body
//    frame), and its median over time for a figure;
//  - the position error split into what the rollout's own velocities imply (pose integrated
//    from them) and what the log's twist implies for its own pose (no model);
//  - the local stability of the α-combined velocity dynamics along the rollouts;
//  - the position error at 5 s by speed region (windows binned by the mean logged speed);
//  - for an FE: ‖α‖₂ of the windows' ridge fits (median, 90 %, max), the cancellation
//    ‖α‖₁ / |Σ_j α_j|, and the condition number of G + λI (median, 90 %);
//  - single-basis rollouts: each basis alone (α = e_j) over the same windows (diverged
//    count, median position error at the horizon), and every basis alone plus the
//    windows' median α from rest under constant commands on a grid reaching beyond the
//    data (largest |vx|, |wz| reached in 10 s, diverged or not).
// Deterministic for a seed; no training.

#include <filesystem>
#include <string>
#include <vector>

#include "terrafe/experiments/kstep_eval.h"

namespace terrafe::experiments {

struct ComponentErrors {
  std::vector<double> px_py, psi, vx, vy, wz;  // median |error| at k = 1..H (position: |p̂ − p|)
  // The position error split: of the pose integrated (core::TwistPoseIncrement, trapezoid)
  // from the rollout's own velocities — what its velocity dynamics alone cost — and of the
  // pose integrated from the logged velocities, no model involved: how far the log's twist
  // and pose disagree (slip, odometry over-reading), the floor of any kinematic pose.
  std::vector<double> position_from_velocity, logged_twist_position;
};

// Local stability of the coefficient-combined velocity dynamics along the rollouts: the
// spectral radius ρ of J = ∂(vx, vy, wz)_{t+1} / ∂(vx, vy, wz)_t (central differences, the
// window's α and logged command), every 10th step of every window until it diverges.
// ρ > 1: the one-step velocity map expands errors there.
struct VelocityStability {
  long samples = 0;
  double radius_median = 0.0, radius_p90 = 0.0, radius_max = 0.0;
  double expanding_fraction = 0.0;  // of the samples, ρ > 1
};

struct SpeedBin {
  double low = 0.0, high = 0.0;  // mean logged speed of the window, m/s
  long windows = 0;
  double position_at_5s = 0.0;  // median position error, m (NaN when empty)
};

struct BasisProbe {
  std::string what;               // "basis j" or "median α"
  long diverged = 0;              // of the windows
  double position_at_horizon = 0.0;  // median, m (+inf if most diverged)
  // From rest, constant commands (v, w) on the grid for 10 s.
  double max_abs_vx = 0.0, max_abs_wz = 0.0;
  int grid_diverged = 0, grid_size = 0;
};

struct ModelDiagnosis {
  std::string label;
  std::string scene;
  ComponentErrors errors;
  VelocityStability stability;
  std::vector<SpeedBin> speed_bins;
  bool is_fe = false;
  double alpha_norm_median = 0.0, alpha_norm_p90 = 0.0, alpha_norm_max = 0.0;
  double cancellation_median = 0.0;  // ‖α‖₁ / |Σ α_j|
  double condition_median = 0.0, condition_p90 = 0.0;
  std::vector<BasisProbe> probes;
  double logged_max_speed = 0.0;     // the scene's largest |vx|, m/s (where the data ends)
};

struct RolloutDiagnosis {
  std::vector<ModelDiagnosis> models;  // label-major, then scene
  double nominal_dt = 0.1;
  KStepOptions options;
};

RolloutDiagnosis DiagnoseRollouts(const std::vector<models::BasisSet>& models, const std::vector<std::string>& labels,
                                  const std::vector<data::TransitionSet>& sets, const KStepOptions& options);

std::string FormatRolloutDiagnosis(const RolloutDiagnosis& diagnosis);  // markdown
// diagnosis.md, diagnosis_components.csv (label,scene,step,time_s,component,median_abs_error)
// and diagnosis_components.png (one panel per component, log y); false (with the reason)
// when only the plot failed.
bool WriteRolloutDiagnosis(const std::filesystem::path& out_dir, const RolloutDiagnosis& diagnosis, std::string* error);

}  // namespace terrafe::experiments
