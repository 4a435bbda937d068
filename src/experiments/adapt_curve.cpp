#include "terrafe/experiments/adapt_curve.h"
#include "terrafe/experiments/plotting.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <iostream>
#include <limits>
#include <map>
#include <optional>
#include <sstream>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "terrafe/adapt/coefficient_estimator.h"
#include "terrafe/adapt/least_squares.h"
#include "terrafe/core/file_io.h"
#include "terrafe/core/options.h"
#include "terrafe/data/dataset.h"
#include "terrafe/experiments/datasets.h"
#include "terrafe/experiments/one_step_eval.h"
#include "terrafe/models/checkpoint.h"
#include "terrafe/models/runtime_model.h"
#include "terrafe/train/checkpoint_io.h"

namespace terrafe::experiments {
namespace fs = std::filesystem;

bool AdaptCurveOptions::IsValid(std::string* error) const {
  OptionsChecker check("AdaptCurveOptions");
  check.Require(!window_sizes.empty(), "window_sizes", "[]", "must not be empty");
  for (int n : window_sizes) check.Require(n >= 1, "window_sizes", n, "every n must be >= 1");
  check.Require(ridge_lambda > 0.0, "ridge_lambda", ridge_lambda, "must be > 0");
  check.Require(max_queries_per_scene >= 0, "max_queries_per_scene", max_queries_per_scene, "must be >= 0 (0 = all)");
  return check.Finish(error);
}

double AdaptCurveResult::Mse(const std::string& scene, const std::string& method, int n) const {
  for (const auto& r : rows) {
    if (r.scene == scene && r.method == method && r.n == n) return r.mse;
  }
  return std::numeric_limits<double>::quiet_NaN();
}

namespace {

const std::vector<std::string>& Methods() {
  static const std::vector<std::string> methods{"fe-window", "fe-window-prior", "fe-rls", "node"};
  return methods;
}

struct Accumulator {
  double sum = 0.0;
  long count = 0;
};

}  // namespace

AdaptCurveResult RunAdaptCurve(const models::BasisSet& fe, const models::BasisSet* node,
                               const std::vector<data::TransitionSet>& sets, const AdaptCurveOptions& options) {
  Validate(options);
  if (fe.config().kind != models::ModelKind::kFunctionEncoder) {
    throw std::invalid_argument("adapt-curve: --model must be a function encoder, got '" +
                                models::ToString(fe.config().kind) + "'");
  }
  if (node != nullptr && node->config().kind != models::ModelKind::kNeuralOde) {
    throw std::invalid_argument("adapt-curve: --node must be a neural ODE, got '" + models::ToString(node->config().kind) +
                                "'");
  }
  const int k = fe.num_bases();
  const int n_max = *std::max_element(options.window_sizes.begin(), options.window_sizes.end());

  AdaptCurveResult result;
  if (options.prior_scenes.empty()) {
    if (options.stored_prior.size() != k) {
      throw std::invalid_argument(fmt::format(
          "adapt-curve: the model stores no prior of its {} coefficients (a runtime model, written by train, has "
          "one); give --prior-scenes to fit one on scenes of the data",
          k));
    }
    result.prior = options.stored_prior;
    result.prior_scenes = options.stored_prior_scenes;
    result.prior_source = "stored";
  } else {
    result.prior_scenes = options.prior_scenes;
    result.prior_source = "data";
    std::vector<data::TransitionSet> prior_sets;
    for (const auto& merged : data::MergeByScene(sets)) {
      if (std::find(result.prior_scenes.begin(), result.prior_scenes.end(), merged.scene) != result.prior_scenes.end()) {
        prior_sets.push_back(merged);
        result.prior_includes_evaluated.push_back(merged.scene);
      }
    }
    if (prior_sets.empty()) {
      throw std::invalid_argument(fmt::format("adapt-curve: none of the prior scenes ({}) is in the data",
                                              fmt::join(result.prior_scenes, ", ")));
    }
    result.prior = adapt::MeanTerrainCoefficients(fe, prior_sets, options.ridge_lambda);
  }

  for (const auto& [scene, scene_sets] : data::GroupByScene(sets)) {
    // Steps evaluable for every n, then an even subsample of them.
    long evaluable = 0;
    for (const auto& set : scene_sets) evaluable += std::max<long>(0, static_cast<long>(set.size()) - n_max);
    if (evaluable == 0) continue;
    const long stride = options.max_queries_per_scene > 0
                            ? std::max<long>(1, (evaluable + options.max_queries_per_scene - 1) / options.max_queries_per_scene)
                            : 1;
    std::map<std::pair<std::string, int>, Accumulator> acc;
    long evaluable_index = 0;
    for (const auto& set : scene_sets) {
      if (static_cast<long>(set.size()) <= n_max) continue;
      const auto samples = adapt::MakeSamples(fe, set.transitions);
      std::vector<char> is_query(samples.size(), 0);
      for (std::size_t t = static_cast<std::size_t>(n_max); t < samples.size(); ++t, ++evaluable_index) {
        is_query[t] = evaluable_index % stride == 0;
      }
      auto score = [&](const std::string& method, int n, const adapt::Vector6d& prediction, std::size_t t) {
        auto& a = acc[{method, n}];
        a.sum += (prediction - samples[t].target).squaredNorm();
        a.count += kStateDim;
      };
      for (int n : options.window_sizes) {
        adapt::SlidingWindowLs paper(k, n, options.ridge_lambda);
        adapt::SlidingWindowLs with_prior(k, n, options.ridge_lambda, result.prior);
        adapt::RecursiveLs rls(k, 1.0 - 1.0 / static_cast<double>(n), options.ridge_lambda, result.prior);
        for (std::size_t t = 0; t < samples.size(); ++t) {
          if (is_query[t]) {
            score("fe-window", n, samples[t].basis * paper.Solve(), t);
            score("fe-window-prior", n, samples[t].basis * with_prior.Solve(), t);
            score("fe-rls", n, samples[t].basis * rls.Solve(), t);
          }
          paper.Add(samples[t].basis, samples[t].target);
          with_prior.Add(samples[t].basis, samples[t].target);
          rls.Add(samples[t].basis, samples[t].target);
        }
      }
      if (node != nullptr) {
        std::vector<data::Transition> queries;
        for (std::size_t t = 0; t < samples.size(); ++t) {
          if (is_query[t]) queries.push_back(set.transitions[t]);
        }
        const auto node_samples = adapt::MakeSamples(*node, queries);
        Accumulator a;
        for (const auto& s : node_samples) {
          a.sum += (s.basis.col(0) - s.target).squaredNorm();
          a.count += kStateDim;
        }
        for (int n : options.window_sizes) {
          acc[{"node", n}].sum += a.sum;
          acc[{"node", n}].count += a.count;
        }
      }
    }
    for (const auto& method : Methods()) {
      for (int n : options.window_sizes) {
        const auto it = acc.find({method, n});
        if (it == acc.end() || it->second.count == 0) continue;
        const bool trained_on = std::find(options.trained_scenes.begin(), options.trained_scenes.end(), scene) !=
                                options.trained_scenes.end();
        result.rows.push_back({scene, EvaluationRole(scene, trained_on, {}), method, n, it->second.sum / it->second.count,
                               it->second.count / kStateDim});
      }
    }
  }
  return result;
}

void WriteAdaptCurveCsv(const fs::path& path, const AdaptCurveResult& result) {
  std::ostringstream out;
  out << "scene,role,method,n,mse,queries\n";
  for (const auto& r : result.rows) out << fmt::format("{},{},{},{},{:.9g},{}\n", r.scene, r.role, r.method, r.n, r.mse, r.queries);
  WriteFileAtomically(path, out.str());
}

std::string FormatAdaptCurveTable(const AdaptCurveResult& result) {
  std::vector<int> ns;
  std::vector<std::string> scenes;
  for (const auto& r : result.rows) {
    if (std::find(ns.begin(), ns.end(), r.n) == ns.end()) ns.push_back(r.n);
    if (std::find(scenes.begin(), scenes.end(), r.scene) == scenes.end()) scenes.push_back(r.scene);
  }
  std::sort(ns.begin(), ns.end());
  std::ostringstream out;
  for (const auto& scene : scenes) {
    std::string role;
    long queries = 0;
    for (const auto& r : result.rows) {
      if (r.scene == scene) {
        role = r.role;
        queries = r.queries;
      }
    }
    out << fmt::format("{} ({}, {} steps)\n  {:<16}", scene, role, queries, "n =");
    for (int n : ns) out << fmt::format("{:>10}", n);
    out << "\n";
    for (const auto& method : Methods()) {
      if (std::isnan(result.Mse(scene, method, ns.front()))) continue;
      out << fmt::format("  {:<16}", method);
      for (int n : ns) out << fmt::format("{:>10.3e}", result.Mse(scene, method, n));
      out << "\n";
    }
  }
  return out.str();
}

bool PlotAdaptCurve(const fs::path& csv_path, const AdaptCurveResult& result, std::string* error) {
  std::vector<std::string> scenes;
  for (const auto& r : result.rows) {
    if (std::find(scenes.begin(), scenes.end(), r.scene) == scenes.end()) scenes.push_back(r.scene);
  }
  if (scenes.empty()) {
    if (error) *error = "nothing to plot";
    return false;
  }
  // Scenes the model was not trained on first: they carry the paper's claim.
  auto role_of = [&](const std::string& scene) {
    for (const auto& r : result.rows) {
      if (r.scene == scene) return r.role;
    }
    return std::string();
  };
  std::stable_sort(scenes.begin(), scenes.end(), [&](const std::string& a, const std::string& b) {
    return (role_of(a) != "in_distribution") > (role_of(b) != "in_distribution");
  });
  const int cols = std::min<int>(4, static_cast<int>(scenes.size()));
  const int rows = (static_cast<int>(scenes.size()) + cols - 1) / cols;
  fs::path png = csv_path;
  png.replace_extension(".png");
  fs::path script = csv_path;
  script.replace_extension(".gp");
  std::ostringstream gp;
  gp << "# Generated by terrafe adapt-curve: gnuplot " << script.filename().string() << "\n";
  gp << fmt::format("set terminal pngcairo size {},{} font 'Sans,10'\n", 380 * cols, 320 * rows + 40);
  gp << "set output " << GnuplotQuote(png) << "\n";
  gp << "set datafile separator ','\n";
  gp << "set logscale xy\nset grid\nset key top right font ',8'\n";
  gp << "set xtics (1,2,3,5,10,20,50,100)\nset format y '%.1e'\n";
  gp << "set xlabel 'n (online transitions)'\nset ylabel 'one-step MSE'\n";
  gp << fmt::format("set multiplot layout {},{} title 'Online adaptation: one-step MSE vs. n previous transitions "
                    "(quick-preset models)'\n",
                    rows, cols);
  const std::string csv = GnuplotQuote(csv_path);
  struct Line { const char* method; const char* title; const char* style; };
  const Line lines[] = {{"fe-window", "FE window LS (paper)", "lw 2 lc rgb '#1f77b4' pt 7 ps 0.6"},
                        {"fe-window-prior", "FE window LS + prior", "lw 2 lc rgb '#2ca02c' pt 5 ps 0.6"},
                        {"fe-rls", "FE RLS (rho = 1 - 1/n)", "lw 2 lc rgb '#ff7f0e' pt 9 ps 0.7"},
                        {"node", "NODE", "lw 2 dt 2 lc rgb '#d62728'"}};
  for (const auto& scene : scenes) {
    std::string role;
    for (const auto& r : result.rows) {
      if (r.scene == scene) role = r.role;
    }
    std::replace(role.begin(), role.end(), '_', ' ');
    gp << "set title '" << scene << " (" << role << ")' noenhanced\n";
    gp << "plot ";
    bool first = true;
    for (const auto& l : lines) {
      if (std::isnan(result.Mse(scene, l.method, result.rows.front().n)) &&
          std::none_of(result.rows.begin(), result.rows.end(),
                       [&](const AdaptCurveRow& r) { return r.scene == scene && r.method == l.method; })) {
        continue;
      }
      if (!first) gp << ", \\\n     ";
      first = false;
      gp << fmt::format("{} using (strcol(1) eq '{}' && strcol(3) eq '{}' ? $4 : 1/0):5 with linespoints {} title '{}'", csv,
                        scene, l.method, l.style, l.title);
    }
    gp << "\n";
  }
  gp << "unset multiplot\n";
  return WriteAndRenderGnuplot(script, gp.str(), error);
}



AdaptCurveResult RunAdaptCurveCommand(const fs::path& fe_dir, const fs::path& node_dir, const std::vector<fs::path>& data,
                                      const fs::path& out_dir, const AdaptCurveOptions& options) {
  const auto runs = LoadRuns(ExpandRunDirs(data), data::PreprocessOptions{});
  return RunAdaptCurveCommand(fe_dir, node_dir, runs.sets, data, out_dir, options);
}

AdaptCurveResult RunAdaptCurveCommand(const fs::path& fe_dir, const fs::path& node_dir,
                                      const std::vector<data::TransitionSet>& sets, const std::vector<fs::path>& data,
                                      const fs::path& out_dir, const AdaptCurveOptions& options) {
  const auto fe = train::LoadCheckpoint(ResolveCheckpointDir(fe_dir));
  std::optional<models::LoadedModel> node;
  if (!node_dir.empty()) node = train::LoadCheckpoint(ResolveCheckpointDir(node_dir));
  AdaptCurveOptions resolved = options;
  if (resolved.trained_scenes.empty()) resolved.trained_scenes = TrainedScenes(fe_dir);
  if (resolved.prior_scenes.empty() && resolved.stored_prior.size() == 0) {
    // The prior training stored beside the weights (model.json); checkpoints from before
    // runtime models have none, and RunAdaptCurve then says so.
    try {
      const auto runtime = models::LoadModel(fe_dir);
      const auto& alpha = runtime.manifest.prior.alpha;
      resolved.stored_prior = Eigen::Map<const Eigen::VectorXd>(alpha.data(), static_cast<Eigen::Index>(alpha.size()));
      resolved.stored_prior_scenes = runtime.manifest.prior.scenes;
    } catch (const models::RuntimeModelError&) {
    }
  }
  const auto result = RunAdaptCurve(fe.bases, node ? &node->bases : nullptr, sets, resolved);
  fs::create_directories(out_dir);
  nlohmann::json config = {{"fe_model", fe_dir.string()},
                           {"fe_steps", fe.manifest.step},
                           {"node_model", node_dir.string()},
                           {"node_steps", node ? node->manifest.step : 0},
                           {"window_sizes", options.window_sizes},
                           {"ridge_lambda", options.ridge_lambda},
                           {"max_queries_per_scene", options.max_queries_per_scene},
                           {"prior_source", result.prior_source},
                           {"prior_scenes", result.prior_scenes},
                           {"prior_includes_evaluated_scenes", result.prior_includes_evaluated},
                           {"prior", std::vector<double>(result.prior.data(), result.prior.data() + result.prior.size())}};
  for (const auto& d : data) config["data"].push_back(d.string());
  WriteFileAtomically(out_dir / "config.json", config.dump(2) + "\n");
  const fs::path csv = out_dir / "adapt_curve.csv";
  WriteAdaptCurveCsv(csv, result);
  std::cout << "one-step MSE vs n online transitions (raw units)\n"
            << (result.prior_source == "stored"
                    ? fmt::format("prior: the model's stored prior (its training scenes: {})\n",
                                  fmt::join(result.prior_scenes, ", "))
                    : fmt::format("prior: fitted on scenes {} of the evaluated data\n",
                                  fmt::join(result.prior_includes_evaluated, ", ")))
            << FormatAdaptCurveTable(result);
  if (!result.prior_includes_evaluated.empty()) {
    std::cerr << fmt::format("adapt-curve: the prior was fitted on evaluated scenes ({}): their fe-window-prior and "
                             "fe-rls rows use a prior that has seen their data\n",
                             fmt::join(result.prior_includes_evaluated, ", "));
  }
  std::string error;
  if (!PlotAdaptCurve(csv, result, &error)) std::cerr << "warning: " << error << "\n";
  std::cout << "wrote " << csv.string() << " and " << (out_dir / "adapt_curve.png").string() << "\n";
  return result;
}

}  // namespace terrafe::experiments
