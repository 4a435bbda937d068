#include "terrafe/experiments/plotting.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <map>
#include <sstream>

#include <fmt/format.h>

#include "terrafe/core/error.h"
#include "terrafe/core/file_io.h"
#include "terrafe/core/statistics.h"
#include "terrafe/experiments/datasets.h"
#include "terrafe/experiments/subprocess.h"
#include "terrafe/train/metrics_csv.h"

namespace terrafe::experiments {
namespace fs = std::filesystem;

void RunGnuplot(const fs::path& script) {
  const ProcessResult run = RunProcess({"gnuplot", script.string()});
  if (!run.started) {
    throw Error("cannot run gnuplot for " + script.string() + " (" + run.start_error +
                "; scripts/install-deps installs it)");
  }
  if (run.exit_code != 0) {
    throw Error("gnuplot failed on " + script.string() + " (exit status " + std::to_string(run.exit_code) +
                "): " + run.output.substr(0, 500));
  }
}

std::string GnuplotQuote(const std::string& text) {
  if (text.find_first_of("\n\r") != std::string::npos) {
    throw Error("gnuplot script: '" + text + "' holds a line break");
  }
  std::string quoted = "'";
  for (const char c : text) quoted += c == '\'' ? std::string("''") : std::string(1, c);
  return quoted + "'";
}

bool AnyFinite(const std::vector<double>& values) {
  return std::any_of(values.begin(), values.end(), [](double v) { return std::isfinite(v); });
}

bool WriteAndRenderGnuplot(const fs::path& script, const std::string& script_text, std::string* error) {
  WriteFileAtomically(script, script_text);
  try {
    RunGnuplot(script);
  } catch (const Error& e) {
    if (error) *error = e.what();
    return false;
  }
  return true;
}

namespace {

struct Metrics {
  std::vector<long> steps;
  std::map<std::string, std::vector<double>> role_mse;  // role -> value per step
};

// A metrics column's scene is in-distribution only if the run was trained on it (its
// data.json); runs without one fall back to the paper's scene names.
std::string MetricsRole(const std::string& scene, const TrainingProvenance* provenance) {
  if (provenance == nullptr) return PaperSceneRole(scene);
  const auto& trained = provenance->train_scenes;
  if (std::find(trained.begin(), trained.end(), scene) != trained.end()) return "in_distribution";
  const std::string role = PaperSceneRole(scene);
  return role == "in_distribution" ? "heldout" : role;
}

// The evaluation columns of a run's metrics.csv ("mse_<scene>"), each with its role for this
// run; no columns and no steps for an empty file. Throws InputError for a row with the
// wrong number of fields.
struct RunColumns {
  fs::path path;
  bool has_header = false;
  std::vector<long> steps;
  std::vector<std::string> scenes, roles;  // per column
  std::vector<std::vector<double>> mse;    // [column][row]
};

RunColumns ReadRunColumns(const fs::path& run_dir) {
  RunColumns run;
  run.path = run_dir / "metrics.csv";
  TrainingProvenance provenance;
  const bool has_provenance = ReadTrainingProvenance(run_dir, &provenance);
  const train::MetricsCsv csv = train::ReadMetricsCsv(run.path);
  run.has_header = !csv.columns.empty();
  for (std::size_t c = 3; c < csv.columns.size(); ++c) {
    run.scenes.push_back(csv.columns[c].substr(4));
    run.roles.push_back(MetricsRole(run.scenes.back(), has_provenance ? &provenance : nullptr));
  }
  run.mse.resize(run.scenes.size());
  for (std::size_t r = 0; r < csv.rows.size(); ++r) {
    const auto& values = csv.rows[r];
    if (values.size() != csv.columns.size()) {
      throw InputError(run.path.string(), csv.line_numbers[r], "", "wrong number of fields");
    }
    run.steps.push_back(static_cast<long>(values[0]));
    for (std::size_t c = 0; c < run.scenes.size(); ++c) run.mse[c].push_back(values[c + 3]);
  }
  return run;
}

// Per role, the mean over its scenes at every step.
std::map<std::string, std::vector<double>> RoleMeans(const RunColumns& run) {
  std::map<std::string, std::vector<double>> means;
  for (std::size_t r = 0; r < run.steps.size(); ++r) {
    std::map<std::string, std::pair<double, int>> sums;
    for (std::size_t c = 0; c < run.scenes.size(); ++c) {
      auto& [sum, count] = sums[run.roles[c]];
      sum += run.mse[c][r];
      ++count;
    }
    for (const auto& [role, sc] : sums) means[role].push_back(sc.first / sc.second);
  }
  return means;
}

Metrics ReadRunMetrics(const fs::path& run_dir) {
  const RunColumns run = ReadRunColumns(run_dir);
  if (!run.has_header) throw InputError(run.path.string(), 1, "", "empty metrics file");
  return {run.steps, RoleMeans(run)};
}

}  // namespace

std::string FormatHeldOutDuringTraining(const std::vector<fs::path>& run_dirs) {
  std::ostringstream md;
  md << "| run | scene (role) | lowest MSE (step) | final MSE (step) | final / lowest |\n|---|---|---|---|---|\n";
  auto row = [&](const std::string& run, const std::string& what, const std::vector<long>& steps,
                 const std::vector<double>& values) {
    std::size_t best = values.size();
    for (std::size_t r = 0; r < values.size(); ++r) {
      if (std::isfinite(values[r]) && (best == values.size() || values[r] < values[best])) best = r;
    }
    if (best == values.size()) {
      md << "| " << run << " | " << what << " | n/a | n/a | n/a |\n";
      return;
    }
    const double last = values.back();
    md << fmt::format("| {} | {} | {:.3e} ({}) | {:.3e} ({}) | {:.2f} |\n", run, what, values[best], steps[best], last,
                      steps.back(), last / values[best]);
  };
  for (const auto& dir : run_dirs) {
    const RunColumns columns = ReadRunColumns(dir);
    if (columns.steps.empty()) continue;
    const std::string run = dir.filename().string();
    for (std::size_t c = 0; c < columns.scenes.size(); ++c) {
      if (columns.roles[c] != "in_distribution") {
        row(run, columns.scenes[c] + " (" + columns.roles[c] + ")", columns.steps, columns.mse[c]);
      }
    }
    const auto trained = std::count(columns.roles.begin(), columns.roles.end(), "in_distribution");
    if (trained > 0) {
      row(run, "training scenes (mean of " + std::to_string(trained) + ")", columns.steps,
          RoleMeans(columns).at("in_distribution"));
    }
  }
  return md.str();
}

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
  // One panel per role that some run has a finite value for.
  std::vector<std::pair<std::string, std::string>> panels;
  for (const auto& [role, title] : std::vector<std::pair<std::string, std::string>>{
           {"in_distribution", "in-distribution (test splits)"},
           {"interpolation", "interpolation (scene5)"},
           {"extrapolation", "extrapolation (scene1, ice)"},
           {"heldout", "held out (never trained on)"}}) {
    bool finite = false;
    for (const auto& [label, runs] : by_label) {
      for (const auto& m : runs) {
        const auto it = m.role_mse.find(role);
        finite = finite || (it != m.role_mse.end() && AnyFinite(it->second));
      }
    }
    if (finite) panels.emplace_back(role, title);
  }
  if (panels.empty()) {
    throw Error("training curves " + png.string() + ": no finite data to plot (metrics.csv of " +
                run_dirs.front().string() + " has no finite evaluation MSE)");
  }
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
        const double median = MedianOfSorted(values);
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
     << fmt::format("set terminal pngcairo size {},460 font 'DejaVu Sans,11'\n", 500 * panels.size())
     << "set output " << GnuplotQuote(png) << "\n"
     << "set multiplot layout 1," << panels.size() << " title 'One-step MSE during training: median over seeds, band = min-max'\n"
     << "set logscale y\nset format y '%.0e'\nset grid\nset key top right\n"
     << "set xlabel 'training step'\nset ylabel 'one-step MSE (raw units)'\n";
  for (const auto& [role, title] : panels) {
    gp << "set title '" << title << "'\nplot ";
    for (std::size_t l = 0; l < unique_labels.size(); ++l) {
      const int b = block_of[{role, unique_labels[l]}];
      const std::string& color = colors[l % colors.size()];
      gp << (l ? ", \\\n     " : "") << GnuplotQuote(dat_path) << " index " << b
         << " using 1:3:4 with filledcurves fs transparent solid 0.2 noborder lc rgb '" << color << "' notitle, \\\n     "
         << GnuplotQuote(dat_path) << " index " << b << " using 1:2 with lines lw 2 lc rgb '" << color << "' title "
         << GnuplotQuote(unique_labels[l] + " (" + std::to_string(by_label[unique_labels[l]].size()) + ")");
    }
    gp << "\n";
  }
  gp << "unset multiplot\n";
  WriteFileAtomically(gp_path, gp.str());
  RunGnuplot(gp_path);
}

namespace {

// Iciness θ of the paper's scenes (DESIGN.md); -1 for any other scene.
double SceneIciness(const std::string& scene) {
  static const std::map<std::string, double> theta{{"scene0", 0.0},   {"scene6", 0.25},  {"scene7", 0.5},
                                                   {"scene2", 0.75},  {"scene5", 0.812}, {"scene3", 0.875},
                                                   {"scene4", 0.939}, {"scene1", 1.0}};
  const auto it = theta.find(scene);
  return it == theta.end() ? -1.0 : it->second;
}

std::string ShortRole(const std::string& role) {
  if (role == "in_distribution") return "in-dist.";
  if (role == "interpolation") return "interp.";
  if (role == "extrapolation") return "extrap.";
  if (role == "heldout") return "held out";
  return role;
}

std::vector<std::string> SplitCsvLine(const std::string& line) {
  std::vector<std::string> fields;
  std::string field;
  std::istringstream in(line);
  while (std::getline(in, field, ',')) fields.push_back(field);
  if (!line.empty() && line.back() == ',') fields.emplace_back();
  return fields;
}

double ParseNumber(const std::string& text, const fs::path& path, std::size_t line, const std::string& field) {
  try {
    std::size_t used = 0;
    const double value = std::stod(text, &used);
    if (used != text.size()) throw std::invalid_argument(text);
    return value;
  } catch (const std::exception&) {
    throw InputError(path.string(), line, field, "not a number: '" + text + "'");
  }
}

}  // namespace

OneStepSummary ReadOneStepSummaryCsv(const fs::path& path) {
  std::istringstream in(ReadFile(path));
  std::string line;
  if (!std::getline(in, line)) throw InputError(path.string(), 1, "", "empty file");
  if (!line.empty() && line.back() == '\r') line.pop_back();
  const auto header = SplitCsvLine(line);
  if (header.size() < 3 || header[0] != "scene" || header[1] != "role") {
    throw InputError(path.string(), 1, "", "expected a header 'scene,role,...' (terrafe eval output)");
  }
  const bool is_table = header[2] == "queries";
  const std::size_t first = is_table ? 3 : 2;
  if (!is_table && (header.size() - 2) % 3 != 0) {
    throw InputError(path.string(), 1, "", "a summary needs median_<L>,min_<L>,max_<L> triples after scene,role");
  }
  OneStepTable table;
  OneStepSummary summary;
  for (std::size_t c = first; c < header.size(); ++c) {
    if (is_table) {
      if (header[c].rfind("mse_", 0) != 0) throw InputError(path.string(), 1, header[c], "expected mse_<model>");
      table.models.push_back(header[c].substr(4));
    } else {
      const std::size_t l = (c - 2) / 3;
      const char* prefix = (c - 2) % 3 == 0 ? "median_" : (c - 2) % 3 == 1 ? "min_" : "max_";
      if (header[c].rfind(prefix, 0) != 0) {
        throw InputError(path.string(), 1, header[c], std::string("expected ") + prefix + "<label>");
      }
      const std::string label = header[c].substr(std::string(prefix).size());
      if ((c - 2) % 3 == 0) {
        summary.labels.push_back(label);
      } else if (label != summary.labels[l]) {
        throw InputError(path.string(), 1, header[c], "label differs from its median_ column '" + summary.labels[l] + "'");
      }
    }
  }
  std::size_t line_number = 1;
  while (std::getline(in, line)) {
    ++line_number;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty()) continue;
    const auto fields = SplitCsvLine(line);
    if (fields.size() != header.size()) {
      throw InputError(path.string(), line_number, "",
                       fmt::format("{} fields, the header has {}", fields.size(), header.size()));
    }
    std::vector<double> values;
    for (std::size_t c = first; c < fields.size(); ++c) values.push_back(ParseNumber(fields[c], path, line_number, header[c]));
    if (is_table) {
      table.scenes.push_back(fields[0]);
      table.roles.push_back(fields[1]);
      table.num_queries.push_back(static_cast<long>(ParseNumber(fields[2], path, line_number, "queries")));
      table.mse.push_back(values);
    } else {
      summary.scenes.push_back(fields[0]);
      summary.roles.push_back(fields[1]);
      std::vector<double> med, lo, hi;
      for (std::size_t l = 0; l < summary.labels.size(); ++l) {
        med.push_back(values[3 * l]);
        lo.push_back(values[3 * l + 1]);
        hi.push_back(values[3 * l + 2]);
      }
      summary.median.push_back(med);
      summary.min.push_back(lo);
      summary.max.push_back(hi);
    }
  }
  if (!is_table) return summary;  // runs per label are not recorded in a summary file
  return SummarizeByLabel(table);
}

void PlotErrorPerScene(const OneStepSummary& summary, const fs::path& png) {
  if (summary.scenes.empty() || summary.labels.empty()) throw Error("error-per-scene plot: no scenes or labels to plot");
  bool finite = false;
  for (const auto& row : summary.median) finite = finite || AnyFinite(row);
  if (!finite) throw Error("error-per-scene plot " + png.string() + ": no finite data to plot (every MSE is NaN)");
  // Scenes by iciness (pavement → ice), other scenes after them by name.
  std::vector<std::size_t> order(summary.scenes.size());
  for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) {
    const double ta = SceneIciness(summary.scenes[a]), tb = SceneIciness(summary.scenes[b]);
    if ((ta < 0) != (tb < 0)) return tb < 0;
    if (ta != tb) return ta < tb;
    return summary.scenes[a] < summary.scenes[b];
  });
  const std::size_t num_labels = summary.labels.size();
  const double spread = 0.5;
  std::ostringstream dat;
  for (std::size_t l = 0; l < num_labels; ++l) {
    const double offset = num_labels > 1 ? spread * (static_cast<double>(l) / static_cast<double>(num_labels - 1) - 0.5) : 0.0;
    dat << "# " << summary.labels[l] << ": x median min max scene\n";
    for (std::size_t x = 0; x < order.size(); ++x) {
      const std::size_t s = order[x];
      dat << fmt::format("{:.4g} {:.9g} {:.9g} {:.9g} {}\n", static_cast<double>(x) + offset, summary.median[s][l],
                         summary.min[s][l], summary.max[s][l], summary.scenes[s]);
    }
    dat << "\n\n";
  }
  fs::path dat_path = png, gp_path = png;
  dat_path.replace_extension(".dat");
  gp_path.replace_extension(".gp");
  WriteFileAtomically(dat_path, dat.str());
  std::ostringstream tics;
  for (std::size_t x = 0; x < order.size(); ++x) {
    const std::size_t s = order[x];
    const double theta = SceneIciness(summary.scenes[s]);
    std::string tic = summary.scenes[s];
    if (theta >= 0) tic += fmt::format("\\nθ = {:.3g}", theta);
    tic += "\\n(" + ShortRole(s < summary.roles.size() ? summary.roles[s] : "") + ")";
    tics << (x ? ", " : "") << "\"" << tic << "\" " << x;
  }
  const std::vector<std::string> colors{"#1565c0", "#c62828", "#2e7d32", "#6a1b9a", "#ef6c00"};
  const std::vector<int> point_types{7, 5, 9, 11, 13};
  std::ostringstream gp;
  gp << "# terrafe one-step error per scene: gnuplot " << gp_path.filename().string() << "\n"
     << fmt::format("set terminal pngcairo size {},520 font 'DejaVu Sans,11'\n", std::max(700, 110 * static_cast<int>(order.size()) + 200))
     << "set output " << GnuplotQuote(png) << "\n"
     << "set title 'One-step MSE per scene: median over models sharing a label, bars = min-max'\n"
     << "set logscale y\nset format y '10^{%T}'\nset mytics 10\nset grid ytics mytics lw 0.5\n"
     << "set key outside right top\nset bmargin 7\n"
     << "set xtics (" << tics.str() << ") noenhanced\n"
     << fmt::format("set xrange [-0.6:{:.1f}]\n", static_cast<double>(order.size()) - 0.4)
     << "set xlabel 'scene, ordered by iciness θ (pavement → ice)' offset 0,-2.2\n"
     << "set ylabel 'one-step MSE (raw units)'\nplot ";
  for (std::size_t l = 0; l < num_labels; ++l) {
    const std::string& color = colors[l % colors.size()];
    std::string title = summary.labels[l];
    if (l < summary.runs.size() && summary.runs[l] > 0) title += fmt::format(" ({} models)", summary.runs[l]);
    gp << (l ? ", \\\n     " : "") << GnuplotQuote(dat_path) << " index " << l
       << " using 1:2 with lines lw 1 dt 2 lc rgb '" << color << "' notitle, \\\n     " << GnuplotQuote(dat_path)
       << " index " << l << " using 1:2:3:4 with yerrorbars pt " << point_types[l % point_types.size()]
       << " ps 1.3 lw 1.5 lc rgb '" << color << "' title " << GnuplotQuote(title) << " noenhanced";
  }
  gp << "\n";
  WriteFileAtomically(gp_path, gp.str());
  RunGnuplot(gp_path);
}

}  // namespace terrafe::experiments
