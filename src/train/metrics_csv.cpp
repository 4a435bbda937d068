#include "terrafe/train/metrics_csv.h"

#include <sstream>
#include <stdexcept>

#include "terrafe/core/error.h"
#include "terrafe/core/file_io.h"

namespace terrafe::train {

MetricsCsv ReadMetricsCsv(const std::filesystem::path& path) {
  std::istringstream in(ReadFile(path));
  MetricsCsv csv;
  std::string line, cell;
  if (!std::getline(in, line)) return csv;
  for (std::stringstream header(line); std::getline(header, cell, ',');) csv.columns.push_back(cell);
  std::size_t line_number = 1;
  while (std::getline(in, line)) {
    ++line_number;
    std::vector<double> values;
    for (std::stringstream fields(line); std::getline(fields, cell, ',');) {
      try {
        values.push_back(std::stod(cell));
      } catch (const std::exception&) {
        const std::size_t c = values.size();
        throw InputError(path.string(), line_number, c < csv.columns.size() ? csv.columns[c] : "",
                         "not a number: '" + cell + "'");
      }
    }
    csv.rows.push_back(std::move(values));
    csv.line_numbers.push_back(line_number);
  }
  return csv;
}

}  // namespace terrafe::train
