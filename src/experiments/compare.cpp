#include "terrafe/experiments/compare.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <iostream>
#include <limits>
#include <map>
#include <optional>
#include <set>
#include <sstream>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "terrafe/adapt/calibration.h"
#include "terrafe/adapt/meta_estimators.h"
#include "terrafe/core/body_frame.h"
#include "terrafe/core/error.h"
#include "terrafe/core/file_io.h"
#include "terrafe/core/options.h"
#include "terrafe/core/se2.h"
#include "terrafe/core/statistics.h"
#include "terrafe/experiments/datasets.h"
#include "terrafe/experiments/kstep_eval.h"
#include "terrafe/experiments/one_step_eval.h"
#include "terrafe/experiments/plotting.h"
#include "terrafe/models/runtime_model.h"
#include "terrafe/train/checkpoint_io.h"

namespace terrafe::experiments {
namespace fs = std::filesystem;

namespace {
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

double MinOf(const std::vector<double>& v) { return v.empty() ? kNaN : *std::min_element(v.begin(), v.end()); }
double MaxOf(const std::vector<double>& v) { return v.empty() ? kNaN : *std::max_element(v.begin(), v.end()); }

Eigen::Map<const adapt::Vector6d> AsVector(const StateArray& a) { return Eigen::Map<const adapt::Vector6d>(a.data()); }

// A chain of transitions with no gap: x_{i+1} is the state after transition i.
bool Contiguous(const data::Transition& a, const data::Transition& b) {
  return std::abs(b.time - (a.time + a.dt)) < 1e-3;
}

}  // namespace

const std::vector<std::string>& CompareMethodNames() {
  static const std::vector<std::string> names{"zero-change", "unicycle", "linear-rls", "node",     "fe-prior",
                                              "fe-offline",  "fe-window", "fe-rls",    "fe-rls+cd", "fe-kalman",
                                              "fe-nlms",     "fe-bayes",  "nf-rls",    "alpaca",    "maml",
                                              "fe-res-rls",  "fe-rollout"};
  return names;
}

const std::vector<std::string>& DefaultCompareMethods() {
  static const std::vector<std::string> names = [] {
    std::vector<std::string> v;
    for (const auto& m : CompareMethodNames()) {
      if (m != "alpaca" && m != "maml" && m != "fe-res-rls" && m != "fe-rollout") v.push_back(m);
    }
    return v;
  }();
  return names;
}

void CheckCompareMethods(const std::vector<std::string>& methods) {
  if (methods.empty()) throw Error("compare: no method given");
  const auto& known = CompareMethodNames();
  for (const auto& m : methods) {
    if (std::find(known.begin(), known.end(), m) == known.end()) {
      throw Error(fmt::format("compare: unknown method '{}' (known: {})", m, fmt::join(known, ", ")));
    }
  }
}

std::string CompareMethodNeeds(const std::string& method) {
  if (method == "node") return "node";
  if (method == "nf-rls") return "nf";
  if (method == "alpaca" || method == "maml") return method;
  if (method == "fe-res-rls") return "fe-res";
  if (method.rfind("fe-", 0) == 0) return "fe";
  return "";
}

bool NeedsPriorData(const std::string& method) {
  return method == "fe-kalman" || method == "fe-nlms" || method == "fe-bayes";
}

bool CompareOptions::IsValid(std::string* error) const {
  OptionsChecker check("CompareOptions");
  std::string methods_error;
  bool methods_ok = true;
  try {
    CheckCompareMethods(methods);
  } catch (const Error& e) {
    methods_ok = false;
    methods_error = e.what();
  }
  check.Require(methods_ok, "methods", fmt::format("[{}]", fmt::join(methods, ",")), methods_error);
  check.Require(ridge_lambda > 0.0 && std::isfinite(ridge_lambda), "ridge_lambda", ridge_lambda, "must be > 0");
  check.Require(!horizons_s.empty(), "horizons_s", "[]", "must not be empty");
  for (double h : horizons_s) check.Require(h > 0.0 && h <= 600.0, "horizons_s", h, "must be in (0, 600] s");
  check.Require(kstep_every_s > 0.0, "kstep_every_s", kstep_every_s, "must be > 0");
  check.Require(window_size >= 1, "window_size", window_size, "must be >= 1");
  std::string rollout_error;
  check.Require(rollout.IsValid(&rollout_error), "rollout", "{...}", rollout_error);
  check.Require(rls_forgetting > 0.0 && rls_forgetting <= 1.0, "rls_forgetting", rls_forgetting, "must be in (0, 1]");
  check.Require(kalman_process_fraction >= 0.0, "kalman_process_fraction", kalman_process_fraction, "must be >= 0");
  check.Require(nlms_step > 0.0 && nlms_step < 2.0, "nlms_step", nlms_step, "must be in (0, 2)");
  check.Require(bayes_forgetting > 0.0 && bayes_forgetting <= 1.0, "bayes_forgetting", bayes_forgetting,
                "must be in (0, 1]");
  check.Require(bayes_prior_shrink > 0.0, "bayes_prior_shrink", bayes_prior_shrink, "must be > 0");
  check.Require(alpaca_forgetting > 0.0 && alpaca_forgetting <= 1.0, "alpaca_forgetting", alpaca_forgetting,
                "must be in (0, 1]");
  check.Require(maml_inner_steps >= -1 && maml_inner_steps <= 1000, "maml_inner_steps", maml_inner_steps,
                "must be in [0, 1000] (-1: as meta-trained)");
  check.Require(maml_inner_lr >= 0.0 && std::isfinite(maml_inner_lr), "maml_inner_lr", maml_inner_lr,
                "must be >= 0 (0: as meta-trained)");
  check.Require(maml_window >= 0, "maml_window", maml_window, "must be >= 0 (0: as meta-trained)");
  check.Require(after_switch_s > 0.0, "after_switch_s", after_switch_s, "must be > 0");
  check.Require(recovery.smoothing_s > 0.0, "recovery.smoothing_s", recovery.smoothing_s, "must be > 0");
  check.Require(recovery.recovery_factor > 1.0, "recovery.recovery_factor", recovery.recovery_factor, "must be > 1");
  return check.Finish(error);
}

std::vector<CompareStream> MakeCompareStreams(const std::vector<data::TransitionSet>& sets) {
  std::vector<CompareStream> streams;
  std::map<std::string, std::size_t> index;
  for (const auto& set : sets) {
    auto [it, inserted] = index.emplace(set.source, streams.size());
    if (inserted) streams.push_back({set.source, {}});
    streams[it->second].sets.push_back(set);
  }
  for (auto& s : streams) {
    std::stable_sort(s.sets.begin(), s.sets.end(),
                     [](const auto& a, const auto& b) { return a.start_time < b.start_time; });
    std::set<std::string> scenes;
    for (const auto& set : s.sets) scenes.insert(set.scene);
    s.name = scenes.size() == 1 && !scenes.begin()->empty() ? *scenes.begin() : fs::path(s.name).filename().string();
  }
  return streams;
}

namespace {

// Ridge toward the prior, so its in-sample error is never above the prior's.
Eigen::VectorXd OfflineSolve(const models::BasisSet& bases, const CompareStream& stream, const CompareOptions& options,
                             const Eigen::VectorXd& prior) {
  std::vector<data::Transition> scored;
  for (const auto& set : stream.sets) {
    for (const auto& t : set.transitions) {
      if (t.time >= options.score_from_s && adapt::IsUsableTransition(t)) scored.push_back(t);
    }
  }
  if (scored.empty()) throw Error("compare: stream '" + stream.name + "' has no scored transition for fe-offline");
  return adapt::BatchRidge(adapt::MakeSamples(bases, scored), options.ridge_lambda, prior).coefficients;
}

}  // namespace

std::unique_ptr<adapt::OnlineEstimator> MakeCompareEstimator(const std::string& method, const CompareModels& models,
                                                             const std::vector<data::TransitionSet>& prior_sets,
                                                             const CompareStream& stream,
                                                             const CompareOptions& options) {
  CheckCompareMethods({method});
  if (method == "zero-change") return std::make_unique<adapt::ZeroChangeEstimator>();
  if (method == "unicycle") return std::make_unique<adapt::UnicycleEstimator>();
  if (method == "linear-rls") {
    return std::make_unique<adapt::LinearFeatureRls>(method, options.rls_forgetting, options.ridge_lambda);
  }
  const std::string needs = CompareMethodNeeds(method);
  if (method == "alpaca") {
    if (!models.alpaca) throw Error("compare: method 'alpaca' needs an ALPaCA model (--alpaca) for seed " + models.seed);
    return std::make_unique<adapt::AlpacaEstimator>(method, models.alpaca, options.alpaca_forgetting);
  }
  if (method == "maml") {
    if (!models.maml) throw Error("compare: method 'maml' needs a MAML model (--maml) for seed " + models.seed);
    const auto& trained = models.maml->settings;
    adapt::MamlRunOptions run;
    run.inner_steps = options.maml_inner_steps >= 0 ? options.maml_inner_steps : trained.inner_steps;
    run.inner_lr = options.maml_inner_lr > 0.0 ? options.maml_inner_lr : trained.inner_lr;
    run.window = options.maml_window > 0 ? options.maml_window : trained.window;
    run.safeguard = options.maml_safeguard;
    auto node = std::shared_ptr<const models::BasisSet>(models.maml, &models.maml->node.bases);
    return std::make_unique<adapt::MamlEstimator>(method, node, run, trained.loss_weights);
  }
  const auto& bases = needs == "node"     ? models.node
                      : needs == "nf"     ? models.nf
                      : needs == "fe-res" ? models.fe_res
                                          : models.fe;
  if (!bases) {
    throw Error(fmt::format("compare: method '{}' needs {} bases (--{}) for seed {}", method,
                            needs == "nf" ? "Euler-integrator FE (Neural-Fly-style)" : needs, needs, models.seed));
  }
  if ((needs == "fe-res") != bases->has_residual()) {
    throw Error(fmt::format("compare: method '{}' needs {} model (--{}), the one given for seed {} is a '{}'", method,
                            needs == "fe-res" ? "an FE + Res (train --model fe-res)" : "a model without a residual",
                            needs, models.seed, models::ModelName(bases->config())));
  }
  const bool want_node = needs == "node";
  if (want_node != (bases->config().kind == models::ModelKind::kNeuralOde)) {
    throw Error(fmt::format("compare: method '{}' needs a {} model, the one given for seed {} is a '{}'", method,
                            want_node ? "node" : "fe", models.seed, models::ToString(bases->config().kind)));
  }
  if (method == "node") return std::make_unique<adapt::FixedCoefficientsEstimator>(method, bases, Eigen::VectorXd::Ones(1));
  const auto& fit_on = models.prior_sets && !models.prior_sets->empty() ? *models.prior_sets : prior_sets;
  adapt::BayesPrior prior;
  if (!fit_on.empty()) {
    prior = adapt::FitBayesPrior(*bases, fit_on, options.ridge_lambda, options.bayes_prior_shrink);
  } else {
    const Eigen::VectorXd& stored = needs == "nf" ? models.nf_prior : needs == "fe-res" ? models.fe_res_prior : models.fe_prior;
    if (stored.size() != bases->num_bases()) {
      throw Error(fmt::format("compare: method '{}' needs a prior: no prior data (--prior-data, --train-until, or the "
                              "training runs the model's data.json names) and seed {}'s model stores none",
                              method, models.seed));
    }
    if (NeedsPriorData(method)) {
      throw Error(fmt::format("compare: method '{}' needs the prior's spread and noise model, fitted on training data: "
                              "seed {} has only its model's stored prior mean (its training runs are not readable); "
                              "give --prior-data",
                              method, models.seed));
    }
    prior.mean = stored;
  }
  if (method == "fe-prior") return std::make_unique<adapt::FixedCoefficientsEstimator>(method, bases, prior.mean);
  if (method == "fe-offline") {
    return std::make_unique<adapt::FixedCoefficientsEstimator>(method, bases, OfflineSolve(*bases, stream, options, prior.mean));
  }
  adapt::AdaptationOptions a;
  a.ridge_lambda = options.ridge_lambda;
  a.forgetting = options.rls_forgetting;
  a.window_size = options.window_size;
  if (method == "fe-window") {
    a.method = adapt::EstimatorMethod::kSlidingWindow;
    return std::make_unique<adapt::AdapterEstimator>(method, bases, a, prior.mean);
  }
  if (method == "fe-rollout") {
    return std::make_unique<adapt::RolloutFitEstimator>(method, bases, options.rollout.With(a), prior.mean);
  }
  if (method == "fe-rls" || method == "nf-rls" || method == "fe-res-rls") return std::make_unique<adapt::AdapterEstimator>(method, bases, a, prior.mean);
  if (method == "fe-rls+cd") {
    a.change_detection.enabled = true;
    return std::make_unique<adapt::AdapterEstimator>(method, bases, a, prior.mean);
  }
  if (method == "fe-kalman") {
    adapt::KalmanOptions k;
    k.process_noise = options.kalman_process_fraction * prior.covariance.trace() / bases->num_bases();
    return std::make_unique<adapt::KalmanEstimator>(method, bases, k, prior.mean, prior.covariance, prior.noise_variance);
  }
  if (method == "fe-nlms") {
    adapt::NlmsOptions n;
    n.step = options.nlms_step;
    return std::make_unique<adapt::NlmsEstimator>(method, bases, n, prior.mean, prior.noise_variance.cwiseSqrt().cwiseInverse());
  }
  // fe-bayes
  return std::make_unique<adapt::BayesEstimator>(method, bases, prior, options.bayes_forgetting);
}

namespace {

struct StreamData {
  std::vector<data::Transition> transitions;  // time order
  std::vector<char> contiguous_next;          // transition i+1 follows i without a gap
  std::vector<double> switches;
  std::vector<SwitchPoint> switch_points;
};

StreamData Flatten(const CompareStream& stream, const CompareOptions& options) {
  StreamData d;
  for (const auto& set : stream.sets) d.transitions.insert(d.transitions.end(), set.transitions.begin(), set.transitions.end());
  d.contiguous_next.assign(d.transitions.size(), 0);
  for (std::size_t i = 0; i + 1 < d.transitions.size(); ++i) {
    d.contiguous_next[i] = Contiguous(d.transitions[i], d.transitions[i + 1]);
  }
  SwitchExperimentOptions so = options.recovery;
  so.train_until_s = options.score_from_s;
  d.switch_points = FindSwitches(stream.sets, so);
  for (const auto& s : d.switch_points) d.switches.push_back(s.time);
  return d;
}

// Steps (1-based) of each horizon, for a nominal dt.
std::vector<int> HorizonSteps(const CompareOptions& options, double dt) {
  std::vector<int> steps;
  for (double h : options.horizons_s) steps.push_back(std::max(1, static_cast<int>(std::lround(h / dt))));
  return steps;
}

struct RunOutput {
  CompareRow row;
  std::vector<double> time, error;
  adapt::CalibrationCounter all, after;
  bool calibrated = false;
};

RunOutput RunOne(adapt::OnlineEstimator& estimator, const StreamData& d, const CompareOptions& options,
                 const std::vector<int>& steps) {
  RunOutput out;
  const int horizon = *std::max_element(steps.begin(), steps.end());
  std::vector<std::vector<double>> pos(steps.size()), head(steps.size()), acc(steps.size());
  std::vector<double> update_us;
  double next_origin = -std::numeric_limits<double>::infinity();
  double sum = 0.0;
  const std::size_t n = d.transitions.size();
  // The contiguous run ahead of each transition (how many steps can be rolled out).
  std::vector<long> ahead(n, 1);
  for (std::size_t i = n; i-- > 0;) ahead[i] = (i + 1 < n && d.contiguous_next[i]) ? ahead[i + 1] + 1 : 1;
  for (std::size_t i = 0; i < n; ++i) {
    const auto& t = d.transitions[i];
    if (t.time >= options.score_from_s && adapt::IsUsableTransition(t)) {
      const adapt::IncrementPrediction p = estimator.Predict(t.state, t.command, t.dt);
      const double e = (p.mean - AsVector(t.delta)).squaredNorm() / kStateDim;
      sum += e;
      out.time.push_back(t.time);
      out.error.push_back(e);
      if (p.has_covariance) {
        out.calibrated = true;
        out.all.Add(p, AsVector(t.delta));
        const bool after = std::any_of(d.switches.begin(), d.switches.end(), [&](double s) {
          return t.time >= s && t.time < s + options.after_switch_s;
        });
        if (after) out.after.Add(p, AsVector(t.delta));
      }
      // k-step rollout from the current estimate, frozen.
      if (t.time >= next_origin && ahead[i] >= horizon) {
        next_origin = t.time + options.kstep_every_s;
        ++out.row.origins;
        StateArray x = t.state;
        double accumulated = 0.0;
        bool diverged = false;
        for (int k = 1; k <= horizon; ++k) {
          const auto& step = d.transitions[i + static_cast<std::size_t>(k) - 1];
          const StateArray logged = k < static_cast<int>(ahead[i]) ? d.transitions[i + static_cast<std::size_t>(k)].state
                                                                   : ApplyBodyFrameDelta(step.state, step.delta);
          if (!diverged) {
            try {
              const auto q = estimator.Predict(x, step.command, step.dt);
              x = ApplyBodyFrameDelta(x, {q.mean[0], q.mean[1], q.mean[2], q.mean[3], q.mean[4], q.mean[5]});
            } catch (const std::invalid_argument&) {
              diverged = true;  // a non-finite predicted state
            }
            diverged = diverged || std::abs(x[kVx]) > 1e3 || std::abs(x[kVy]) > 1e3 || std::abs(x[kWz]) > 1e3;
          }
          const double e_k = diverged ? std::numeric_limits<double>::infinity() : StateSquaredError(x, logged);
          accumulated += e_k;
          for (std::size_t g = 0; g < steps.size(); ++g) {
            if (steps[g] != k) continue;
            pos[g].push_back(diverged ? e_k : std::hypot(x[kPx] - logged[kPx], x[kPy] - logged[kPy]));
            head[g].push_back(diverged ? e_k : std::abs(WrapAngle(x[kPsi] - logged[kPsi])));
            acc[g].push_back(accumulated);
          }
        }
      }
    }
    const auto start = std::chrono::steady_clock::now();
    estimator.Update(t);
    const auto stop = std::chrono::steady_clock::now();
    if (estimator.adapts()) update_us.push_back(std::chrono::duration<double, std::micro>(stop - start).count());
  }
  out.row.transitions = static_cast<long>(out.error.size());
  out.row.one_step_mse = out.error.empty() ? kNaN : sum / static_cast<double>(out.error.size());
  for (std::size_t h = 0; h < steps.size(); ++h) {
    out.row.position_m.push_back(Median(pos[h]));
    out.row.heading_rad.push_back(Median(head[h]));
    out.row.accumulated.push_back(Median(acc[h]));
  }
  out.row.update_us_median = update_us.empty() ? 0.0 : Median(update_us);
  out.row.update_us_p99 = update_us.empty() ? 0.0 : Quantile(update_us, 0.99);
  out.row.state_size = estimator.StateSize();
  out.row.adapts = estimator.adapts();
  // Recovery after each measurable switch.
  double recovered_sum = 0.0;
  int recovered = 0;
  for (const auto& s : d.switch_points) {
    if (!s.not_measurable.empty()) continue;
    ++out.row.switches;
    const RecoveryLevels r = MeasureRecovery(out.time, out.error, s.time, s.end, options.recovery);
    if (std::isinf(r.recovery_s) || std::isnan(r.recovery_s)) {
      ++out.row.never_recovered;
    } else {
      recovered_sum += r.recovery_s;
      ++recovered;
    }
  }
  out.row.mean_recovery_s = recovered > 0 && out.row.adapts ? recovered_sum / recovered : kNaN;
  // A method that never updates has nothing to recover: no recovery time, none "never recovered".
  if (!out.row.adapts) out.row.never_recovered = 0;
  return out;
}

CalibrationRow ToCalibrationRow(const CompareRow& row, const std::string& part, const adapt::CalibrationCounter& c) {
  return {row.stream, row.method, row.seed, part, c.count(), c.marginal50(), c.marginal90(), c.joint50(), c.joint90(),
          c.nll()};
}

}  // namespace

CompareResult RunCompare(const std::vector<CompareModels>& models, const std::vector<CompareStream>& streams,
                         const std::vector<data::TransitionSet>& prior_sets, const CompareOptions& options) {
  Validate(options);
  if (streams.empty()) throw Error("compare: no stream to evaluate (the data gave no transitions)");
  CompareResult result;
  result.options = options;
  // The nominal dt over every stream: the horizons in steps.
  double dt_sum = 0.0;
  long dt_count = 0;
  std::vector<StreamData> flat;
  for (const auto& stream : streams) {
    flat.push_back(Flatten(stream, options));
    long scored = 0;
    for (const auto& t : flat.back().transitions) {
      scored += t.time >= options.score_from_s;
      dt_sum += t.dt;
      ++dt_count;
    }
    if (scored == 0) {
      throw Error(fmt::format("compare: stream '{}' has no transition at or after the scoring start {:.1f} s",
                              stream.name, options.score_from_s));
    }
  }
  result.nominal_dt = dt_sum / static_cast<double>(dt_count);
  const std::vector<int> steps = HorizonSteps(options, result.nominal_dt);
  const std::vector<CompareModels> no_models{CompareModels{"-", nullptr, nullptr, nullptr}};
  for (std::size_t s = 0; s < streams.size(); ++s) {
    result.streams.push_back(streams[s].name);
    result.switch_times.push_back(flat[s].switches);
    for (const auto& method : options.methods) {
      const bool seedless = CompareMethodNeeds(method).empty();
      const auto& sets = seedless ? no_models : models;
      if (sets.empty()) throw Error("compare: method '" + method + "' needs trained models and none was given");
      for (std::size_t m = 0; m < sets.size(); ++m) {
        auto estimator = MakeCompareEstimator(method, sets[m], prior_sets, streams[s], options);
        RunOutput out = RunOne(*estimator, flat[s], options, steps);
        out.row.stream = streams[s].name;
        out.row.method = method;
        out.row.seed = sets[m].seed;
        if (out.calibrated) {
          result.calibration.push_back(ToCalibrationRow(out.row, "all", out.all));
          if (out.after.count() > 0) result.calibration.push_back(ToCalibrationRow(out.row, "after-switch", out.after));
        }
        if (m == 0) result.traces.push_back({streams[s].name, method, sets[m].seed, out.time, out.error});
        result.rows.push_back(std::move(out.row));
      }
    }
  }
  return result;
}

namespace {

std::string Num(double v, const char* spec = "{:.3g}") {
  if (std::isnan(v)) return "-";
  if (std::isinf(v)) return "inf";
  return fmt::format(fmt::runtime(spec), v);
}

// "median [min, max]" over the rows' values (one value: just it).
std::string Spread(const std::vector<double>& values, const char* spec = "{:.3g}") {
  if (values.size() <= 1) return values.empty() ? "-" : Num(values.front(), spec);
  return fmt::format("{} [{}, {}]", Num(Median(values), spec), Num(MinOf(values), spec), Num(MaxOf(values), spec));
}

std::vector<const CompareRow*> RowsOf(const CompareResult& r, const std::string& stream, const std::string& method) {
  std::vector<const CompareRow*> rows;
  for (const auto& row : r.rows) {
    if (row.stream == stream && row.method == method) rows.push_back(&row);
  }
  return rows;
}

template <typename F>
std::vector<double> Collect(const std::vector<const CompareRow*>& rows, F f) {
  std::vector<double> v;
  for (const auto* r : rows) v.push_back(f(*r));
  return v;
}

}  // namespace

std::string FormatCompareTables(const CompareResult& result) {
  std::ostringstream md;
  const auto& o = result.options;
  if (!result.prior_sources.empty()) {
    md << fmt::format("FE prior: {}.\n\n", fmt::join(result.prior_sources, "; "));
  }
  if (!result.prior_includes_evaluated.empty()) {
    md << fmt::format("**The prior contains evaluated scenes: {}** (their streams are scored with a prior that has "
                      "seen their data).\n\n",
                      fmt::join(result.prior_includes_evaluated, ", "));
  }
  for (std::size_t s = 0; s < result.streams.size(); ++s) {
    const std::string& stream = result.streams[s];
    md << fmt::format("### {}\n\n", stream);
    std::vector<const CompareRow*> any = RowsOf(result, stream, o.methods.front());
    md << fmt::format("{} scored transitions, {} k-step origins, {} measurable switch(es); median [min, max] over "
                      "seeds; k-step errors are medians over the origins; update µs: wall time of each Update on the machine that "
                      "ran this (given the bases' evaluation of the prediction, which FE methods share with it), "
                      "comparable only within one run.\n\n",
                      any.empty() ? 0 : any.front()->transitions, any.empty() ? 0 : any.front()->origins,
                      any.empty() ? 0 : any.front()->switches);
    md << "| method | seeds | one-step MSE |";
    for (double h : o.horizons_s) md << fmt::format(" pos {:g} s (m) |", h);
    for (double h : o.horizons_s) md << fmt::format(" head {:g} s (rad) |", h);
    md << fmt::format(" acc. MSE {:g} s |", o.horizons_s.back());
    md << " recovery (s) | never | update µs med / p99 | state |\n";
    md << "|---|---|---|";
    for (std::size_t i = 0; i < 2 * o.horizons_s.size() + 1; ++i) md << "---|";
    md << "---|---|---|---|\n";
    for (const auto& method : o.methods) {
      const auto rows = RowsOf(result, stream, method);
      if (rows.empty()) continue;
      md << fmt::format("| {} | {} | {} |", method, rows.size(),
                        Spread(Collect(rows, [](const CompareRow& r) { return r.one_step_mse; })));
      for (std::size_t h = 0; h < o.horizons_s.size(); ++h) {
        md << fmt::format(" {} |", Spread(Collect(rows, [h](const CompareRow& r) { return r.position_m[h]; }), "{:.2f}"));
      }
      for (std::size_t h = 0; h < o.horizons_s.size(); ++h) {
        md << fmt::format(" {} |", Spread(Collect(rows, [h](const CompareRow& r) { return r.heading_rad[h]; }), "{:.2f}"));
      }
      md << fmt::format(" {} |", Spread(Collect(rows, [](const CompareRow& r) { return r.accumulated.back(); })));
      const auto rec = Collect(rows, [](const CompareRow& r) { return r.mean_recovery_s; });
      int never = 0, switches = 0;
      for (const auto* r : rows) {
        never += r->never_recovered;
        switches += r->switches;
      }
      if (!rows.front()->adapts) {
        md << fmt::format(" {} | - |", switches > 0 ? std::string("does not adapt") : std::string("-"));
      } else {
        md << fmt::format(" {} | {} |", switches > 0 ? Spread(rec, "{:.1f}") : std::string("-"),
                          switches > 0 ? fmt::format("{}/{}", never, switches) : std::string("-"));
      }
      const auto med = Collect(rows, [](const CompareRow& r) { return r.update_us_median; });
      const auto p99 = Collect(rows, [](const CompareRow& r) { return r.update_us_p99; });
      const bool fixed = rows.front()->update_us_median == 0.0 && rows.front()->state_size == 0;
      md << fmt::format(" {} | {} |\n",
                        fixed ? std::string("- (fixed)")
                              : fmt::format("{} / {}", Num(Median(med), "{:.1f}"), Num(Median(p99), "{:.1f}")),
                        rows.front()->state_size);
    }
    md << "\n";
  }
  if (!result.calibration.empty()) {
    md << "### Calibration of the predictive distributions\n\n"
          "Fraction of true increments inside the central 50 % / 90 % intervals (marginal: per component; joint: "
          "6-D Mahalanobis against χ²₆), and the mean negative log-likelihood (nats, raw units). Nominal: 0.50 / "
          "0.90. Median [min, max] over seeds.\n\n";
    md << "| stream | method | part | n | marginal 50 % | marginal 90 % | joint 50 % | joint 90 % | NLL |\n"
          "|---|---|---|---|---|---|---|---|---|\n";
    std::vector<std::tuple<std::string, std::string, std::string>> keys;
    for (const auto& c : result.calibration) {
      auto key = std::make_tuple(c.stream, c.method, c.part);
      if (std::find(keys.begin(), keys.end(), key) == keys.end()) keys.push_back(key);
    }
    for (const auto& [stream, method, part] : keys) {
      std::vector<double> n, m50, m90, j50, j90, nll;
      for (const auto& c : result.calibration) {
        if (c.stream != stream || c.method != method || c.part != part) continue;
        n.push_back(static_cast<double>(c.transitions));
        m50.push_back(c.marginal50);
        m90.push_back(c.marginal90);
        j50.push_back(c.joint50);
        j90.push_back(c.joint90);
        nll.push_back(c.nll);
      }
      md << fmt::format("| {} | {} | {} | {} | {} | {} | {} | {} | {} |\n", stream, method, part, Num(Median(n), "{:.0f}"),
                        Spread(m50, "{:.2f}"), Spread(m90, "{:.2f}"), Spread(j50, "{:.2f}"), Spread(j90, "{:.2f}"),
                        Spread(nll, "{:.1f}"));
    }
    md << "\n";
  }
  return md.str();
}

std::string WriteCompareResults(const fs::path& dir, const CompareResult& result) {
  fs::create_directories(dir);
  const auto& o = result.options;
  std::ostringstream csv;
  csv << "stream,method,seed,transitions,one_step_mse";
  for (double h : o.horizons_s) csv << fmt::format(",pos_m_{0:g}s,heading_rad_{0:g}s,acc_mse_{0:g}s", h);
  csv << ",origins,switches,never_recovered,mean_recovery_s,update_us_median,update_us_p99,state_size\n";
  for (const auto& r : result.rows) {
    csv << fmt::format("{},{},{},{},{:.9g}", r.stream, r.method, r.seed, r.transitions, r.one_step_mse);
    for (std::size_t h = 0; h < o.horizons_s.size(); ++h) {
      csv << fmt::format(",{:.6g},{:.6g},{:.6g}", r.position_m[h], r.heading_rad[h], r.accumulated[h]);
    }
    csv << fmt::format(",{},{},{},{:.3f},{:.3f},{:.3f},{}\n", r.origins, r.switches, r.never_recovered,
                       r.mean_recovery_s, r.update_us_median, r.update_us_p99, r.state_size);
  }
  WriteFileAtomically(dir / "compare.csv", csv.str());
  std::ostringstream cal;
  cal << "stream,method,seed,part,transitions,marginal50,marginal90,joint50,joint90,nll\n";
  for (const auto& c : result.calibration) {
    cal << fmt::format("{},{},{},{},{},{:.4f},{:.4f},{:.4f},{:.4f},{:.6g}\n", c.stream, c.method, c.seed, c.part,
                       c.transitions, c.marginal50, c.marginal90, c.joint50, c.joint90, c.nll);
  }
  WriteFileAtomically(dir / "calibration.csv", cal.str());
  std::ostringstream tr;
  tr << "stream,method,seed,time,error\n";
  for (const auto& t : result.traces) {
    for (std::size_t i = 0; i < t.time.size(); ++i) {
      tr << fmt::format("{},{},{},{:.3f},{:.6g}\n", t.stream, t.method, t.seed, t.time[i], t.error[i]);
    }
  }
  WriteFileAtomically(dir / "trace.csv", tr.str());
  WriteFileAtomically(dir / "compare.md", "# terrafe compare\n\n" + FormatCompareTables(result));

  std::string messages;
  // Error over time per method (1 s moving mean), switches marked: one figure per stream.
  for (std::size_t s = 0; s < result.streams.size(); ++s) {
    const std::string& stream = result.streams[s];
    std::ostringstream dat;
    std::vector<std::string> methods;
    for (const auto& t : result.traces) {
      if (t.stream != stream) continue;
      const int window = std::max(1, static_cast<int>(std::lround(1.0 / result.nominal_dt)));
      dat << "# " << t.method << "\n";
      for (std::size_t i = 0; i < t.time.size(); ++i) {
        double sum = 0.0;
        int count = 0;
        for (std::size_t j = i >= static_cast<std::size_t>(window) ? i - window + 1 : 0; j <= i; ++j) {
          sum += t.error[j];
          ++count;
        }
        dat << fmt::format("{:.3f} {:.6g}\n", t.time[i], sum / count);
      }
      dat << "\n\n";
      methods.push_back(t.method);
    }
    const std::string stem = "compare-" + stream;
    WriteFileAtomically(dir / (stem + ".dat"), dat.str());
    std::ostringstream gp;
    gp << "# Generated by terrafe compare\nset terminal pngcairo size 1400,800 font 'Sans,10'\n";
    gp << "set output " << GnuplotQuote((dir / (stem + ".png")).string()) << "\n";
    gp << "set logscale y\nset grid\nset key outside right font ',9'\nset xlabel 'time (s)'\n"
          "set ylabel 'one-step MSE (1 s moving mean)'\n";
    gp << "set title " << GnuplotQuote(stream + ": one-step error of each method, predict-before-update; dotted: terrain switches") << "\n";
    for (double t : result.switch_times[s]) {
      gp << fmt::format("set arrow from {0:.3f}, graph 0 to {0:.3f}, graph 1 nohead lw 2 lc rgb '#555555' dt 3\n", t);
    }
    gp << "plot ";
    for (std::size_t m = 0; m < methods.size(); ++m) {
      gp << (m ? ", \\\n     " : "") << GnuplotQuote((dir / (stem + ".dat")).string()) << " index " << m
         << fmt::format(" using 1:2 with lines lw 1.5 lc {} dt {} title ", m % 8 + 1, m / 8 + 1) << GnuplotQuote(methods[m]);
    }
    gp << "\n";
    std::string error;
    if (!WriteAndRenderGnuplot(dir / (stem + ".gp"), gp.str(), &error)) messages += "figure " + stem + ": " + error + "\n";
  }
  // Bars per stream: one-step MSE, median and min–max over seeds (the eval plot).
  OneStepSummary summary;
  summary.labels = o.methods;
  for (const auto& method : o.methods) summary.runs.push_back(static_cast<int>(RowsOf(result, result.streams.front(), method).size()));
  for (const auto& stream : result.streams) {
    summary.scenes.push_back(stream);
    summary.roles.push_back("stream");
    std::vector<double> med, lo, hi;
    for (const auto& method : o.methods) {
      const auto v = Collect(RowsOf(result, stream, method), [](const CompareRow& r) { return r.one_step_mse; });
      med.push_back(Median(v));
      lo.push_back(MinOf(v));
      hi.push_back(MaxOf(v));
    }
    summary.median.push_back(med);
    summary.min.push_back(lo);
    summary.max.push_back(hi);
  }
  try {
    PlotErrorPerScene(summary, dir / "compare-bars.png");
  } catch (const Error& e) {
    messages += std::string("figure compare-bars: ") + e.what() + "\n";
  }
  return messages;
}

namespace {

std::vector<std::shared_ptr<const models::BasisSet>> LoadAll(const std::vector<fs::path>& dirs) {
  std::vector<std::shared_ptr<const models::BasisSet>> out;
  for (const auto& d : dirs) {
    out.push_back(std::make_shared<const models::BasisSet>(train::LoadCheckpoint(ResolveCheckpointDir(d)).bases));
  }
  return out;
}

nlohmann::json OptionsJson(const CompareOptions& o) {
  nlohmann::json j = {{"methods", o.methods},
          {"ridge_lambda", o.ridge_lambda},
          {"score_from_s", o.score_from_s},
          {"horizons_s", o.horizons_s},
          {"kstep_every_s", o.kstep_every_s},
          {"window_size", o.window_size},
          {"rls_forgetting", o.rls_forgetting},
          {"kalman_process_fraction", o.kalman_process_fraction},
          {"nlms_step", o.nlms_step},
          {"bayes_forgetting", o.bayes_forgetting},
          {"bayes_prior_shrink", o.bayes_prior_shrink},
          {"alpaca_forgetting", o.alpaca_forgetting},
          {"maml_inner_steps", o.maml_inner_steps},
          {"maml_inner_lr", o.maml_inner_lr},
          {"maml_window", o.maml_window},
          {"maml_safeguard", o.maml_safeguard},
          {"after_switch_s", o.after_switch_s},
          {"settle_s", o.recovery.settle_s},
          {"smoothing_s", o.recovery.smoothing_s},
          {"recovery_factor", o.recovery.recovery_factor}};
  // Recorded only when the method runs, so that a compare (or a reproduce stage) without
  // fe-rollout keeps the record and stage hash it had before the method existed.
  if (std::find(o.methods.begin(), o.methods.end(), "fe-rollout") != o.methods.end()) {
    j["rollout"] = o.rollout;
  }
  return j;
}

std::vector<std::string> Strings(const std::vector<fs::path>& paths) {
  std::vector<std::string> s;
  for (const auto& p : paths) s.push_back(p.string());
  return s;
}

// The folders a method's needs (CompareMethodNeeds, not "") are given in.
const std::vector<std::filesystem::path>& ModelsFor(const CompareCommand& command, const std::string& needs) {
  return needs == "fe"       ? command.fe
         : needs == "node"   ? command.node
         : needs == "alpaca" ? command.alpaca
         : needs == "maml"   ? command.maml
         : needs == "fe-res" ? command.fe_res
                             : command.nf;
}

// A method whose estimator starts from (or is) the FE prior.
bool IsPriorMethod(const std::string& method) {
  const std::string needs = CompareMethodNeeds(method);
  return needs == "fe" || needs == "nf" || needs == "fe-res";
}

std::vector<std::string> SortedCopy(std::vector<std::string> v) {
  std::sort(v.begin(), v.end());
  return v;
}

}  // namespace

nlohmann::json CompareOptionsJson(const CompareOptions& options) { return OptionsJson(options); }

std::vector<std::string> CompareMethodsWithModels(const CompareCommand& command, std::vector<std::string>* left_out) {
  const auto& defaults = DefaultCompareMethods();
  std::vector<std::string> methods;
  for (const auto& m : CompareMethodNames()) {
    // fe-rollout is never a default: it is asked for by name (--methods).
    if (m == "fe-rollout") continue;
    const std::string needs = CompareMethodNeeds(m);
    if (needs.empty() || !ModelsFor(command, needs).empty()) {
      methods.push_back(m);
    } else if (left_out != nullptr && std::find(defaults.begin(), defaults.end(), m) != defaults.end()) {
      left_out->push_back(m);
    }
  }
  return methods;
}

CompareResult RunCompareCommand(const CompareCommand& command) {
  CompareOptions options = command.options;
  if (command.train_until_s >= 0.0) options.score_from_s = std::max(options.score_from_s, command.train_until_s);
  Validate(options);
  const std::size_t seeds = std::max(
      {command.fe.size(), command.node.size(), command.nf.size(), command.alpaca.size(), command.maml.size(),
       command.fe_res.size()});
  for (const auto* list : {&command.fe, &command.node, &command.nf, &command.alpaca, &command.maml, &command.fe_res}) {
    if (!list->empty() && list->size() != seeds) {
      throw Error(fmt::format("compare: --fe, --node, --nf, --alpaca, --maml and --fe-res must name one folder per seed each ({} given for "
                              "one, {} for another)",
                              list->size(), seeds));
    }
  }
  // Each method's models must be given before anything is loaded.
  for (const auto& m : options.methods) {
    const std::string needs = CompareMethodNeeds(m);
    if (!needs.empty() && ModelsFor(command, needs).empty()) {
      throw Error("compare: method '" + m + "' needs --" + needs + " models");
    }
  }
  const auto fe = LoadAll(command.fe), node = LoadAll(command.node), nf = LoadAll(command.nf),
             fe_res = LoadAll(command.fe_res);
  std::vector<std::shared_ptr<const models::AlpacaModel>> alpaca;
  for (const auto& d : command.alpaca) alpaca.push_back(std::make_shared<const models::AlpacaModel>(models::LoadAlpacaModel(d)));
  std::vector<std::shared_ptr<const models::MamlModel>> maml;
  for (const auto& d : command.maml) maml.push_back(std::make_shared<const models::MamlModel>(models::LoadMamlModel(d)));
  std::vector<CompareModels> models;
  for (std::size_t i = 0; i < seeds; ++i) {
    models.push_back({std::to_string(i), fe.empty() ? nullptr : fe[i], node.empty() ? nullptr : node[i],
                      nf.empty() ? nullptr : nf[i], alpaca.empty() ? nullptr : alpaca[i],
                      maml.empty() ? nullptr : maml[i], fe_res.empty() ? nullptr : fe_res[i]});
  }
  data::PreprocessOptions preprocess;
  preprocess.initial_scene = command.initial_scene;
  const auto runs = LoadRuns(ExpandRunDirs(command.data), preprocess);
  std::set<std::string> evaluated;
  for (const auto& set : runs.sets) evaluated.insert(set.scene);

  // What each seed's FE-kind models were trained on (data.json), for the default prior and
  // the leak check; all of a seed's FE-kind folders must agree.
  bool any_prior_method = false;
  for (const auto& m : options.methods) any_prior_method = any_prior_method || IsPriorMethod(m);
  std::vector<std::optional<TrainingProvenance>> provenance(seeds);
  std::vector<fs::path> provenance_dir(seeds);
  for (std::size_t i = 0; i < seeds && any_prior_method; ++i) {
    for (const auto* list : {&command.fe, &command.nf, &command.fe_res}) {
      if (list->empty()) continue;
      TrainingProvenance p;
      if (!ReadTrainingProvenance(ResolveCheckpointDir((*list)[i]), &p)) continue;
      if (provenance[i] && SortedCopy(provenance[i]->train_scenes) != SortedCopy(p.train_scenes)) {
        throw Error(fmt::format("compare: {} and {} (seed {}) were trained on different scenes (their data.json); "
                                "give --prior-data and --prior-scenes",
                                provenance_dir[i].string(), (*list)[i].string(), i));
      }
      if (!provenance[i]) {
        provenance[i] = p;
        provenance_dir[i] = (*list)[i];
      }
    }
  }
  std::set<std::string> trained_scenes;  // over every seed; empty: not known
  for (const auto& p : provenance) {
    if (p) trained_scenes.insert(p->train_scenes.begin(), p->train_scenes.end());
  }

  std::vector<data::TransitionSet> prior_sets;
  std::vector<std::string> prior_sources;
  std::set<std::string> prior_scenes_used;
  if (!command.prior_data.empty()) {
    std::vector<std::string> wanted = command.prior_scenes;
    std::string which = "--prior-scenes";
    if (wanted.empty() && !trained_scenes.empty()) {
      wanted.assign(trained_scenes.begin(), trained_scenes.end());
      which = "the models' training scenes (data.json)";
    }
    const auto prior_runs = LoadRuns(ExpandRunDirs(command.prior_data), preprocess);
    for (const auto& set : prior_runs.sets) {
      if (wanted.empty() || std::find(wanted.begin(), wanted.end(), set.scene) != wanted.end()) {
        prior_sets.push_back(set);
        prior_scenes_used.insert(set.scene);
      }
    }
    if (prior_sets.empty()) {
      throw Error(fmt::format("compare: --prior-data holds none of {} ({})", which, fmt::join(wanted, ", ")));
    }
    prior_sources.push_back(fmt::format("fitted on --prior-data, scenes {}{}", fmt::join(prior_scenes_used, ", "),
                                        wanted.empty() ? " (all its scenes: the models have no data.json)"
                                                       : " (" + which + ")"));
  } else if (command.train_until_s < 0.0 && any_prior_method) {
    // Each seed's own training data, as its data.json names it; else its stored prior.
    std::map<std::string, std::shared_ptr<const std::vector<data::TransitionSet>>> loaded;
    for (std::size_t i = 0; i < seeds; ++i) {
      const auto& p = provenance[i];
      std::string unreadable;
      if (p) {
        const std::string key = nlohmann::json{{"runs", p->runs}, {"scenes", p->train_scenes},
                                               {"fraction", p->split.train_fraction}, {"seed", p->split.seed},
                                               {"contiguous", p->split.contiguous},
                                               {"initial_scene", p->loading.initial_scene}}.dump();
        auto it = loaded.find(key);
        if (it == loaded.end()) {
          try {
            std::vector<fs::path> run_paths(p->runs.begin(), p->runs.end());
            const auto training = LoadRuns(ExpandRunDirs(run_paths), p->loading);
            auto sets = std::make_shared<std::vector<data::TransitionSet>>();
            for (auto& scene : BuildLearningData(training.sets, p->train_scenes, p->split).train_scenes) {
              data::TransitionSet set;
              set.source = provenance_dir[i].string();
              set.scene = scene.scene;
              set.transitions = std::move(scene.train);
              sets->push_back(std::move(set));
            }
            it = loaded.emplace(key, std::move(sets)).first;
          } catch (const std::exception& e) {
            unreadable = e.what();
          }
        }
        if (it != loaded.end()) {
          models[i].prior_sets = it->second;
          prior_scenes_used.insert(p->train_scenes.begin(), p->train_scenes.end());
          prior_sources.push_back(fmt::format("seed {}: fitted on its training scenes' training split ({}; {}/data.json)",
                                              i, fmt::join(p->train_scenes, ", "), provenance_dir[i].string()));
          continue;
        }
      }
      // The stored priors (model.json), for the methods that need only the mean.
      std::vector<std::string> stored_scenes;
      auto stored = [&](const std::vector<fs::path>& dirs) {
        if (dirs.empty()) return Eigen::VectorXd();
        try {
          const auto runtime = models::LoadModel(dirs[i]);
          const auto& alpha = runtime.manifest.prior.alpha;
          if (!alpha.empty()) stored_scenes = runtime.manifest.prior.scenes;
          return Eigen::VectorXd(Eigen::Map<const Eigen::VectorXd>(alpha.data(), static_cast<Eigen::Index>(alpha.size())));
        } catch (const models::RuntimeModelError&) {
          return Eigen::VectorXd();
        }
      };
      models[i].fe_prior = stored(command.fe);
      models[i].nf_prior = stored(command.nf);
      models[i].fe_res_prior = stored(command.fe_res);
      prior_scenes_used.insert(stored_scenes.begin(), stored_scenes.end());
      prior_sources.push_back(fmt::format(
          "seed {}: the model's stored prior (scenes {}){}", i, fmt::join(stored_scenes, ", "),
          p ? fmt::format("; its training runs are not readable ({})", unreadable) : std::string("; no data.json")));
    }
    // Methods that need more than a stored mean, for seeds that have only that.
    const bool mean_only = std::any_of(models.begin(), models.end(), [](const CompareModels& m) { return !m.prior_sets; });
    if (mean_only) {
      std::vector<std::string> kept, dropped;
      for (const auto& m : options.methods) (NeedsPriorData(m) ? dropped : kept).push_back(m);
      if (!dropped.empty() && command.drop_methods_without_prior_data) {
        std::cerr << fmt::format("compare: left out for want of prior data (--prior-data; the models' training runs "
                                 "are not readable): {}\n",
                                 fmt::join(dropped, ", "));
        options.methods = kept;
        CheckCompareMethods(options.methods);
      }
    }
  }
  if (command.train_until_s >= 0.0) {
    std::set<std::string> own;
    for (const auto& set : runs.sets) {
      if (!set.empty() && set.transitions.back().time + set.transitions.back().dt <= command.train_until_s + 1e-6) {
        prior_sets.push_back(set);
        own.insert(set.scene);
      }
    }
    prior_sources.push_back(fmt::format("fitted on the segments of --data ending by --train-until {:g} s (scenes {})",
                                        command.train_until_s, fmt::join(own, ", ")));
    prior_scenes_used.insert(own.begin(), own.end());
  }
  // A prior that holds an evaluated scene: refused when no model was trained on it (the
  // test terrain would be in the prior) unless it is --train-until's own past; labelled otherwise.
  std::vector<std::string> prior_includes_evaluated;
  for (const auto& scene : prior_scenes_used) {
    if (evaluated.count(scene) == 0) continue;
    prior_includes_evaluated.push_back(scene);
    if (command.train_until_s < 0.0 && !trained_scenes.empty() && trained_scenes.count(scene) == 0) {
      throw Error(fmt::format("compare: the prior data holds scene '{}', which --data evaluates and the models were "
                              "not trained on (their data.json): the prior would contain the test terrain; leave it "
                              "out of --prior-scenes",
                              scene));
    }
  }
  if (!any_prior_method) {
    prior_sources.clear();
    prior_includes_evaluated.clear();
  }
  if (!prior_includes_evaluated.empty()) {
    std::cerr << fmt::format("compare: the FE prior contains evaluated scenes ({}): labelled in compare.md\n",
                             fmt::join(prior_includes_evaluated, ", "));
  }
  const auto streams = MakeCompareStreams(runs.sets);
  fs::create_directories(command.out_dir);
  nlohmann::json config = {{"command", "compare"},
                                 {"options", OptionsJson(options)},
                                 {"fe", Strings(command.fe)},
                                 {"node", Strings(command.node)},
                                 {"nf", Strings(command.nf)},
                                 {"alpaca", Strings(command.alpaca)},
                                 {"maml", Strings(command.maml)},
                                 {"data", Strings(command.data)},
                                 {"prior_data", Strings(command.prior_data)},
                                 {"prior_scenes", command.prior_scenes},
                                 {"prior_sets", prior_sets.size()},
                                 {"prior_sources", prior_sources},
                                 {"prior_includes_evaluated_scenes", prior_includes_evaluated},
                                 {"initial_scene", command.initial_scene},
                                 {"train_until_s", command.train_until_s},
                                 {"update_timing", "steady_clock around each Update, this machine, as loaded"}};
  if (!command.fe_res.empty()) config["fe_res"] = Strings(command.fe_res);  // only when given: older records unchanged
  WriteFileAtomically(command.out_dir / "config.json", config.dump(2) + "\n");
  CompareResult result = RunCompare(models, streams, prior_sets, options);
  result.prior_sources = prior_sources;
  result.prior_includes_evaluated = prior_includes_evaluated;
  const std::string messages = WriteCompareResults(command.out_dir, result);
  std::cout << FormatCompareTables(result);
  if (!messages.empty()) std::cerr << messages;
  return result;
}

}  // namespace terrafe::experiments
