#pragma once
// A timelapse of predicted rollouts during a fast turn (the paper's "high-speed turn on
// ice" figure): in the world x–y plane, the logged path and, at each of `snapshots`
// times `snapshot_every_s` apart, every model's open-loop rollout over `horizon_s` from
// the logged state with the logged commands (kstep_eval.h, RolloutOverLog).
//
// Window choice (deterministic): among every window of the scene's segments that spans
// all snapshots and their horizons, (snapshots − 1)·every + horizon steps, and has
// `example_transitions` transitions before it in its segment, the one with the highest
// mean of |vx|·|wz| over its logged states (speed × yaw rate: a fast turn); the earliest
// on ties. Steps are times divided by the scene's median dt, rounded.
// FE coefficients: at each snapshot, the ridge fit on the `example_transitions`
// transitions immediately preceding it (what the robot would have seen online); a
// neural ODE has none.

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "terrafe/core/driving_log.h"
#include "terrafe/core/types.h"
#include "terrafe/data/transition.h"
#include "terrafe/models/basis_set.h"

namespace terrafe::experiments {

struct TimelapseOptions {
  std::string scene = "scene1";
  double horizon_s = 3.0;         // length of each predicted rollout
  int snapshots = 6;              // rollouts drawn
  double snapshot_every_s = 1.0;  // time between rollout starts
  int example_transitions = 100;  // n of the FE coefficient fit
  double ridge_lambda = 1e-3;
  std::uint64_t seed = 0;  // recorded only: the window choice and the fits are deterministic

  bool IsValid(std::string* error) const;
};

struct TimelapseSnapshot {
  double time = 0.0;       // logged time of the rollout start, s
  std::size_t index = 0;   // transition index in the chosen segment
  StateArray start{};      // logged state there
};

struct TimelapseModel {
  std::string label;
  // predicted[s][i]: x̂_i of the rollout from snapshot s, i = 0..horizon_steps (NaN once diverged).
  std::vector<std::vector<StateArray>> predicted;
  std::vector<double> final_position_error_m;  // per snapshot, |p̂ − p| at the horizon (inf if diverged)
};

struct TimelapseResult {
  std::string scene;
  std::string source;        // run of the chosen segment
  double nominal_dt = 0.1;   // median dt of the scene, s
  int horizon_steps = 0;
  int every_steps = 0;
  int example_transitions = 0;
  std::size_t window_start = 0;  // transition index of the first snapshot
  int window_steps = 0;          // (snapshots − 1)·every_steps + horizon_steps
  double start_time = 0.0, end_time = 0.0;
  double score = 0.0;            // mean |vx|·|wz| over the window, m·rad/s²
  double mean_speed = 0.0;       // mean |vx|, m/s
  double mean_abs_yaw_rate = 0.0;  // mean |wz|, rad/s
  std::vector<StateArray> logged;  // logged states over the window (window_steps + 1)
  std::vector<TimelapseSnapshot> snapshots;
  std::vector<TimelapseModel> models;  // one per model, in input order
};

// Picks the window and rolls every model out. Labels: one per model (empty: "model<m>").
// Throws terrafe::Error naming the scene when it is absent or has no long enough segment.
TimelapseResult ComputeRolloutTimelapse(const std::vector<models::BasisSet>& models,
                                        const std::vector<std::string>& labels,
                                        const std::vector<data::TransitionSet>& sets, const TimelapseOptions& options);

// Draws a computed timelapse: one panel per label (models sharing a label, e.g. seeds,
// drawn in the same colour), equal axes shared by the panels; the logged path in black
// with the snapshot starts marked. Writes <png>.dat and <png>.gp beside the PNG; false
// (with the reason in *error) when gnuplot fails.
bool PlotRolloutTimelapse(const TimelapseResult& result, const std::filesystem::path& png, std::string* error);

// Loads the checkpoints (a folder or its checkpoint/), computes and draws. Throws for bad
// checkpoints, options or data (as ComputeRolloutTimelapse); false only when rendering fails.
bool PlotRolloutTimelapse(const std::vector<std::filesystem::path>& checkpoint_dirs,
                          const std::vector<std::string>& labels, const std::vector<data::TransitionSet>& sets,
                          const TimelapseOptions& options, const std::filesystem::path& png, std::string* error);

// A scripted manoeuvre on the built-in simulator, for a timelapse through a turn faster
// than random driving produces: 12 s of slalom (ω = 0.8·sin(2πt / 3 s)) while the speed
// command ramps from 1 to 4.5 m/s, then 10 s of a hard turn at full speed (v = 4.5 m/s,
// ω = 1.0 rad/s; on ice the robot spins out and slides). The whole plane is `scene`;
// exact odometry at 50 Hz, commands at 10 Hz.
// Deterministic. Throws terrafe::Error for an unknown scene.
DrivingLog SimulateFastTurnLog(const std::string& scene);

// One line per snapshot and model: time, final position error.
std::string FormatTimelapseSummary(const TimelapseResult& result);

}  // namespace terrafe::experiments
