#include "terrafe/data/stats.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <fmt/format.h>

#include "terrafe/data/dataset.h"
#include "terrafe/data/log_io.h"

namespace terrafe::data {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

struct RangeAccumulator {
  double min = std::numeric_limits<double>::infinity();
  double max = -std::numeric_limits<double>::infinity();
  void Add(double v) {
    min = std::min(min, v);
    max = std::max(max, v);
  }
  Range Get() const { return min <= max ? Range{min, max} : Range{kNaN, kNaN}; }
};

double Rate(std::size_t n, double duration) { return duration > 0 && n > 1 ? (n - 1) / duration : 0.0; }

std::string FormatRange(const Range& r) {
  if (std::isnan(r.min)) return "-";
  return fmt::format("{:+.2f}..{:+.2f}", r.min, r.max);
}

}  // namespace

RunStats ComputeRunStats(const DrivingLog& log, const PreprocessReport& report, const std::vector<TransitionSet>& sets) {
  RunStats s;
  s.name = log.name;
  s.odom_rows = log.odom.size();
  s.command_rows = log.commands.size();
  if (!log.odom.empty()) s.duration_s = log.odom.back().stamp - log.odom.front().stamp;
  s.odom_rate_hz = Rate(log.odom.size(), s.duration_s);
  std::size_t distinct = log.odom.empty() ? 0 : 1;
  for (std::size_t i = 1; i < log.odom.size(); ++i) {
    const OdomSample& a = log.odom[i - 1];
    const OdomSample& b = log.odom[i];
    if (a.x != b.x || a.y != b.y || a.yaw != b.yaw || a.vx != b.vx || a.vy != b.vy || a.wz != b.wz) ++distinct;
  }
  s.odom_update_rate_hz = Rate(distinct, s.duration_s);
  if (log.commands.size() > 1) {
    s.command_rate_hz = Rate(log.commands.size(), log.commands.back().time - log.commands.front().time);
  }
  s.transitions = CountTransitions(sets);
  s.segments = sets.size();
  s.scenes = SceneLabels(sets);

  RangeAccumulator speed, yaw_rate, v_cmd, w_cmd;
  double dt_sum = 0.0;
  double vy_sq = 0.0;
  for (const TransitionSet& set : sets) {
    for (const Transition& t : set.transitions) {
      speed.Add(t.state[kVx]);
      yaw_rate.Add(t.state[kWz]);
      v_cmd.Add(t.command[kVCmd]);
      w_cmd.Add(t.command[kWCmd]);
      dt_sum += t.dt;
      vy_sq += t.state[kVy] * t.state[kVy];
    }
  }
  if (s.transitions > 0) {
    s.mean_dt_s = dt_sum / static_cast<double>(s.transitions);
    s.lateral_velocity_rms_mps = std::sqrt(vy_sq / static_cast<double>(s.transitions));
  }
  s.speed_mps = speed.Get();
  s.yaw_rate_rps = yaw_rate.Get();
  s.command_speed_mps = v_cmd.Get();
  s.command_yaw_rate_rps = w_cmd.Get();
  s.rows_kept = report.rows_kept;
  s.rows_dropped = report.dropped_rows();
  s.drops = report.BriefDrops();
  s.retimed = report.timing.retimed;
  s.bunched = report.timing.retimed || !report.timing.rejected.empty();
  s.timing = report.timing.Describe();
  s.twist_pose = MeasureTwistPoseAgreement(sets);
  return s;
}

RunStats ComputeRunStats(const std::filesystem::path& run_dir, const PreprocessOptions& options) {
  const DrivingLog log = ReadDrivingLog(run_dir);
  PreprocessReport report;
  const std::vector<TransitionSet> sets = BuildTransitionSets(log, options, &report);
  return ComputeRunStats(log, report, sets);
}

std::string FormatRunStatsTable(const std::vector<RunStats>& stats) {
  std::size_t name_width = 3;
  for (const RunStats& s : stats) name_width = std::max(name_width, s.name.size());
  std::string out = fmt::format(
      "{:<{}}  {:>7}  {:>6}  {:>6}  {:>6}  {:>6}  {:>5}  {:>6}  {:>4}  {:>6}  {:<14}  {:<14}  {:<14}  {:<14}  {:>6}  "
      "{}\n",
      "run", name_width, "dur[s]", "odomHz", "updHz", "cmdHz", "rows", "kept", "trans", "segs", "dt[ms]",
      "vx[m/s]", "wz[rad/s]", "v_cmd[m/s]", "w_cmd[rad/s]", "vyRMS", "scenes");
  for (const RunStats& s : stats) {
    std::string scenes;
    for (std::size_t i = 0; i < s.scenes.size(); ++i) {
      scenes.append(i ? "," : "").append(s.scenes[i].empty() ? "(none)" : s.scenes[i]);
    }
    out += fmt::format(
        "{:<{}}  {:>7.1f}  {:>6.1f}  {:>6.1f}  {:>6.1f}  {:>6}  {:>5}  {:>6}  {:>4}  {:>6.1f}  {:<14}  {:<14}  "
        "{:<14}  {:<14}  {:>6.3f}  {}\n",
        s.name, name_width, s.duration_s, s.odom_rate_hz, s.odom_update_rate_hz, s.command_rate_hz, s.odom_rows,
        s.rows_kept, s.transitions, s.segments, s.mean_dt_s * 1e3, FormatRange(s.speed_mps),
        FormatRange(s.yaw_rate_rps), FormatRange(s.command_speed_mps), FormatRange(s.command_yaw_rate_rps),
        s.lateral_velocity_rms_mps, scenes);
  }
  out += "dropped odometry rows:\n";
  for (const RunStats& s : stats) {
    out += fmt::format("  {:<{}}  {:>6} dropped: {}\n", s.name, name_width, s.rows_dropped, s.drops);
  }
  const bool any_bunched = std::any_of(stats.begin(), stats.end(), [](const RunStats& s) { return s.bunched; });
  if (any_bunched) {
    out += "sample times (runs received in bursts):\n";
    for (const RunStats& s : stats) {
      if (s.bunched) out += fmt::format("  {:<{}}  {}\n", s.name, name_width, s.timing);
    }
  }
  out += "logged twist against logged pose (per transition, pose increment from the velocities vs the pose's own):\n";
  for (const RunStats& s : stats) out += fmt::format("  {:<{}}  {}\n", s.name, name_width, s.twist_pose.Describe());
  return out;
}

}  // namespace terrafe::data
