// libFuzzer harness: the driving-log CSV parsers (data/log_io.h) and the preprocessing
// behind `terrafe data stats` and training (data/preprocess.h).
//
// Input: the text of odom.csv, optionally followed by a line "---" and the text of
// cmd_vel.csv, optionally followed by another line "---" and the text of triggers.csv
// (the seeds in fuzz/corpus/log_preprocess/ show the layout).
//
// Properties checked beyond "no crash, no sanitizer report":
//  - bad text is rejected with terrafe::InputError, never another exception;
//  - formatting the parsed rows and parsing them again gives the same rows, bit for bit;
//  - BuildTransitionSets, under two option sets, throws nothing for a parsed log and its
//    report adds up: rows read = kept + subsampled out + dropped (only with
//    TERRAFE_FUZZ_ROW_INVARIANT, see fuzz/CMakeLists.txt), rows kept = transitions +
//    segments, the counts match the sets returned; every transition is finite, its dt
//    lies in [min_dt_s, max_gap_s] and time increases along a set and from set to set.

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <string>
#include <string_view>
#include <vector>

#include "fuzz_check.h"
#include "terrafe/core/error.h"
#include "terrafe/data/log_io.h"
#include "terrafe/data/preprocess.h"

namespace {

using namespace terrafe;

// Splits at lines "---": odom, cmd_vel, triggers (at most three sections).
std::vector<std::string_view> SplitSections(std::string_view input) {
  constexpr std::string_view kSeparator = "\n---\n";
  std::vector<std::string_view> sections;
  while (sections.size() < 2) {
    const std::size_t at = input.find(kSeparator);
    if (at == std::string_view::npos) break;
    sections.push_back(input.substr(0, at + 1));
    input.remove_prefix(at + kSeparator.size());
  }
  sections.push_back(input);
  return sections;
}

bool SameBits(double a, double b) { return std::memcmp(&a, &b, sizeof(double)) == 0; }

template <typename Row, typename Fields>
void CheckSameRows(const std::vector<Row>& a, const std::vector<Row>& b, Fields fields, const char* what) {
  FUZZ_CHECK(a.size() == b.size(), "%s: %zu rows parsed, %zu after a round trip", what, a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i) {
    const auto fa = fields(a[i]);
    const auto fb = fields(b[i]);
    for (std::size_t k = 0; k < fa.size(); ++k) {
      FUZZ_CHECK(SameBits(fa[k], fb[k]), "%s row %zu field %zu: %.17g became %.17g", what, i, k, fa[k], fb[k]);
    }
  }
}

void CheckRoundTrip(const DrivingLog& log) {
  const auto odom_fields = [](const OdomSample& s) {
    return std::vector<double>{s.record_time, s.stamp, s.x, s.y, s.yaw, s.vx, s.vy, s.wz};
  };
  const auto command_fields = [](const CommandSample& c) {
    return std::vector<double>{c.time, c.linear_x, c.linear_y, c.linear_z, c.angular_x, c.angular_y, c.angular_z};
  };
  CheckSameRows(log.odom, data::ParseOdomCsv(data::FormatOdomCsv(log.odom), "odom.csv"), odom_fields, "odom");
  if (!log.commands.empty()) {
    CheckSameRows(log.commands, data::ParseCommandCsv(data::FormatCommandCsv(log.commands), "cmd_vel.csv"),
                  command_fields, "cmd_vel");
  }
  const auto triggers = data::ParseTriggerCsv(data::FormatTriggerCsv(log.triggers), "triggers.csv");
  FUZZ_CHECK(triggers.size() == log.triggers.size(), "triggers: %zu rows became %zu", log.triggers.size(),
             triggers.size());
  for (std::size_t i = 0; i < triggers.size(); ++i) {
    FUZZ_CHECK(SameBits(triggers[i].time, log.triggers[i].time) && triggers[i].scene == log.triggers[i].scene,
               "trigger row %zu changed in a round trip", i);
  }
}

bool Finite(const auto& values) {
  for (double v : values) {
    if (!std::isfinite(v)) return false;
  }
  return true;
}

void CheckPreprocess(const DrivingLog& log, const data::PreprocessOptions& options) {
  data::PreprocessReport report;
  const auto sets = data::BuildTransitionSets(log, options, &report);
  FUZZ_CHECK(report.odom_rows_read == log.odom.size(), "odom_rows_read %zu, log has %zu", report.odom_rows_read,
             log.odom.size());
#ifdef TERRAFE_FUZZ_ROW_INVARIANT
  FUZZ_CHECK(report.odom_rows_read == report.rows_kept + report.subsampled_out_rows + report.dropped_rows(),
             "rows read %zu != kept %zu + subsampled %zu + dropped %zu (%s)", report.odom_rows_read,
             report.rows_kept, report.subsampled_out_rows, report.dropped_rows(), report.BriefDrops().c_str());
#endif
  FUZZ_CHECK(report.segments == sets.size(), "report says %zu segments, %zu sets", report.segments, sets.size());
  std::size_t transitions = 0;
  double last_time = -INFINITY;
  for (const auto& set : sets) {
    FUZZ_CHECK(!set.transitions.empty() && set.transitions.size() >= options.min_segment_transitions,
               "a set of %zu transitions (min_segment_transitions %zu)", set.transitions.size(),
               options.min_segment_transitions);
    transitions += set.transitions.size();
    for (const auto& tr : set.transitions) {
      FUZZ_CHECK(Finite(tr.state) && Finite(tr.delta) && Finite(tr.command) && std::isfinite(tr.time),
                 "a non-finite transition at t = %.17g", tr.time);
      FUZZ_CHECK(tr.dt >= options.min_dt_s && tr.dt <= options.max_gap_s, "dt %.17g outside [%g, %g] at t = %.17g",
                 tr.dt, options.min_dt_s, options.max_gap_s, tr.time);
      FUZZ_CHECK(tr.time > last_time, "time %.17g does not increase (previous %.17g)", tr.time, last_time);
      last_time = tr.time;
    }
  }
  FUZZ_CHECK(report.transitions == transitions, "report says %zu transitions, sets hold %zu", report.transitions,
             transitions);
  FUZZ_CHECK(report.rows_kept == report.transitions + report.segments, "rows kept %zu != transitions %zu + segments %zu",
             report.rows_kept, report.transitions, report.segments);
  FUZZ_CHECK(report.dropped_rows() <= report.odom_rows_read, "more rows dropped (%zu) than read (%zu)",
             report.dropped_rows(), report.odom_rows_read);
}

// The defaults (as `terrafe data stats` runs) and a stricter variant that exercises the
// other branches: the recording clock, no default scene, no command timeout, 20 Hz.
std::vector<data::PreprocessOptions> OptionSets() {
  data::PreprocessOptions defaults;
  defaults.scene = "scene0";
  data::PreprocessOptions variant;
  variant.odom_clock = data::OdomClock::kRecording;
  variant.target_rate_hz = 20.0;
  variant.min_dt_s = 0.02;
  variant.max_gap_s = 0.2;
  variant.max_command_age_s = 0.0;
  variant.stall_min_duration_s = 0.1;
  variant.max_consecutive_spikes = 1;
  variant.min_segment_transitions = 2;
  return {defaults, variant};
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* bytes, std::size_t size) {
  const std::string_view input(reinterpret_cast<const char*>(bytes), size);
  const auto sections = SplitSections(input);
  DrivingLog log;
  log.name = "fuzz";
  try {
    log.odom = data::ParseOdomCsv(sections[0], "odom.csv");
    if (sections.size() > 1) log.commands = data::ParseCommandCsv(sections[1], "cmd_vel.csv");
    if (sections.size() > 2) log.triggers = data::ParseTriggerCsv(sections[2], "triggers.csv");
  } catch (const InputError&) {
    return 0;  // a clean rejection
  }
  CheckRoundTrip(log);
  static const std::vector<data::PreprocessOptions> option_sets = OptionSets();
  for (const auto& options : option_sets) CheckPreprocess(log, options);
  return 0;
}
