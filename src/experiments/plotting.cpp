#include "terrafe/experiments/plotting.h"

#include <algorithm>
#include <array>
#include <cstdio>
#include <map>
#include <sstream>

#include <fmt/format.h>

#include "terrafe/core/error.h"
#include "terrafe/core/file_io.h"
#include "terrafe/experiments/datasets.h"
#include "terrafe/train/metrics_csv.h"

namespace terrafe::experiments {
namespace fs = std::filesystem;

void RunGnuplot(const fs::path& script) {
  const std::string command = "gnuplot '" + script.string() + "' 2>&1";
  FILE* pipe = ::popen(command.c_str(), "r");
  if (pipe == nullptr) throw Error("cannot run gnuplot for " + script.string());
  std::string output;
  std::array<char, 256> buffer{};
  while (std::fgets(buffer.data(), buffer.size(), pipe) != nullptr) output += buffer.data();
  const int status = ::pclose(pipe);
  if (status != 0) {
    throw Error("gnuplot failed on " + script.string() + " (is gnuplot installed? scripts/install-deps installs it): " +
                output.substr(0, 500));
  }
}

namespace {

struct Metrics {
  std::vector<long> steps;
  std::map<std::string, std::vector<double>> role_mse;  // role -> value per step
};

Metrics ReadRunMetrics(const fs::path& run_dir) {
  const fs::path path = run_dir / "metrics.csv";
  const train::MetricsCsv csv = train::ReadMetricsCsv(path);
  if (csv.columns.empty()) throw InputError(path.string(), 1, "", "empty metrics file");
  Metrics metrics;
  for (std::size_t r = 0; r < csv.rows.size(); ++r) {
    const auto& values = csv.rows[r];
    if (values.size() != csv.columns.size()) {
      throw InputError(path.string(), csv.line_numbers[r], "", "wrong number of fields");
    }
    metrics.steps.push_back(static_cast<long>(values[0]));
    std::map<std::string, std::pair<double, int>> sums;
    for (std::size_t c = 3; c < csv.columns.size(); ++c) {
      const std::string scene = csv.columns[c].substr(4);  // "mse_<scene>"
      auto& [sum, count] = sums[PaperSceneRole(scene)];
      sum += values[c];
      ++count;
    }
    for (const auto& [role, sc] : sums) metrics.role_mse[role].push_back(sc.first / sc.second);
  }
  return metrics;
}

}  // namespace

void PlotTrainingCurves(const std::vector<fs::path>& run_dirs, const std::vector<std::string>& labels,
                        const fs::path& png) {
  if (run_dirs.empty()) throw std::invalid_argument("no training runs to plot");
  std::vector<std::string> unique_labels;
  std::map<std::string, std::vector<Metrics>> by_label;
  for (std::size_t i = 0; i < run_dirs.size(); ++i) {
    const std::string label = i < labels.size() ? labels[i] : run_dirs[i].filename().string();
    if (!by_label.count(label)) unique_labels.push_back(label);
    by_label[label].push_back(ReadRunMetrics(run_dirs[i]));
  }
  const std::vector<std::pair<std::string, std::string>> panels{
      {"in_distribution", "in-distribution (test splits)"},
      {"interpolation", "interpolation (scene5)"},
      {"extrapolation", "extrapolation (scene1, ice)"}};
  // Data: one gnuplot index block per (panel, label): step median min max.
  std::ostringstream dat;
  int block = 0;
  std::map<std::pair<std::string, std::string>, int> block_of;
  for (const auto& [role, title] : panels) {
    for (const auto& label : unique_labels) {
      const auto& runs = by_label[label];
      dat << "# " << role << " " << label << "\n";
      const std::size_t rows = std::min_element(runs.begin(), runs.end(), [](const Metrics& a, const Metrics& b) {
                                 return a.steps.size() < b.steps.size();
                               })->steps.size();
      bool any = false;
      for (std::size_t r = 0; r < rows; ++r) {
        std::vector<double> values;
        for (const auto& m : runs) {
          const auto it = m.role_mse.find(role);
          if (it != m.role_mse.end() && r < it->second.size()) values.push_back(it->second[r]);
        }
        if (values.empty()) continue;
        any = true;
        std::sort(values.begin(), values.end());
        const std::size_t n = values.size();
        const double median = n % 2 ? values[n / 2] : 0.5 * (values[n / 2 - 1] + values[n / 2]);
        dat << runs[0].steps[r] << " " << median << " " << values.front() << " " << values.back() << "\n";
      }
      if (!any) dat << "nan nan nan nan\n";
      dat << "\n\n";
      block_of[{role, label}] = block++;
    }
  }
  fs::path dat_path = png, gp_path = png;
  dat_path.replace_extension(".dat");
  gp_path.replace_extension(".gp");
  WriteFileAtomically(dat_path, dat.str());
  const std::vector<std::string> colors{"#1565c0", "#c62828", "#2e7d32", "#6a1b9a", "#ef6c00"};
  std::ostringstream gp;
  gp << "# terrafe training curves: gnuplot " << gp_path.filename().string() << "\n"
     << "set terminal pngcairo size 1500,460 font 'DejaVu Sans,11'\n"
     << "set output '" << png.string() << "'\n"
     << "set multiplot layout 1,3 title 'One-step MSE during training: median over seeds, band = min-max'\n"
     << "set logscale y\nset format y '%.0e'\nset grid\nset key top right\n"
     << "set xlabel 'training step'\nset ylabel 'one-step MSE (raw units)'\n";
  for (const auto& [role, title] : panels) {
    gp << "set title '" << title << "'\nplot ";
    for (std::size_t l = 0; l < unique_labels.size(); ++l) {
      const int b = block_of[{role, unique_labels[l]}];
      const std::string& color = colors[l % colors.size()];
      gp << (l ? ", \\\n     " : "") << "'" << dat_path.string() << "' index " << b
         << " using 1:3:4 with filledcurves fs transparent solid 0.2 noborder lc rgb '" << color << "' notitle, \\\n     '"
         << dat_path.string() << "' index " << b << " using 1:2 with lines lw 2 lc rgb '" << color << "' title '"
         << unique_labels[l] << " (" << by_label[unique_labels[l]].size() << ")'";
    }
    gp << "\n";
  }
  gp << "unset multiplot\n";
  WriteFileAtomically(gp_path, gp.str());
  RunGnuplot(gp_path);
}

}  // namespace terrafe::experiments
