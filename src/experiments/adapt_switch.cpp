#include "terrafe/experiments/adapt_switch.h"
#include "terrafe/experiments/plotting.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <iostream>
#include <sstream>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "terrafe/core/error.h"
#include "terrafe/core/file_io.h"
#include "terrafe/core/options.h"
#include "terrafe/data/log_io.h"
#include "terrafe/data/preprocess.h"
#include "terrafe/experiments/adapt_curve.h"
#include "terrafe/experiments/one_step_eval.h"
#include "terrafe/models/checkpoint.h"
#include "terrafe/train/checkpoint_io.h"

namespace terrafe::experiments {
namespace fs = std::filesystem;

std::vector<SwitchMethod> DefaultSwitchMethods() {
  std::vector<SwitchMethod> methods;
  SwitchMethod fixed;
  fixed.name = "fixed";
  fixed.fixed = true;
  methods.push_back(fixed);

  SwitchMethod window;
  window.name = "window-20";
  window.options.method = adapt::EstimatorMethod::kSlidingWindow;
  window.options.window_size = 20;
  methods.push_back(window);

  SwitchMethod rls;
  rls.name = "rls-0.95";
  rls.options.method = adapt::EstimatorMethod::kRecursive;
  rls.options.forgetting = 0.95;
  methods.push_back(rls);

  SwitchMethod rls_cd = rls;
  rls_cd.name = "rls-0.98+cd";
  rls_cd.options.forgetting = 0.98;
  rls_cd.options.change_detection.enabled = true;
  methods.push_back(rls_cd);

  SwitchMethod window_cd = window;
  window_cd.name = "window-50+cd";
  window_cd.options.window_size = 50;
  window_cd.options.change_detection.enabled = true;
  methods.push_back(window_cd);
  return methods;
}

bool SwitchExperimentOptions::IsValid(std::string* error) const {
  OptionsChecker check("SwitchExperimentOptions");
  check.Require(settle_s >= 0.0, "settle_s", settle_s, "must be >= 0");
  check.Require(smoothing_s > 0.0, "smoothing_s", smoothing_s, "must be > 0");
  check.Require(recovery_factor > 1.0, "recovery_factor", recovery_factor, "must be > 1");
  check.Require(ridge_lambda > 0.0, "ridge_lambda", ridge_lambda, "must be > 0");
  check.Require(!methods.empty(), "methods", "[]", "must not be empty");
  for (const auto& m : methods) {
    std::string e;
    const bool ok = m.options.IsValid(&e);
    check.Require(ok, "methods[" + m.name + "].options", "{...}", e);
  }
  return check.Finish(error);
}

train::TrainerOptions DefaultSwitchTrainerOptions() {
  train::TrainerOptions o;
  o.model = models::ModelConfig::PaperFunctionEncoder();
  o.model.hidden = {64, 64};
  o.steps = 2000;
  o.functions_per_batch = 4;
  o.example_points = 50;
  o.query_points = 150;
  o.eval_every = 250;
  o.checkpoint_every = 500;
  o.eval_examples = 50;
  o.num_threads = 2;
  return o;
}

std::vector<train::SceneData> SwitchTrainingFunctions(const std::vector<data::TransitionSet>& sets,
                                                      double train_until_s) {
  std::vector<train::SceneData> functions;
  for (const auto& set : sets) {
    if (set.empty() || set.transitions.back().time + set.transitions.back().dt > train_until_s + 1e-6) continue;
    train::SceneData d;
    d.scene = fmt::format("{}@{:.0f}s", set.scene.empty() ? "unlabelled" : set.scene, set.start_time);
    d.train = set.transitions;
    // The in-distribution score is on the segment's last fifth (a chain, not a random split).
    d.test.assign(set.transitions.end() - static_cast<long>(set.size() / 5), set.transitions.end());
    if (d.test.empty()) d.test = d.train;
    functions.push_back(std::move(d));
  }
  return functions;
}

namespace {

double MeanOver(const std::vector<double>& time, const std::vector<double>& error, double from, double to) {
  double sum = 0.0;
  long count = 0;
  for (std::size_t i = 0; i < time.size(); ++i) {
    if (time[i] >= from && time[i] < to) {
      sum += error[i];
      ++count;
    }
  }
  return count > 0 ? sum / static_cast<double>(count) : std::numeric_limits<double>::quiet_NaN();
}

double MeanOver(const SwitchTrace& trace, double from, double to) { return MeanOver(trace.time, trace.error, from, to); }

}  // namespace

RecoveryLevels MeasureRecovery(const std::vector<double>& time, const std::vector<double>& error, double start,
                               double end, const SwitchExperimentOptions& options) {
  RecoveryLevels r;
  r.settled = MeanOver(time, error, start + options.settle_s, end);
  r.recovery_s = std::numeric_limits<double>::infinity();
  for (std::size_t i = 0; i < time.size(); ++i) {
    const double t = time[i];
    if (t < start || t >= end) continue;
    if (t < start + 2.0) r.peak = std::max(r.peak, error[i]);
    if (std::isinf(r.recovery_s) && MeanOver(time, error, t, t + options.smoothing_s) <= options.recovery_factor * r.settled) {
      r.recovery_s = t - start;
    }
  }
  return r;
}

std::vector<SwitchPoint> FindSwitches(const std::vector<data::TransitionSet>& sets,
                                      const SwitchExperimentOptions& options) {
  std::vector<SwitchPoint> switches;
  if (sets.empty()) return switches;
  for (std::size_t i = 1; i < sets.size(); ++i) {
    if (sets[i].scene != sets[i - 1].scene && sets[i].start_time >= options.train_until_s - 0.5) {
      switches.push_back({sets[i].start_time, 0.0, sets[i].scene, {}});
    }
  }
  const double log_end = sets.back().end_time;
  for (std::size_t w = 0; w < switches.size(); ++w) {
    auto& s = switches[w];
    s.end = w + 1 < switches.size() ? switches[w + 1].time : log_end;
    const double length = s.end - s.time;
    if (length < options.settle_s + options.smoothing_s) {
      s.not_measurable = fmt::format("{:.1f} s to the {}, shorter than settle {:.1f} s + smoothing {:.1f} s", length,
                                     w + 1 < switches.size() ? "next switch" : "end of the log", options.settle_s,
                                     options.smoothing_s);
      continue;
    }
    bool settled_data = false;
    for (const auto& set : sets) {
      for (const auto& t : set.transitions) settled_data = settled_data || (t.time >= s.time + options.settle_s && t.time < s.end);
    }
    if (!settled_data) {
      s.not_measurable = fmt::format("no transition in [{:.1f}, {:.1f}) s to settle on", s.time + options.settle_s, s.end);
    }
  }
  return switches;
}

void CheckSwitchLogMeasurable(const std::vector<data::TransitionSet>& sets, const SwitchExperimentOptions& options) {
  if (sets.empty()) throw Error("adapt-switch: not measurable: the log gave no transitions");
  double first_end = std::numeric_limits<double>::infinity();
  long train = 0;
  for (const auto& set : sets) {
    if (set.empty()) continue;
    const double end = set.transitions.back().time + set.transitions.back().dt;
    first_end = std::min(first_end, end);
    if (end <= options.train_until_s + 1e-6) train += static_cast<long>(set.size());
  }
  if (train == 0) {
    throw Error(fmt::format("adapt-switch: not measurable: no segment ends by --train-until {:.1f} s (the first ends "
                            "at {:.1f} s), so there is nothing to train the log's FE on",
                            options.train_until_s, first_end));
  }
  const auto switches = FindSwitches(sets, options);
  if (switches.empty()) {
    std::vector<std::string> all;
    for (std::size_t i = 1; i < sets.size(); ++i) {
      if (sets[i].scene != sets[i - 1].scene) all.push_back(fmt::format("{:.1f} s", sets[i].start_time));
    }
    throw Error(fmt::format("adapt-switch: not measurable: no terrain switch at or after --train-until {:.1f} s "
                            "(the log ends at {:.1f} s; its switches: {})",
                            options.train_until_s, sets.back().end_time,
                            all.empty() ? std::string("none") : fmt::format("{}", fmt::join(all, ", "))));
  }
  std::vector<std::string> reasons;
  for (const auto& s : switches) {
    if (s.not_measurable.empty()) return;
    reasons.push_back(fmt::format("{:.1f} s: {}", s.time, s.not_measurable));
  }
  throw Error(fmt::format("adapt-switch: not measurable: no switch after --train-until {:.1f} s can settle ({})",
                          options.train_until_s, fmt::join(reasons, "; ")));
}

SwitchExperimentResult RunSwitchExperiment(const std::vector<NamedBases>& bases,
                                           const std::vector<data::TransitionSet>& sets,
                                           const SwitchExperimentOptions& options) {
  Validate(options);
  CheckSwitchLogMeasurable(sets, options);
  SwitchExperimentResult result;
  const std::vector<SwitchPoint> switches = FindSwitches(sets, options);
  for (const auto& s : switches) result.switch_times.push_back(s.time);
  const double log_end = sets.back().end_time;
  std::vector<data::TransitionSet> training_sets;
  for (const auto& set : sets) {
    if (!set.empty() && set.transitions.back().time + set.transitions.back().dt <= options.train_until_s + 1e-6) {
      training_sets.push_back(set);
      result.train_transitions += static_cast<long>(set.size());
    } else {
      for (const auto& t : set.transitions) result.eval_transitions += t.time >= options.train_until_s;
    }
  }
  if (training_sets.empty()) throw std::invalid_argument("adapt-switch: no segment ends before train_until_s");

  for (const auto& named : bases) {
    const Eigen::VectorXd prior = adapt::MeanTerrainCoefficients(*named.bases, training_sets, options.ridge_lambda);
    std::vector<adapt::RegressionSample> samples;
    std::vector<double> times;
    for (const auto& set : sets) {
      auto s = adapt::MakeSamples(*named.bases, set.transitions);
      samples.insert(samples.end(), std::make_move_iterator(s.begin()), std::make_move_iterator(s.end()));
      for (const auto& t : set.transitions) times.push_back(t.time);
    }
    for (const auto& method : options.methods) {
      SwitchTrace trace;
      trace.bases = named.label;
      trace.method = method.name;
      trace.time = times;
      adapt::AdaptationOptions o = method.options;
      o.ridge_lambda = options.ridge_lambda;
      adapt::CoefficientEstimator estimator(named.bases->num_bases(), o, prior);
      for (const auto& s : samples) {
        if (method.fixed) {
          trace.error.push_back((s.basis * prior - s.target).squaredNorm() / static_cast<double>(kStateDim));
          trace.alarm.push_back(0);
          trace.low_excitation.push_back(0);
          continue;
        }
        const auto& summary = estimator.Update(s.basis, s.target);
        trace.error.push_back(summary.innovation_mse);
        trace.alarm.push_back(summary.change_detected ? 1 : 0);
        trace.low_excitation.push_back(summary.status == adapt::AdaptStatus::kLowExcitation ? 1 : 0);
      }
      SwitchExperimentResult::MethodSummary ms;
      ms.bases = named.label;
      ms.method = method.name;
      ms.mean_error = MeanOver(trace, options.train_until_s, log_end + 1.0);
      long after = 0, low = 0;
      for (std::size_t i = 0; i < trace.time.size(); ++i) {
        if (trace.time[i] < options.train_until_s) continue;
        ++after;
        ms.alarms += trace.alarm[i];
        low += trace.low_excitation[i];
      }
      ms.low_excitation_fraction = after > 0 ? static_cast<double>(low) / static_cast<double>(after) : 0.0;
      double recovery_sum = 0.0;
      int recovered = 0;
      for (std::size_t w = 0; w < switches.size(); ++w) {
        const double start = switches[w].time;
        const double end = w + 1 < switches.size() ? switches[w + 1].time : log_end + 1.0;
        SwitchRecovery r;
        r.bases = named.label;
        r.method = method.name;
        r.switch_time = start;
        r.to_scene = switches[w].to_scene;
        if (!switches[w].not_measurable.empty()) {
          // No settled level: report why instead of figures that mean nothing.
          r.not_measurable = switches[w].not_measurable;
          r.settled = r.peak = r.recovery_s = std::numeric_limits<double>::quiet_NaN();
          ++ms.unmeasurable_switches;
          result.recoveries.push_back(r);
          continue;
        }
        ++ms.measured_switches;
        const RecoveryLevels levels = MeasureRecovery(trace.time, trace.error, start, end, options);
        r.settled = levels.settled;
        r.peak = levels.peak;
        r.recovery_s = levels.recovery_s;
        for (std::size_t i = 0; i < trace.time.size(); ++i) {
          const double t = trace.time[i];
          if (t < start || t >= end) continue;
          if (trace.alarm[i] && r.alarm_delay_s < 0.0 && t < start + 3.0) r.alarm_delay_s = t - start;
        }
        if (std::isinf(r.recovery_s)) {
          ++ms.never_recovered;
        } else {
          recovery_sum += r.recovery_s;
          ++recovered;
        }
        result.recoveries.push_back(r);
      }
      ms.mean_recovery_s =
          recovered > 0 ? recovery_sum / static_cast<double>(recovered) : std::numeric_limits<double>::quiet_NaN();
      result.summaries.push_back(ms);
      result.traces.push_back(std::move(trace));
    }
  }
  return result;
}

std::string FormatSwitchTable(const SwitchExperimentResult& result) {
  std::ostringstream out;
  out << fmt::format("{:<12} {:<14} {:>9} {:>10} {:>10} {:>10} {:>10} {:>9}\n", "bases", "method", "switch_s", "to",
                     "settled", "peak", "recover_s", "alarm_s");
  for (const auto& r : result.recoveries) {
    if (!r.not_measurable.empty()) {
      out << fmt::format("{:<12} {:<14} {:>9.1f} {:>10} not measurable ({})\n", r.bases, r.method, r.switch_time,
                         r.to_scene, r.not_measurable);
      continue;
    }
    out << fmt::format("{:<12} {:<14} {:>9.1f} {:>10} {:>10.3e} {:>10.3e} {:>10.2f} {:>9}\n", r.bases, r.method,
                       r.switch_time, r.to_scene, r.settled, r.peak, r.recovery_s,
                       r.alarm_delay_s < 0 ? std::string("-") : fmt::format("{:.1f}", r.alarm_delay_s));
  }
  out << fmt::format("\n{:<12} {:<14} {:>16} {:>9} {:>18} {:>8} {:>10}\n", "bases", "method", "mean_recover_s",
                     "never", "mean_err_after", "alarms", "low_excit");
  int skipped = 0;
  for (const auto& s : result.summaries) {
    const std::string mean = std::isfinite(s.mean_recovery_s) ? fmt::format("{:.2f}", s.mean_recovery_s) : "-";
    out << fmt::format("{:<12} {:<14} {:>16} {:>9} {:>18.3e} {:>8} {:>9.1f}%\n", s.bases, s.method, mean,
                       fmt::format("{}/{}", s.never_recovered, s.measured_switches), s.mean_error, s.alarms,
                       100.0 * s.low_excitation_fraction);
    skipped = std::max(skipped, s.unmeasurable_switches);
  }
  out << fmt::format("mean_recover_s: over the measurable switches that recovered; never: measurable switches "
                     "without recovery");
  if (skipped > 0) out << fmt::format("; {} switch(es) not measurable, left out", skipped);
  out << "\n";
  return out.str();
}

void WriteSwitchResults(const fs::path& dir, const SwitchExperimentResult& result) {
  std::ostringstream sw;
  sw << "bases,method,switch_time,to_scene,settled,peak,recovery_s,alarm_delay_s,not_measurable\n";
  for (const auto& r : result.recoveries) {
    sw << fmt::format("{},{},{:.3f},{},{:.9g},{:.9g},{:.3f},{:.3f},\"{}\"\n", r.bases, r.method, r.switch_time, r.to_scene,
                      r.settled, r.peak, r.recovery_s, r.alarm_delay_s, r.not_measurable);
  }
  WriteFileAtomically(dir / "switches.csv", sw.str());
  std::ostringstream sm;
  sm << "bases,method,mean_recovery_s,mean_error_after_train,alarms_after_train,low_excitation_fraction,"
        "measured_switches,never_recovered,unmeasurable_switches\n";
  for (const auto& s : result.summaries) {
    sm << fmt::format("{},{},{:.3f},{:.9g},{},{:.4f},{},{},{}\n", s.bases, s.method, s.mean_recovery_s, s.mean_error,
                      s.alarms, s.low_excitation_fraction, s.measured_switches, s.never_recovered,
                      s.unmeasurable_switches);
  }
  WriteFileAtomically(dir / "summary.csv", sm.str());
  std::vector<std::string> labels;
  for (const auto& t : result.traces) {
    if (std::find(labels.begin(), labels.end(), t.bases) == labels.end()) labels.push_back(t.bases);
  }
  // One trace file per basis set: time, then one error column per method (gnuplot-friendly).
  for (const auto& label : labels) {
    std::vector<const SwitchTrace*> traces;
    for (const auto& t : result.traces) {
      if (t.bases == label) traces.push_back(&t);
    }
    std::ostringstream csv;
    csv << "time";
    for (const auto* t : traces) csv << "," << t->method << "," << t->method << "_alarm";
    csv << "\n";
    for (std::size_t i = 0; i < traces.front()->time.size(); ++i) {
      csv << fmt::format("{:.3f}", traces.front()->time[i]);
      for (const auto* t : traces) csv << fmt::format(",{:.6g},{}", t->error[i], static_cast<int>(t->alarm[i]));
      csv << "\n";
    }
    const fs::path trace_csv = dir / ("trace-" + label + ".csv");
    WriteFileAtomically(trace_csv, csv.str());

    std::ostringstream gp;
    const fs::path png = dir / ("switch-" + label + ".png");
    gp << "# Generated by terrafe adapt-switch\n";
    gp << "set terminal pngcairo size 1400,900 font 'Sans,10'\n";
    gp << "set output " << GnuplotQuote(png) << "\n";
    gp << "set datafile separator ','\n";
    gp << "set logscale y\nset format y '10^{%L}'\nset grid\nset key inside top left horizontal font ',9' opaque\n";
    gp << "set yrange [1e-6:1]\n";
    const double t0 = result.switch_times.empty() ? traces.front()->time.front() : result.switch_times.front() - 15.0;
    gp << fmt::format("set xrange [{:.1f}:*]\n", t0);
    for (double s : result.switch_times) {
      gp << fmt::format("set arrow from {0:.3f}, graph 0 to {0:.3f}, graph 1 nohead lw 2 lc rgb '#555555' dt 3\n", s);
    }
    gp << fmt::format("set multiplot layout {},1 title 'Phoenix pavement/ice switching log, bases: {} — one-step "
                      "error (0.5 s moving mean); dotted lines: terrain switches'\n",
                      traces.size(), label);
    gp << "set lmargin 10\nset rmargin 3\n";
    const char* colors[] = {"#7f7f7f", "#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#d62728", "#8c564b"};
    // A 5-sample (0.5 s) centred moving mean keeps the single-step noise readable.
    gp << "ma(c) = (b4 = b3, b3 = b2, b2 = b1, b1 = b0, b0 = column(c), (b0 + b1 + b2 + b3 + b4) / 5.0)\n";
    for (std::size_t m = 0; m < traces.size(); ++m) {
      const int col = 2 + 2 * static_cast<int>(m);
      gp << (m + 1 == traces.size() ? "set xlabel 'time (s)'\n" : "unset xlabel\n");
      gp << "set ylabel 'MSE'\n";
      gp << fmt::format("b0 = b1 = b2 = b3 = b4 = NaN\n");
      gp << fmt::format(
          "plot {0} every ::1 using 1:{1} with lines lw 0.6 lc rgb '#cccccc' title '{2} (per step)', \\\n"
          "     '' every ::1 using ($1 - 0.2):(ma({1})) with lines lw 2 lc rgb '{3}' title '{2}', \\\n"
          "     '' every ::1 using 1:(column({4}) > 0 ? column({1}) : 1/0) with points pt 9 ps 1.2 lc rgb '#d62728' "
          "title 'change alarm'\n",
          GnuplotQuote(trace_csv), col, traces[m]->method, colors[m % 7], col + 1);
    }
    gp << "unset multiplot\n";
    const fs::path script = dir / ("switch-" + label + ".gp");
    WriteFileAtomically(script, gp.str());
    RunGnuplot(script);
  }
}



SwitchExperimentResult RunSwitchPipeline(const SwitchPipelineOptions& options) {
  Validate(options.experiment);
  Validate(options.trainer);
  Validate(options.loading);
  data::PreprocessReport report;
  const auto log = data::ReadDrivingLog(options.log_dir, nullptr, options.loading.command_limits);
  const auto sets = data::BuildTransitionSets(log, options.loading, &report);
  std::cout << "log " << options.log_dir.string() << ": " << report.transitions << " transitions in " << sets.size()
            << " segments (" << report.BriefDrops() << ")\n";
  for (const auto& s : sets) {
    std::cout << fmt::format("  segment {:<8} {:7.1f} - {:7.1f} s  {:4} transitions\n", s.scene, s.start_time,
                             s.end_time, s.size());
  }
  // Refuse before training when no recovery can be measured.
  CheckSwitchLogMeasurable(sets, options.experiment);
  const auto functions = SwitchTrainingFunctions(sets, options.experiment.train_until_s);
  std::vector<train::EvalSet> eval_sets;
  for (const auto& s : sets) {
    if (s.start_time >= options.experiment.train_until_s - 0.5 && s.size() > static_cast<std::size_t>(options.trainer.eval_examples)) {
      eval_sets.push_back({fmt::format("{}@{:.0f}s", s.scene, s.start_time), "heldout", s.transitions});
    }
  }
  std::cout << "training the log's FE on";
  for (const auto& f : functions) std::cout << " " << f.scene << " (" << f.train.size() << ")";
  std::cout << "\n";
  fs::create_directories(options.out_dir);
  const auto summary = train::Train(options.trainer, functions, eval_sets, options.out_dir / "fe-log", options.show_progress);
  std::cout << summary.BriefReport() << "\n";

  std::vector<NamedBases> bases;
  bases.push_back({"log-fe", std::make_shared<const models::BasisSet>(
                                 train::LoadCheckpoint(ResolveCheckpointDir(options.out_dir / "fe-log")).bases)});
  for (const auto& dir : options.extra_models) {
    auto loaded = train::LoadCheckpoint(ResolveCheckpointDir(dir));
    bases.push_back({"sim-" + dir.filename().string(), std::make_shared<const models::BasisSet>(std::move(loaded.bases))});
  }
  const auto result = RunSwitchExperiment(bases, sets, options.experiment);

  nlohmann::json config = {{"log", options.log_dir.string()},
                           {"train_until_s", options.experiment.train_until_s},
                           {"settle_s", options.experiment.settle_s},
                           {"smoothing_s", options.experiment.smoothing_s},
                           {"recovery_factor", options.experiment.recovery_factor},
                           {"ridge_lambda", options.experiment.ridge_lambda},
                           {"loading", {{"initial_scene", options.loading.initial_scene},
                                        {"max_command_speed_mps", options.loading.command_limits.max_linear_mps},
                                        {"max_command_yaw_rate_rps", options.loading.command_limits.max_angular_rps},
                                        {"recover_sample_times", options.loading.sample_times.enabled}}},
                           {"trainer", options.trainer},
                           {"train_transitions", result.train_transitions},
                           {"eval_transitions", result.eval_transitions}};
  for (const auto& d : options.extra_models) config["extra_models"].push_back(d.string());
  for (const auto& m : options.experiment.methods) {
    config["methods"].push_back({{"name", m.name},
                                 {"fixed", m.fixed},
                                 {"method", adapt::ToString(m.options.method)},
                                 {"window_size", m.options.window_size},
                                 {"forgetting", m.options.forgetting},
                                 {"change_detection", m.options.change_detection.enabled},
                                 {"low_excitation", adapt::ToString(m.options.low_excitation)},
                                 {"min_eigenvalue", m.options.min_eigenvalue}});
  }
  WriteFileAtomically(options.out_dir / "config.json", config.dump(2) + "\n");
  WriteSwitchResults(options.out_dir, result);
  std::cout << FormatSwitchTable(result);
  return result;
}

}  // namespace terrafe::experiments
