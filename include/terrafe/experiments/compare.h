#pragma once
// `terrafe compare`: every online-adaptation method on the same streams of
// logged transitions, predict-before-update.
//
// Protocol (recorded in config.json):
//  - A stream is one run (source): its transition sets in time order, walked once, never
//    reset across terrain switches. Transitions before `score_from_s` are used (the
//    estimators update on them) but not scored.
//  - At each transition t every method first predicts dx_t from the past only
//    (adapt::OnlineEstimator::Predict), then updates with it (the update is timed: µs per
//    Update, median and p99 over the stream, on whatever machine ran it).
//  - one-step error: (1/6) Σ_c (dx̂_c − dx_c)², raw units (as `eval`), mean over the scored
//    transitions;
//  - k-step error from the current estimate: every `kstep_every_s` (at the first scored
//    transition with a full horizon of contiguous transitions ahead) the method is rolled
//    out open loop over the logged commands for the longest horizon, from the logged
//    state, with its estimate of that moment frozen (Predict only); at each horizon h
//    (s; step round(h / dt̄)): the position error (m, world frame), the absolute heading
//    error (rad, wrapped) and the accumulated MSE A_k of `terrafe kstep`
//    (StateSquaredError summed over steps 1..k); medians over the origins;
//  - recovery after each terrain switch of the stream (a change of scene label between
//    consecutive sets, at or after score_from_s; triggers.csv for logs, the collector's
//    triggers for simulated crossings): MeasureRecovery (adapt_switch.h) on the one-step
//    error trace, with settle_s / smoothing_s / recovery_factor;
//  - calibration (methods with a predictive covariance: fe-bayes, fe-kalman, alpaca):
//    adapt::CalibrationCounter over the scored transitions and, separately, over those
//    within after_switch_s after a switch;
//  - state size: OnlineEstimator::StateSize.
// Methods that need trained models take them from a CompareModels entry (one per training
// seed: FE / NODE / Euler-FE bases, an ALPaCA model, a MAML NODE initialisation);
// methods without trained parts (zero-change, unicycle, linear-rls) run once per stream
// (seed "-").

#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "terrafe/adapt/estimators.h"
#include "terrafe/adapt/rollout_fit.h"
#include "terrafe/data/transition.h"
#include "terrafe/experiments/adapt_switch.h"
#include "terrafe/models/alpaca_model.h"
#include "terrafe/models/basis_set.h"
#include "terrafe/models/maml_model.h"

namespace terrafe::experiments {

// Every method name `compare` knows, in table order.
const std::vector<std::string>& CompareMethodNames();
// The default methods: all but the meta-learned ones (alpaca, maml), which need models of
// their own (`terrafe compare` adds them when --alpaca / --maml are given).
const std::vector<std::string>& DefaultCompareMethods();
// Throws terrafe::Error for an unknown name, listing the known ones.
void CheckCompareMethods(const std::vector<std::string>& methods);
// What a method needs: "fe" (FE bases), "node", "nf" (Euler-integrator FE bases, the
// Neural-Fly-style features), "alpaca", "maml", "fe-res" (an FE + Res model: fe-res-rls,
// RLS on dx − g_res) or "" (nothing trained).
std::string CompareMethodNeeds(const std::string& method);

struct CompareOptions {
  std::vector<std::string> methods = DefaultCompareMethods();
  double ridge_lambda = 1e-3;         // λ of every FE ridge / RLS / window fit
  double score_from_s = -1e300;       // transitions before are used, not scored
  std::vector<double> horizons_s = {1.0, 5.0, 10.0};
  double kstep_every_s = 5.0;
  int window_size = 50;               // fe-window, fe-rollout (its window LS and the transitions it rolls out)
  // fe-rollout (adapt::RolloutFitEstimator): fe-window's LS refitted to the window's
  // open-loop rollout error on this schedule.
  adapt::RolloutRefitSchedule rollout;
  double rls_forgetting = 0.98;       // fe-rls, fe-rls+cd, nf-rls, linear-rls
  double kalman_process_fraction = 0.01;  // fe-kalman Q = f · trace(P0)/k · I per transition
  double nlms_step = 0.5;             // fe-nlms μ (component weights 1/σ_c of the noise model)
  double bayes_forgetting = 0.98;     // fe-bayes ρ (1: the exact posterior of all data)
  double bayes_prior_shrink = 0.1;    // FitBayesPrior shrink
  double alpaca_forgetting = 0.98;    // alpaca ρ (1: the exact posterior, as published)
  // maml: the run-time inner loop; steps < 0, lr 0, window 0: as meta-trained (the model's
  // maml.json). Steps 0: the meta-learned θ0 with no adaptation (an ablation).
  int maml_inner_steps = -1;
  double maml_inner_lr = 0.0;
  int maml_window = 0;
  bool maml_safeguard = false;        // MamlRunOptions::safeguard (not part of MAML)
  double after_switch_s = 5.0;        // calibration "after switches" window
  SwitchExperimentOptions recovery;   // settle_s, smoothing_s, recovery_factor (methods unused)

  bool IsValid(std::string* error) const;
};

// Every option, as config.json records it.
nlohmann::json CompareOptionsJson(const CompareOptions& options);

// One training seed's models; any may be null when no method needs it.
struct CompareModels {
  std::string seed;  // label, e.g. "0"
  std::shared_ptr<const models::BasisSet> fe, node, nf;
  std::shared_ptr<const models::AlpacaModel> alpaca;
  std::shared_ptr<const models::MamlModel> maml;
  std::shared_ptr<const models::BasisSet> fe_res;  // FE + Res (fe-res-rls)
  // This seed's own prior data (its training scenes' training split, from data.json);
  // null or empty: the prior_sets RunCompare is given.
  std::shared_ptr<const std::vector<data::TransitionSet>> prior_sets;
  // The priors the models store (model.json: the mean α of their training scenes), used by
  // the methods that need only a prior mean when there is no prior data; empty: none.
  Eigen::VectorXd fe_prior, nf_prior, fe_res_prior;
};

struct CompareRow {
  std::string stream, method, seed;
  long transitions = 0;        // scored
  double one_step_mse = 0.0;
  std::vector<double> position_m, heading_rad, accumulated;  // per horizon, medians over origins
  long origins = 0;
  int switches = 0, never_recovered = 0;
  // Over the recovered switches (NaN: none, or a method that does not adapt: fixed
  // coefficients or no estimate at all, whose error after a switch is never "recovered").
  double mean_recovery_s = 0.0;
  bool adapts = true;  // OnlineEstimator::adapts(); false: the recovery reads "does not adapt"
  double update_us_median = 0.0, update_us_p99 = 0.0;
  long state_size = 0;
};

struct CalibrationRow {
  std::string stream, method, seed, part;  // part: "all" or "after-switch"
  long transitions = 0;
  double marginal50 = 0.0, marginal90 = 0.0, joint50 = 0.0, joint90 = 0.0, nll = 0.0;
};

struct CompareTrace {
  std::string stream, method, seed;
  std::vector<double> time, error;
};

struct CompareResult {
  std::vector<CompareRow> rows;
  std::vector<CalibrationRow> calibration;
  std::vector<CompareTrace> traces;  // the first seed (and the seedless methods)
  std::vector<std::string> streams;
  std::vector<std::vector<double>> switch_times;  // per stream
  // Where the FE prior came from (one line per source, for compare.md), and the evaluated
  // scenes whose data it contains (their streams are scored with a prior that saw them).
  std::vector<std::string> prior_sources;
  std::vector<std::string> prior_includes_evaluated;
  CompareOptions options;
  double nominal_dt = 0.1;
};

// Streams of `sets`: one per source, sets in time order; the name is the scene when the
// source has one scene label, else the source's folder name.
struct CompareStream {
  std::string name;
  std::vector<data::TransitionSet> sets;
};
std::vector<CompareStream> MakeCompareStreams(const std::vector<data::TransitionSet>& sets);

// The estimator of `method` for one model set; prior_sets: the training data of the FE
// prior and the FE-Bayes / Kalman noise model (models.prior_sets, when set, instead);
// without prior data the method's stored prior (models.fe_prior, ...) serves the methods
// that need only its mean, and the others (NeedsPriorData) are refused; stream: the
// stream (for fe-offline only, which solves on its scored transitions: it uses the
// future). Throws terrafe::Error naming the method when a model or prior it needs is missing.
std::unique_ptr<adapt::OnlineEstimator> MakeCompareEstimator(const std::string& method, const CompareModels& models,
                                                             const std::vector<data::TransitionSet>& prior_sets,
                                                             const CompareStream& stream,
                                                             const CompareOptions& options);

// The methods that need the prior's spread and noise model (fitted on training data), not
// only a stored prior mean: fe-kalman, fe-nlms, fe-bayes.
bool NeedsPriorData(const std::string& method);

// Runs every method of options on every stream for every model set. Throws terrafe::Error
// for no streams, a stream with nothing scored, or no prior data when an FE method runs.
CompareResult RunCompare(const std::vector<CompareModels>& models, const std::vector<CompareStream>& streams,
                         const std::vector<data::TransitionSet>& prior_sets, const CompareOptions& options);

// compare.csv, calibration.csv, trace.csv, compare.md (tables), figures (compare-<stream>.png:
// error over time per method, switches marked; compare-bars.png: one-step MSE per stream,
// median and min–max over seeds). Every file atomically. Figures that gnuplot cannot render
// are reported in the returned message (the tables are still written).
std::string WriteCompareResults(const std::filesystem::path& dir, const CompareResult& result);
std::string FormatCompareTables(const CompareResult& result);

// The whole `terrafe compare`: loads models (a folder per seed for each kind present), the
// runs (LoadRuns, default preprocessing with initial_scene), the prior data, writes
// everything and config.json under out_dir. The prior data:
//  - prior_data given: those runs, restricted to prior_scenes, by default to the models'
//    training scenes (data.json; all scenes for models without one);
//  - else, without train_until_s: each seed's own training data, as its data.json names
//    it (runs, loading, training scenes, the training split); where those runs cannot be
//    read, the model's stored prior (mean-only methods; the NeedsPriorData ones are
//    refused, or left out when drop_methods_without_prior_data);
//  - plus the segments of `data` ending by train_until_s when it is set.
// A prior that holds a scene evaluated in `data` is refused when the models were not
// trained on that scene (the test terrain would be in the prior), otherwise labelled
// (CompareResult::prior_includes_evaluated, compare.md, config.json, stderr).

struct CompareCommand {
  std::vector<std::filesystem::path> fe, node, nf;  // one per seed; equal counts where given
  std::vector<std::filesystem::path> alpaca, maml;  // likewise
  std::vector<std::filesystem::path> fe_res;        // likewise: FE + Res models (fe-res-rls)
  std::vector<std::filesystem::path> data, prior_data;
  std::vector<std::string> prior_scenes;
  std::string initial_scene;
  double train_until_s = -1.0;  // < 0: not used
  std::filesystem::path out_dir;
  CompareOptions options;
  // Methods chosen by default (not by name): a NeedsPriorData method without prior data is
  // left out with a note instead of refused.
  bool drop_methods_without_prior_data = false;
};
CompareResult RunCompareCommand(const CompareCommand& command);
// The methods `command` has the models for, in CompareMethodNames() order: the default
// methods whose models are given (and the model-free ones), then alpaca, maml and
// fe-res-rls when their models are given. *left_out (may be null): the default methods
// dropped for want of models.
std::vector<std::string> CompareMethodsWithModels(const CompareCommand& command, std::vector<std::string>* left_out);

}  // namespace terrafe::experiments
