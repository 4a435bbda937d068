#include "terrafe/data/preprocess.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <sstream>

#include <fmt/format.h>

#include "terrafe/core/body_frame.h"
#include "terrafe/core/error.h"
#include "terrafe/core/options.h"
#include "terrafe/core/se2.h"

namespace terrafe::data {
namespace {

enum class Split { kNone, kGap, kStall, kDiscontinuity, kCommand, kScene, kSampling };

struct Candidate {
  std::size_t row = 0;  // index into log.odom
  double t = 0.0;
  Split split = Split::kNone;  // why the run must be split before this row
  std::size_t command = 0;     // index into the effective commands
  std::string scene;
};

bool SamePayload(const OdomSample& a, const OdomSample& b) {
  return a.x == b.x && a.y == b.y && a.yaw == b.yaw && a.vx == b.vx && a.vy == b.vy && a.wz == b.wz;
}

bool SameRow(const OdomSample& a, const OdomSample& b) {
  return a.record_time == b.record_time && a.stamp == b.stamp && SamePayload(a, b);
}

// Commands sorted by strictly increasing time; at equal times the later row wins.
std::vector<CommandSample> EffectiveCommands(const std::vector<CommandSample>& commands, std::size_t* dropped) {
  std::vector<CommandSample> out;
  out.reserve(commands.size());
  for (const CommandSample& c : commands) {
    if (!out.empty() && c.time < out.back().time) {
      ++*dropped;
      continue;
    }
    if (!out.empty() && c.time == out.back().time) {
      ++*dropped;
      out.back() = c;
      continue;
    }
    out.push_back(c);
  }
  return out;
}

// Index of the latest command at or before t, or npos.
constexpr std::size_t kNone = static_cast<std::size_t>(-1);
std::size_t LatestCommandAtOrBefore(const std::vector<CommandSample>& commands, double t) {
  const auto it = std::upper_bound(commands.begin(), commands.end(), t,
                                   [](double value, const CommandSample& c) { return value < c.time; });
  if (it == commands.begin()) return kNone;
  return static_cast<std::size_t>(it - commands.begin()) - 1;
}

bool Moving(const CommandSample& c, double threshold) {
  return std::abs(c.linear_x) > threshold || std::abs(c.angular_z) > threshold;
}

// Does any command in force during [t0, t1] say move?
bool CommandedToMove(const std::vector<CommandSample>& commands, double t0, double t1, double threshold) {
  std::size_t k = LatestCommandAtOrBefore(commands, t0);
  if (k == kNone) k = 0;
  for (; k < commands.size() && commands[k].time <= t1; ++k) {
    if (Moving(commands[k], threshold)) return true;
  }
  return false;
}

struct SceneChange {
  double time;
  std::string scene;
};

// Triggers in time order, normalised, with repeats of the scene in force removed.
std::vector<SceneChange> SceneChanges(const std::vector<TerrainTrigger>& triggers, const std::string& initial) {
  std::vector<SceneChange> sorted;
  for (const TerrainTrigger& t : triggers) sorted.push_back({t.time, NormalizeSceneLabel(t.scene)});
  std::stable_sort(sorted.begin(), sorted.end(),
                   [](const SceneChange& a, const SceneChange& b) { return a.time < b.time; });
  std::vector<SceneChange> out;
  std::string current = initial;
  for (SceneChange& c : sorted) {
    if (!out.empty() && out.back().time == c.time) {  // same instant: the later row wins
      out.back().scene = c.scene;
      continue;
    }
    if (c.scene == (out.empty() ? current : out.back().scene)) continue;
    out.push_back(std::move(c));
  }
  return out;
}

const std::string& SceneAt(const std::vector<SceneChange>& changes, const std::string& initial, double t) {
  const auto it = std::upper_bound(changes.begin(), changes.end(), t,
                                   [](double value, const SceneChange& c) { return value < c.time; });
  return it == changes.begin() ? initial : std::prev(it)->scene;
}

StateArray StateOf(const OdomSample& s, double yaw) { return {s.x, s.y, yaw, s.vx, s.vy, s.wz}; }

std::string Plural(std::size_t n, const char* word) { return std::to_string(n) + " " + word; }

}  // namespace

bool PreprocessOptions::IsValid(std::string* error) const {
  OptionsChecker check("PreprocessOptions");
  check.Require(std::isfinite(target_rate_hz) && target_rate_hz > 0, "target_rate_hz", target_rate_hz, "must be > 0");
  const double period = target_rate_hz > 0 ? 1.0 / target_rate_hz : 0.0;
  check.Require(min_dt_s > 0 && min_dt_s <= period, "min_dt_s", min_dt_s, "must be in (0, 1/target_rate_hz]");
  check.Require(max_gap_s >= period, "max_gap_s", max_gap_s, "must be >= 1/target_rate_hz");
  check.Require(stall_min_duration_s > 0, "stall_min_duration_s", stall_min_duration_s, "must be > 0");
  check.Require(moving_command_threshold >= 0, "moving_command_threshold", moving_command_threshold, "must be >= 0");
  check.Require(max_command_age_s >= 0, "max_command_age_s", max_command_age_s, "must be >= 0 (0 disables)");
  check.Require(max_speed_mps > 0, "max_speed_mps", max_speed_mps, "must be > 0");
  check.Require(max_yaw_rate_rps > 0, "max_yaw_rate_rps", max_yaw_rate_rps, "must be > 0");
  check.Require(max_accel_mps2 > 0, "max_accel_mps2", max_accel_mps2, "must be > 0");
  check.Require(max_yaw_accel_rps2 > 0, "max_yaw_accel_rps2", max_yaw_accel_rps2, "must be > 0");
  check.Require(max_consecutive_spikes >= 1, "max_consecutive_spikes", max_consecutive_spikes, "must be >= 1");
  check.Require(min_segment_transitions >= 1, "min_segment_transitions", min_segment_transitions, "must be >= 1");
  std::string nested_error;
  check.Require(sample_times.IsValid(&nested_error), "sample_times", "", nested_error);
  check.Require(command_limits.IsValid(&nested_error), "command_limits", "", nested_error);
  return check.Finish(error);
}

std::size_t PreprocessReport::dropped_rows() const {
  return duplicate_rows + non_increasing_time_rows + repeated_rows + stalled_rows + spike_rows +
         before_first_command_rows + stale_command_rows + unlabelled_rows + short_segment_rows;
}

std::string PreprocessReport::BriefDrops() const {
  std::ostringstream out;
  bool first = true;
  auto item = [&](const char* name, std::size_t n) {
    if (n == 0) return;
    out << (first ? "" : ", ") << name << " " << n;
    first = false;
  };
  item("duplicate", duplicate_rows);
  item("non-increasing", non_increasing_time_rows);
  item("repeated", repeated_rows);
  item("stalled", stalled_rows);
  item("spike", spike_rows);
  item("before-cmd", before_first_command_rows);
  item("stale-cmd", stale_command_rows);
  if (unlabelled_rows > 0) {
    out << (first ? "" : ", ") << fmt::format("unlabelled {} ({:.1f} s before the first trigger)", unlabelled_rows,
                                               unlabelled_s);
    first = false;
  }
  item("short-seg", short_segment_rows);
  if (first) out << "none";
  return out.str();
}

std::string PreprocessReport::Summary() const {
  std::ostringstream out;
  out << (source.empty() ? "log" : source) << ": " << odom_rows_read << " odometry rows read, " << rows_kept
      << " kept as states of " << transitions << " transitions in " << Plural(segments, "segment(s)") << ", "
      << subsampled_out_rows << " skipped by subsampling, " << dropped_rows() << " dropped\n";
  auto line = [&](std::size_t n, const char* what) {
    if (n > 0) out << "  dropped " << n << " " << what << "\n";
  };
  line(duplicate_rows, "duplicate rows (identical to the previous row)");
  line(non_increasing_time_rows, "rows with non-increasing time");
  line(repeated_rows, "repeated rows (stale measurement re-published)");
  line(stalled_rows, "rows of stalled odometry (frozen while commanded to move)");
  line(spike_rows, "spike rows (speed, yaw rate or acceleration beyond physical bounds)");
  line(before_first_command_rows, "rows before the first command");
  line(stale_command_rows, "rows whose latest command was too old");
  if (unlabelled_rows > 0) {
    out << fmt::format("  dropped {} rows ({:.1f} s) before the first terrain trigger at t={:.3f} s: terrain unknown "
                       "(give it with --initial-scene NAME to keep them)\n",
                       unlabelled_rows, unlabelled_s, first_trigger_time);
  }
  line(short_segment_rows, "rows in segments too short to keep");
  auto split = [&](std::size_t n, const char* what) {
    if (n > 0) out << "  split " << n << " time(s) at " << what << "\n";
  };
  split(gap_splits, "gaps in the odometry");
  split(stall_splits, "stalls");
  split(discontinuity_splits, "pose discontinuities");
  split(command_splits, "rows without a command in force");
  split(scene_splits, "terrain switches");
  split(sampling_splits, "places with no row near the sampling period");
  out << "  sample times: " << timing.Describe() << "\n";
  out << "  commands: " << command_rows_read << " read";
  if (command_non_increasing_rows > 0) out << ", " << command_non_increasing_rows << " dropped (non-increasing time)";
  if (commands_before_odometry > 0) out << ", " << commands_before_odometry << " before the first odometry row";
  out << "\n";
  return out.str();
}

std::string NormalizeSceneLabel(std::string_view label) {
  while (!label.empty() && std::isspace(static_cast<unsigned char>(label.front()))) label.remove_prefix(1);
  while (!label.empty() && std::isspace(static_cast<unsigned char>(label.back()))) label.remove_suffix(1);
  std::string lower;
  for (char c : label) lower.push_back(static_cast<char>(std::tolower(static_cast<unsigned char>(c))));
  if (lower.starts_with("scene")) {
    std::size_t k = 5;
    while (k < lower.size() && (lower[k] == '_' || lower[k] == '-' || lower[k] == ' ')) ++k;
    const std::string digits = lower.substr(k);
    if (!digits.empty() && std::all_of(digits.begin(), digits.end(),
                                       [](char c) { return std::isdigit(static_cast<unsigned char>(c)); })) {
      return "scene" + digits;
    }
  }
  return std::string(label);
}

std::vector<TransitionSet> BuildTransitionSets(const DrivingLog& log, const PreprocessOptions& options,
                                               PreprocessReport* report_out) {
  Validate(options);
  PreprocessReport report;
  report.source = log.name;
  report.odom_rows_read = log.odom.size();
  report.command_rows_read = log.commands.size();
  report.trigger_rows_read = log.triggers.size();

  // Times on the chosen clock, then the sample times when the run was received in bursts.
  std::vector<double> row_time(log.odom.size());
  for (std::size_t i = 0; i < log.odom.size(); ++i) {
    row_time[i] = options.odom_clock == OdomClock::kMeasurement ? log.odom[i].stamp : log.odom[i].record_time;
  }
  row_time = RecoverSampleTimes(log.odom, row_time, options.sample_times, &report.timing);
  const auto clock = [&](std::size_t i) { return row_time[i]; };
  const std::vector<CommandSample> commands = EffectiveCommands(log.commands, &report.command_non_increasing_rows);

  // 1a. Duplicates and non-increasing time.
  std::vector<Candidate> ordered;
  ordered.reserve(log.odom.size());
  for (std::size_t i = 0; i < log.odom.size(); ++i) {
    const OdomSample& s = log.odom[i];
    if (i > 0 && SameRow(s, log.odom[i - 1])) {
      ++report.duplicate_rows;
      continue;
    }
    if (!ordered.empty() && clock(i) <= ordered.back().t) {
      const OdomSample& last = log.odom[ordered.back().row];
      if (SamePayload(s, last)) {
        ++report.repeated_rows;  // a stale re-publication, out of order
        continue;
      }
      // A new measurement stamped like the stale re-publication just before it (the
      // Jackal logs do this): the new one replaces the stale one.
      const bool last_is_stale =
          ordered.size() >= 2 && SamePayload(last, log.odom[ordered[ordered.size() - 2].row]);
      if (clock(i) == ordered.back().t && last_is_stale) {
        ++report.repeated_rows;
        ordered.back().row = i;
        continue;
      }
      ++report.non_increasing_time_rows;
      continue;
    }
    Candidate c;
    c.row = i;
    c.t = clock(i);
    ordered.push_back(std::move(c));
  }
  if (!ordered.empty()) {
    for (const CommandSample& c : commands) report.commands_before_odometry += c.time < ordered.front().t ? 1 : 0;
  }

  // 1b. Frozen runs: repeated (short, or standing still) or stalled (long, commanded to move).
  std::vector<Candidate> unfrozen;
  unfrozen.reserve(ordered.size());
  Split carry = Split::kNone;
  for (std::size_t a = 0; a < ordered.size();) {
    std::size_t b = a;
    const OdomSample& first = log.odom[ordered[a].row];
    while (b + 1 < ordered.size() && SamePayload(log.odom[ordered[b + 1].row], first)) ++b;
    Candidate head = ordered[a];
    if (head.split == Split::kNone) head.split = carry;
    carry = Split::kNone;
    unfrozen.push_back(head);
    if (b > a) {
      const double frozen_until = b + 1 < ordered.size() ? ordered[b + 1].t : ordered[b].t;
      const bool long_freeze = frozen_until - ordered[a].t > options.stall_min_duration_s;
      if (!long_freeze) {
        report.repeated_rows += b - a;
      } else if (CommandedToMove(commands, ordered[a].t, frozen_until, options.moving_command_threshold)) {
        report.stalled_rows += b - a;
        carry = Split::kStall;
      } else {
        for (std::size_t k = a + 1; k <= b; ++k) unfrozen.push_back(ordered[k]);  // standing still
      }
    }
    a = b + 1;
  }

  // Each stage's input is released once the next holds the survivors (peak memory on big logs).
  std::vector<Candidate>().swap(ordered);

  // 1c. Spikes, relative to the last accepted row; a persistent jump is a discontinuity.
  std::vector<Candidate> clean;
  clean.reserve(unfrozen.size());
  {
    std::vector<std::size_t> pending;
    Split pending_split = Split::kNone;
    bool force_accept = false;
    // A rewind revisits rows: an absolutely bad one is counted on its first visit only.
    std::vector<char> counted_bad(unfrozen.size(), 0);
    for (std::size_t k = 0; k < unfrozen.size();) {
      Candidate c = unfrozen[k];
      const OdomSample& s = log.odom[c.row];
      if (c.split != Split::kNone && pending_split == Split::kNone) pending_split = c.split;
      const bool absolute_bad = std::abs(s.vx) > options.max_speed_mps || std::abs(s.vy) > options.max_speed_mps ||
                                std::abs(s.wz) > options.max_yaw_rate_rps;
      if (absolute_bad) {
        if (!counted_bad[k]) ++report.spike_rows;
        counted_bad[k] = 1;
        ++k;
        continue;
      }
      bool relative_ok = true;
      if (!clean.empty() && !force_accept) {
        const OdomSample& p = log.odom[clean.back().row];
        const double dt = c.t - clean.back().t;
        const double speed = std::hypot(s.x - p.x, s.y - p.y) / dt;
        const double yaw_rate = std::abs(WrapAngle(s.yaw - p.yaw)) / dt;
        relative_ok = speed <= options.max_speed_mps && yaw_rate <= options.max_yaw_rate_rps &&
                      std::abs(s.vx - p.vx) / dt <= options.max_accel_mps2 &&
                      std::abs(s.vy - p.vy) / dt <= options.max_accel_mps2 &&
                      std::abs(s.wz - p.wz) / dt <= options.max_yaw_accel_rps2;
      }
      if (relative_ok) {
        if (force_accept && !clean.empty()) {
          c.split = Split::kDiscontinuity;
        } else if (c.split == Split::kNone) {
          c.split = pending_split;
        }
        if (!force_accept) report.spike_rows += pending.size();
        pending.clear();
        pending_split = Split::kNone;
        force_accept = false;
        clean.push_back(std::move(c));
        ++k;
        continue;
      }
      pending.push_back(k);
      ++k;
      if (static_cast<int>(pending.size()) >= options.max_consecutive_spikes) {
        // The values did not come back: take them as a new start.
        k = pending.front();
        pending.clear();
        force_accept = true;
      }
    }
    report.spike_rows += pending.size();
  }

  std::vector<Candidate>().swap(unfrozen);

  // 2-3. Commands in force and terrain labels.
  const bool has_triggers = !log.triggers.empty();
  // Before the first trigger: options.initial_scene if given, else options.scene.
  const std::string initial_scene =
      NormalizeSceneLabel(has_triggers && !options.initial_scene.empty() ? options.initial_scene : options.scene);
  const std::vector<SceneChange> changes = SceneChanges(log.triggers, initial_scene);
  double first_unlabelled_t = 0.0;
  std::vector<Candidate> labelled;
  labelled.reserve(clean.size());
  carry = Split::kNone;
  for (Candidate& c : clean) {
    if (c.split != Split::kNone && carry == Split::kNone) carry = c.split;
    const std::size_t k = LatestCommandAtOrBefore(commands, c.t);
    if (k == kNone) {
      ++report.before_first_command_rows;
      carry = Split::kCommand;
      continue;
    }
    if (options.max_command_age_s > 0 && c.t - commands[k].time > options.max_command_age_s) {
      ++report.stale_command_rows;
      carry = Split::kCommand;
      continue;
    }
    const std::string& scene = SceneAt(changes, initial_scene, c.t);
    if (has_triggers && scene.empty()) {
      if (report.unlabelled_rows == 0) first_unlabelled_t = c.t;
      ++report.unlabelled_rows;
      carry = Split::kScene;
      continue;
    }
    c.command = k;
    c.scene = scene;
    c.split = carry;
    carry = Split::kNone;
    labelled.push_back(std::move(c));
  }

  if (report.unlabelled_rows > 0 && !changes.empty()) {
    // Unlabelled rows are exactly those before the first trigger.
    report.first_trigger_time = changes.front().time;
    report.unlabelled_s = changes.front().time - first_unlabelled_t;
  }

  std::vector<Candidate>().swap(clean);
  std::vector<double>().swap(row_time);

  // 4. Segments.
  std::vector<std::vector<const Candidate*>> segments;
  auto count_split = [&](Split why) {
    switch (why) {
      case Split::kGap: ++report.gap_splits; break;
      case Split::kStall: ++report.stall_splits; break;
      case Split::kDiscontinuity: ++report.discontinuity_splits; break;
      case Split::kCommand: ++report.command_splits; break;
      case Split::kScene: ++report.scene_splits; break;
      case Split::kSampling: ++report.sampling_splits; break;
      case Split::kNone: break;
    }
  };
  for (std::size_t i = 0; i < labelled.size(); ++i) {
    const Candidate& c = labelled[i];
    Split why = c.split;
    if (i > 0) {
      const Candidate& p = labelled[i - 1];
      if (why == Split::kNone && c.scene != p.scene) why = Split::kScene;
      if (why == Split::kNone && c.t - p.t > options.max_gap_s) why = Split::kGap;
    }
    if (segments.empty() || (i > 0 && why != Split::kNone)) {
      if (!segments.empty()) count_split(why);
      segments.emplace_back();
    }
    segments.back().push_back(&c);
  }

  // 5-6. Unwrap, subsample, build transitions.
  const double period = 1.0 / options.target_rate_hz;
  std::vector<TransitionSet> sets;
  std::vector<double> yaw;
  auto emit = [&](const std::vector<const Candidate*>& rows, const std::vector<std::size_t>& picked) {
    if (picked.size() < 2 || picked.size() - 1 < options.min_segment_transitions) {
      report.short_segment_rows += picked.size();
      return;
    }
    TransitionSet set;
    set.source = log.name;
    set.scene = rows[picked.front()]->scene;
    set.start_time = rows[picked.front()]->t;
    set.end_time = rows[picked.back()]->t;
    set.transitions.reserve(picked.size() - 1);
    for (std::size_t j = 0; j + 1 < picked.size(); ++j) {
      const Candidate& a = *rows[picked[j]];
      const Candidate& b = *rows[picked[j + 1]];
      Transition tr;
      tr.time = a.t;
      tr.state = StateOf(log.odom[a.row], yaw[picked[j]]);
      const StateArray next = StateOf(log.odom[b.row], yaw[picked[j + 1]]);
      tr.command = {commands[a.command].linear_x, commands[a.command].angular_z};
      tr.dt = b.t - a.t;
      tr.delta = BodyFrameDelta(tr.state, next);
      set.transitions.push_back(tr);
    }
    report.rows_kept += picked.size();
    report.transitions += set.transitions.size();
    sets.push_back(std::move(set));
  };
  for (const auto& rows : segments) {
    yaw.resize(rows.size());
    for (std::size_t i = 0; i < rows.size(); ++i) yaw[i] = log.odom[rows[i]->row].yaw;
    UnwrapAngles(std::span<double>(yaw));

    std::vector<std::size_t> picked = {0};
    std::size_t cur = 0;
    while (cur + 1 < rows.size()) {
      const double target = rows[cur]->t + period;
      std::size_t j = cur + 1;
      while (j < rows.size() && rows[j]->t < target) ++j;
      // Candidates: the last row before the target and the first at or after it.
      std::size_t best = kNone;
      double best_error = 0.0;
      for (std::size_t cand : {j - 1, j}) {
        if (cand <= cur || cand >= rows.size()) continue;
        const double dt = rows[cand]->t - rows[cur]->t;
        if (dt < options.min_dt_s || dt > options.max_gap_s) continue;
        const double error = std::abs(dt - period);
        if (best == kNone || error < best_error) {
          best = cand;
          best_error = error;
        }
      }
      if (best == kNone) {
        if (j >= rows.size()) break;  // the segment ends closer than min_dt_s
        // No row fits here: end this chain and start a new one at the next row.
        emit(rows, picked);
        count_split(Split::kSampling);
        cur = cur + 1;
        picked = {cur};
        continue;
      }
      picked.push_back(best);
      cur = best;
    }
    emit(rows, picked);
  }
  // Every row that survived cleaning and labelling is either picked or skipped.
  report.subsampled_out_rows = labelled.size() - report.rows_kept - report.short_segment_rows;
  report.segments = sets.size();
  if (report_out != nullptr) *report_out = report;
  return sets;
}

}  // namespace terrafe::data
