#pragma once
// `terrafe kstep`: the paper's multi-step (k-step) prediction error — open-loop rollouts
// of each model over the logged commands, accumulated MSE against the logged states over
// a 10 s horizon, median with a 10–90 % band over 100 rollouts per model, on the
// held-out scenes (scene5 interpolation, scene1 extrapolation).
//
// Protocol (every choice here is recorded in config.json by RunKStepCommand):
//  - A rollout window is `horizon_steps` consecutive transitions of one segment
//    (TransitionSet: an unbroken chain, so a window never bridges a gap, a split or a
//    scene change). Windows are drawn uniformly (seeded) among every eligible start of
//    the scene, without replacement when there are enough (else with replacement).
//  - From the logged state x_0 at the window start the model is integrated for H steps:
//    step i feeds the LOGGED command u_i and the logged dt_i, predicts the model-frame
//    increment dx = Σ_j α_j G_j(s, u_i, dt_i) (a neural ODE: its one network, α = 1) and
//    composes it, x̂_{i+1} = ApplyBodyFrameDelta(x̂_i, dx) (terrafe/core/body_frame.h).
//    All rollouts of one model are one batch per step.
//  - FE coefficients: one ridge fit (G + λI) α = F per rollout (function_encoder.h), from
//    `example_transitions` transitions of the same scene that are not in the window:
//      kPreceding (default)  the n transitions immediately before the window in its
//                            segment (t0−n … t0−1): what the robot would have seen online;
//                            a window is eligible only if its segment has them;
//      kElsewhere            n transitions drawn at random (seeded) from the scene's
//                            transitions outside the window (any segment).
//    Eligibility is the same for every model, so FE and NODE see the same windows.
//  - Coefficient estimators (`estimators`): "ls" the ridge fit above; "rollout" the
//    rollout fit of adapt/rollout_fit.h started from it, on the same examples (their
//    chains cut into pieces of rollout_fit.horizon_steps). Every FE is scored once per
//    estimator, under the label "<label>" (ls) and "<label>+rollout"; a neural ODE once.
//    The cost of the rollout fit (rollouts, basis evaluations per update) is recorded.
//    "map" and "prior-ridge": the ridge fit shrunk toward the training terrains' prior
//    instead of toward zero (adapt/prior_shrinkage.h), once per weight in prior_weights,
//    labelled "<label>+map" (one weight) or "<label>+map@<w>" (several). The prior (ᾱ, P0,
//    σ²) is adapt::FitBayesPrior on the sets of prior_scenes (the models' training scenes:
//    read from each model's data.json when empty), with the model's λ = ridge_lambda and
//    shrink prior_shrink, fitted per model and evaluated scene and NEVER on the evaluated
//    scene: it is left out of the prior's scenes (so a training scene is scored
//    leave-one-scene-out, the tuning protocol of docs/multistep.md).
//    "affine": the ridge fit constrained to Σ_j α_j = 1 (models::SolveAffineRidge),
//    "<label>+affine".
//  - Pairing: the r-th model of every label (e.g. seed r of FE and seed r of NODE) uses
//    the same windows (draw r of the scene); different r draw different windows. Models
//    sharing a label are pooled: each contributes rollouts_per_model rollouts.
//  - Error at step k (k = 1..H), in raw units like the one-step MSE (mean over 6 components):
//      e_k = (1/6) [ (p̂x−px)² + (p̂y−py)² + wrap(ψ̂−ψ)² + (v̂x−vx)² + (v̂y−vy)² + (ŵz−wz)² ]
//    position in the world frame (m; the sum of the two is frame-invariant), heading
//    wrapped to (−π, π] (rad), velocities in each state's own body frame (m/s, rad/s).
//    The accumulated error A_k = Σ_{i=1..k} e_i is non-decreasing in k.
//  - Readable errors at step k, beside A_k: the position error |p̂_k − p_k| (m, world
//    frame) and the heading error |wrap(ψ̂_k − ψ_k)| (rad); the report gives their median
//    and 10–90 % band at 1, 5 and 10 s (kstep.md, kstep_summary.csv) over the same
//    windows as A_k.
//  - A rollout whose predicted state becomes non-finite or absurd (|v| or |wz| > 1e3)
//    counts as diverged: its error is +inf from that step on (it sorts above every
//    finite rollout in the percentiles; the curve records how many diverged).
//  - Scenes a model was trained on are not excluded from the windows: this evaluation is
//    meant for the held-out scenes.
//  - Deterministic for a given seed, data and models.

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "terrafe/adapt/estimators.h"
#include "terrafe/adapt/prior_shrinkage.h"
#include "terrafe/adapt/rollout_fit.h"
#include "terrafe/core/types.h"
#include "terrafe/data/transition.h"
#include "terrafe/models/basis_set.h"
#include "terrafe/models/dynamics_model.h"

namespace terrafe::experiments {

enum class KStepExamples { kPreceding, kElsewhere };
// Fixed models scored beside the learned ones: zero change (body velocity held,
// models/zero_change.h) and the kinematic unicycle (models/unicycle.h).
enum class KStepBaseline { kZeroChange, kUnicycle };
std::string ToString(KStepBaseline baseline);              // "zero-change", "unicycle"
bool ParseKStepBaseline(const std::string& name, KStepBaseline* baseline);  // false if not a baseline's name
enum class KStepEstimator { kLeastSquares, kRolloutFit, kMap, kPriorRidge, kAffine };
std::string ToString(KStepEstimator estimator);              // "ls", "rollout", "map", "prior-ridge", "affine"
KStepEstimator ParseKStepEstimator(const std::string& name);  // throws std::invalid_argument
std::string ToString(KStepExamples examples);            // "preceding", "elsewhere"
KStepExamples ParseKStepExamples(const std::string& name);  // throws std::invalid_argument

struct KStepOptions {
  std::vector<std::string> scenes = {"scene5", "scene1"};
  int horizon_steps = 100;       // H: 10 s at 10 Hz
  int rollouts_per_model = 100;
  int example_transitions = 100;  // n of the FE coefficient fit
  KStepExamples examples = KStepExamples::kPreceding;
  double ridge_lambda = 1e-3;     // λ, the paper's (and `terrafe eval`'s) value
  std::uint64_t seed = 0;
  std::vector<KStepEstimator> estimators = {KStepEstimator::kLeastSquares};  // per FE
  adapt::RolloutFitOptions rollout_fit;
  // The prior estimators (map, prior-ridge): their weights w (each scored on its own), the
  // scenes their prior is fitted on (empty: the models' training scenes) and FitBayesPrior's
  // shrink of P0.
  std::vector<double> prior_weights = {1.0};
  std::vector<std::string> prior_scenes;
  double prior_shrink = 0.1;
  // Scored on draw 0 of each scene (the windows of the first model of every label), under
  // their own names; their rollouts have model = -1.
  std::vector<KStepBaseline> baselines;

  bool IsValid(std::string* error) const;
};

// One open-loop window of a log: transitions [start, start + steps) of *set.
struct LogWindow {
  const data::TransitionSet* set = nullptr;
  std::size_t start = 0;
};

// Logged states x_0 … x_steps of a window (x_0 = transitions[start].state).
std::vector<StateArray> LoggedStates(const LogWindow& window, int steps);

// α per window, batched over all windows: the ridge fit on that window's examples for a
// function encoder, shrunk toward a prior when `shrinkage` is given (adapt::SolveTowardPrior;
// null: the plain ridge), or constrained to Σα = 1 when `affine` (models::SolveAffineRidge);
// [1] for a neural ODE (examples ignored). Throws
// std::invalid_argument for an FE window without examples.
std::vector<Eigen::VectorXd> FitWindowCoefficients(const models::BasisSet& model,
                                                   const std::vector<std::vector<data::Transition>>& examples,
                                                   double lambda, const adapt::PriorShrinkage* shrinkage = nullptr,
                                                   bool affine = false);

// Open-loop rollouts of `model` over every window at once (see the protocol above):
// result[w][i] is x̂_i of window w, i = 0..steps (x̂_0 the logged start state). A diverged
// rollout is NaN from the step it diverged on. Throws std::invalid_argument when a window
// runs past its set's end or coefficients and windows disagree in number or size.
std::vector<std::vector<StateArray>> RolloutOverLog(const models::BasisSet& model,
                                                    const std::vector<Eigen::VectorXd>& coefficients,
                                                    const std::vector<LogWindow>& windows, int steps);
// The same through a fixed model (a baseline).
std::vector<std::vector<StateArray>> RolloutOverLog(const models::DynamicsModel& model,
                                                    const std::vector<LogWindow>& windows, int steps);

// e_k of the protocol for one predicted/logged state pair; +inf if `predicted` is not finite.
double StateSquaredError(const StateArray& predicted, const StateArray& logged);

// The rollouts of draw `replica` on one scene: windows and their FE examples. `sets` may
// hold every scene (the scene's sets are picked by label) and must outlive the result.
// Throws terrafe::Error naming the scene when it is absent or has no eligible window.
struct KStepDraw {
  LogWindow window;
  std::vector<data::Transition> examples;
};
std::vector<KStepDraw> DrawKStepRollouts(const std::vector<data::TransitionSet>& sets, const std::string& scene,
                                         const KStepOptions& options, std::uint64_t replica);

struct KStepRollout {
  std::string label;
  int model = 0;  // index into the models / checkpoint_dirs; -1 for a baseline
  std::string scene;
  std::string source;  // the window's run
  double start_time = 0.0;
  std::vector<double> accumulated;     // A_1 … A_H
  std::vector<double> position_error;  // |p̂_k − p_k|, m, k = 1..H (+inf once diverged)
  std::vector<double> heading_error;   // |wrap(ψ̂_k − ψ_k)|, rad, k = 1..H (+inf once diverged)
  int diverged_at = 0;              // first step k with e_k = inf, 0 if none
};

// Median and 10–90 % band of one quantity over the pooled rollouts, k = 1..H.
struct KStepBand {
  std::vector<double> median, p10, p90;
};

struct KStepCurve {
  std::string label;
  std::string scene;
  std::string role;  // EvaluationRole: in_distribution only for a scene a model of the label was trained on (data.json)
  std::vector<double> median, p10, p90;  // A_k over the pooled rollouts, k = 1..H
  KStepBand position;                    // position error, m
  KStepBand heading;                     // heading error, rad
  long rollouts = 0;
  int models = 0;
  long diverged = 0;
};

struct KStepResult {
  std::vector<KStepCurve> curves;      // label-major (labels in first-appearance order), then options.scenes
  std::vector<KStepRollout> rollouts;  // every rollout, raw
  // The rollout fit's cost, summed over its updates (one per FE rollout window).
  long rollout_fit_updates = 0;
  long rollout_fit_rollouts = 0;           // piece rollouts
  long rollout_fit_basis_evaluations = 0;  // rows × steps × k
  double rollout_fit_cost_reduction = 0.0;  // median of final / initial window cost
  double nominal_dt = 0.1;             // mean logged dt over every window, s (for the time axis)
  // The priors the map / prior-ridge estimators used: one per model and evaluated scene.
  struct Prior {
    int model = 0;
    std::string scene;                      // the evaluated scene (left out of `scenes`)
    std::vector<std::string> scenes;        // the scenes it was fitted on
    adapt::BayesPrior prior;
  };
  std::vector<Prior> priors;
  KStepOptions options;

  const KStepCurve* Find(const std::string& label, const std::string& scene) const;  // null if absent
};

// The evaluation on loaded models (labels[m] for models[m]; empty labels: "model<m>").
KStepResult RunKStepEval(const std::vector<models::BasisSet>& models, const std::vector<std::string>& labels,
                         const std::vector<data::TransitionSet>& sets, const KStepOptions& options);
// The same from checkpoint folders (a folder or its checkpoint/; empty labels: folder names).
KStepResult RunKStepEval(const std::vector<std::filesystem::path>& checkpoint_dirs,
                         const std::vector<std::string>& labels, const std::vector<data::TransitionSet>& sets,
                         const KStepOptions& options);

// label,scene,role,step,time_s,median,p10,p90,rollouts,diverged (one row per curve and k).
void WriteKStepCsv(const std::filesystem::path& path, const KStepResult& result);
// label,model,scene,source,start_time,diverged_at,A_1,…,A_H (one row per rollout).
void WriteKStepRolloutsCsv(const std::filesystem::path& path, const KStepResult& result);
// Per scene, one row per label: accumulated MSE "median [p10, p90]" at 1 s, 5 s, 10 s
// (k = round(t / nominal_dt), those within the horizon, and always at k = H).
std::string FormatKStepTable(const KStepResult& result);
// The report a person reads: per scene, one row per label with the position error (m),
// the heading error (rad) and A_k, each "median [p10, p90]", at 1 s, 5 s and 10 s (the
// steps of FormatKStepTable); markdown.
std::string FormatKStepMarkdown(const KStepResult& result);
// The same numbers as CSV: label,scene,role,step,time_s,position_m_{median,p10,p90},
// heading_rad_{median,p10,p90},accumulated_{median,p10,p90},rollouts,diverged.
void WriteKStepSummaryCsv(const std::filesystem::path& path, const KStepResult& result);
// One panel per scene, log y, median line + 10–90 % band per label over the horizon in s.
// Writes <png>.dat and <png>.gp beside the PNG; false (with the reason) when gnuplot fails.
bool PlotKStep(const std::filesystem::path& png, const KStepResult& result, std::string* error);

// The whole `terrafe kstep`: loads the checkpoints and runs (LoadRuns, default
// preprocessing), writes out_dir/kstep.{csv,md,dat,gp,png}, kstep_summary.csv, kstep_rollouts.csv and
// config.json (effective options, seed, models, data), prints the table.
KStepResult RunKStepCommand(const std::vector<std::filesystem::path>& model_dirs, const std::vector<std::string>& labels,
                            const std::vector<std::filesystem::path>& data, const std::filesystem::path& out_dir,
                            const KStepOptions& options);
// The same on runs already loaded (`sets`); `data` only names them in config.json.
KStepResult RunKStepCommand(const std::vector<std::filesystem::path>& model_dirs, const std::vector<std::string>& labels,
                            const std::vector<data::TransitionSet>& sets,
                            const std::vector<std::filesystem::path>& data, const std::filesystem::path& out_dir,
                            const KStepOptions& options);

}  // namespace terrafe::experiments
