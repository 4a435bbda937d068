#pragma once
// `terrafe adapt-switch`: online adaptation across terrain switches on a log with
// triggers (the Phoenix Warthog pavement/ice log switches every 30 s).
//
// 1. Bases that span the log's robot: a small FE trained (train::Train) on the log's
//    segments that end by train_until_s, each segment between triggers one function
//    (labelled "<scene>@<start>s"). Optionally also bases trained elsewhere (e.g. on
//    terrafe's simulator) to measure transfer.
// 2. For each set of bases, the prior is the mean of the training segments' batch fits;
//    every method walks the whole log in time order (across the switches, never reset)
//    and records, per transition, the one-step error of the prediction made *before*
//    the transition is used.
// 3. Per switch at or after train_until_s: the settled level L = mean error over
//    [switch + settle_s, next switch); the recovery time = the first t ≥ switch at which
//    the error averaged over [t, t + smoothing_s) is ≤ recovery_factor · L, minus the
//    switch time.

#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "terrafe/adapt/coefficient_estimator.h"
#include "terrafe/data/preprocess.h"
#include "terrafe/data/transition.h"
#include "terrafe/models/basis_set.h"
#include "terrafe/train/trainer.h"

namespace terrafe::experiments {

struct SwitchMethod {
  std::string name;
  bool fixed = false;  // predict with the prior, never adapt
  adapt::AdaptationOptions options;
};

// fixed, window-20, rls-0.95, rls-0.98+cd, window-50+cd.
std::vector<SwitchMethod> DefaultSwitchMethods();

struct SwitchExperimentOptions {
  double train_until_s = 270.0;
  double settle_s = 10.0;
  double smoothing_s = 0.5;
  double recovery_factor = 1.5;
  double ridge_lambda = 1e-3;
  std::vector<SwitchMethod> methods = DefaultSwitchMethods();

  bool IsValid(std::string* error) const;
};

// The small FE for the log's robot (k = 8, MLP [8, 64, 64, 6], 2,000 steps of 4 functions
// x (50 + 150) points, 2 threads).
train::TrainerOptions DefaultSwitchTrainerOptions();

struct SwitchTrace {
  std::string bases;   // label of the basis set
  std::string method;
  std::vector<double> time;   // x_t time of each transition, s
  std::vector<double> error;  // one-step MSE (raw units, mean over 6 components)
  std::vector<char> alarm;    // change detected at this transition
  std::vector<char> low_excitation;
};

// A terrain switch of the log, and whether a recovery time can be measured after it.
struct SwitchPoint {
  double time = 0.0;           // start of the segment with the new scene, s
  double end = 0.0;            // next switch (or the log's end), s
  std::string to_scene;
  std::string not_measurable;  // empty: measurable; else why not (e.g. "12.0 s to the next switch, ...")
};

// The switches at or after train_until_s. A switch is not measurable when the settled
// level cannot be formed: fewer than settle_s + smoothing_s seconds to the next switch,
// or no transition in [switch + settle_s, next switch).
std::vector<SwitchPoint> FindSwitches(const std::vector<data::TransitionSet>& sets,
                                      const SwitchExperimentOptions& options);

// Refuses (terrafe::Error with the reason) a log on which nothing can be measured: no
// segment ends by train_until_s (no training data), no switch at or after it, or no
// switch measurable. Called before any training.
void CheckSwitchLogMeasurable(const std::vector<data::TransitionSet>& sets, const SwitchExperimentOptions& options);

// The figures of one switch [start, end) on an error trace (time order), as defined at the
// top: settled = mean error over [start + settle_s, end) (NaN with no data there), peak =
// max error in [start, start + 2 s), recovery_s = first t ≥ start whose error averaged over
// [t, t + smoothing_s) is ≤ recovery_factor · settled, minus start (+inf if never).
struct RecoveryLevels {
  double settled = 0.0;
  double peak = 0.0;
  double recovery_s = 0.0;
};
RecoveryLevels MeasureRecovery(const std::vector<double>& time, const std::vector<double>& error, double start,
                               double end, const SwitchExperimentOptions& options);

struct SwitchRecovery {
  std::string bases;
  std::string method;
  double switch_time = 0.0;
  std::string to_scene;
  std::string not_measurable;  // non-empty: no figures below (NaN), and why
  double settled = 0.0;        // L
  double peak = 0.0;           // max error in the first 2 s
  double recovery_s = 0.0;     // +inf if never
  double alarm_delay_s = -1.0; // first change alarm after the switch (−1: none within 3 s)
};

struct SwitchExperimentResult {
  std::vector<double> switch_times;  // evaluated switches
  std::vector<SwitchTrace> traces;
  std::vector<SwitchRecovery> recoveries;
  // Mean over the evaluated switches, per (bases, method), and the mean error after
  // train_until_s.
  struct MethodSummary {
    std::string bases, method;
    double mean_recovery_s = 0.0;  // over the measurable switches that recovered (NaN: none)
    int measured_switches = 0;     // measurable switches
    int unmeasurable_switches = 0; // skipped (SwitchRecovery::not_measurable)
    int never_recovered = 0;       // measurable switches without a recovery (recovery_s = +inf)
    double mean_error = 0.0;
    long alarms = 0;
    double low_excitation_fraction = 0.0;  // of the updates after train_until_s
  };
  std::vector<MethodSummary> summaries;
  long train_transitions = 0;
  long eval_transitions = 0;
};

struct NamedBases {
  std::string label;
  std::shared_ptr<const models::BasisSet> bases;
};

// Splits `sets` (one per segment, time order) at train_until_s into training functions.
std::vector<train::SceneData> SwitchTrainingFunctions(const std::vector<data::TransitionSet>& sets,
                                                      double train_until_s);

SwitchExperimentResult RunSwitchExperiment(const std::vector<NamedBases>& bases,
                                           const std::vector<data::TransitionSet>& sets,
                                           const SwitchExperimentOptions& options);

// switches.csv (per switch and method), trace.csv (time,bases,method,error,alarm),
// and a figure per basis set (<stem>-<bases>.png): error over time, switches marked.
void WriteSwitchResults(const std::filesystem::path& dir, const SwitchExperimentResult& result);
std::string FormatSwitchTable(const SwitchExperimentResult& result);

// The whole `terrafe adapt-switch` run: reads and preprocesses the log, trains (or
// resumes) the log's FE into out_dir/fe-log, loads the extra checkpoints (label = folder
// name), runs the experiment and writes everything under out_dir (config.json included).
struct SwitchPipelineOptions {
  std::filesystem::path log_dir;
  std::vector<std::filesystem::path> extra_models;  // e.g. the simulator-trained FE
  std::filesystem::path out_dir;
  train::TrainerOptions trainer = DefaultSwitchTrainerOptions();
  SwitchExperimentOptions experiment;
  // How the log is read: initial_scene labels the rows before its first trigger (default:
  // dropped), command bounds, sample-time recovery.
  data::PreprocessOptions loading;
  bool show_progress = true;
};
SwitchExperimentResult RunSwitchPipeline(const SwitchPipelineOptions& options);

}  // namespace terrafe::experiments
