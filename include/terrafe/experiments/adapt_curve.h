#pragma once
// `terrafe adapt-curve`: the paper's online-adaptation experiment. For each scene the
// log is walked in time order; at each evaluated step t the FE coefficients are fitted
// from the previous n transitions only (t−n … t−1) and transition t is predicted.
// One-step MSE (raw units, mean over the 6 components) against n, for
//   fe-window        window LS, ridge toward 0 (exactly the paper's fit on n points),
//   fe-window-prior  window LS, ridge toward the prior (by default the model's stored prior:
//                    the mean α of its training scenes, from its runtime model),
//   fe-rls           RLS with forgetting ρ = 1 − 1/n (memory n), ridge toward the prior,
//   node             the neural-ODE baseline (no adaptation: flat in n).
// Every method and n is scored on the same steps (t ≥ max n within each segment).

#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "terrafe/data/transition.h"
#include "terrafe/models/basis_set.h"

namespace terrafe::experiments {

struct AdaptCurveOptions {
  std::vector<int> window_sizes = {1, 2, 3, 5, 10, 20, 50, 100};
  double ridge_lambda = 1e-3;          // λ (the paper's)
  int max_queries_per_scene = 2000;    // evaluated steps per scene, evenly spaced; 0 = all
  // The prior: empty prior_scenes = stored_prior (the model's own, fitted by training on
  // its training scenes: stored_prior_scenes); otherwise the mean α of these scenes of the
  // evaluated data (which the result labels: those scenes are evaluated too). Refused
  // (std::invalid_argument) when the chosen prior is not there: no stored prior of size k,
  // or none of prior_scenes in the data. Never silently zero.
  std::vector<std::string> prior_scenes;
  Eigen::VectorXd stored_prior;
  std::vector<std::string> stored_prior_scenes;
  // The scenes the model was trained on (its data.json): the only in_distribution ones.
  std::vector<std::string> trained_scenes;

  bool IsValid(std::string* error) const;
};

struct AdaptCurveRow {
  std::string scene;
  std::string role;    // EvaluationRole with AdaptCurveOptions::trained_scenes
  std::string method;  // fe-window, fe-window-prior, fe-rls, node
  int n = 0;
  double mse = 0.0;
  long queries = 0;
};

struct AdaptCurveResult {
  std::vector<AdaptCurveRow> rows;
  Eigen::VectorXd prior;
  std::vector<std::string> prior_scenes;
  std::string prior_source;  // "stored" (the model's) or "data" (prior_scenes of the evaluated data)
  // Evaluated scenes whose transitions the prior was fitted on (prior_source "data"): their
  // fe-window-prior and fe-rls rows use a prior that has seen the test data.
  std::vector<std::string> prior_includes_evaluated;
  double Mse(const std::string& scene, const std::string& method, int n) const;  // NaN if absent
};

// node may be null (no baseline rows). Throws OptionsError / std::invalid_argument.
AdaptCurveResult RunAdaptCurve(const models::BasisSet& fe, const models::BasisSet* node,
                               const std::vector<data::TransitionSet>& sets, const AdaptCurveOptions& options);

// scene,role,method,n,mse,queries
void WriteAdaptCurveCsv(const std::filesystem::path& path, const AdaptCurveResult& result);
// Per scene: one line per method, one column per n.
std::string FormatAdaptCurveTable(const AdaptCurveResult& result);
// Writes <stem>.gp next to the CSV and renders <stem>.png with gnuplot (one panel per
// scene, log-log). Returns false (with a message in *error) when gnuplot fails.
bool PlotAdaptCurve(const std::filesystem::path& csv_path, const AdaptCurveResult& result, std::string* error);

// The whole `terrafe adapt-curve` run: loads the checkpoints (folder or its checkpoint/)
// and the runs, writes out_dir/adapt_curve.{csv,gp,png} and config.json, prints the table.
AdaptCurveResult RunAdaptCurveCommand(const std::filesystem::path& fe_dir, const std::filesystem::path& node_dir,
                                      const std::vector<std::filesystem::path>& data, const std::filesystem::path& out_dir,
                                      const AdaptCurveOptions& options);
// The same on runs already loaded (`sets`); `data` only names them in config.json.
AdaptCurveResult RunAdaptCurveCommand(const std::filesystem::path& fe_dir, const std::filesystem::path& node_dir,
                                      const std::vector<data::TransitionSet>& sets,
                                      const std::vector<std::filesystem::path>& data, const std::filesystem::path& out_dir,
                                      const AdaptCurveOptions& options);

}  // namespace terrafe::experiments
