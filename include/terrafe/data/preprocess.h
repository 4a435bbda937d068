#pragma once
// From a driving log to body-frame transitions (DESIGN.md, "Model frame").
//
// Pipeline, in order (each odometry row ends in exactly one bucket of PreprocessReport:
// kept, subsampled out, or dropped for one reason):
//  0. Sample times: when the run was received in bursts (many new measurements logged
//     microseconds apart), every row's time is replaced by its recovered sample time
//     (sample_times.h); the steps below use those times. Other runs keep their times.
//  1. Clean the native-rate odometry (50-100 Hz):
//     - duplicate:        identical to the previous row in every column (time included);
//     - non-increasing:   time not after the last accepted row (but different content);
//     - repeated:         same pose and velocities as the last accepted row at a later
//                         time: a re-published stale measurement (the Jackal logs publish
//                         at 100 Hz but update at ~10 Hz); the first occurrence is kept;
//     - stalled:          odometry frozen for longer than stall_min_duration_s while the
//                         command in force says move: the frozen rows are dropped and the
//                         run is split there (frozen while commanded to stand still is a
//                         robot standing still and is kept);
//     - spike:            implied speed (pose difference / dt), logged speed, yaw rate or
//                         acceleration beyond physical bounds relative to the last
//                         accepted row; after max_consecutive_spikes rejections in a row
//                         the new values are taken as a discontinuity (pose reset): the
//                         run is split and they are kept.
//  2. Pair each row with the latest command at or before its time ("latest at or before";
//     commands with non-increasing times are dropped first, a later one at an equal time
//     replacing the earlier). Rows before the first command, or whose latest command is
//     older than max_command_age_s, are dropped.
//  3. Label rows with the terrain: the scene of the latest trigger at or before the row's
//     time (labels normalised, "scene_1" -> "scene1"); before the first trigger
//     options.initial_scene (else options.scene), with no triggers at all options.scene.
//     Rows with no label while the log has triggers are dropped (terrain unknown).
//     Consecutive triggers with the same scene do not split.
//  4. Split into segments at every gap longer than max_gap_s, every stall or
//     discontinuity, every dropped row of step 2/3 and every change of scene; a
//     transition never bridges a split.
//  5. Per segment: unwrap yaw (continuous from the logged value at the segment start) and
//     subsample to target_rate_hz: from the last kept row at t, keep the row whose time is
//     closest to t + 1/target_rate_hz; dt is the true time difference of the kept rows.
//     A kept row less than min_dt_s after the previous one ends the segment.
//  6. Transitions: state = x_t (unwrapped yaw), command = u at t, dt = true dt,
//     delta = BodyFrameDelta(x_t, x_{t+1}); one TransitionSet per segment.
//
// Time: odometry uses its measurement time ("time") by default, the recording time
// ("Time") with odom_clock = kRecording. cmd_vel.csv and
// triggers.csv have only the recording time "Time". In every shipped log the two odometry
// clocks are identical; the measurement time is the physically right one when they differ
// (it is when the robot was in that state).

#include <cstddef>
#include <string>
#include <string_view>
#include <vector>

#include "terrafe/core/driving_log.h"
#include "terrafe/data/log_io.h"
#include "terrafe/data/sample_times.h"
#include "terrafe/data/transition.h"

namespace terrafe::data {

enum class OdomClock {
  kMeasurement,  // odom.csv "time" (default)
  kRecording,    // odom.csv "Time"
};

struct PreprocessOptions {
  double target_rate_hz = 10.0;     // transitions are ~1/target_rate_hz apart
  double max_gap_s = 0.15;          // longest transition; a longer gap in the odometry splits
  double min_dt_s = 0.05;           // shortest transition
  OdomClock odom_clock = OdomClock::kMeasurement;

  // Stalls: odometry frozen longer than this while |v_cmd| or |w_cmd| exceeds the threshold.
  double stall_min_duration_s = 0.3;
  double moving_command_threshold = 0.05;  // m/s and rad/s

  // A command older than this is no longer in force (ROS drivers stop on a cmd_vel
  // timeout). 0 disables the check.
  double max_command_age_s = 0.5;

  // Spikes: bounds a ground robot cannot exceed (generous: ice makes wheel odometry
  // over-read, which is real data, not a spike).
  double max_speed_mps = 15.0;           // |implied speed|, |vx|, |vy|
  double max_yaw_rate_rps = 10.0;        // |implied yaw rate|, |wz|
  double max_accel_mps2 = 50.0;          // |dvx/dt|, |dvy/dt|
  double max_yaw_accel_rps2 = 150.0;     // |dwz/dt|
  int max_consecutive_spikes = 3;

  // Segments giving fewer transitions than this are dropped.
  std::size_t min_segment_transitions = 1;

  // Terrain label for a log without triggers, and for the rows before its first trigger.
  // Normalised like trigger labels.
  std::string scene;
  // The terrain before the first trigger of a log *with* triggers (CLI --initial-scene);
  // overrides `scene` there. Empty: those rows are dropped as unlabelled.
  std::string initial_scene;

  // Sample-time recovery for runs received in bursts (see sample_times.h).
  SampleTimeOptions sample_times;

  // Plausible command bounds, applied when the log is read by a loader that takes these
  // options (experiments::LoadRuns, `terrafe data stats`); BuildTransitionSets itself
  // receives commands already read.
  CommandLimits command_limits;

  bool IsValid(std::string* error) const;
};

// Where every odometry row went, and why.
struct PreprocessReport {
  std::string source;
  std::size_t odom_rows_read = 0;
  std::size_t command_rows_read = 0;
  std::size_t trigger_rows_read = 0;

  // Dropped odometry rows, by reason.
  std::size_t duplicate_rows = 0;
  std::size_t non_increasing_time_rows = 0;
  std::size_t repeated_rows = 0;
  std::size_t stalled_rows = 0;
  std::size_t spike_rows = 0;
  std::size_t before_first_command_rows = 0;
  std::size_t stale_command_rows = 0;
  std::size_t unlabelled_rows = 0;      // before the first trigger, no options.scene
  double unlabelled_s = 0.0;            // seconds of odometry dropped before the first trigger
  double first_trigger_time = 0.0;      // when unlabelled_rows > 0
  std::size_t short_segment_rows = 0;   // in segments below min_segment_transitions

  std::size_t subsampled_out_rows = 0;  // valid rows skipped by the ~10 Hz subsampling
  std::size_t rows_kept = 0;            // rows that are a state of some transition (x_t or x_{t+1})
  std::size_t transitions = 0;
  std::size_t segments = 0;             // = number of TransitionSets

  // Where the run was split (a split is not a drop).
  std::size_t gap_splits = 0;
  std::size_t stall_splits = 0;
  std::size_t discontinuity_splits = 0;
  std::size_t command_splits = 0;       // a row without a command in force
  std::size_t scene_splits = 0;
  std::size_t sampling_splits = 0;      // no row within [min_dt_s, max_gap_s] of the last kept one

  // Sample times: whether the run was bunched and re-timed, and by how much.
  SampleTimeReport timing;

  // Commands.
  std::size_t commands_before_odometry = 0;  // timed before the first odometry row
  std::size_t command_non_increasing_rows = 0;

  std::size_t dropped_rows() const;
  // Human-readable, several lines: rows read/kept, every non-zero drop with its reason,
  // the splits. rows read == kept + subsampled out + dropped always holds.
  std::string Summary() const;
  // One line: "dup 141, repeated 10537, spike 2, ..." (non-zero counts only).
  std::string BriefDrops() const;
};

// Builds the transition sets of a log (one per segment, in time order; each set is an
// unbroken chain: transitions[i+1].state is the x_{t+1} of transitions[i]).
// Throws OptionsError for invalid options.
std::vector<TransitionSet> BuildTransitionSets(const DrivingLog& log, const PreprocessOptions& options = {},
                                               PreprocessReport* report = nullptr);

// "scene_1", "Scene 1", "scene-1" -> "scene1"; other labels are trimmed and returned as is.
std::string NormalizeSceneLabel(std::string_view label);

}  // namespace terrafe::data
