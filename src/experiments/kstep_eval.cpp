#include "terrafe/experiments/kstep_eval.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <iostream>
#include <limits>
#include <numeric>
#include <optional>
#include <sstream>
#include <stdexcept>

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <nlohmann/json.hpp>

#include "terrafe/core/body_frame.h"
#include "terrafe/core/error.h"
#include "terrafe/core/file_io.h"
#include "terrafe/core/hash.h"
#include "terrafe/core/options.h"
#include "terrafe/core/rng.h"
#include "terrafe/core/statistics.h"
#include "terrafe/data/dataset.h"
#include "terrafe/experiments/datasets.h"
#include "terrafe/experiments/one_step_eval.h"
#include "terrafe/experiments/plotting.h"
#include "terrafe/models/checkpoint.h"
#include "terrafe/models/function_encoder.h"
#include "terrafe/models/rollout.h"
#include "terrafe/models/transition_batch.h"
#include "terrafe/models/unicycle.h"
#include "terrafe/models/zero_change.h"
#include "terrafe/train/checkpoint_io.h"

namespace terrafe::experiments {
namespace fs = std::filesystem;

std::string ToString(KStepExamples examples) {
  return examples == KStepExamples::kPreceding ? "preceding" : "elsewhere";
}

KStepExamples ParseKStepExamples(const std::string& name) {
  if (name == "preceding") return KStepExamples::kPreceding;
  if (name == "elsewhere") return KStepExamples::kElsewhere;
  throw std::invalid_argument("unknown k-step example source '" + name + "' (expected 'preceding' or 'elsewhere')");
}

std::string ToString(KStepEstimator estimator) {
  switch (estimator) {
    case KStepEstimator::kLeastSquares: return "ls";
    case KStepEstimator::kRolloutFit: return "rollout";
    case KStepEstimator::kMap: return "map";
    case KStepEstimator::kPriorRidge: return "prior-ridge";
    case KStepEstimator::kAffine: return "affine";
  }
  return "?";
}

KStepEstimator ParseKStepEstimator(const std::string& name) {
  if (name == "ls") return KStepEstimator::kLeastSquares;
  if (name == "rollout") return KStepEstimator::kRolloutFit;
  if (name == "map") return KStepEstimator::kMap;
  if (name == "prior-ridge") return KStepEstimator::kPriorRidge;
  if (name == "affine") return KStepEstimator::kAffine;
  throw std::invalid_argument("unknown coefficient estimator '" + name +
                              "' (expected 'ls', 'rollout', 'map', 'prior-ridge' or 'affine')");
}

std::string ToString(KStepBaseline baseline) {
  return baseline == KStepBaseline::kZeroChange ? "zero-change" : "unicycle";
}

bool ParseKStepBaseline(const std::string& name, KStepBaseline* baseline) {
  if (name == "zero-change") *baseline = KStepBaseline::kZeroChange;
  else if (name == "unicycle") *baseline = KStepBaseline::kUnicycle;
  else return false;
  return true;
}

namespace {

bool UsesPrior(KStepEstimator e) { return e == KStepEstimator::kMap || e == KStepEstimator::kPriorRidge; }

}  // namespace

bool KStepOptions::IsValid(std::string* error) const {
  OptionsChecker check("KStepOptions");
  check.Require(!scenes.empty(), "scenes", "[]", "must name at least one scene");
  for (const auto& scene : scenes) check.Require(!scene.empty(), "scenes", "''", "scene names must not be empty");
  check.Require(horizon_steps >= 1, "horizon_steps", horizon_steps, "must be >= 1");
  check.Require(rollouts_per_model >= 1, "rollouts_per_model", rollouts_per_model, "must be >= 1");
  check.Require(example_transitions >= 1, "example_transitions", example_transitions, "must be >= 1");
  check.Require(std::isfinite(ridge_lambda) && ridge_lambda > 0.0, "ridge_lambda", ridge_lambda, "must be finite and > 0");
  check.Require(!estimators.empty(), "estimators", "[]", "must name at least one coefficient estimator");
  std::string fit_error;
  check.Require(rollout_fit.IsValid(&fit_error), "rollout_fit", "{...}", fit_error);
  check.Require(!prior_weights.empty(), "prior_weights", "[]", "must hold at least one weight");
  for (double w : prior_weights) {
    check.Require(!std::isnan(w) && w >= 0.0, "prior_weights", w, "must be >= 0 (inf: the prior itself)");
  }
  for (std::size_t i = 0; i < prior_weights.size(); ++i) {
    for (std::size_t j = 0; j < i; ++j) {
      check.Require(prior_weights[i] != prior_weights[j], "prior_weights", prior_weights[i], "must not repeat");
    }
  }
  for (const auto& scene : prior_scenes) check.Require(!scene.empty(), "prior_scenes", "''", "scene names must not be empty");
  check.Require(std::isfinite(prior_shrink) && prior_shrink > 0.0, "prior_shrink", prior_shrink, "must be finite and > 0");
  for (std::size_t i = 0; i < baselines.size(); ++i) {
    for (std::size_t j = 0; j < i; ++j) {
      check.Require(baselines[i] != baselines[j], "baselines", ToString(baselines[i]), "must not repeat");
    }
  }
  return check.Finish(error);
}

const KStepCurve* KStepResult::Find(const std::string& label, const std::string& scene) const {
  for (const auto& c : curves) {
    if (c.label == label && c.scene == scene) return &c;
  }
  return nullptr;
}

std::vector<StateArray> LoggedStates(const LogWindow& window, int steps) {
  const auto& t = window.set->transitions;
  if (window.start + static_cast<std::size_t>(steps) > t.size()) {
    throw std::invalid_argument(fmt::format("window [{}, {}) runs past the end of '{}' ({} transitions)", window.start,
                                            window.start + static_cast<std::size_t>(steps), window.set->source, t.size()));
  }
  std::vector<StateArray> states;
  states.reserve(static_cast<std::size_t>(steps) + 1);
  states.push_back(t[window.start].state);
  for (int i = 1; i <= steps; ++i) {
    const std::size_t j = window.start + static_cast<std::size_t>(i);
    // A set is an unbroken chain: the next transition's state is x_{t+1}; the last one's comes from its delta.
    states.push_back(j < t.size() ? t[j].state : ApplyBodyFrameDelta(t[j - 1].state, t[j - 1].delta));
  }
  return states;
}

std::vector<Eigen::VectorXd> FitWindowCoefficients(const models::BasisSet& model,
                                                   const std::vector<std::vector<data::Transition>>& examples,
                                                   double lambda, const adapt::PriorShrinkage* shrinkage,
                                                   bool affine) {
  if (model.config().kind != models::ModelKind::kFunctionEncoder) {
    return std::vector<Eigen::VectorXd>(examples.size(), Eigen::VectorXd::Ones(model.num_bases()));
  }
  // One batch for every window's examples; then one small ridge solve per window.
  std::vector<data::Transition> all;
  for (std::size_t w = 0; w < examples.size(); ++w) {
    if (examples[w].empty()) throw std::invalid_argument(fmt::format("FE coefficient fit: window {} has no examples", w));
    all.insert(all.end(), examples[w].begin(), examples[w].end());
  }
  if (all.empty()) return {};
  const models::ModelBatch batch = models::ToModelBatch(all);
  const auto increments = model.Increments(batch);
  // FE + Res: α is fitted on dx − g_res.
  const models::StateBatch targets = models::TargetBatch(all) - model.ResidualIncrement(batch);
  std::vector<Eigen::VectorXd> alphas;
  alphas.reserve(examples.size());
  Eigen::Index row = 0;
  for (const auto& window_examples : examples) {
    const auto n = static_cast<Eigen::Index>(window_examples.size());
    std::vector<models::StateBatch> slice;
    slice.reserve(increments.size());
    for (const auto& g : increments) slice.emplace_back(g.middleRows(row, n));
    const auto system = models::BuildCoefficientSystem(slice, targets.middleRows(row, n));
    alphas.push_back(shrinkage ? adapt::SolveTowardPrior(system, lambda, *shrinkage)
                     : affine  ? models::SolveAffineRidge(system, lambda)
                               : models::SolveRidge(system, lambda));
    row += n;
  }
  return alphas;
}

namespace {

void CheckWindows(const std::vector<LogWindow>& windows, int steps) {
  if (steps < 0) throw std::invalid_argument("RolloutOverLog: steps must be >= 0");
  for (std::size_t w = 0; w < windows.size(); ++w) {
    if (windows[w].set == nullptr) throw std::invalid_argument(fmt::format("RolloutOverLog: window {} has no set", w));
    if (windows[w].start + static_cast<std::size_t>(steps) > windows[w].set->size()) {
      throw std::invalid_argument(fmt::format("RolloutOverLog: window [{}, {}) runs past the end of '{}' ({} transitions)",
                                              windows[w].start, windows[w].start + static_cast<std::size_t>(steps),
                                              windows[w].set->source, windows[w].set->size()));
    }
  }
}

std::vector<StateArray> WindowStarts(const std::vector<LogWindow>& windows) {
  std::vector<StateArray> start(windows.size());
  for (std::size_t w = 0; w < windows.size(); ++w) start[w] = windows[w].set->transitions[windows[w].start].state;
  return start;
}

// The logged commands and sample times of each window, open loop.
models::RolloutInputs LoggedInputs(const std::vector<LogWindow>& windows) {
  return [&windows](std::size_t w, int i) {
    const auto& logged = windows[w].set->transitions[windows[w].start + static_cast<std::size_t>(i)];
    return models::RolloutStepInput{logged.command, logged.dt};
  };
}

}  // namespace

std::vector<std::vector<StateArray>> RolloutOverLog(const models::BasisSet& model,
                                                    const std::vector<Eigen::VectorXd>& coefficients,
                                                    const std::vector<LogWindow>& windows, int steps) {
  if (coefficients.size() != windows.size()) {
    throw std::invalid_argument(fmt::format("RolloutOverLog: {} windows but {} coefficient vectors", windows.size(),
                                            coefficients.size()));
  }
  CheckWindows(windows, steps);
  const int k = model.num_bases();
  Eigen::MatrixXd alpha(static_cast<Eigen::Index>(windows.size()), k);  // [window, basis]
  for (std::size_t w = 0; w < windows.size(); ++w) {
    if (coefficients[w].size() != k) {
      throw std::invalid_argument(fmt::format("RolloutOverLog: window {} has {} coefficients, the model {} bases", w,
                                              coefficients[w].size(), k));
    }
    alpha.row(static_cast<Eigen::Index>(w)) = coefficients[w].transpose();
  }
  auto paths = models::Rollout(model, WindowStarts(windows), alpha, std::vector<int>(windows.size(), steps),
                               LoggedInputs(windows));
  return std::move(paths.states);
}

std::vector<std::vector<StateArray>> RolloutOverLog(const models::DynamicsModel& model,
                                                    const std::vector<LogWindow>& windows, int steps) {
  CheckWindows(windows, steps);
  auto paths =
      models::Rollout(model, WindowStarts(windows), std::vector<int>(windows.size(), steps), LoggedInputs(windows));
  return std::move(paths.states);
}

double StateSquaredError(const StateArray& predicted, const StateArray& logged) {
  for (double v : predicted) {
    if (!std::isfinite(v)) return std::numeric_limits<double>::infinity();
  }
  const double heading = std::remainder(predicted[kPsi] - logged[kPsi], 2.0 * M_PI);
  double sum = heading * heading;
  for (int c : {kPx, kPy, kVx, kVy, kWz}) sum += (predicted[c] - logged[c]) * (predicted[c] - logged[c]);
  return sum / static_cast<double>(kStateDim);
}

namespace {

std::vector<const data::TransitionSet*> SceneSets(const std::vector<data::TransitionSet>& sets,
                                                  const std::string& scene) {
  std::vector<const data::TransitionSet*> out;
  for (const auto& set : sets) {
    if (set.scene == scene) out.push_back(&set);
  }
  return out;
}

}  // namespace

std::vector<KStepDraw> DrawKStepRollouts(const std::vector<data::TransitionSet>& sets, const std::string& scene,
                                         const KStepOptions& options, std::uint64_t replica) {
  Validate(options);
  const auto scene_sets = SceneSets(sets, scene);
  if (scene_sets.empty()) {
    std::string present;
    for (const auto& s : data::SceneLabels(sets)) present += (present.empty() ? "" : ", ") + (s.empty() ? "''" : s);
    throw Error("k-step: no transitions of scene '" + scene + "' in the data (scenes present: " + present + ")");
  }
  const auto h = static_cast<std::size_t>(options.horizon_steps);
  const auto n = static_cast<std::size_t>(options.example_transitions);
  const bool preceding = options.examples == KStepExamples::kPreceding;
  std::size_t total = 0, longest = 0;
  std::vector<LogWindow> eligible;
  for (const auto* set : scene_sets) {
    total += set->size();
    longest = std::max(longest, set->size());
    const std::size_t first = preceding ? n : 0;
    for (std::size_t start = first; start + h <= set->size(); ++start) eligible.push_back({set, start});
  }
  if (!preceding && total < h + n) eligible.clear();
  if (eligible.empty()) {
    if (preceding) {
      throw Error(fmt::format(
          "k-step: scene '{}' has no segment with {} consecutive transitions ({} example_transitions before a "
          "{}-step horizon); the longest of its {} segments has {} (draw the examples elsewhere in the scene: "
          "--examples-from elsewhere; or use fewer examples or a shorter horizon)",
          scene, n + h, n, h, scene_sets.size(), longest));
    }
    throw Error(fmt::format(
        "k-step: scene '{}' cannot give a {}-step window plus {} example transitions outside it: the longest of its "
        "{} segments has {} transitions, {} in all",
        scene, h, n, scene_sets.size(), longest, total));
  }
  // The stream depends on the scene's name and the replica only, not on which other scenes run.
  Rng rng = Rng(options.seed).Fork(Fnv1a64(scene) ^ (0x9e3779b97f4a7c15ULL * (replica + 1)));
  const auto rollouts = static_cast<std::size_t>(options.rollouts_per_model);
  std::vector<LogWindow> chosen;
  if (eligible.size() >= rollouts) {
    // Partial Fisher–Yates: distinct windows.
    for (std::size_t i = 0; i < rollouts; ++i) {
      const auto j = static_cast<std::size_t>(rng.UniformInt(static_cast<std::int64_t>(i),
                                                             static_cast<std::int64_t>(eligible.size() - 1)));
      std::swap(eligible[i], eligible[j]);
      chosen.push_back(eligible[i]);
    }
  } else {
    for (std::size_t i = 0; i < rollouts; ++i) {
      chosen.push_back(eligible[static_cast<std::size_t>(rng.UniformInt(0, static_cast<std::int64_t>(eligible.size() - 1)))]);
    }
  }
  std::vector<KStepDraw> draws;
  draws.reserve(chosen.size());
  for (const auto& window : chosen) {
    KStepDraw draw{window, {}};
    const auto& t = window.set->transitions;
    if (preceding) {
      draw.examples.assign(t.begin() + static_cast<std::ptrdiff_t>(window.start - n),
                           t.begin() + static_cast<std::ptrdiff_t>(window.start));
    } else {
      std::vector<const data::Transition*> outside;
      outside.reserve(total);
      for (const auto* set : scene_sets) {
        for (std::size_t i = 0; i < set->size(); ++i) {
          if (set == window.set && i >= window.start && i < window.start + h) continue;
          outside.push_back(&set->transitions[i]);
        }
      }
      for (std::size_t i = 0; i < n; ++i) {
        const auto j = static_cast<std::size_t>(
            rng.UniformInt(static_cast<std::int64_t>(i), static_cast<std::int64_t>(outside.size() - 1)));
        std::swap(outside[i], outside[j]);
        draw.examples.push_back(*outside[i]);
      }
    }
    draws.push_back(std::move(draw));
  }
  return draws;
}

namespace {

std::vector<KStepRollout> ScorePredicted(const std::vector<std::vector<StateArray>>& predicted,
                                         const std::vector<LogWindow>& windows, const KStepOptions& options,
                                         double* dt_sum, long* dt_count);

struct RolloutFitCost {
  long updates = 0, rollouts = 0, basis_evaluations = 0;
  std::vector<double> reductions;
};

std::vector<KStepRollout> ScoreRollouts(const models::BasisSet& model, const std::vector<KStepDraw>& draws,
                                        const KStepOptions& options, KStepEstimator estimator,
                                        const adapt::PriorShrinkage* shrinkage, RolloutFitCost* cost, double* dt_sum,
                                        long* dt_count) {
  std::vector<LogWindow> windows;
  std::vector<std::vector<data::Transition>> examples;
  for (const auto& d : draws) {
    windows.push_back(d.window);
    examples.push_back(d.examples);
  }
  auto alphas = FitWindowCoefficients(model, examples, options.ridge_lambda, shrinkage,
                                      estimator == KStepEstimator::kAffine);
  if (estimator == KStepEstimator::kRolloutFit) {
    for (std::size_t w = 0; w < alphas.size(); ++w) {
      const auto fit = adapt::FitRolloutCoefficients(model, examples[w], alphas[w], options.rollout_fit);
      alphas[w] = fit.coefficients;
      ++cost->updates;
      cost->rollouts += fit.rollouts;
      cost->basis_evaluations += fit.basis_evaluations;
      if (fit.initial_cost > 0 && std::isfinite(fit.initial_cost)) cost->reductions.push_back(fit.final_cost / fit.initial_cost);
    }
  }
  return ScorePredicted(RolloutOverLog(model, alphas, windows, options.horizon_steps), windows, options, dt_sum,
                        dt_count);
}

std::vector<LogWindow> Windows(const std::vector<KStepDraw>& draws) {
  std::vector<LogWindow> windows;
  for (const auto& d : draws) windows.push_back(d.window);
  return windows;
}

std::vector<KStepRollout> ScoreBaseline(KStepBaseline baseline, const std::vector<KStepDraw>& draws,
                                        const KStepOptions& options) {
  const models::UnicycleModel unicycle;
  const models::ZeroChangeModel zero_change;
  const models::DynamicsModel& model =
      baseline == KStepBaseline::kUnicycle ? static_cast<const models::DynamicsModel&>(unicycle) : zero_change;
  const auto windows = Windows(draws);
  return ScorePredicted(RolloutOverLog(model, windows, options.horizon_steps), windows, options, nullptr, nullptr);
}

std::vector<KStepRollout> ScorePredicted(const std::vector<std::vector<StateArray>>& predicted,
                                         const std::vector<LogWindow>& windows, const KStepOptions& options,
                                         double* dt_sum, long* dt_count) {
  std::vector<KStepRollout> out;
  for (std::size_t w = 0; w < windows.size(); ++w) {
    const auto logged = LoggedStates(windows[w], options.horizon_steps);
    KStepRollout r;
    r.source = windows[w].set->source;
    r.start_time = windows[w].set->transitions[windows[w].start].time;
    double acc = 0.0;
    for (int k = 1; k <= options.horizon_steps; ++k) {
      const double e = StateSquaredError(predicted[w][static_cast<std::size_t>(k)], logged[static_cast<std::size_t>(k)]);
      if (std::isinf(e) && r.diverged_at == 0) r.diverged_at = k;
      acc += e;
      r.accumulated.push_back(acc);
      const auto& p = predicted[w][static_cast<std::size_t>(k)];
      const auto& x = logged[static_cast<std::size_t>(k)];
      if (std::isinf(e)) {
        r.position_error.push_back(std::numeric_limits<double>::infinity());
        r.heading_error.push_back(std::numeric_limits<double>::infinity());
      } else {
        r.position_error.push_back(std::hypot(p[kPx] - x[kPx], p[kPy] - x[kPy]));
        r.heading_error.push_back(std::abs(std::remainder(p[kPsi] - x[kPsi], 2.0 * M_PI)));
      }
      if (dt_sum != nullptr) {
        *dt_sum += windows[w].set->transitions[windows[w].start + static_cast<std::size_t>(k) - 1].dt;
        ++*dt_count;
      }
    }
    out.push_back(std::move(r));
  }
  return out;
}

}  // namespace

KStepResult RunKStepEval(const std::vector<models::BasisSet>& models, const std::vector<std::string>& labels,
                         const std::vector<data::TransitionSet>& sets, const KStepOptions& options) {
  Validate(options);
  if (models.empty() && options.baselines.empty()) throw std::invalid_argument("k-step: no models to evaluate");
  if (!labels.empty() && labels.size() != models.size()) {
    throw std::invalid_argument(fmt::format("k-step: {} labels for {} models (give one --label per --model, or none)",
                                            labels.size(), models.size()));
  }
  KStepResult result;
  result.options = options;
  // One entry per model and estimator (a neural ODE: least squares only, i.e. α = 1).
  struct Entry {
    std::size_t model;
    KStepEstimator estimator;
    double weight = 0.0;  // map / prior-ridge
  };
  std::vector<Entry> entries;
  std::vector<std::string> model_labels, unique_labels;
  std::vector<std::uint64_t> replica;  // position of each entry within its label
  bool needs_prior = false;
  for (std::size_t m = 0; m < models.size(); ++m) {
    const std::string base = labels.empty() ? "model" + std::to_string(m) : labels[m];
    const bool fe = models[m].config().kind == models::ModelKind::kFunctionEncoder;
    for (const auto estimator : options.estimators) {
      if (!fe && estimator != options.estimators.front()) continue;
      const bool plain = !fe || estimator == KStepEstimator::kLeastSquares;
      const bool prior = fe && UsesPrior(estimator);
      needs_prior = needs_prior || prior;
      const std::vector<double> weights = prior ? options.prior_weights : std::vector<double>{0.0};
      for (const double w : weights) {
        entries.push_back({m, fe ? estimator : KStepEstimator::kLeastSquares, w});
        std::string label = plain ? base : base + "+" + ToString(estimator);
        if (prior && options.prior_weights.size() > 1) label += fmt::format("@{:g}", w);
        model_labels.push_back(label);
        replica.push_back(
            static_cast<std::uint64_t>(std::count(model_labels.begin(), model_labels.end() - 1, model_labels.back())));
        if (replica.back() == 0) unique_labels.push_back(model_labels.back());
      }
    }
  }
  for (const auto baseline : options.baselines) {
    if (std::find(unique_labels.begin(), unique_labels.end(), ToString(baseline)) != unique_labels.end()) {
      throw std::invalid_argument("k-step: a model is labelled '" + ToString(baseline) + "', the name of a baseline");
    }
    unique_labels.push_back(ToString(baseline));
    model_labels.push_back(ToString(baseline));
  }
  if (needs_prior && options.prior_scenes.empty()) {
    throw Error("k-step: the map / prior-ridge estimators need the scenes to fit the prior on (the models' training "
                "scenes: KStepOptions.prior_scenes, --prior-scenes; read from each model's data.json when the models "
                "are given as folders)");
  }
  RolloutFitCost fit_cost;
  double dt_sum = 0.0;
  long dt_count = 0;
  for (const auto& scene : options.scenes) {
    std::vector<std::vector<KStepDraw>> draws_of_replica;
    // The prior of each model for this scene: FitBayesPrior on the prior scenes but this one.
    std::vector<std::string> prior_scenes;
    for (const auto& s : options.prior_scenes) {
      if (s != scene && std::find(prior_scenes.begin(), prior_scenes.end(), s) == prior_scenes.end()) prior_scenes.push_back(s);
    }
    std::vector<data::TransitionSet> prior_sets;
    std::vector<int> prior_of(models.size(), -1);  // index into result.priors
    for (std::size_t e = 0; e < entries.size(); ++e) {
      const std::size_t m = entries[e].model;
      if (!UsesPrior(entries[e].estimator) || prior_of[m] >= 0) continue;
      if (prior_sets.empty()) {
        for (const auto& set : sets) {
          if (std::find(prior_scenes.begin(), prior_scenes.end(), set.scene) != prior_scenes.end()) prior_sets.push_back(set);
        }
        if (prior_sets.empty()) {
          throw Error(fmt::format("k-step: no transitions of the prior scenes ({}) in the data for the map / "
                                  "prior-ridge prior of scene '{}' (the evaluated scene is never one of them; "
                                  "--prior-scenes)",
                                  prior_scenes.empty() ? std::string("none left")
                                                       : fmt::format("{}", fmt::join(prior_scenes, ", ")),
                                  scene));
        }
      }
      KStepResult::Prior p;
      p.model = static_cast<int>(m);
      p.scene = scene;
      p.scenes = prior_scenes;
      p.prior = adapt::FitBayesPrior(models[m], prior_sets, options.ridge_lambda, options.prior_shrink);
      prior_of[m] = static_cast<int>(result.priors.size());
      result.priors.push_back(std::move(p));
    }
    for (std::size_t e = 0; e < entries.size(); ++e) {
      const std::size_t m = entries[e].model;
      while (draws_of_replica.size() <= replica[e]) {
        draws_of_replica.push_back(DrawKStepRollouts(sets, scene, options, draws_of_replica.size()));
      }
      std::optional<adapt::PriorShrinkage> shrinkage;
      if (UsesPrior(entries[e].estimator)) {
        shrinkage = adapt::MakePriorShrinkage(result.priors[static_cast<std::size_t>(prior_of[m])].prior,
                                              entries[e].estimator == KStepEstimator::kMap
                                                  ? adapt::ShrinkageMetric::kPrecision
                                                  : adapt::ShrinkageMetric::kIdentity,
                                              entries[e].weight);
      }
      for (auto& r : ScoreRollouts(models[m], draws_of_replica[replica[e]], options, entries[e].estimator,
                                   shrinkage ? &*shrinkage : nullptr, &fit_cost, &dt_sum, &dt_count)) {
        r.label = model_labels[e];
        r.model = static_cast<int>(m);
        r.scene = scene;
        result.rollouts.push_back(std::move(r));
      }
    }
    if (!options.baselines.empty() && draws_of_replica.empty()) {
      draws_of_replica.push_back(DrawKStepRollouts(sets, scene, options, 0));
    }
    for (const auto baseline : options.baselines) {
      for (auto& r : ScoreBaseline(baseline, draws_of_replica[0], options)) {
        r.label = ToString(baseline);
        r.model = -1;
        r.scene = scene;
        result.rollouts.push_back(std::move(r));
      }
    }
  }
  if (dt_count > 0) result.nominal_dt = dt_sum / static_cast<double>(dt_count);
  result.rollout_fit_updates = fit_cost.updates;
  result.rollout_fit_rollouts = fit_cost.rollouts;
  result.rollout_fit_basis_evaluations = fit_cost.basis_evaluations;
  if (!fit_cost.reductions.empty()) {
    std::sort(fit_cost.reductions.begin(), fit_cost.reductions.end());
    result.rollout_fit_cost_reduction = Quantile(fit_cost.reductions, 0.5);
  }
  for (const auto& label : unique_labels) {
    for (const auto& scene : options.scenes) {
      KStepCurve curve;
      curve.label = label;
      curve.scene = scene;
      curve.role = EvaluationRole(scene, false, {});  // RunKStepEval on model folders: from their data.json
      curve.models = static_cast<int>(std::count(model_labels.begin(), model_labels.end(), label));
      std::vector<const KStepRollout*> pool;
      for (const auto& r : result.rollouts) {
        if (r.label == label && r.scene == scene) pool.push_back(&r);
      }
      curve.rollouts = static_cast<long>(pool.size());
      for (const auto* r : pool) curve.diverged += r->diverged_at > 0;
      std::vector<double> values(pool.size());
      auto band = [&](int k, std::vector<double> KStepRollout::*of, std::vector<double>* median, std::vector<double>* p10,
                      std::vector<double>* p90) {
        for (std::size_t i = 0; i < pool.size(); ++i) values[i] = (pool[i]->*of)[static_cast<std::size_t>(k)];
        std::sort(values.begin(), values.end());
        median->push_back(QuantileOfSorted(values, 0.5));
        p10->push_back(QuantileOfSorted(values, 0.1));
        p90->push_back(QuantileOfSorted(values, 0.9));
      };
      for (int k = 0; k < options.horizon_steps; ++k) {
        band(k, &KStepRollout::accumulated, &curve.median, &curve.p10, &curve.p90);
        band(k, &KStepRollout::position_error, &curve.position.median, &curve.position.p10, &curve.position.p90);
        band(k, &KStepRollout::heading_error, &curve.heading.median, &curve.heading.p10, &curve.heading.p90);
      }
      result.curves.push_back(std::move(curve));
    }
  }
  return result;
}

KStepResult RunKStepEval(const std::vector<fs::path>& checkpoint_dirs, const std::vector<std::string>& labels,
                         const std::vector<data::TransitionSet>& sets, const KStepOptions& options) {
  Validate(options);
  if (!labels.empty() && labels.size() != checkpoint_dirs.size()) {
    throw std::invalid_argument(fmt::format("k-step: {} labels for {} models (give one --label per --model, or none)",
                                            labels.size(), checkpoint_dirs.size()));
  }
  std::vector<models::BasisSet> models;
  std::vector<std::string> names = labels;
  for (const auto& dir : checkpoint_dirs) {
    models.push_back(train::LoadCheckpoint(ResolveCheckpointDir(dir)).bases);
    if (labels.empty()) names.push_back((dir.has_filename() ? dir : dir.parent_path()).filename().string());
  }
  KStepOptions resolved = options;
  const bool needs_prior = std::any_of(options.estimators.begin(), options.estimators.end(), UsesPrior);
  if (needs_prior && resolved.prior_scenes.empty()) {
    // The models' own training scenes (data.json beside the checkpoint); FE models only, and they must agree.
    std::optional<std::vector<std::string>> scenes;
    for (std::size_t m = 0; m < models.size(); ++m) {
      if (models[m].config().kind != models::ModelKind::kFunctionEncoder) continue;
      fs::path dir = checkpoint_dirs[m];
      if (!dir.has_filename()) dir = dir.parent_path();
      TrainingProvenance provenance;
      if (!ReadTrainingProvenance(dir, &provenance) && !ReadTrainingProvenance(ResolveCheckpointDir(dir), &provenance)) {
        throw Error("k-step: no data.json (the training scenes) beside " + checkpoint_dirs[m].string() +
                    " for the map / prior-ridge prior; give --prior-scenes");
      }
      auto train_scenes = provenance.train_scenes;
      std::sort(train_scenes.begin(), train_scenes.end());
      if (scenes && *scenes != train_scenes) {
        throw Error("k-step: the FE models were trained on different scenes (" + checkpoint_dirs[m].string() +
                    "); the map / prior-ridge prior needs one set: give --prior-scenes");
      }
      scenes = train_scenes;
    }
    if (scenes) resolved.prior_scenes = *scenes;
  }
  KStepResult result = RunKStepEval(models, names, sets, resolved);
  // Roles from what the models were trained on: in-distribution when a model of the
  // curve's label was trained on the scene (its data.json), never by the scene's name.
  std::vector<std::vector<std::string>> trained(checkpoint_dirs.size());
  for (std::size_t m = 0; m < checkpoint_dirs.size(); ++m) trained[m] = TrainedScenes(checkpoint_dirs[m]);
  for (auto& curve : result.curves) {
    bool trained_on = false;
    for (std::size_t m = 0; m < names.size(); ++m) {
      trained_on = trained_on || (names[m] == curve.label && std::find(trained[m].begin(), trained[m].end(),
                                                                       curve.scene) != trained[m].end());
    }
    curve.role = EvaluationRole(curve.scene, trained_on, {});
  }
  return result;
}

void WriteKStepCsv(const fs::path& path, const KStepResult& result) {
  std::ostringstream out;
  out << "label,scene,role,step,time_s,median,p10,p90,rollouts,diverged\n";
  for (const auto& c : result.curves) {
    for (std::size_t k = 0; k < c.median.size(); ++k) {
      out << fmt::format("{},{},{},{},{:.4f},{:.9g},{:.9g},{:.9g},{},{}\n", c.label, c.scene, c.role, k + 1,
                         static_cast<double>(k + 1) * result.nominal_dt, c.median[k], c.p10[k], c.p90[k], c.rollouts,
                         c.diverged);
    }
  }
  WriteFileAtomically(path, out.str());
}

void WriteKStepRolloutsCsv(const fs::path& path, const KStepResult& result) {
  std::ostringstream out;
  out << "label,model,scene,source,start_time,diverged_at";
  for (int k = 1; k <= result.options.horizon_steps; ++k) out << ",A_" << k;
  out << "\n";
  for (const auto& r : result.rollouts) {
    out << fmt::format("{},{},{},{},{:.4f},{}", r.label, r.model, r.scene, r.source, r.start_time, r.diverged_at);
    for (double a : r.accumulated) out << fmt::format(",{:.6g}", a);
    out << "\n";
  }
  WriteFileAtomically(path, out.str());
}

namespace {

// The role of a scene in the tables: its curves' roles (they differ when one label's
// models were trained on it and another's not), joined by "/".
std::string SceneRole(const KStepResult& result, const std::string& scene) {
  std::vector<std::string> roles;
  for (const auto& c : result.curves) {
    if (c.scene == scene && std::find(roles.begin(), roles.end(), c.role) == roles.end()) roles.push_back(c.role);
  }
  return roles.empty() ? EvaluationRole(scene, false, {}) : fmt::format("{}", fmt::join(roles, "/"));
}

// Steps at which the table reports A_k: 1 s, 5 s, 10 s within the horizon, and the horizon.
std::vector<int> TableSteps(const KStepResult& result) {
  const int h = result.options.horizon_steps;
  std::vector<int> steps;
  for (double t : {1.0, 5.0, 10.0}) {
    const int k = static_cast<int>(std::lround(t / result.nominal_dt));
    if (k >= 1 && k <= h && std::find(steps.begin(), steps.end(), k) == steps.end()) steps.push_back(k);
  }
  if (std::find(steps.begin(), steps.end(), h) == steps.end()) steps.push_back(h);
  return steps;
}

}  // namespace

std::string FormatKStepTable(const KStepResult& result) {
  const auto steps = TableSteps(result);
  std::ostringstream out;
  for (const auto& scene : result.options.scenes) {
    out << fmt::format("{} ({})\n  {:<12}", scene, SceneRole(result, scene), "label");
    for (int k : steps) out << fmt::format(" {:>30}", fmt::format("A at {:.1f} s (k={})", k * result.nominal_dt, k));
    out << fmt::format(" {:>9} {:>9}\n", "rollouts", "diverged");
    for (const auto& c : result.curves) {
      if (c.scene != scene) continue;
      out << fmt::format("  {:<12}", c.label);
      for (int k : steps) {
        const auto i = static_cast<std::size_t>(k - 1);
        out << fmt::format(" {:>30}", fmt::format("{:.3e} [{:.2e}, {:.2e}]", c.median[i], c.p10[i], c.p90[i]));
      }
      out << fmt::format(" {:>9} {:>9}\n", c.rollouts, c.diverged);
    }
  }
  return out.str();
}

std::string FormatKStepMarkdown(const KStepResult& result) {
  const auto steps = TableSteps(result);
  auto cell = [](const std::vector<double>& median, const std::vector<double>& p10, const std::vector<double>& p90,
                 std::size_t i, const char* format) {
    auto number = [&](double v) { return std::isfinite(v) ? fmt::format(fmt::runtime(format), v) : std::string("inf"); };
    return number(median[i]) + " [" + number(p10[i]) + ", " + number(p90[i]) + "]";
  };
  std::ostringstream out;
  out << fmt::format(
      "# k-step error of open-loop rollouts over logged commands\n\n"
      "{} rollouts per model and scene, {}-step horizon ({:.1f} s at a mean dt of {:.3f} s), FE coefficients from the "
      "{} {} example transitions, λ = {:g}, seed {}. Each cell: median [10 %, 90 %] over the pooled rollouts; the same "
      "windows for every label. Position error |p̂ − p| in metres (world frame), heading error |wrap(ψ̂ − ψ)| in "
      "radians, both at that time; A = accumulated MSE (raw units, mean over the 6 state components, summed over the "
      "steps so far).\n",
      result.options.rollouts_per_model, result.options.horizon_steps,
      result.options.horizon_steps * result.nominal_dt, result.nominal_dt, result.options.example_transitions,
      result.options.examples == KStepExamples::kPreceding ? "preceding" : "elsewhere-drawn",
      result.options.ridge_lambda, result.options.seed);
  if (result.rollout_fit_updates > 0) {
    out << fmt::format(
        "\n'+rollout' labels: α refined by the rollout fit (adapt/rollout_fit.h; pieces of {} steps, {} Gauss–Newton "
        "iterations) from the LS fit on the same examples: {} updates, {:.0f} piece rollouts and {:.0f} basis "
        "evaluations (rows × steps × k) per update; median window cost after / before {:.3f}.\n",
        result.options.rollout_fit.horizon_steps, result.options.rollout_fit.iterations, result.rollout_fit_updates,
        static_cast<double>(result.rollout_fit_rollouts) / result.rollout_fit_updates,
        static_cast<double>(result.rollout_fit_basis_evaluations) / result.rollout_fit_updates,
        result.rollout_fit_cost_reduction);
  }
  if (!result.priors.empty()) {
    const std::string weights = fmt::format("{:g}", fmt::join(result.options.prior_weights, ", "));
    const std::string scenes = fmt::format("{}", fmt::join(result.options.prior_scenes, ", "));
    out << fmt::format(
        "\n'+map' / '+prior-ridge' labels: the ridge fit shrunk toward the training terrains' prior ᾱ instead of "
        "toward 0 (adapt/prior_shrinkage.h; map: penalty w (σ̄²/n)(α − ᾱ)ᵀP0⁻¹(α − ᾱ), w = 1 the Gaussian posterior; "
        "prior-ridge: w ||α − ᾱ||²), w = {}; prior fitted (FitBayesPrior, shrink {:g}) on {}, the evaluated scene "
        "always left out.\n",
        weights, result.options.prior_shrink, scenes);
  }
  for (const auto& scene : result.options.scenes) {
    out << fmt::format("\n## {} ({})\n\n| label |", scene, SceneRole(result, scene));
    for (int k : steps) out << fmt::format(" position at {0:.1f} s (m) | heading at {0:.1f} s (rad) | A at {0:.1f} s |", k * result.nominal_dt);
    out << " rollouts | diverged |\n|---|";
    for (std::size_t i = 0; i < steps.size(); ++i) out << "---|---|---|";
    out << "---|---|\n";
    for (const auto& c : result.curves) {
      if (c.scene != scene) continue;
      out << "| " << c.label << " |";
      for (int k : steps) {
        const auto i = static_cast<std::size_t>(k - 1);
        out << " " << cell(c.position.median, c.position.p10, c.position.p90, i, "{:.3f}") << " | "
            << cell(c.heading.median, c.heading.p10, c.heading.p90, i, "{:.3f}") << " | "
            << cell(c.median, c.p10, c.p90, i, "{:.3g}") << " |";
      }
      out << fmt::format(" {} | {} |\n", c.rollouts, c.diverged);
    }
  }
  return out.str();
}

void WriteKStepSummaryCsv(const fs::path& path, const KStepResult& result) {
  const auto steps = TableSteps(result);
  std::ostringstream out;
  out << "label,scene,role,step,time_s,position_m_median,position_m_p10,position_m_p90,heading_rad_median,"
         "heading_rad_p10,heading_rad_p90,accumulated_median,accumulated_p10,accumulated_p90,rollouts,diverged\n";
  for (const auto& c : result.curves) {
    for (int k : steps) {
      const auto i = static_cast<std::size_t>(k - 1);
      out << fmt::format("{},{},{},{},{:.4f},{:.9g},{:.9g},{:.9g},{:.9g},{:.9g},{:.9g},{:.9g},{:.9g},{:.9g},{},{}\n",
                         c.label, c.scene, c.role, k, k * result.nominal_dt, c.position.median[i], c.position.p10[i],
                         c.position.p90[i], c.heading.median[i], c.heading.p10[i], c.heading.p90[i], c.median[i],
                         c.p10[i], c.p90[i], c.rollouts, c.diverged);
    }
  }
  WriteFileAtomically(path, out.str());
}

bool PlotKStep(const fs::path& png, const KStepResult& result, std::string* error) {
  if (result.curves.empty()) {
    if (error) *error = "k-step plot: nothing to plot";
    return false;
  }
  fs::path dat_path = png, gp_path = png;
  dat_path.replace_extension(".dat");
  gp_path.replace_extension(".gp");
  // One index block per curve: time_s median p10 p90 (non-finite values written as NaN: gnuplot skips them).
  std::ostringstream dat;
  auto finite = [](double v) { return std::isfinite(v) ? fmt::format("{:.9g}", v) : std::string("NaN"); };
  for (const auto& c : result.curves) {
    dat << "# " << c.label << " " << c.scene << "\n";
    for (std::size_t k = 0; k < c.median.size(); ++k) {
      dat << fmt::format("{:.4f} {} {} {}\n", static_cast<double>(k + 1) * result.nominal_dt, finite(c.median[k]),
                         finite(c.p10[k]), finite(c.p90[k]));
    }
    dat << "\n\n";
  }
  WriteFileAtomically(dat_path, dat.str());
  std::vector<std::string> labels;
  for (const auto& c : result.curves) {
    if (std::find(labels.begin(), labels.end(), c.label) == labels.end()) labels.push_back(c.label);
  }
  const std::vector<std::string> colors{"#1565c0", "#c62828", "#2e7d32", "#6a1b9a", "#ef6c00"};
  const auto& scenes = result.options.scenes;
  const int cols = static_cast<int>(scenes.size());
  std::ostringstream gp;
  gp << "# terrafe k-step error: gnuplot " << gp_path.filename().string() << "\n"
     << fmt::format("set terminal pngcairo size {},480 font 'DejaVu Sans,11'\n", std::max(560, 520 * cols))
     << "set output " << GnuplotQuote(png) << "\n"
     << fmt::format("set multiplot layout 1,{} title 'Accumulated k-step MSE of open-loop rollouts over logged "
                    "commands: median, band = 10-90 %'\n",
                    cols)
     << "set logscale y\nset format y '10^{%T}'\nset grid\nset key top left font ',10'\n"
     << "set xlabel 'prediction horizon (s)'\nset ylabel 'accumulated MSE (raw units)'\n"
     << fmt::format("set xrange [0:{:.4f}]\n", result.options.horizon_steps * result.nominal_dt);
  for (const auto& scene : scenes) {
    std::string role = SceneRole(result, scene);
    std::replace(role.begin(), role.end(), '_', ' ');
    // Headroom above the data for the key: two decades over the highest band.
    double lo = std::numeric_limits<double>::infinity(), hi = 0.0;
    for (const auto& c : result.curves) {
      if (c.scene != scene) continue;
      for (double v : c.p10) {
        if (std::isfinite(v) && v > 0.0) lo = std::min(lo, v);
      }
      for (double v : c.p90) {
        if (std::isfinite(v)) hi = std::max(hi, v);
      }
    }
    if (std::isfinite(lo) && hi > lo) gp << fmt::format("set yrange [{:.3g}:{:.3g}]\n", lo / 2.0, hi * 100.0);
    else gp << "set yrange [*:*]\n";
    gp << "set title '" << scene << " (" << role << ")' noenhanced\nplot ";
    bool first = true;
    for (std::size_t b = 0; b < result.curves.size(); ++b) {
      const auto& c = result.curves[b];
      if (c.scene != scene) continue;
      const auto l = static_cast<std::size_t>(std::find(labels.begin(), labels.end(), c.label) - labels.begin());
      const std::string& color = colors[l % colors.size()];
      gp << (first ? "" : ", \\\n     ") << GnuplotQuote(dat_path) << " index " << b
         << " using 1:3:4 with filledcurves fs transparent solid 0.2 noborder lc rgb '" << color << "' notitle, \\\n     "
         << GnuplotQuote(dat_path) << " index " << b << " using 1:2 with lines lw 2 lc rgb '" << color << "' title '"
         << c.label << fmt::format(" ({} models, {} rollouts{})' noenhanced", c.models, c.rollouts,
                                   c.diverged ? fmt::format(", {} diverged", c.diverged) : "");
      first = false;
    }
    gp << "\n";
  }
  gp << "unset multiplot\n";
  return WriteAndRenderGnuplot(gp_path, gp.str(), error);
}

KStepResult RunKStepCommand(const std::vector<fs::path>& model_dirs, const std::vector<std::string>& labels,
                            const std::vector<fs::path>& data, const fs::path& out_dir, const KStepOptions& options) {
  Validate(options);
  const auto runs = LoadRuns(ExpandRunDirs(data), data::PreprocessOptions{});
  return RunKStepCommand(model_dirs, labels, runs.sets, data, out_dir, options);
}

KStepResult RunKStepCommand(const std::vector<fs::path>& model_dirs, const std::vector<std::string>& labels,
                            const std::vector<data::TransitionSet>& sets, const std::vector<fs::path>& data,
                            const fs::path& out_dir, const KStepOptions& options) {
  const auto t0 = std::chrono::steady_clock::now();
  const KStepResult result = RunKStepEval(model_dirs, labels, sets, options);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  fs::create_directories(out_dir);
  nlohmann::json config = {{"scenes", options.scenes},
                           {"horizon_steps", options.horizon_steps},
                           {"rollouts_per_model", options.rollouts_per_model},
                           {"example_transitions", options.example_transitions},
                           {"examples", ToString(options.examples)},
                           {"ridge_lambda", options.ridge_lambda},
                           {"seed", options.seed},
                           {"nominal_dt_s", result.nominal_dt},
                           {"error", "e_k = mean over (px, py, wrapped psi, vx, vy, wz) of squared error; A_k = sum e_1..e_k"},
                           {"labels", labels},
                           {"wall_s", seconds}};
  for (const auto e : options.estimators) config["estimators"].push_back(ToString(e));
  for (const auto b : options.baselines) config["baselines"].push_back(ToString(b));
  if (result.rollout_fit_updates > 0) {
    config["rollout_fit"] = {{"horizon_steps", options.rollout_fit.horizon_steps},
                             {"iterations", options.rollout_fit.iterations},
                             {"initial_damping", options.rollout_fit.initial_damping},
                             {"max_rejections", options.rollout_fit.max_rejections},
                             {"fd_step", options.rollout_fit.fd_step},
                             {"prior_weight", options.rollout_fit.prior_weight},
                             {"updates", result.rollout_fit_updates},
                             {"piece_rollouts_per_update",
                              static_cast<double>(result.rollout_fit_rollouts) / result.rollout_fit_updates},
                             {"basis_evaluations_per_update",
                              static_cast<double>(result.rollout_fit_basis_evaluations) / result.rollout_fit_updates},
                             {"median_cost_ratio_final_over_ls", result.rollout_fit_cost_reduction}};
  }
  if (!result.priors.empty()) {
    config["prior"] = {{"weights", nlohmann::json::array()},
                       {"shrink", options.prior_shrink},
                       {"source", "adapt::FitBayesPrior on the prior scenes' sets (the evaluated scene left out), "
                                  "lambda = ridge_lambda"},
                       {"fits", nlohmann::json::array()}};
    for (double w : options.prior_weights) config["prior"]["weights"].push_back(std::isinf(w) ? nlohmann::json("inf") : nlohmann::json(w));
    for (const auto& p : result.priors) {
      const auto& b = p.prior;
      config["prior"]["fits"].push_back(
          {{"model", p.model},
           {"scene", p.scene},
           {"scenes", p.scenes},
           {"sets", b.sets},
           {"transitions", b.transitions},
           {"mean", std::vector<double>(b.mean.data(), b.mean.data() + b.mean.size())},
           {"covariance_diagonal", b.variances()},
           {"noise_variance", std::vector<double>(b.noise_variance.data(), b.noise_variance.data() + kStateDim)}});
    }
  }
  for (const auto& m : model_dirs) config["models"].push_back(m.string());
  for (const auto& d : data) config["data"].push_back(d.string());
  WriteFileAtomically(out_dir / "config.json", config.dump(2) + "\n");
  WriteKStepCsv(out_dir / "kstep.csv", result);
  WriteKStepRolloutsCsv(out_dir / "kstep_rollouts.csv", result);
  WriteKStepSummaryCsv(out_dir / "kstep_summary.csv", result);
  WriteFileAtomically(out_dir / "kstep.md", FormatKStepMarkdown(result));
  std::cout << fmt::format("accumulated k-step MSE (raw units), median [p10, p90], {} rollouts per model, {} s\n",
                           options.rollouts_per_model, fmt::format("{:.1f}", seconds))
            << FormatKStepTable(result);
  std::string error;
  if (!PlotKStep(out_dir / "kstep.png", result, &error)) std::cerr << "warning: " << error << "\n";
  std::cout << FormatKStepMarkdown(result);
  std::cout << "wrote " << (out_dir / "kstep.md").string()
            << ", kstep_summary.csv, kstep.csv, kstep_rollouts.csv, kstep.png, config.json\n";
  return result;
}

}  // namespace terrafe::experiments
