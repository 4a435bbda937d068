#pragma once
// Reading and writing driving logs: one folder per run with
//   odom.csv      Time,time,xPos,yPos,yaw,xVel,yVel,zAngVel
//   cmd_vel.csv   Time,linear.x,linear.y,linear.z,angular.x,angular.y,angular.z
//   triggers.csv  Time,Scene            (optional: the terrain in force from Time on)
// the layout of the real robot logs (../shared/data) and of the simulator's output.
//
// The reader is faithful: it checks the *format* (columns, numbers) and returns the rows
// as logged; defects in the *content* (repeated rows, stalls, spikes, ...) are the job of
// preprocess.h. Columns are located by header name (extra columns are ignored, order is
// free; names are case-sensitive: "Time" and "time" are different columns). A UTF-8 BOM,
// CRLF line ends and trailing blank lines are accepted.
//
// Errors: every malformed input throws terrafe::InputError naming the file, the 1-based
// line and the field, e.g. "run/odom.csv:17: field 'xVel': not a number: 'abc'":
// a missing required file or column, an empty file, a header without rows (allowed in
// triggers.csv: no triggers), a row with
// the wrong number of fields, a blank line inside the data, a non-numeric, NaN, Inf or
// out-of-range number, a command beyond CommandLimits, an empty scene label.

#include <cstddef>
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

#include "terrafe/core/driving_log.h"

namespace terrafe::data {

inline constexpr std::string_view kOdomFileName = "odom.csv";
inline constexpr std::string_view kCommandFileName = "cmd_vel.csv";
inline constexpr std::string_view kTriggerFileName = "triggers.csv";

// Plausible bounds of the commands in cmd_vel.csv: a value beyond them (1e300, a unit
// mix-up) is refused with an InputError naming file, line and field, like a non-finite one.
struct CommandLimits {
  double max_linear_mps = 50.0;   // |linear.x|, |linear.y|, |linear.z|
  double max_angular_rps = 50.0;  // |angular.x|, |angular.y|, |angular.z|

  bool IsValid(std::string* error) const;
};

// What the reader saw (it never drops a row; see PreprocessReport for that).
struct LoadReport {
  std::filesystem::path run_dir;
  std::size_t odom_rows = 0;
  std::size_t command_rows = 0;
  std::size_t trigger_rows = 0;
  bool has_triggers = false;  // triggers.csv was present
};

// Reads a run folder. DrivingLog::name is the folder's name. Throws InputError (bad or
// missing content, missing required file, run_dir not a directory) or IoError (a file
// exists but cannot be read).
// The files are streamed (read in chunks and parsed line by line): memory holds the rows,
// not the text. Commands beyond `limits` are refused (InputError).
DrivingLog ReadDrivingLog(const std::filesystem::path& run_dir, LoadReport* report = nullptr,
                          const CommandLimits& limits = {});

// Writes a run folder (created if missing) in the same layout: odom.csv, cmd_vel.csv and,
// only when the log has triggers, triggers.csv (a stale triggers.csv is removed otherwise).
// Each file is written atomically (temporary file + rename): a failure leaves the previous
// file intact. Doubles are written in shortest round-trip form, so
// ReadDrivingLog(dir) reproduces `log` bit-exactly (name aside: it becomes the folder's name).
// Throws terrafe::Error for content that cannot be represented (non-finite numbers, scene
// labels containing ',' or line breaks, or empty), IoError when writing fails.
void WriteDrivingLog(const std::filesystem::path& run_dir, const DrivingLog& log);

// The per-file parsers and formatters behind the two functions above. `file` is only used
// in error messages.
std::vector<OdomSample> ParseOdomCsv(std::string_view text, const std::string& file);
std::vector<CommandSample> ParseCommandCsv(std::string_view text, const std::string& file,
                                           const CommandLimits& limits = {});
std::vector<TerrainTrigger> ParseTriggerCsv(std::string_view text, const std::string& file);
std::string FormatOdomCsv(const std::vector<OdomSample>& odom);
std::string FormatCommandCsv(const std::vector<CommandSample>& commands);
std::string FormatTriggerCsv(const std::vector<TerrainTrigger>& triggers);

}  // namespace terrafe::data
