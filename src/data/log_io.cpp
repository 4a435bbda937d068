#include "terrafe/data/log_io.h"

#include <array>
#include <charconv>
#include <cmath>
#include <string_view>
#include <system_error>
#include <type_traits>

#include <fmt/format.h>

#include "terrafe/core/error.h"
#include "terrafe/core/file_io.h"
#include "terrafe/core/options.h"

namespace terrafe::data {
namespace {

namespace fs = std::filesystem;

constexpr std::array<std::string_view, 8> kOdomColumns = {"Time", "time", "xPos", "yPos",
                                                          "yaw",  "xVel", "yVel", "zAngVel"};
constexpr std::array<std::string_view, 7> kCommandColumns = {"Time",      "linear.x",  "linear.y", "linear.z",
                                                             "angular.x", "angular.y", "angular.z"};
constexpr std::array<std::string_view, 2> kTriggerColumns = {"Time", "Scene"};

std::string_view Trim(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t' || s.back() == '\r')) s.remove_suffix(1);
  return s;
}

std::string Quote(std::string_view s) {
  constexpr std::size_t kMax = 40;
  std::string out = "'";
  out.append(s.substr(0, kMax));
  if (s.size() > kMax) out.append("...");
  out.append("'");
  return out;
}

double ParseDouble(std::string_view raw, const std::string& file, std::size_t line, std::string_view field) {
  std::string_view s = Trim(raw);
  if (s.empty()) throw InputError(file, line, std::string(field), "empty value");
  std::string_view digits = s;
  if (digits.front() == '+') digits.remove_prefix(1);
  double value = 0.0;
  const auto [ptr, ec] = std::from_chars(digits.data(), digits.data() + digits.size(), value);
  if (ec == std::errc::invalid_argument) {
    throw InputError(file, line, std::string(field), "not a number: " + Quote(s));
  }
  if (ec == std::errc::result_out_of_range) {
    throw InputError(file, line, std::string(field), "number out of range: " + Quote(s));
  }
  if (ptr != digits.data() + digits.size()) {
    throw InputError(file, line, std::string(field), "not a number (trailing characters): " + Quote(s));
  }
  if (!std::isfinite(value)) throw InputError(file, line, std::string(field), "not a finite number: " + Quote(s));
  return value;
}

// Splits `line` at commas into `fields` (cleared first).
void SplitFields(std::string_view line, std::vector<std::string_view>& fields) {
  fields.clear();
  std::size_t start = 0;
  while (true) {
    const std::size_t comma = line.find(',', start);
    if (comma == std::string_view::npos) {
      fields.push_back(line.substr(start));
      return;
    }
    fields.push_back(line.substr(start, comma - start));
    start = comma + 1;
  }
}

bool IsBlank(std::string_view line) { return Trim(line).empty(); }

// A CSV file with a header naming its columns, fed one line at a time (without its '\n'):
// calls on_row(line_number, values) for every data row, where values[k] is the field of
// columns[k]. The same parser serves text in memory and files streamed in chunks.
template <std::size_t N, typename OnRow>
class CsvParser {
 public:
  CsvParser(const std::string& file, const std::array<std::string_view, N>& columns, bool rows_required,
            OnRow& on_row)
      : file_(file), columns_(columns), rows_required_(rows_required), on_row_(on_row) {
    for (std::size_t k = 0; k < N; ++k) expected_header_.append(k ? "," : "").append(columns[k]);
  }

  void Line(std::string_view line) {
    ++line_number_;
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    if (line_number_ == 1) {
      if (line.starts_with("\xEF\xBB\xBF")) line.remove_prefix(3);
      Header(line);
      return;
    }
    if (IsBlank(line)) {
      if (blank_line_ == 0) blank_line_ = line_number_;
      return;
    }
    if (blank_line_ != 0) {
      throw InputError(file_, blank_line_, "", "blank line inside the data (more rows follow at line " +
                                                   std::to_string(line_number_) + ")");
    }
    SplitFields(line, fields_);
    if (fields_.size() != width_) {
      // Name the first column that is missing, or the first extra field.
      const std::string field = fields_.size() < width_ ? header_names_[fields_.size()]
                                                        : "column " + std::to_string(width_ + 1) + " (extra)";
      throw InputError(file_, line_number_, field,
                       "wrong number of fields: " + std::to_string(fields_.size()) + " instead of " +
                           std::to_string(width_));
    }
    for (std::size_t k = 0; k < N; ++k) values_[k] = fields_[index_[k]];
    on_row_(line_number_, values_);
    ++rows_;
  }

  void Finish() const {
    if (line_number_ == 0) EmptyFile();
    if (rows_ == 0 && rows_required_) throw InputError(file_, 2, "", "no data rows after the header");
  }

 private:
  [[noreturn]] void EmptyFile() const {
    throw InputError(file_, 1, "header", "file is empty; expected the header '" + expected_header_ + "'");
  }

  void Header(std::string_view line) {
    if (IsBlank(line)) EmptyFile();
    SplitFields(line, fields_);
    width_ = fields_.size();
    for (std::string_view f : fields_) header_names_.emplace_back(Trim(f));
    for (std::size_t k = 0; k < N; ++k) {
      std::size_t found = width_;
      for (std::size_t j = 0; j < width_; ++j) {
        if (Trim(fields_[j]) != columns_[k]) continue;
        if (found != width_) {
          throw InputError(file_, 1, std::string(columns_[k]), "column appears twice in the header");
        }
        found = j;
      }
      if (found == width_) {
        throw InputError(file_, 1, std::string(columns_[k]),
                         "missing column (header is " + Quote(line) + ", expected '" + expected_header_ + "')");
      }
      index_[k] = found;
    }
  }

  const std::string& file_;
  const std::array<std::string_view, N>& columns_;
  bool rows_required_;
  OnRow& on_row_;
  std::string expected_header_;
  std::size_t line_number_ = 0;
  std::size_t width_ = 0;
  std::vector<std::string> header_names_;
  std::array<std::size_t, N> index_{};
  std::vector<std::string_view> fields_;
  std::array<std::string_view, N> values_;
  std::size_t rows_ = 0;
  std::size_t blank_line_ = 0;  // first blank line seen, allowed only at the end
};

// Feeds `text` line by line ('\n'-separated; a last line without '\n' counts).
template <typename Parser>
void FeedText(std::string_view text, Parser& parser) {
  std::size_t pos = 0;
  while (pos < text.size()) {
    std::size_t end = text.find('\n', pos);
    if (end == std::string_view::npos) end = text.size();
    parser.Line(text.substr(pos, end - pos));
    pos = end + 1;
  }
}

// A log row is ~100 bytes; a "line" longer than this is not CSV (a binary or sparse file).
constexpr std::size_t kMaxLineBytes = std::size_t{1} << 20;

// Streams a file through `parser` in chunks: only one chunk and one line are in memory,
// and a line longer than kMaxLineBytes is refused before it is held whole.
template <typename Parser>
void FeedFile(const fs::path& path, Parser& parser) {
  std::string partial;  // a line cut by the chunk boundary
  std::size_t line = 0;  // lines completed so far
  const auto check_length = [&](std::size_t length) {
    if (length <= kMaxLineBytes) return;
    throw InputError(path.string(), line + 1, "",
                     fmt::format("line longer than {} bytes: not a CSV log (a log row is ~100 bytes)", kMaxLineBytes));
  };
  ReadFileInChunks(path, [&](std::string_view chunk) {
    std::size_t pos = 0;
    while (true) {
      const std::size_t end = chunk.find('\n', pos);
      if (end == std::string_view::npos) {
        check_length(partial.size() + (chunk.size() - pos));
        partial.append(chunk.substr(pos));
        return;
      }
      check_length(partial.size() + (end - pos));
      if (partial.empty()) {
        parser.Line(chunk.substr(pos, end - pos));
      } else {
        partial.append(chunk.substr(pos, end - pos));
        parser.Line(partial);
        partial.clear();
      }
      ++line;
      pos = end + 1;
    }
  });
  if (!partial.empty()) parser.Line(partial);
}

template <std::size_t N, typename OnRow>
void ParseCsv(std::string_view text, const std::string& file, const std::array<std::string_view, N>& columns,
              bool rows_required, OnRow&& on_row) {
  CsvParser<N, std::remove_reference_t<OnRow>> parser(file, columns, rows_required, on_row);
  FeedText(text, parser);
  parser.Finish();
}

template <std::size_t N, typename OnRow>
void ParseCsvFile(const fs::path& path, const std::array<std::string_view, N>& columns, bool rows_required,
                  OnRow&& on_row) {
  const std::string file = path.string();
  CsvParser<N, std::remove_reference_t<OnRow>> parser(file, columns, rows_required, on_row);
  FeedFile(path, parser);
  parser.Finish();
}

void AppendDouble(std::string& out, double value) {
  char buffer[32];
  const auto [ptr, ec] = std::to_chars(buffer, buffer + sizeof(buffer), value);
  if (ec != std::errc()) throw Error("cannot format a number");
  out.append(buffer, ptr);
}

void RequireFinite(double value, std::string_view what, std::size_t row, std::string_view field) {
  if (std::isfinite(value)) return;
  throw Error(std::string(what) + " row " + std::to_string(row) + " field '" + std::string(field) +
              "' is not finite; it cannot be written");
}

void RequireFile(const fs::path& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) {
    throw InputError(path.string(), 0, "", "required file is missing (a run folder holds odom.csv and cmd_vel.csv)");
  }
}

}  // namespace

namespace {

auto OdomRowParser(std::vector<OdomSample>& rows, const std::string& file) {
  return [&rows, &file](std::size_t line, const auto& v) {
    OdomSample s;
    s.record_time = ParseDouble(v[0], file, line, kOdomColumns[0]);
    s.stamp = ParseDouble(v[1], file, line, kOdomColumns[1]);
    s.x = ParseDouble(v[2], file, line, kOdomColumns[2]);
    s.y = ParseDouble(v[3], file, line, kOdomColumns[3]);
    s.yaw = ParseDouble(v[4], file, line, kOdomColumns[4]);
    s.vx = ParseDouble(v[5], file, line, kOdomColumns[5]);
    s.vy = ParseDouble(v[6], file, line, kOdomColumns[6]);
    s.wz = ParseDouble(v[7], file, line, kOdomColumns[7]);
    rows.push_back(s);
  };
}

// A command component beyond its plausible bound is a corrupted file, not a command.
double CheckedCommand(double value, double bound, const char* unit, const std::string& file, std::size_t line,
                      std::string_view field) {
  if (std::abs(value) <= bound) return value;
  throw InputError(file, line, std::string(field),
                   fmt::format("implausible command {:g} {} (|value| must be <= {:g}; see CommandLimits)", value,
                               unit, bound));
}

auto CommandRowParser(std::vector<CommandSample>& rows, const std::string& file, const CommandLimits& limits) {
  return [&rows, &file, limits](std::size_t line, const auto& v) {
    const auto linear = [&](std::size_t k) {
      return CheckedCommand(ParseDouble(v[k], file, line, kCommandColumns[k]), limits.max_linear_mps, "m/s", file,
                            line, kCommandColumns[k]);
    };
    const auto angular = [&](std::size_t k) {
      return CheckedCommand(ParseDouble(v[k], file, line, kCommandColumns[k]), limits.max_angular_rps, "rad/s",
                            file, line, kCommandColumns[k]);
    };
    CommandSample c;
    c.time = ParseDouble(v[0], file, line, kCommandColumns[0]);
    c.linear_x = linear(1);
    c.linear_y = linear(2);
    c.linear_z = linear(3);
    c.angular_x = angular(4);
    c.angular_y = angular(5);
    c.angular_z = angular(6);
    rows.push_back(c);
  };
}

auto TriggerRowParser(std::vector<TerrainTrigger>& rows, const std::string& file) {
  return [&rows, &file](std::size_t line, const auto& v) {
    TerrainTrigger t;
    t.time = ParseDouble(v[0], file, line, kTriggerColumns[0]);
    t.scene = std::string(Trim(v[1]));
    if (t.scene.empty()) throw InputError(file, line, "Scene", "empty scene label");
    rows.push_back(std::move(t));
  };
}

// Room for the rows of a file of `bytes`, estimated generously from a typical row width
// (pages of an over-estimate that are never written do not become resident).
std::size_t RowEstimate(const fs::path& path, std::size_t bytes_per_row) {
  std::error_code ec;
  const auto size = fs::file_size(path, ec);
  return ec ? 0 : static_cast<std::size_t>(size / bytes_per_row) + 1;
}

}  // namespace

bool CommandLimits::IsValid(std::string* error) const {
  OptionsChecker check("CommandLimits");
  check.Require(max_linear_mps > 0, "max_linear_mps", max_linear_mps, "must be > 0");
  check.Require(max_angular_rps > 0, "max_angular_rps", max_angular_rps, "must be > 0");
  return check.Finish(error);
}

std::vector<OdomSample> ParseOdomCsv(std::string_view text, const std::string& file) {
  std::vector<OdomSample> rows;
  rows.reserve(text.size() / 120 + 1);
  ParseCsv(text, file, kOdomColumns, true, OdomRowParser(rows, file));
  return rows;
}

std::vector<CommandSample> ParseCommandCsv(std::string_view text, const std::string& file,
                                           const CommandLimits& limits) {
  Validate(limits);
  std::vector<CommandSample> rows;
  rows.reserve(text.size() / 60 + 1);
  ParseCsv(text, file, kCommandColumns, true, CommandRowParser(rows, file, limits));
  return rows;
}

std::vector<TerrainTrigger> ParseTriggerCsv(std::string_view text, const std::string& file) {
  std::vector<TerrainTrigger> rows;
  ParseCsv(text, file, kTriggerColumns, false, TriggerRowParser(rows, file));
  return rows;
}

std::string FormatOdomCsv(const std::vector<OdomSample>& odom) {
  std::string out = "Time,time,xPos,yPos,yaw,xVel,yVel,zAngVel\n";
  out.reserve(out.size() + odom.size() * 160);
  for (std::size_t i = 0; i < odom.size(); ++i) {
    const OdomSample& s = odom[i];
    const std::array<double, 8> values = {s.record_time, s.stamp, s.x, s.y, s.yaw, s.vx, s.vy, s.wz};
    for (std::size_t k = 0; k < values.size(); ++k) {
      RequireFinite(values[k], "odometry", i, kOdomColumns[k]);
      if (k) out.push_back(',');
      AppendDouble(out, values[k]);
    }
    out.push_back('\n');
  }
  return out;
}

std::string FormatCommandCsv(const std::vector<CommandSample>& commands) {
  std::string out = "Time,linear.x,linear.y,linear.z,angular.x,angular.y,angular.z\n";
  out.reserve(out.size() + commands.size() * 100);
  for (std::size_t i = 0; i < commands.size(); ++i) {
    const CommandSample& c = commands[i];
    const std::array<double, 7> values = {c.time,      c.linear_x,  c.linear_y, c.linear_z,
                                          c.angular_x, c.angular_y, c.angular_z};
    for (std::size_t k = 0; k < values.size(); ++k) {
      RequireFinite(values[k], "command", i, kCommandColumns[k]);
      if (k) out.push_back(',');
      AppendDouble(out, values[k]);
    }
    out.push_back('\n');
  }
  return out;
}

std::string FormatTriggerCsv(const std::vector<TerrainTrigger>& triggers) {
  std::string out = "Time,Scene\n";
  for (std::size_t i = 0; i < triggers.size(); ++i) {
    const TerrainTrigger& t = triggers[i];
    RequireFinite(t.time, "trigger", i, "Time");
    if (t.scene.empty() || t.scene.find_first_of(",\r\n") != std::string::npos || Trim(t.scene) != t.scene) {
      throw Error("trigger row " + std::to_string(i) + " scene " + Quote(t.scene) +
                  " cannot be written (empty, surrounding spaces, ',' or a line break)");
    }
    AppendDouble(out, t.time);
    out.push_back(',');
    out.append(t.scene);
    out.push_back('\n');
  }
  return out;
}

DrivingLog ReadDrivingLog(const fs::path& run_dir, LoadReport* report, const CommandLimits& limits) {
  std::error_code ec;
  if (!fs::is_directory(run_dir, ec)) {
    throw InputError(run_dir.string(), 0, "", fs::exists(run_dir, ec) ? "not a directory" : "run folder not found");
  }
  DrivingLog log;
  fs::path normalized = fs::weakly_canonical(run_dir, ec);
  if (ec) normalized = run_dir.lexically_normal();
  log.name = (normalized.has_filename() ? normalized : normalized.parent_path()).filename().string();

  const fs::path odom_path = run_dir / kOdomFileName;
  const fs::path command_path = run_dir / kCommandFileName;
  const fs::path trigger_path = run_dir / kTriggerFileName;
  // Streamed: the file's text is never held whole, only the parsed rows.
  RequireFile(odom_path);
  RequireFile(command_path);
  Validate(limits);
  const std::string odom_file = odom_path.string();
  const std::string command_file = command_path.string();
  const std::string trigger_file = trigger_path.string();
  log.odom.reserve(RowEstimate(odom_path, 100));
  ParseCsvFile(odom_path, kOdomColumns, true, OdomRowParser(log.odom, odom_file));
  log.commands.reserve(RowEstimate(command_path, 50));
  ParseCsvFile(command_path, kCommandColumns, true, CommandRowParser(log.commands, command_file, limits));
  const bool has_triggers = fs::exists(trigger_path, ec);
  if (has_triggers) ParseCsvFile(trigger_path, kTriggerColumns, false, TriggerRowParser(log.triggers, trigger_file));

  if (report != nullptr) {
    report->run_dir = run_dir;
    report->odom_rows = log.odom.size();
    report->command_rows = log.commands.size();
    report->trigger_rows = log.triggers.size();
    report->has_triggers = has_triggers;
  }
  return log;
}

void WriteDrivingLog(const fs::path& run_dir, const DrivingLog& log) {
  // Format everything first so that bad content fails before any file is touched.
  const std::string odom = FormatOdomCsv(log.odom);
  const std::string commands = FormatCommandCsv(log.commands);
  const std::string triggers = log.triggers.empty() ? std::string() : FormatTriggerCsv(log.triggers);
  WriteFileAtomically(run_dir / kOdomFileName, odom);
  WriteFileAtomically(run_dir / kCommandFileName, commands);
  const fs::path trigger_path = run_dir / kTriggerFileName;
  if (!log.triggers.empty()) {
    WriteFileAtomically(trigger_path, triggers);
  } else {
    std::error_code ec;
    fs::remove(trigger_path, ec);
    if (ec) throw IoError("cannot remove stale " + trigger_path.string() + ": " + ec.message());
  }
}

}  // namespace terrafe::data
