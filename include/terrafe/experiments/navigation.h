#pragma once
// Closed-loop navigation trials (`terrafe navigate`): MPPI at 10 Hz drives the simulated
// Warthog through a seeded random forest to three waypoints, planning through one of
//   "unicycle"  the kinematic unicycle,
//   "oracle"    the simulator's own vehicle model (fewer samples: it is ~50 physics steps
//               per planned step),
//   a checkpoint directory: a neural ODE, or a function encoder whose coefficients are
//               adapted online (adapt::OnlineAdapter) from the robot's own odometry,
//               starting from the mean of the per-scene fits on the training logs.
// Worlds: "forest" — the whole plane is `terrain`; "mixed" — pavement with bands of
// `terrain` across the course (x in [12, 24] and [34, 46] m).
// With an estimator keeping a coefficient covariance (FE-Bayes, FE-Kalman) the planner can
// grow its tree clearance by the predicted position spread (control/uncertainty.h).
// Every trial keeps its seed (forest layout, waypoints, MPPI noise), so any run replays.

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "terrafe/adapt/coefficient_estimator.h"
#include "terrafe/adapt/rollout_fit.h"
#include "terrafe/control/adaptive_controller.h"
#include "terrafe/control/critics.h"
#include "terrafe/control/mppi.h"
#include "terrafe/control/recovery.h"
#include "terrafe/control/rollout_engine.h"
#include "terrafe/sim/world.h"

namespace terrafe::experiments {

// control::DefaultControllerMppi(): K = 256, T = 60 (6 s), temperature λ = 1.0.
control::MppiOptions DefaultNavigationMppi();

struct NavigationOptions {
  // Range limits (IsValid), beyond which a run is a typo or an effective hang.
  static constexpr int kMaxTrials = 100'000;
  static constexpr double kMaxTimeS = 86'400.0;  // one day per trial
  static constexpr int kMaxSteps = 10'000'000;   // control steps per trial (max_time_s / mppi.dt_s)

  std::string world = "forest";  // "forest" | "mixed"
  std::string terrain = "scene1";
  std::filesystem::path terrain_file;  // terrain JSON (sim/terrain.h) adding to the built-ins; empty: built-ins
  std::string model = "unicycle";  // "unicycle" | "oracle" | checkpoint directory
  std::string label;               // name in tables; default: model or checkpoint folder name
  int trials = 20;                 // in [1, kMaxTrials]
  std::uint64_t seed = 0;          // trial i uses seed + i
  // Index of the first trial: a run of trials first_trial .. first_trial + trials - 1 (one
  // block of a longer run, e.g. one reproduce job); trial i keeps seed + i and its file names,
  // so blocks run apart give the trials of one run. first_trial + trials <= kMaxTrials.
  int first_trial = 0;
  // K, T, noise, bounds ... (dt_s is the control period). Defaults: the closed-loop
  // settings that worked best within 10 Hz on the 2 cores (K = 256, T = 60, λ = 1).
  control::MppiOptions mppi = DefaultNavigationMppi();
  int oracle_samples = 0;          // > 0: K for the oracle instead of mppi.num_samples
  double oracle_physics_dt_s = 0.005;  // the oracle's rollout step (the simulator runs at 2 ms)
  nlohmann::json critics = control::CriticSet::DefaultConfig();
  control::Precision precision = control::Precision::kFp32;
  bool reference_rollout = false;  // learned models through ReferenceNeuralRollout (slow)
  // The engine's kernel choices (threading, fused / AMX input layer); its precision and
  // num_threads come from `precision` and `num_threads` here.
  control::RolloutEngineOptions engine = control::ControllerConfig::DefaultControllerEngine();
  int num_threads = 2;
  control::RecoveryOptions recovery;     // contact / stuck back-off (control/recovery.h)
  adapt::AdaptationOptions adaptation;   // FE only
  bool adapt_online = true;              // FE: adapt α online (false: the prior throughout)
  std::filesystem::path prior_logs;      // training-scene logs for the FE prior (empty: uniform 1/k)
  // FE online estimator (adapt/estimators.h, set by AdaptiveController::SetEstimator):
  // "" the controller's own (adaptation: window LS / RLS); "fe-bayes" the Gaussian
  // posterior over α (ρ = bayes_forgetting); "fe-kalman" the random-walk Kalman filter
  // (Q = kalman_process_fraction · trace(P0)/k · I); "fe-rollout" the window LS of
  // `adaptation` (window_size, ridge_lambda) refitted to the window's rollout error every
  // `rollout` schedule (adapt::RolloutFitEstimator, as compare's fe-rollout). All
  // fit their prior (mean, P0, noise) on prior_logs with FitBayesPrior (λ = the model's
  // ridge_lambda), as compare does.
  std::string estimator;
  double bayes_forgetting = 0.98;        // (0, 1]
  double bayes_prior_shrink = 0.1;       // > 0
  double kalman_process_fraction = 0.01; // >= 0
  adapt::RolloutRefitSchedule rollout;   // fe-rollout (refit_every in control steps)
  // The uncertainty-aware tree clearance (control/uncertainty.h); clearance_sigmas > 0
  // needs estimator fe-bayes or fe-kalman.
  control::UncertaintyOptions uncertainty;
  double max_time_s = 80.0;        // in (0, kMaxTimeS], and max_time_s / mppi.dt_s <= kMaxSteps
  // Course: start at (0, 0) facing +x, three waypoints at x = 15, 30, 45 m with y drawn
  // in [-waypoint_spread_m, waypoint_spread_m] (the last at y = 0), trees in between.
  double waypoint_spread_m = 7.0;
  double waypoint_radius_m = 1.5;
  sim::ForestOptions forest;  // x/y range, count, radii, gap; seed and goal are set per trial
  int plot_every_steps = 20;  // rollouts drawn every this many control steps
  int plot_rollouts = 12;     // in [0, kMaxPlotRollouts]; the snapshots must fit in memory
  static constexpr int kMaxPlotRollouts = 1000;

  bool IsValid(std::string* error) const;
};

nlohmann::json ToJson(const NavigationOptions& options);

struct TrialResult {
  int trial = 0;
  std::uint64_t seed = 0;
  int waypoints_reached = 0;
  int num_waypoints = 0;
  int collisions = 0;
  bool completed = false;        // every waypoint reached
  double time_s = 0.0;           // to the last waypoint, or the time limit
  double path_length_m = 0.0;
  double peak_lateral_mps = 0.0; // max |vy| (body-frame sideways slip speed)
  double peak_slip_angle_rad = 0.0;  // max |atan2(vy, |vx|)| while |v| > 0.5 m/s
  int safe_stops = 0;
  int recoveries = 0;            // back-offs (contact or stuck)
  double recovery_time_s = 0.0;  // time driven by the recovery instead of MPPI
  double mean_step_ms = 0.0;     // MPPI wall time per control step
  double max_step_ms = 0.0;
  double mean_ess = 0.0;
  // Uncertainty on (options.uncertainty): means over the MPPI steps of σ_T (m, the
  // predicted position spread at the horizon's end) and of the sensitivity rollouts'
  // wall time (ms); 0 when off.
  double mean_sigma_end_m = 0.0;
  double mean_uncertainty_ms = 0.0;
  std::string end_reason;        // "completed" | "time limit"
  std::filesystem::path plot;    // PNG (empty if gnuplot failed)
};

// A trial is collision-free when it reached every waypoint without a collision: one that
// stood still (safe stops) or was stuck until the time limit avoided nothing.
bool CollisionFree(const TrialResult& trial);
// Below this path length (m) a trial counts as one in which the robot never moved.
inline constexpr double kNeverMovedM = 0.1;
bool NeverMoved(const TrialResult& trial);

struct NavigationRun {
  NavigationOptions options;
  std::string label;
  std::vector<TrialResult> trials;
};

// Builds the world of one trial (trees clear of the start and of every waypoint).
sim::World MakeNavigationWorld(const NavigationOptions& options, std::uint64_t trial_seed);

// The run's name in tables and its output folder: options.label, or derived from the
// model (a checkpoint folder's name, "-fp32"/"-bf16" for the engine's precision).
std::string NavigationLabel(const NavigationOptions& options);
// The controller each trial runs (its MPPI seed is set per trial).
control::ControllerConfig MakeControllerConfig(const NavigationOptions& options);
// The inverse: the controller fields of *options from a controller config (e.g. a YAML file).
void ApplyControllerConfig(const control::ControllerConfig& config, NavigationOptions* options);

// Runs options.trials trials and writes, under out_dir: trial_<i>.png (+ .dat/.gp in
// plots/), trials.csv, summary.md, config.json (effective options, seeds) and
// controller.yaml (the effective controller config, readable by navigate --config).
// Each step: simulator -> odometry -> AdaptiveController::Step -> command. Holds out_dir's
// lock (core/folder_lock.h) throughout: a second run on the folder is refused. A model
// folder with a runtime model that fails to load is an error naming the reason; only one
// without a runtime model is read as a LibTorch checkpoint (said on stderr).
NavigationRun RunNavigation(const NavigationOptions& options, const std::filesystem::path& out_dir);

// One line per run (model): trials, completed, collision-free, waypoints, collisions, time.
std::string FormatNavigationSummary(const std::vector<NavigationRun>& runs);
void WriteNavigationComparison(const std::filesystem::path& path, const std::vector<NavigationRun>& runs);

}  // namespace terrafe::experiments
