#include "terrafe/experiments/timelapse.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>

#include <fmt/format.h>

#include "terrafe/core/error.h"
#include "terrafe/core/file_io.h"
#include "terrafe/core/options.h"
#include "terrafe/experiments/datasets.h"
#include "terrafe/experiments/kstep_eval.h"
#include "terrafe/experiments/one_step_eval.h"
#include "terrafe/experiments/plotting.h"
#include "terrafe/models/checkpoint.h"
#include "terrafe/sim/simulator.h"
#include "terrafe/sim/terrain.h"
#include "terrafe/train/checkpoint_io.h"

namespace terrafe::experiments {
namespace fs = std::filesystem;

bool TimelapseOptions::IsValid(std::string* error) const {
  OptionsChecker check("TimelapseOptions");
  check.Require(!scene.empty(), "scene", "''", "must name a scene");
  check.Require(std::isfinite(horizon_s) && horizon_s > 0.0, "horizon_s", horizon_s, "must be > 0");
  check.Require(snapshots >= 1, "snapshots", snapshots, "must be >= 1");
  check.Require(std::isfinite(snapshot_every_s) && snapshot_every_s > 0.0, "snapshot_every_s", snapshot_every_s,
                "must be > 0");
  check.Require(example_transitions >= 1, "example_transitions", example_transitions, "must be >= 1");
  check.Require(std::isfinite(ridge_lambda) && ridge_lambda > 0.0, "ridge_lambda", ridge_lambda, "must be finite and > 0");
  return check.Finish(error);
}

TimelapseResult ComputeRolloutTimelapse(const std::vector<models::BasisSet>& models,
                                        const std::vector<std::string>& labels,
                                        const std::vector<data::TransitionSet>& sets, const TimelapseOptions& options) {
  Validate(options);
  if (models.empty()) throw std::invalid_argument("timelapse: no models");
  if (!labels.empty() && labels.size() != models.size()) {
    throw std::invalid_argument(fmt::format("timelapse: {} labels for {} models", labels.size(), models.size()));
  }
  std::vector<const data::TransitionSet*> scene_sets;
  std::vector<double> dts;
  for (const auto& set : sets) {
    if (set.scene != options.scene) continue;
    scene_sets.push_back(&set);
    for (const auto& t : set.transitions) dts.push_back(t.dt);
  }
  if (scene_sets.empty() || dts.empty()) throw Error("timelapse: no transitions of scene '" + options.scene + "' in the data");
  std::nth_element(dts.begin(), dts.begin() + static_cast<std::ptrdiff_t>(dts.size() / 2), dts.end());

  TimelapseResult result;
  result.scene = options.scene;
  result.nominal_dt = dts[dts.size() / 2];
  result.horizon_steps = std::max(1, static_cast<int>(std::lround(options.horizon_s / result.nominal_dt)));
  result.every_steps = std::max(1, static_cast<int>(std::lround(options.snapshot_every_s / result.nominal_dt)));
  result.window_steps = (options.snapshots - 1) * result.every_steps + result.horizon_steps;
  result.example_transitions = options.example_transitions;
  const auto n = static_cast<std::size_t>(options.example_transitions);
  const auto span = static_cast<std::size_t>(result.window_steps);

  // The fastest turn: max over windows of the mean |vx|·|wz| (prefix sums per segment).
  const data::TransitionSet* best_set = nullptr;
  double best = -1.0;
  std::size_t longest = 0;
  for (const auto* set : scene_sets) {
    longest = std::max(longest, set->size());
    if (set->size() < n + span) continue;
    std::vector<double> prefix(set->size() + 1, 0.0);
    for (std::size_t i = 0; i < set->size(); ++i) {
      const auto& x = set->transitions[i].state;
      prefix[i + 1] = prefix[i] + std::abs(x[kVx]) * std::abs(x[kWz]);
    }
    for (std::size_t start = n; start + span <= set->size(); ++start) {
      const double score = (prefix[start + span] - prefix[start]) / static_cast<double>(span);
      if (score > best) {
        best = score;
        best_set = set;
        result.window_start = start;
      }
    }
  }
  if (best_set == nullptr) {
    throw Error(fmt::format("timelapse: scene '{}' has no segment with {} transitions ({} example_transitions + {} "
                            "steps of snapshots and horizon); the longest of its {} segments has {}",
                            options.scene, n + span, n, span, scene_sets.size(), longest));
  }
  result.source = best_set->source;
  result.score = best;
  const LogWindow window{best_set, result.window_start};
  result.logged = LoggedStates(window, result.window_steps);
  for (std::size_t i = 0; i < span; ++i) {
    const auto& x = best_set->transitions[result.window_start + i].state;
    result.mean_speed += std::abs(x[kVx]) / static_cast<double>(span);
    result.mean_abs_yaw_rate += std::abs(x[kWz]) / static_cast<double>(span);
  }
  result.start_time = best_set->transitions[result.window_start].time;
  result.end_time = result.start_time;
  for (std::size_t i = 0; i < span; ++i) result.end_time += best_set->transitions[result.window_start + i].dt;

  std::vector<LogWindow> windows;
  std::vector<std::vector<data::Transition>> examples;
  for (int s = 0; s < options.snapshots; ++s) {
    const std::size_t index = result.window_start + static_cast<std::size_t>(s * result.every_steps);
    const auto& t = best_set->transitions;
    result.snapshots.push_back({t[index].time, index, t[index].state});
    windows.push_back({best_set, index});
    examples.emplace_back(t.begin() + static_cast<std::ptrdiff_t>(index - n), t.begin() + static_cast<std::ptrdiff_t>(index));
  }
  for (std::size_t m = 0; m < models.size(); ++m) {
    TimelapseModel out;
    out.label = labels.empty() ? "model" + std::to_string(m) : labels[m];
    const auto alphas = FitWindowCoefficients(models[m], examples, options.ridge_lambda);
    out.predicted = RolloutOverLog(models[m], alphas, windows, result.horizon_steps);
    for (std::size_t s = 0; s < windows.size(); ++s) {
      const StateArray& p = out.predicted[s].back();
      const StateArray& x = result.logged[s * static_cast<std::size_t>(result.every_steps) +
                                          static_cast<std::size_t>(result.horizon_steps)];
      const double e = std::hypot(p[kPx] - x[kPx], p[kPy] - x[kPy]);
      out.final_position_error_m.push_back(std::isfinite(e) ? e : std::numeric_limits<double>::infinity());
    }
    result.models.push_back(std::move(out));
  }
  return result;
}

std::string FormatTimelapseSummary(const TimelapseResult& result) {
  std::ostringstream out;
  out << fmt::format("{}: fastest turn in {} at t = {:.1f}-{:.1f} s (mean |vx| {:.2f} m/s, mean |wz| {:.2f} rad/s); "
                     "{}-step rollouts every {} steps\n",
                     result.scene, result.source, result.start_time, result.end_time, result.mean_speed,
                     result.mean_abs_yaw_rate, result.horizon_steps, result.every_steps);
  out << fmt::format("  {:<12}", "position error at horizon (m): t =");
  for (const auto& s : result.snapshots) out << fmt::format(" {:>8.1f}", s.time);
  out << "\n";
  for (const auto& m : result.models) {
    out << fmt::format("  {:<12}", m.label) << std::string(22, ' ');
    for (double e : m.final_position_error_m) out << fmt::format(" {:>8.3f}", e);
    out << "\n";
  }
  return out.str();
}

bool PlotRolloutTimelapse(const TimelapseResult& result, const fs::path& png, std::string* error) {
  if (result.models.empty() || result.logged.empty()) {
    if (error) *error = "timelapse plot: nothing to plot";
    return false;
  }
  fs::path dat_path = png, gp_path = png;
  dat_path.replace_extension(".dat");
  gp_path.replace_extension(".gp");
  // Blocks: 0 logged path (x y time), 1 snapshot starts (x y time), then one per model and
  // snapshot (x y step).
  std::ostringstream dat;
  double xmin = std::numeric_limits<double>::infinity(), xmax = -xmin, ymin = xmin, ymax = -xmin;
  auto extend = [&](const StateArray& x) {
    if (!std::isfinite(x[kPx]) || !std::isfinite(x[kPy])) return;
    xmin = std::min(xmin, x[kPx]);
    xmax = std::max(xmax, x[kPx]);
    ymin = std::min(ymin, x[kPy]);
    ymax = std::max(ymax, x[kPy]);
  };
  dat << "# logged path: x_m y_m\n";
  for (const auto& x : result.logged) {
    dat << fmt::format("{:.6f} {:.6f}\n", x[kPx], x[kPy]);
    extend(x);
  }
  std::vector<std::string> labels;
  for (const auto& m : result.models) {
    if (std::find(labels.begin(), labels.end(), m.label) == labels.end()) labels.push_back(m.label);
  }
  // In each panel, a time label goes on the side of the path where fewer of that panel's
  // predicted points are near it.
  const double path_size = std::max({xmax - xmin, ymax - ymin, 1.0});
  const double offset = 0.055 * path_size;
  auto crowding = [&](const std::string& label, double x, double y) {
    int count = 0;
    for (const auto& m : result.models) {
      if (m.label != label) continue;
      for (const auto& rollout : m.predicted) {
        for (const auto& p : rollout) count += std::hypot(p[kPx] - x, p[kPy] - y) < offset;
      }
    }
    return count;
  };
  dat << "\n\n# snapshot starts: x_m y_m time_s, then label_x_m label_y_m per panel\n";
  for (const auto& s : result.snapshots) {
    const double x = s.start[kPx], y = s.start[kPy];
    dat << fmt::format("{:.6f} {:.6f} {:.3f}", x, y, s.time);
    const double nx = -std::sin(s.start[kPsi]) * offset, ny = std::cos(s.start[kPsi]) * offset;  // left normal
    for (const auto& label : labels) {
      const double side = crowding(label, x + nx, y + ny) <= crowding(label, x - nx, y - ny) ? 1.0 : -1.0;
      dat << fmt::format(" {:.6f} {:.6f}", x + side * nx, y + side * ny);
    }
    dat << "\n";
  }
  dat << "\n\n";
  int block = 2;
  std::vector<std::vector<int>> blocks_of_model;
  for (const auto& m : result.models) {
    std::vector<int> blocks;
    for (std::size_t s = 0; s < m.predicted.size(); ++s) {
      dat << "# " << m.label << " snapshot " << s << ": x_m y_m\n";
      for (const auto& x : m.predicted[s]) {
        if (!std::isfinite(x[kPx])) break;
        dat << fmt::format("{:.6f} {:.6f}\n", x[kPx], x[kPy]);
      }
      dat << "\n\n";
      blocks.push_back(block++);
    }
    blocks_of_model.push_back(blocks);
  }
  WriteFileAtomically(dat_path, dat.str());
  // The axes show the logged path with a margin; a prediction running far off is clipped.
  const double cx = 0.5 * (xmin + xmax), cy = 0.5 * (ymin + ymax), half = 0.5 * path_size * 1.35;

  const std::vector<std::string> colors{"#1565c0", "#c62828", "#2e7d32", "#6a1b9a", "#ef6c00"};
  const int cols = static_cast<int>(labels.size());
  std::string role = PaperSceneRole(result.scene);
  std::replace(role.begin(), role.end(), '_', ' ');
  std::ostringstream gp;
  gp << "# terrafe rollout timelapse: gnuplot " << gp_path.filename().string() << "\n"
     << fmt::format("set terminal pngcairo size {},{} font 'DejaVu Sans,11'\n", 80 + 520 * cols, 600)
     << "set output " << GnuplotQuote(png) << "\n"
     << fmt::format("set multiplot layout 1,{} title \"{} ({}): fastest turn, t = {:.1f}-{:.1f} s, mean speed {:.2f} "
                    "m/s, mean |yaw rate| {:.2f} rad/s\\n{:.1f} s open-loop rollouts on the logged commands every "
                    "{:.1f} s (FE coefficients from the {} preceding transitions)\" noenhanced\n",
                    cols, result.scene, role, result.start_time, result.end_time, result.mean_speed,
                    result.mean_abs_yaw_rate, result.horizon_steps * result.nominal_dt,
                    result.every_steps * result.nominal_dt, result.example_transitions)
     << "set size ratio -1\nset grid\nset key top left box opaque font ',9'\n"
     << "set xlabel 'x (m, world)'\nset ylabel 'y (m, world)'\n"
     << fmt::format("set xrange [{:.3f}:{:.3f}]\nset yrange [{:.3f}:{:.3f}]\n", cx - half, cx + half, cy - half,
                    cy + half);
  const std::string d = GnuplotQuote(dat_path);
  for (int l = 0; l < cols; ++l) {
    const std::string& label = labels[static_cast<std::size_t>(l)];
    const std::string& color = colors[static_cast<std::size_t>(l) % colors.size()];
    double worst = 0.0, sum = 0.0;
    int count = 0;
    for (const auto& m : result.models) {
      if (m.label != label) continue;
      for (double e : m.final_position_error_m) {
        worst = std::max(worst, e);
        sum += e;
        ++count;
      }
    }
    const long models_with_label = std::count_if(result.models.begin(), result.models.end(),
                                                 [&](const TimelapseModel& m) { return m.label == label; });
    gp << fmt::format("set title \"{} ({} model{})\\nposition error after {:.1f} s: mean {:.2f} m, max {:.2f} m\" "
                      "noenhanced\n",
                      label, models_with_label, models_with_label == 1 ? "" : "s",
                      result.horizon_steps * result.nominal_dt, count ? sum / count : 0.0, worst)
       << "plot ";
    // Predictions first, the log on top of them.
    bool first = true;
    for (std::size_t m = 0; m < result.models.size(); ++m) {
      if (result.models[m].label != label) continue;
      for (int b : blocks_of_model[m]) {
        gp << (first ? "" : ", \\\n     ") << d << " index " << b << " using 1:2 with lines lw 1.6 lc rgb '"
           << color << "' " << (first ? "title '" + label + " predicted' noenhanced" : "notitle");
        gp << ", \\\n     " << d << " index " << b << " every ::" << result.horizon_steps << "::" << result.horizon_steps
           << " using 1:2 with points pt 6 ps 0.9 lc rgb '" << color << "' notitle";
        first = false;
      }
    }
    gp << ", \\\n     " << d << " index 0 using 1:2 with lines lw 2 lc rgb 'black' title 'logged path', \\\n     " << d
       << " index 1 using 1:2 with points pt 7 ps 1.1 lc rgb 'black' title 'rollout starts', \\\n     " << d
       << fmt::format(" index 1 using {}:{}:(sprintf('+%.0f s', $3 - {:.3f})) with labels center "
                      "font ',9' tc rgb '#444444' notitle",
                      4 + 2 * l, 5 + 2 * l, result.start_time);
    gp << "\n";
  }
  gp << "unset multiplot\n";
  return WriteAndRenderGnuplot(gp_path, gp.str(), error);
}

bool PlotRolloutTimelapse(const std::vector<fs::path>& checkpoint_dirs, const std::vector<std::string>& labels,
                          const std::vector<data::TransitionSet>& sets, const TimelapseOptions& options,
                          const fs::path& png, std::string* error) {
  std::vector<models::BasisSet> models;
  std::vector<std::string> names = labels;
  for (const auto& dir : checkpoint_dirs) {
    models.push_back(train::LoadCheckpoint(ResolveCheckpointDir(dir)).bases);
    if (labels.empty()) names.push_back((dir.has_filename() ? dir : dir.parent_path()).filename().string());
  }
  const TimelapseResult result = ComputeRolloutTimelapse(models, names, sets, options);
  return PlotRolloutTimelapse(result, png, error);
}

DrivingLog SimulateFastTurnLog(const std::string& scene) {
  constexpr double kCommandPeriod = 0.1, kOdomPeriod = 0.02, kSlalomS = 12.0, kTurnS = 10.0;
  constexpr double kPi = 3.14159265358979323846;
  sim::Simulator simulator(sim::SimulatorOptions{}, sim::SceneTerrain(scene), scene);
  simulator.Reset(State{});
  DrivingLog log;
  log.name = "fast-turn-" + scene;
  auto record_odometry = [&] {
    const State& x = simulator.state();
    const double t = simulator.time();
    log.odom.push_back({t, t, x.px, x.py, x.psi, x.vx, x.vy, x.wz});
  };
  record_odometry();
  const int commands = static_cast<int>(std::lround((kSlalomS + kTurnS) / kCommandPeriod));
  const int odom_per_command = static_cast<int>(std::lround(kCommandPeriod / kOdomPeriod));
  for (int c = 0; c < commands; ++c) {
    const double t = c * kCommandPeriod;
    Command u;
    if (t < kSlalomS) {
      u.v = 1.0 + 3.5 * t / kSlalomS;
      u.w = 0.8 * std::sin(2.0 * kPi * t / 3.0);
    } else {
      u.v = 4.5;
      u.w = 1.0;
    }
    CommandSample command;
    command.time = t;
    command.linear_x = u.v;
    command.angular_z = u.w;
    log.commands.push_back(command);
    for (int k = 0; k < odom_per_command; ++k) {
      simulator.Step(u, kOdomPeriod);
      record_odometry();
    }
  }
  return log;
}

}  // namespace terrafe::experiments
