#pragma once
// metrics.csv of a training run (written by Train): a header
// "step,wall_s,train_loss,mse_<set>..." and one numeric row per evaluation.

#include <cstddef>
#include <filesystem>
#include <string>
#include <vector>

namespace terrafe::train {

struct MetricsCsv {
  std::vector<std::string> columns;        // empty for an empty file
  std::vector<std::vector<double>> rows;   // as many values as the line had; callers check
  std::vector<std::size_t> line_numbers;   // 1-based line of each row
};

// Throws IoError when the file cannot be read and InputError (file, line, column) for
// a cell that is not a number.
MetricsCsv ReadMetricsCsv(const std::filesystem::path& path);

}  // namespace terrafe::train
