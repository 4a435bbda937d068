#pragma once
// Per-run dataset statistics and the table printed by `terrafe data stats DIR...`.

#include <cstddef>
#include <filesystem>
#include <string>
#include <vector>

#include "terrafe/core/driving_log.h"
#include "terrafe/data/preprocess.h"
#include "terrafe/data/transition.h"
#include "terrafe/data/twist_pose.h"

namespace terrafe::data {

// A [min, max] range; both NaN when there was nothing to measure.
struct Range {
  double min = 0.0;
  double max = 0.0;
};

struct RunStats {
  std::string name;
  double duration_s = 0.0;            // last - first odometry time, as logged
  std::size_t odom_rows = 0;
  std::size_t command_rows = 0;
  double odom_rate_hz = 0.0;          // rows per second, as logged
  double odom_update_rate_hz = 0.0;   // distinct measurements per second (repeats removed)
  double command_rate_hz = 0.0;
  std::size_t transitions = 0;
  std::size_t segments = 0;
  std::vector<std::string> scenes;    // distinct labels of the sets, sorted
  double mean_dt_s = 0.0;             // over transitions
  Range speed_mps;                    // vx of the transitions' states
  Range yaw_rate_rps;                 // wz of the transitions' states
  Range command_speed_mps;            // v_cmd of the transitions
  Range command_yaw_rate_rps;         // w_cmd of the transitions
  double lateral_velocity_rms_mps = 0.0;  // vy of the transitions' states
  std::size_t rows_kept = 0;
  std::size_t rows_dropped = 0;
  std::string drops;                  // PreprocessReport::BriefDrops()
  bool retimed = false;               // sample times recovered (the run was received in bursts)
  bool bunched = false;               // received in bursts (re-timed or not)
  std::string timing;                 // SampleTimeReport::Describe()
  TwistPoseAgreement twist_pose;      // the logged twist against the logged pose
};

RunStats ComputeRunStats(const DrivingLog& log, const PreprocessReport& report,
                         const std::vector<TransitionSet>& sets);

// Read + preprocess + ComputeRunStats for one run folder (what `terrafe data stats` does
// per DIR). Throws what ReadDrivingLog and BuildTransitionSets throw.
RunStats ComputeRunStats(const std::filesystem::path& run_dir, const PreprocessOptions& options = {});

// A fixed-width table, one row per run, then one "drops" line per run, then one "sample
// times" line per run that was received in bursts (re-timed, and by how much, or why not),
// then one "twist/pose" line per run.
std::string FormatRunStatsTable(const std::vector<RunStats>& stats);

}  // namespace terrafe::data
