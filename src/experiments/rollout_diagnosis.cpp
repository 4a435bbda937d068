#include "terrafe/experiments/rollout_diagnosis.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>

#include <Eigen/Eigenvalues>
#include <fmt/format.h>

#include "terrafe/core/body_frame.h"
#include "terrafe/core/file_io.h"
#include "terrafe/core/options.h"
#include "terrafe/core/statistics.h"
#include "terrafe/experiments/datasets.h"
#include "terrafe/experiments/plotting.h"
#include "terrafe/models/function_encoder.h"
#include "terrafe/models/rollout.h"
#include "terrafe/models/transition_batch.h"

namespace terrafe::experiments {
namespace fs = std::filesystem;

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// |error| of each component at every step of every window (+inf once diverged).
ComponentErrors Errors(const std::vector<std::vector<StateArray>>& predicted, const std::vector<LogWindow>& windows,
                       int steps) {
  ComponentErrors out;
  std::vector<std::vector<double>> columns(5, std::vector<double>(windows.size()));
  for (int k = 1; k <= steps; ++k) {
    for (std::size_t w = 0; w < windows.size(); ++w) {
      const auto logged = LoggedStates(windows[w], k).back();
      const auto& p = predicted[w][static_cast<std::size_t>(k)];
      const bool bad = !std::isfinite(p[kPx]);
      columns[0][w] = bad ? kInf : std::hypot(p[kPx] - logged[kPx], p[kPy] - logged[kPy]);
      columns[1][w] = bad ? kInf : std::abs(std::remainder(p[kPsi] - logged[kPsi], 2.0 * M_PI));
      columns[2][w] = bad ? kInf : std::abs(p[kVx] - logged[kVx]);
      columns[3][w] = bad ? kInf : std::abs(p[kVy] - logged[kVy]);
      columns[4][w] = bad ? kInf : std::abs(p[kWz] - logged[kWz]);
    }
    out.px_py.push_back(Median(columns[0]));
    out.psi.push_back(Median(columns[1]));
    out.vx.push_back(Median(columns[2]));
    out.vy.push_back(Median(columns[3]));
    out.wz.push_back(Median(columns[4]));
  }
  // Poses integrated from velocities: the rollout's, and the log's own.
  std::vector<std::vector<double>> from_velocity(static_cast<std::size_t>(steps)),
      logged_twist(static_cast<std::size_t>(steps));
  for (std::size_t w = 0; w < windows.size(); ++w) {
    const auto logged = LoggedStates(windows[w], steps);
    StateArray own = predicted[w][0], from_log = logged[0];
    for (int k = 1; k <= steps; ++k) {
      const double dt = windows[w].set->transitions[windows[w].start + static_cast<std::size_t>(k - 1)].dt;
      own = WithTwistIntegratedPose(own, predicted[w][static_cast<std::size_t>(k)], dt);
      from_log = WithTwistIntegratedPose(from_log, logged[static_cast<std::size_t>(k)], dt);
      const auto& truth = logged[static_cast<std::size_t>(k)];
      from_velocity[static_cast<std::size_t>(k - 1)].push_back(
          std::isfinite(own[kPx]) ? std::hypot(own[kPx] - truth[kPx], own[kPy] - truth[kPy]) : kInf);
      logged_twist[static_cast<std::size_t>(k - 1)].push_back(std::hypot(from_log[kPx] - truth[kPx], from_log[kPy] - truth[kPy]));
    }
  }
  for (int k = 0; k < steps; ++k) {
    out.position_from_velocity.push_back(Median(from_velocity[static_cast<std::size_t>(k)]));
    out.logged_twist_position.push_back(Median(logged_twist[static_cast<std::size_t>(k)]));
  }
  return out;
}

VelocityStability Stability(const models::BasisSet& model, const std::vector<Eigen::VectorXd>& alphas,
                            const std::vector<std::vector<StateArray>>& predicted, const std::vector<LogWindow>& windows,
                            int steps) {
  constexpr int kEvery = 10;
  constexpr double kStep = 1e-3;  // m/s, rad/s: the bases run in float
  constexpr int kVelocity[3] = {kVx, kVy, kWz};
  struct Sample {
    std::size_t window;
    int step;
  };
  std::vector<Sample> samples;
  for (std::size_t w = 0; w < windows.size(); ++w) {
    for (int t = 0; t < steps; t += kEvery) {
      if (models::HasDiverged(predicted[w][static_cast<std::size_t>(t)])) break;
      samples.push_back({w, t});
    }
  }
  VelocityStability out;
  out.samples = static_cast<long>(samples.size());
  if (samples.empty()) return out;
  // Six one-step rollouts per sample: ±kStep on vx, vy, wz.
  std::vector<StateArray> start;
  Eigen::MatrixXd coefficients(static_cast<Eigen::Index>(6 * samples.size()), model.num_bases());
  for (std::size_t i = 0; i < samples.size(); ++i) {
    const StateArray x = ModelFrameState(predicted[samples[i].window][static_cast<std::size_t>(samples[i].step)]);
    for (int d = 0; d < 3; ++d) {
      for (double sign : {1.0, -1.0}) {
        StateArray p = x;
        p[kVelocity[d]] += sign * kStep;
        coefficients.row(static_cast<Eigen::Index>(start.size())) = alphas[samples[i].window].transpose();
        start.push_back(p);
      }
    }
  }
  const auto paths = models::Rollout(model, start, coefficients, std::vector<int>(start.size(), 1),
                                     [&](std::size_t row, int) {
                                       const Sample& s = samples[row / 6];
                                       const auto& t = windows[s.window].set->transitions[windows[s.window].start +
                                                                                          static_cast<std::size_t>(s.step)];
                                       return models::RolloutStepInput{t.command, t.dt};
                                     });
  std::vector<double> radii;
  for (std::size_t i = 0; i < samples.size(); ++i) {
    Eigen::Matrix3d jacobian;
    bool finite = true;
    for (int d = 0; d < 3; ++d) {
      const auto& plus = paths.states[6 * i + 2 * static_cast<std::size_t>(d)][1];
      const auto& minus = paths.states[6 * i + 2 * static_cast<std::size_t>(d) + 1][1];
      for (int r = 0; r < 3; ++r) jacobian(r, d) = (plus[kVelocity[r]] - minus[kVelocity[r]]) / (2.0 * kStep);
      finite = finite && !models::HasDiverged(plus) && !models::HasDiverged(minus);
    }
    if (!finite) continue;
    radii.push_back(Eigen::EigenSolver<Eigen::Matrix3d>(jacobian, false).eigenvalues().cwiseAbs().maxCoeff());
  }
  out.samples = static_cast<long>(radii.size());
  if (radii.empty()) return out;
  out.radius_median = Median(radii);
  out.radius_p90 = Quantile(radii, 0.9);
  out.radius_max = *std::max_element(radii.begin(), radii.end());
  out.expanding_fraction =
      static_cast<double>(std::count_if(radii.begin(), radii.end(), [](double r) { return r > 1.0; })) /
      static_cast<double>(radii.size());
  return out;
}

// A constant-command "log" from rest: the rollout reads only commands and dt.
data::TransitionSet ConstantCommand(double v, double w, int steps, double dt) {
  data::TransitionSet set;
  set.source = fmt::format("constant v={} w={}", v, w);
  for (int i = 0; i < steps; ++i) {
    data::Transition t;
    t.time = i * dt;
    t.command = {v, w};
    t.dt = dt;
    set.transitions.push_back(t);
  }
  return set;
}

int StepAt(double seconds, double dt, int horizon) {
  return std::clamp(static_cast<int>(std::lround(seconds / dt)), 1, horizon);
}

}  // namespace

RolloutDiagnosis DiagnoseRollouts(const std::vector<models::BasisSet>& models, const std::vector<std::string>& labels,
                                  const std::vector<data::TransitionSet>& sets, const KStepOptions& options) {
  Validate(options);
  RolloutDiagnosis out;
  out.options = options;
  const int h = options.horizon_steps;
  double dt_sum = 0.0;
  long dt_count = 0;
  for (const auto& scene : options.scenes) {
    const auto draws = DrawKStepRollouts(sets, scene, options, 0);
    std::vector<LogWindow> windows;
    std::vector<std::vector<data::Transition>> examples;
    for (const auto& d : draws) {
      windows.push_back(d.window);
      examples.push_back(d.examples);
      for (int k = 0; k < h; ++k) dt_sum += d.window.set->transitions[d.window.start + static_cast<std::size_t>(k)].dt, ++dt_count;
    }
    double logged_max_speed = 0.0;
    for (const auto& set : sets) {
      if (set.scene != scene) continue;
      for (const auto& t : set.transitions) logged_max_speed = std::max(logged_max_speed, std::abs(t.state[kVx]));
    }
    for (std::size_t m = 0; m < models.size(); ++m) {
      const auto& model = models[m];
      ModelDiagnosis d;
      d.label = labels.empty() ? "model" + std::to_string(m) : labels[m];
      d.scene = scene;
      d.logged_max_speed = logged_max_speed;
      d.is_fe = model.config().kind == models::ModelKind::kFunctionEncoder;
      const auto alphas = FitWindowCoefficients(model, examples, options.ridge_lambda);
      const auto predicted = RolloutOverLog(model, alphas, windows, h);
      d.errors = Errors(predicted, windows, h);
      d.stability = Stability(model, alphas, predicted, windows, h);
      // Speed regions: the window's mean logged |v|.
      const double dt = dt_count > 0 ? dt_sum / static_cast<double>(dt_count) : 0.1;
      const int k5 = StepAt(5.0, dt, h);
      const std::vector<std::pair<double, double>> bins{{0.0, 0.5}, {0.5, 1.5}, {1.5, 3.0}, {3.0, kInf}};
      for (const auto& [low, high] : bins) {
        SpeedBin bin{low, high, 0, kNaN};
        std::vector<double> errors;
        for (std::size_t w = 0; w < windows.size(); ++w) {
          const auto logged = LoggedStates(windows[w], h);
          double speed = 0.0;
          for (const auto& x : logged) speed += std::hypot(x[kVx], x[kVy]) / static_cast<double>(logged.size());
          if (speed < low || speed >= high) continue;
          const auto& p = predicted[w][static_cast<std::size_t>(k5)];
          errors.push_back(std::isfinite(p[kPx]) ? std::hypot(p[kPx] - logged[static_cast<std::size_t>(k5)][kPx],
                                                              p[kPy] - logged[static_cast<std::size_t>(k5)][kPy])
                                                 : kInf);
        }
        bin.windows = static_cast<long>(errors.size());
        bin.position_at_5s = Median(errors);
        d.speed_bins.push_back(bin);
      }
      Eigen::VectorXd median_alpha = Eigen::VectorXd::Ones(model.num_bases());
      if (d.is_fe) {
        std::vector<double> norms, cancellation, condition;
        const int k = model.num_bases();
        std::vector<std::vector<double>> per_basis(static_cast<std::size_t>(k));
        for (std::size_t w = 0; w < windows.size(); ++w) {
          const auto& a = alphas[w];
          norms.push_back(a.norm());
          cancellation.push_back(a.lpNorm<1>() / std::max(std::abs(a.sum()), 1e-12));
          for (int j = 0; j < k; ++j) per_basis[static_cast<std::size_t>(j)].push_back(a[j]);
          const auto system = models::BuildCoefficientSystem(
              models::EvaluateBases(model, models::ToModelBatch(examples[w])), models::TargetBatch(examples[w]));
          Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(system.gram +
                                                             options.ridge_lambda * Eigen::MatrixXd::Identity(k, k));
          condition.push_back(eig.eigenvalues().maxCoeff() / eig.eigenvalues().minCoeff());
        }
        d.alpha_norm_median = Median(norms);
        d.alpha_norm_p90 = Quantile(norms, 0.9);
        d.alpha_norm_max = *std::max_element(norms.begin(), norms.end());
        d.cancellation_median = Median(cancellation);
        d.condition_median = Median(condition);
        d.condition_p90 = Quantile(condition, 0.9);
        for (int j = 0; j < k; ++j) median_alpha[j] = Median(per_basis[static_cast<std::size_t>(j)]);
      }
      // Single bases (FE) and the median α (NODE: its network) over the windows and the grid.
      std::vector<std::pair<std::string, Eigen::VectorXd>> probes;
      if (d.is_fe) {
        for (int j = 0; j < model.num_bases(); ++j) {
          probes.emplace_back("basis " + std::to_string(j), Eigen::VectorXd::Unit(model.num_bases(), j));
        }
      }
      probes.emplace_back(d.is_fe ? "median α" : "network", median_alpha);
      const double grid_dt = 0.1;
      const int grid_steps = 100;
      std::vector<data::TransitionSet> grid;
      for (double v : {-1.0, 0.0, 1.0, 2.0, 4.0}) {
        for (double w : {-2.0, 0.0, 2.0}) grid.push_back(ConstantCommand(v, w, grid_steps, grid_dt));
      }
      std::vector<LogWindow> grid_windows;
      for (const auto& set : grid) grid_windows.push_back({&set, 0});
      for (const auto& [what, alpha] : probes) {
        BasisProbe probe;
        probe.what = what;
        const auto rolled = RolloutOverLog(model, std::vector<Eigen::VectorXd>(windows.size(), alpha), windows, h);
        std::vector<double> final_errors;
        for (std::size_t w = 0; w < windows.size(); ++w) {
          const auto& p = rolled[w].back();
          const auto logged = LoggedStates(windows[w], h).back();
          if (!std::isfinite(p[kPx])) {
            ++probe.diverged;
            final_errors.push_back(kInf);
          } else {
            final_errors.push_back(std::hypot(p[kPx] - logged[kPx], p[kPy] - logged[kPy]));
          }
        }
        probe.position_at_horizon = Median(final_errors);
        const auto grid_rolled =
            RolloutOverLog(model, std::vector<Eigen::VectorXd>(grid_windows.size(), alpha), grid_windows, grid_steps);
        probe.grid_size = static_cast<int>(grid_windows.size());
        for (const auto& rollout : grid_rolled) {
          bool diverged = false;
          for (const auto& x : rollout) {
            if (!std::isfinite(x[kVx])) {
              diverged = true;
              break;
            }
            probe.max_abs_vx = std::max(probe.max_abs_vx, std::abs(x[kVx]));
            probe.max_abs_wz = std::max(probe.max_abs_wz, std::abs(x[kWz]));
          }
          probe.grid_diverged += diverged;
        }
        d.probes.push_back(probe);
      }
      out.models.push_back(std::move(d));
    }
  }
  if (dt_count > 0) out.nominal_dt = dt_sum / static_cast<double>(dt_count);
  std::stable_sort(out.models.begin(), out.models.end(),
                   [&](const ModelDiagnosis& a, const ModelDiagnosis& b) {
                     auto index = [&](const std::string& l) {
                       return std::find_if(labels.begin(), labels.end(), [&](const auto& x) { return x == l; }) -
                              labels.begin();
                     };
                     return index(a.label) < index(b.label);
                   });
  return out;
}

std::string FormatRolloutDiagnosis(const RolloutDiagnosis& diagnosis) {
  const int h = diagnosis.options.horizon_steps;
  const double dt = diagnosis.nominal_dt;
  std::vector<int> steps;
  for (double t : {1.0, 5.0, 10.0}) {
    const int k = StepAt(t, dt, h);
    if (std::find(steps.begin(), steps.end(), k) == steps.end()) steps.push_back(k);
  }
  auto num = [](double v) { return std::isfinite(v) ? fmt::format("{:.3g}", v) : std::string(std::isnan(v) ? "-" : "inf"); };
  std::ostringstream out;
  out << fmt::format("# Where the rollouts go wrong\n\n{} windows per scene (k-step draw 0, {} examples, {}), horizon {} "
                     "steps ({:.1f} s).\n",
                     diagnosis.options.rollouts_per_model, diagnosis.options.example_transitions,
                     ToString(diagnosis.options.examples), h, h * dt);
  out << "\n## Median absolute error per component\n\nPosition from its velocities: the pose integrated (trapezoid) "
         "from the rollout's own velocities; logged twist: the pose integrated from the logged velocities (no model: "
         "how far the log's twist and pose disagree).\n\n| label | scene | t (s) | position (m) | position from its "
         "velocities (m) | logged twist (m) | heading (rad) | vx (m/s) | vy (m/s) | wz (rad/s) |\n"
         "|---|---|---|---|---|---|---|---|---|---|\n";
  for (const auto& m : diagnosis.models) {
    for (int k : steps) {
      const auto i = static_cast<std::size_t>(k - 1);
      out << fmt::format("| {} | {} | {:.1f} | {} | {} | {} | {} | {} | {} | {} |\n", m.label, m.scene, k * dt,
                         num(m.errors.px_py[i]), num(m.errors.position_from_velocity[i]),
                         num(m.errors.logged_twist_position[i]), num(m.errors.psi[i]), num(m.errors.vx[i]),
                         num(m.errors.vy[i]), num(m.errors.wz[i]));
    }
  }
  out << "\n## Local stability of the velocity dynamics\n\nSpectral radius ρ of the one-step Jacobian "
         "∂(vx, vy, wz)ₜ₊₁/∂(vx, vy, wz)ₜ of the combined model along the rollouts (every 10th step); ρ > 1 expands "
         "velocity errors.\n\n| label | scene | samples | ρ median | ρ 90 % | ρ max | ρ > 1 |\n|---|---|---|---|---|---|---|\n";
  for (const auto& m : diagnosis.models) {
    const auto& s = m.stability;
    out << fmt::format("| {} | {} | {} | {} | {} | {} | {:.1f} % |\n", m.label, m.scene, s.samples, num(s.radius_median),
                       num(s.radius_p90), num(s.radius_max), 100.0 * s.expanding_fraction);
  }
  out << "\n## Position error at 5 s by the window's mean speed\n\n| label | scene |";
  if (!diagnosis.models.empty()) {
    for (const auto& b : diagnosis.models.front().speed_bins) {
      out << (std::isfinite(b.high) ? fmt::format(" {:.1f}-{:.1f} m/s |", b.low, b.high) : fmt::format(" ≥ {:.1f} m/s |", b.low));
    }
    out << "\n|---|---|";
    for (std::size_t i = 0; i < diagnosis.models.front().speed_bins.size(); ++i) out << "---|";
    out << "\n";
  }
  for (const auto& m : diagnosis.models) {
    out << "| " << m.label << " | " << m.scene << " |";
    for (const auto& b : m.speed_bins) out << fmt::format(" {} (n={}) |", num(b.position_at_5s), b.windows);
    out << "\n";
  }
  out << "\n## FE coefficients of the windows' ridge fits\n\n| label | scene | ‖α‖₂ median | ‖α‖₂ 90 % | ‖α‖₂ max | "
         "‖α‖₁/|Σα| median | cond(G+λI) median | cond 90 % |\n|---|---|---|---|---|---|---|---|\n";
  for (const auto& m : diagnosis.models) {
    if (!m.is_fe) continue;
    out << fmt::format("| {} | {} | {} | {} | {} | {} | {} | {} |\n", m.label, m.scene, num(m.alpha_norm_median),
                       num(m.alpha_norm_p90), num(m.alpha_norm_max), num(m.cancellation_median), num(m.condition_median),
                       num(m.condition_p90));
  }
  out << "\n## Single bases and the median α\n\nOver the windows (diverged, median position error at the horizon) and "
         "from rest under constant commands v ∈ {-1, 0, 1, 2, 4} m/s × w ∈ {-2, 0, 2} rad/s for 10 s (largest |vx|, "
         "|wz| reached; diverged); the scene's logged |vx| reaches the value in the last column.\n\n"
         "| label | scene | rollout | diverged | position at horizon (m) | grid max |vx| | grid max |wz| | grid diverged "
         "| logged max |vx| |\n|---|---|---|---|---|---|---|---|---|\n";
  for (const auto& m : diagnosis.models) {
    for (const auto& p : m.probes) {
      out << fmt::format("| {} | {} | {} | {} | {} | {} | {} | {}/{} | {} |\n", m.label, m.scene, p.what, p.diverged,
                         num(p.position_at_horizon), num(p.max_abs_vx), num(p.max_abs_wz), p.grid_diverged, p.grid_size,
                         num(m.logged_max_speed));
    }
  }
  return out.str();
}

bool WriteRolloutDiagnosis(const fs::path& out_dir, const RolloutDiagnosis& diagnosis, std::string* error) {
  fs::create_directories(out_dir);
  WriteFileAtomically(out_dir / "diagnosis.md", FormatRolloutDiagnosis(diagnosis));
  const std::vector<std::pair<std::string, std::vector<double> ComponentErrors::*>> components{
      {"position_m", &ComponentErrors::px_py}, {"heading_rad", &ComponentErrors::psi}, {"vx_mps", &ComponentErrors::vx},
      {"vy_mps", &ComponentErrors::vy},        {"wz_radps", &ComponentErrors::wz},
      {"position_from_velocity_m", &ComponentErrors::position_from_velocity},
      {"logged_twist_position_m", &ComponentErrors::logged_twist_position}};
  std::ostringstream csv, dat;
  csv << "label,scene,step,time_s,component,median_abs_error\n";
  auto finite = [](double v) { return std::isfinite(v) ? fmt::format("{:.9g}", v) : std::string("NaN"); };
  for (const auto& m : diagnosis.models) {
    for (const auto& [name, member] : components) {
      const auto& values = m.errors.*member;
      dat << "# " << m.label << " " << m.scene << " " << name << "\n";
      for (std::size_t k = 0; k < values.size(); ++k) {
        const double t = static_cast<double>(k + 1) * diagnosis.nominal_dt;
        csv << fmt::format("{},{},{},{:.4f},{},{}\n", m.label, m.scene, k + 1, t, name, finite(values[k]));
        dat << fmt::format("{:.4f} {}\n", t, finite(values[k]));
      }
      dat << "\n\n";
    }
  }
  WriteFileAtomically(out_dir / "diagnosis_components.csv", csv.str());
  const fs::path dat_path = out_dir / "diagnosis_components.dat";
  WriteFileAtomically(dat_path, dat.str());
  const std::vector<std::string> colors{"#1565c0", "#c62828", "#2e7d32", "#6a1b9a", "#ef6c00", "#00838f", "#5d4037"};
  std::ostringstream gp;
  gp << "set terminal pngcairo size 2000,800 font 'DejaVu Sans,10'\nset output "
     << GnuplotQuote((out_dir / "diagnosis_components.png").string()) << "\n"
     << "set multiplot layout 2,4 title 'Median absolute error per state component of open-loop rollouts'\n"
     << "set logscale y\nset grid\nset key top left font ',8'\nset xlabel 'prediction horizon (s)'\n";
  for (std::size_t c = 0; c < components.size(); ++c) {
    gp << "set title '" << components[c].first << "' noenhanced\nplot ";
    for (std::size_t i = 0; i < diagnosis.models.size(); ++i) {
      const auto& m = diagnosis.models[i];
      gp << (i ? ", \\\n     " : "") << GnuplotQuote(dat_path.string()) << " index " << i * components.size() + c
         << " using 1:2 with lines lw 2 lc rgb '" << colors[i % colors.size()] << "'"
         << (i / colors.size() % 2 ? " dt 2" : "") << " title '" << m.label << " " << m.scene << "' noenhanced";
    }
    gp << "\n";
  }
  gp << "unset multiplot\n";
  return WriteAndRenderGnuplot(out_dir / "diagnosis_components.gp", gp.str(), error);
}

}  // namespace terrafe::experiments
