#include "terrafe/experiments/navigation.h"
#include "terrafe/experiments/plotting.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <memory>
#include <sstream>

#include <fmt/format.h>

#include "terrafe/adapt/estimators.h"
#include "terrafe/control/adaptive_controller.h"
#include "terrafe/control/controller_config.h"
#include "terrafe/control/recovery.h"
#include "terrafe/control/rollout_models.h"
#include "terrafe/experiments/oracle_rollout.h"
#include "terrafe/core/body_frame.h"
#include "terrafe/core/file_io.h"
#include "terrafe/core/folder_lock.h"
#include "terrafe/core/memory.h"
#include "terrafe/core/options.h"
#include "terrafe/core/progress.h"
#include "terrafe/core/rng.h"
#include "terrafe/experiments/collect.h"
#include "terrafe/experiments/datasets.h"
#include "terrafe/experiments/one_step_eval.h"
#include "terrafe/models/checkpoint.h"
#include "terrafe/models/runtime_model.h"
#include "terrafe/sim/simulator.h"
#include "terrafe/sim/terrain.h"
#include "terrafe/train/checkpoint_io.h"

namespace terrafe::experiments {
namespace {

bool IsLearned(const std::string& model) { return model != "unicycle" && model != "oracle"; }

// Ice bands of the mixed world (x ranges, full height).
constexpr double kMixedBands[][2] = {{12.0, 24.0}, {34.0, 46.0}};

sim::TerrainMap MakeTerrain(const NavigationOptions& o) {
  const auto library = TerrainsWithFile(o.terrain_file);
  if (o.world == "forest") return sim::TerrainMap::Uniform(o.terrain, library);
  sim::TerrainMap map = sim::TerrainMap::Uniform("pavement", library);
  const int band = map.AddTerrain(sim::CanonicalSceneName(o.terrain), library.Get(o.terrain));
  for (const auto& b : kMixedBands) map.AddRectangle(b[0], -1e3, b[1], 1e3, band);
  return map;
}

// The learned model: its bases and (FE) the prior α the controller starts from.
struct LearnedModel {
  std::shared_ptr<const models::BasisSet> bases;
  bool is_fe = false;
  Eigen::VectorXd prior;
  std::string prior_source;  // where the prior came from, for the config and the log
  std::string loaded_from;   // "runtime model" (no LibTorch) | "LibTorch checkpoint"
  std::vector<data::TransitionSet> prior_sets;  // the --prior-logs transitions (FE, when given)
};

// Whether `path` names a runtime model: model.json itself, or a folder with one in it or in
// its checkpoint/ (models::ResolveModelDir's places).
bool HasRuntimeModel(const std::filesystem::path& path) {
  std::error_code ec;
  if (path.filename() == models::kRuntimeManifestName) return std::filesystem::exists(path, ec);
  return std::filesystem::exists(path / models::kRuntimeManifestName, ec) ||
         std::filesystem::exists(path / "checkpoint" / models::kRuntimeManifestName, ec);
}

// The model as a robot loads it: the runtime model (models::LoadModel) with its prior α,
// which training computed from its own scenes. A runtime model that is there but fails to
// load (corrupted, tampered with, non-finite) is an error with its reason: the LibTorch
// checkpoint beside it is never used in its place. Only a folder without a runtime model
// (older runs) is read through the LibTorch loader, and stderr says so. Explicit prior logs
// replace the model's prior by the mean of per-scene fits on those logs.
LearnedModel LoadLearned(const NavigationOptions& o) {
  LearnedModel m;
  std::vector<double> model_prior;
  std::vector<std::string> model_prior_scenes;
  if (HasRuntimeModel(o.model)) {
    auto runtime = models::LoadModel(o.model);
    model_prior = runtime.manifest.prior.alpha;
    model_prior_scenes = runtime.manifest.prior.scenes;
    m.bases = std::make_shared<const models::BasisSet>(std::move(runtime.bases));
    m.loaded_from = "runtime model";
  } else {
    std::filesystem::path dir;
    try {
      dir = ResolveCheckpointDir(o.model);
    } catch (const models::CheckpointError&) {
      models::ResolveModelDir(o.model);  // throws what is there instead: no such folder, not a model folder
      throw;
    }
    std::fprintf(stderr,
                 "warning: navigate: %s has no runtime model (%s); loading its LibTorch checkpoint %s instead, "
                 "which carries no prior α (write a runtime model with `terrafe export %s`)\n",
                 o.model.c_str(), models::kRuntimeManifestName, dir.c_str(), o.model.c_str());
    auto loaded = train::LoadCheckpoint(dir);
    m.bases = std::make_shared<const models::BasisSet>(std::move(loaded.bases));
    m.loaded_from = "LibTorch checkpoint";
  }
  m.is_fe = m.bases->config().kind == models::ModelKind::kFunctionEncoder;
  if (!m.is_fe) return m;
  const int k = m.bases->num_bases();
  m.prior = Eigen::VectorXd::Constant(k, 1.0 / k);
  m.prior_source = "uniform 1/k (the model has no prior and no --prior-logs were given)";
  if (!o.prior_logs.empty()) {
    std::vector<std::filesystem::path> runs;
    for (const auto& scene : PaperTrainScenes()) {
      if (std::filesystem::exists(o.prior_logs / scene / "odom.csv")) runs.push_back(o.prior_logs / scene);
    }
    if (runs.empty()) {
      throw Error("navigate: no training-scene logs (<dir>/scene*/odom.csv) under " + o.prior_logs.string() +
                  " for the FE prior");
    }
    m.prior_sets = LoadRuns(runs, data::PreprocessOptions{}).sets;
    m.prior = adapt::MeanTerrainCoefficients(*m.bases, m.prior_sets, m.bases->config().ridge_lambda, 20, 1000);
    m.prior_source = "mean of the per-scene fits on the logs under " + o.prior_logs.string();
  } else if (static_cast<int>(model_prior.size()) == k) {
    m.prior = Eigen::Map<const Eigen::VectorXd>(model_prior.data(), k);
    std::string scenes;
    for (const auto& scene : model_prior_scenes) scenes += (scenes.empty() ? "" : " ") + scene;
    m.prior_source = "the model's prior (mean of the per-scene fits over its training scenes: " + scenes + ")";
  }
  return m;
}

// The online estimator options.estimator names ("" : none, the controller's own), with
// its prior fitted on the --prior-logs transitions (as terrafe compare does).
std::unique_ptr<adapt::OnlineEstimator> MakeNavigationEstimator(const NavigationOptions& o, const LearnedModel& m,
                                                                const adapt::BayesPrior& prior) {
  if (o.estimator.empty()) return nullptr;
  if (o.estimator == "fe-bayes") {
    return std::make_unique<adapt::BayesEstimator>(o.estimator, m.bases, prior, o.bayes_forgetting);
  }
  if (o.estimator == "fe-rollout") {
    return std::make_unique<adapt::RolloutFitEstimator>(o.estimator, m.bases, o.rollout.With(o.adaptation), prior.mean);
  }
  adapt::KalmanOptions k;
  k.process_noise = o.kalman_process_fraction * prior.covariance.trace() / m.bases->num_bases();
  return std::make_unique<adapt::KalmanEstimator>(o.estimator, m.bases, k, prior.mean, prior.covariance,
                                                  prior.noise_variance);
}

struct Snapshot {
  int step = 0;
  std::vector<std::vector<std::array<float, 2>>> rollouts;  // sampled
  std::vector<std::array<float, 2>> best;                   // lowest cost
};

// A sample of the last plan's rollouts and its lowest-cost one, for the trial plot.
Snapshot TakeSnapshot(const control::Mppi& mppi, int step, int num_rollouts, Rng* pick) {
  Snapshot s;
  s.step = step;
  const int k_total = mppi.options().num_samples, t_total = mppi.options().horizon;
  const auto states = mppi.sampled_states();
  const auto costs = mppi.costs();
  const auto xy = [&](int k) {
    std::vector<std::array<float, 2>> out;
    for (int t = 0; t <= t_total; ++t) {
      const float* p = states.data() + (static_cast<std::size_t>(k) * (t_total + 1) + t) * kStateDim;
      if (std::isfinite(p[0]) && std::isfinite(p[1])) out.push_back({p[0], p[1]});
    }
    return out;
  };
  for (int i = 0; i < num_rollouts; ++i) s.rollouts.push_back(xy(static_cast<int>(pick->UniformInt(0, k_total - 1))));
  int best = 0;
  for (int k = 1; k < k_total; ++k) best = costs[k] < costs[best] ? k : best;
  if (std::isfinite(costs[best])) s.best = xy(best);
  return s;
}

std::string TrialName(int trial) { return fmt::format("trial_{:02d}", trial); }

void WritePlot(const std::filesystem::path& out_dir, const NavigationOptions& o, const std::string& label,
               const sim::World& world, const TrialResult& r, const std::vector<std::array<double, 2>>& path,
               const std::vector<Snapshot>& snapshots, const std::vector<sim::CollisionEvent>& collisions,
               TrialResult* result) {
  const auto plots = out_dir / "plots";
  std::filesystem::create_directories(plots);
  const std::string name = TrialName(r.trial);
  std::ostringstream dat;
  dat << "# trees: x y r\n";
  for (const auto& t : world.trees()) dat << t.x << ' ' << t.y << ' ' << t.radius << '\n';
  dat << "\n\n# waypoints: x y r index\n";
  for (std::size_t i = 0; i < world.waypoints().size(); ++i) {
    const auto& w = world.waypoints()[i];
    dat << w.x << ' ' << w.y << ' ' << w.radius << ' ' << i + 1 << '\n';
  }
  dat << "\n\n# sampled rollouts: x y\n";
  bool any = false;
  for (const auto& s : snapshots) {
    for (const auto& roll : s.rollouts) {
      for (const auto& p : roll) dat << p[0] << ' ' << p[1] << '\n';
      dat << '\n';
      any = true;
    }
  }
  if (!any) dat << "nan nan\n";
  dat << "\n\n# best rollouts: x y\n";
  any = false;
  for (const auto& s : snapshots) {
    for (const auto& p : s.best) dat << p[0] << ' ' << p[1] << '\n';
    dat << '\n';
    any = any || !s.best.empty();
  }
  if (!any) dat << "nan nan\n";
  dat << "\n\n# path: x y\n";
  for (const auto& p : path) dat << p[0] << ' ' << p[1] << '\n';
  dat << "\n\n# collisions: x y\n";
  for (const auto& c : collisions) dat << c.x << ' ' << c.y << '\n';
  if (collisions.empty()) dat << "nan nan\n";
  WriteFileAtomically(plots / (name + ".dat"), dat.str());

  const auto png = out_dir / (name + ".png");
  std::ostringstream gp;
  gp << "set terminal pngcairo size 1400,900 font 'Sans,12'\n";
  gp << "set output " << GnuplotQuote(png) << "\n";
  gp << fmt::format("set title \"{} — {} {} — trial {} (seed {}): {}/{} waypoints, {} collision(s), {:.1f} s, "
                    "peak |vy| {:.2f} m/s\" noenhanced\n",
                    label, o.world, o.terrain, r.trial, r.seed, r.waypoints_reached, r.num_waypoints, r.collisions,
                    r.time_s, r.peak_lateral_mps);
  gp << "set size ratio -1\nset xrange [-4:52]\nset yrange [-17:17]\nset xlabel 'x (m)'\nset ylabel 'y (m)'\n";
  gp << "set key outside right top\nset grid lc rgb '#dddddd'\n";
  if (o.world == "mixed") {
    for (const auto& b : kMixedBands) {
      gp << fmt::format("set object rect from {},-17 to {},17 fc rgb '#d6ecff' fs solid 1.0 noborder behind\n", b[0],
                        b[1]);
    }
    gp << "set label 'ice' at 18,15.5 center tc rgb '#4a7fb0'\nset label 'ice' at 40,15.5 center tc rgb '#4a7fb0'\n";
  }
  const std::string d = GnuplotQuote(plots / (name + ".dat"));
  gp << "plot " << d << " index 2 using 1:2 with lines lw 0.6 lc rgb '#b0b8c8' title 'sampled rollouts', \\\n"
     << "     " << d << " index 3 using 1:2 with lines lw 1.5 lc rgb '#ff9900' title 'lowest-cost rollout', \\\n"
     << "     " << d << " index 0 using 1:2:3 with circles fs solid 1.0 lc rgb '#2e7d32' title 'trees', \\\n"
     << "     " << d << " index 1 using 1:2:3 with circles lw 2 lc rgb '#7b1fa2' title 'waypoints', \\\n"
     << "     " << d << " index 1 using 1:2:4 with labels offset 0,1.8 tc rgb '#7b1fa2' notitle, \\\n"
     << "     " << d << " index 4 using 1:2 with lines lw 2.5 lc rgb '#1565c0' title 'path', \\\n"
     << "     " << d << " index 5 using 1:2 with points pt 2 ps 2.5 lw 3 lc rgb '#d50000' title 'collisions'\n";
  const auto gp_path = plots / (name + ".gp");
  WriteFileAtomically(gp_path, gp.str());
  try {
    RunGnuplot(gp_path);
    if (std::filesystem::exists(png)) result->plot = png;
  } catch (const Error& e) {
    std::fprintf(stderr, "warning: trial plot not rendered: %s\n", e.what());
  }
}

// The uncertainty-aware planner's per-trial figures (beside trials.csv, whose columns stay).
void WriteUncertaintyCsv(const std::filesystem::path& path, const NavigationRun& run) {
  std::string out = "trial,seed,clearance_sigmas,mean_sigma_end_m,mean_uncertainty_ms\n";
  for (const auto& r : run.trials) {
    out += fmt::format("{},{},{},{:.6g},{:.6g}\n", r.trial, r.seed, run.options.uncertainty.clearance_sigmas,
                       r.mean_sigma_end_m, r.mean_uncertainty_ms);
  }
  WriteFileAtomically(path, out);
}

void WriteTrialsCsv(const std::filesystem::path& path, const NavigationRun& run) {
  std::ostringstream out;
  out << "model,world,terrain,trial,seed,waypoints_reached,num_waypoints,collisions,collision_free,completed,time_s,"
         "path_length_m,peak_lateral_mps,peak_slip_angle_rad,safe_stops,recoveries,recovery_time_s,mean_step_ms,max_step_ms,"
         "mean_ess,end_reason\n";
  for (const auto& r : run.trials) {
    out << fmt::format("{},{},{},{},{},{},{},{},{},{},{:.2f},{:.2f},{:.3f},{:.3f},{},{},{:.1f},{:.2f},{:.2f},{:.1f},{}\n",
                       run.label, run.options.world, run.options.terrain, r.trial, r.seed, r.waypoints_reached,
                       r.num_waypoints, r.collisions, CollisionFree(r) ? 1 : 0, r.completed ? 1 : 0, r.time_s,
                       r.path_length_m, r.peak_lateral_mps, r.peak_slip_angle_rad, r.safe_stops, r.recoveries,
                       r.recovery_time_s, r.mean_step_ms,
                       r.max_step_ms, r.mean_ess, r.end_reason);
  }
  WriteFileAtomically(path, out.str());
}

struct Aggregate {
  int n = 0, completed = 0, collision_free = 0, collisions = 0, waypoints = 0, waypoint_total = 0;
  int recoveries = 0, time_outs = 0, safe_stops = 0, never_moved = 0;
  double time_completed = 0.0, time_all = 0.0, path = 0.0, lateral = 0.0, step_ms = 0.0;
};

Aggregate Summarise(const NavigationRun& run) {
  Aggregate a;
  for (const auto& r : run.trials) {
    ++a.n;
    a.completed += r.completed;
    a.time_outs += !r.completed;
    a.collision_free += CollisionFree(r);
    a.collisions += r.collisions;
    a.waypoints += r.waypoints_reached;
    a.waypoint_total += r.num_waypoints;
    if (r.completed) a.time_completed += r.time_s;
    a.time_all += r.time_s;
    a.recoveries += r.recoveries;
    a.safe_stops += r.safe_stops;
    a.never_moved += NeverMoved(r);
    a.path += r.path_length_m;
    a.lateral = std::max(a.lateral, r.peak_lateral_mps);
    a.step_ms += r.mean_step_ms;
  }
  return a;
}

std::string ComparisonTable(const std::vector<NavigationRun>& runs) {
  std::string out =
      "| model | world | terrain | K×T | trials | completed | time-outs | collision-free (completed, no collision) | "
      "waypoints | collisions (total) | mean time to finish (s) | mean time, all trials (s) | safe-stop steps | "
      "recoveries | mean path (m) | peak \\|vy\\| (m/s) | MPPI step (ms) |\n"
      "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
  for (const auto& run : runs) {
    const Aggregate a = Summarise(run);
    if (a.n == 0) continue;
    const int k = run.options.model == "oracle" && run.options.oracle_samples > 0 ? run.options.oracle_samples
                                                                                  : run.options.mppi.num_samples;
    out += fmt::format("| {} | {} | {} | {}×{} | {} | {} ({:.0f} %) | {} | {} ({:.0f} %) | {}/{} | {} | {} | {:.1f} | "
                       "{} | {} | {:.1f} | {:.2f} | {:.1f} |\n",
                       run.label, run.options.world, run.options.terrain, k, run.options.mppi.horizon, a.n,
                       a.completed, 100.0 * a.completed / a.n, a.time_outs, a.collision_free,
                       100.0 * a.collision_free / a.n, a.waypoints, a.waypoint_total, a.collisions,
                       a.completed > 0 ? fmt::format("{:.1f}", a.time_completed / a.completed) : "–",
                       a.time_all / a.n, a.safe_stops, a.recoveries, a.path / a.n, a.lateral, a.step_ms / a.n);
  }
  return out;
}

// "the robot never moved in 2 of 2 trial(s) (...)" when some trial of the run never moved;
// empty otherwise.
std::string NeverMovedWarning(const NavigationRun& run) {
  const Aggregate a = Summarise(run);
  if (a.never_moved == 0) return "";
  return fmt::format("{}: the robot never moved (path < {:g} m) in {} of {} trial(s) ({} safe-stop step(s) in all); "
                     "such a trial avoids no tree and does not count as collision-free: check the model (and the "
                     "time limit)",
                     run.label, kNeverMovedM, a.never_moved, a.n, a.safe_stops);
}

}  // namespace

control::MppiOptions DefaultNavigationMppi() { return control::DefaultControllerMppi(); }

bool CollisionFree(const TrialResult& trial) { return trial.completed && trial.collisions == 0; }

bool NeverMoved(const TrialResult& trial) { return trial.path_length_m < kNeverMovedM; }

bool NavigationOptions::IsValid(std::string* error) const {
  OptionsChecker check("NavigationOptions");
  check.Require(world == "forest" || world == "mixed", "world", world, "must be forest or mixed");
  check.Require(TerrainsWithFile(terrain_file).Contains(terrain), "terrain", terrain,
                terrain_file.empty() ? "must be a known terrain" : "must be built in or defined in " + terrain_file.string());
  check.Require(trials >= 1 && trials <= kMaxTrials, "trials", trials,
                "must be in [1, " + std::to_string(kMaxTrials) + "]");
  check.Require(first_trial >= 0 && first_trial <= kMaxTrials - std::clamp(trials, 1, kMaxTrials), "first_trial",
                first_trial, "must be in [0, " + std::to_string(kMaxTrials) + " - trials]");
  check.Require(oracle_samples >= 0 && oracle_samples <= control::MppiOptions::kMaxSamples, "oracle_samples",
                oracle_samples, "must be in [0, " + std::to_string(control::MppiOptions::kMaxSamples) + "]");
  check.Require(oracle_physics_dt_s >= 0 && oracle_physics_dt_s <= 0.005, "oracle_physics_dt_s", oracle_physics_dt_s,
                "must be in [0, 0.005]");
  check.Require(num_threads >= 1 && num_threads <= 1024, "num_threads", num_threads, "must be in [1, 1024]");
  check.Require(std::isfinite(max_time_s) && max_time_s > 0 && max_time_s <= kMaxTimeS, "max_time_s", max_time_s,
                "must be in (0, 86400] s");
  // The trial's step count is an int: a long limit over a tiny dt_s must not overflow it
  // (it used to wrap to 0 steps, a trial counted collision-free without driving).
  if (std::isfinite(max_time_s) && max_time_s > 0 && std::isfinite(mppi.dt_s) && mppi.dt_s > 0) {
    const double steps = std::ceil(max_time_s / mppi.dt_s);
    check.Require(steps <= kMaxSteps, "max_time_s / mppi.dt_s", steps,
                  "must be <= " + std::to_string(kMaxSteps) + " control steps per trial");
  }
  check.Require(std::isfinite(waypoint_spread_m) && waypoint_spread_m >= 0, "waypoint_spread_m", waypoint_spread_m,
                "must be >= 0");
  check.Require(std::isfinite(waypoint_radius_m) && waypoint_radius_m > 0, "waypoint_radius_m", waypoint_radius_m,
                "must be > 0");
  check.Require(plot_every_steps >= 1, "plot_every_steps", plot_every_steps, "must be >= 1");
  check.Require(plot_rollouts >= 0 && plot_rollouts <= kMaxPlotRollouts, "plot_rollouts", plot_rollouts,
                "must be in [0, " + std::to_string(kMaxPlotRollouts) + "]");
  std::string sub;
  check.Require(estimator.empty() || estimator == "fe-bayes" || estimator == "fe-kalman" || estimator == "fe-rollout",
                "estimator", estimator, "must be empty (the controller's window LS / RLS), fe-bayes, fe-kalman or fe-rollout");
  check.Require(rollout.IsValid(&sub), "rollout", sub, "must be valid");
  check.Require(estimator.empty() || !prior_logs.empty(), "estimator", estimator,
                "needs prior_logs (--prior-logs: the training-scene logs its prior and noise are fitted on)");
  check.Require(std::isfinite(bayes_forgetting) && bayes_forgetting > 0 && bayes_forgetting <= 1, "bayes_forgetting",
                bayes_forgetting, "must be in (0, 1]");
  check.Require(std::isfinite(bayes_prior_shrink) && bayes_prior_shrink > 0, "bayes_prior_shrink", bayes_prior_shrink,
                "must be > 0");
  check.Require(std::isfinite(kalman_process_fraction) && kalman_process_fraction >= 0, "kalman_process_fraction",
                kalman_process_fraction, "must be >= 0");
  check.Require(uncertainty.IsValid(&sub), "uncertainty", sub, "must be valid");
  check.Require(!uncertainty.enabled() || estimator == "fe-bayes" || estimator == "fe-kalman",
                "uncertainty.clearance_sigmas",
                uncertainty.clearance_sigmas,
                "> 0 needs an estimator with a coefficient covariance (estimator fe-bayes or fe-kalman)");
  check.Require(mppi.IsValid(&sub), "mppi", sub, "must be valid");
  check.Require(recovery.IsValid(&sub), "recovery", sub, "must be valid");
  check.Require(forest.IsValid(&sub), "forest", sub, "must be valid");
  return check.Finish(error);
}

nlohmann::json ToJson(const NavigationOptions& o) {
  nlohmann::json j = {{"world", o.world},
          {"terrain", o.terrain},
          {"terrain_file", o.terrain_file.string()},
          {"terrain_params", TerrainParamsToJson(TerrainsWithFile(o.terrain_file).Get(o.terrain))},
          {"model", o.model},
          {"label", o.label},
          {"trials", o.trials},
          {"seed", o.seed},
          {"first_trial", o.first_trial},
          {"trial_seeds", fmt::format("seed + trial index ({}..{})", o.seed + o.first_trial,
                                      o.seed + o.first_trial + o.trials - 1)},
          {"mppi", o.mppi},
          {"oracle_samples", o.oracle_samples},
          {"oracle_physics_dt_s", o.oracle_physics_dt_s},
          {"critics", o.critics},
          {"precision", control::ToString(o.precision)},
          {"reference_rollout", o.reference_rollout},
          {"num_threads", o.num_threads},
          {"recovery",
           {{"enabled", o.recovery.enabled},
            {"backoff_speed_mps", o.recovery.backoff_speed_mps},
            {"backoff_time_s", o.recovery.backoff_time_s},
            {"stuck_time_s", o.recovery.stuck_time_s},
            {"stuck_distance_m", o.recovery.stuck_distance_m},
            {"rate_limit_mps2", o.recovery.rate_limit_mps2}}},
          {"adaptation",
           {{"method", adapt::ToString(o.adaptation.method)},
            {"ridge_lambda", o.adaptation.ridge_lambda},
            {"window_size", o.adaptation.window_size},
            {"forgetting", o.adaptation.forgetting},
            {"low_excitation", adapt::ToString(o.adaptation.low_excitation)},
            {"change_detection", o.adaptation.change_detection.enabled}}},
          {"adapt_online", o.adapt_online},
          {"estimator", o.estimator.empty() ? "controller (adaptation.method)" : o.estimator},
          {"bayes_forgetting", o.bayes_forgetting},
          {"bayes_prior_shrink", o.bayes_prior_shrink},
          {"kalman_process_fraction", o.kalman_process_fraction},
          {"uncertainty", o.uncertainty},
          {"prior_logs", o.prior_logs.string()},
          {"max_time_s", o.max_time_s},
          {"waypoint_spread_m", o.waypoint_spread_m},
          {"waypoint_radius_m", o.waypoint_radius_m},
          {"forest",
           {{"x_min", o.forest.x_min},
            {"x_max", o.forest.x_max},
            {"y_min", o.forest.y_min},
            {"y_max", o.forest.y_max},
            {"num_trees", o.forest.num_trees},
            {"min_radius_m", o.forest.min_radius_m},
            {"max_radius_m", o.forest.max_radius_m},
            {"min_gap_m", o.forest.min_gap_m},
            {"clearance_m", o.forest.clearance_m}}}};
  // Only with the estimator that uses them, so that other runs keep their records (and a
  // reproduce navigate stage its hash).
  if (o.estimator == "fe-rollout") {
    j["rollout"] = o.rollout;
  }
  return j;
}

sim::World MakeNavigationWorld(const NavigationOptions& o, std::uint64_t trial_seed) {
  Rng rng(trial_seed);
  std::vector<sim::Waypoint> waypoints;
  for (double x : {15.0, 30.0}) {
    waypoints.push_back({x, rng.Uniform(-o.waypoint_spread_m, o.waypoint_spread_m), o.waypoint_radius_m});
  }
  waypoints.push_back({45.0, 0.0, o.waypoint_radius_m});
  sim::ForestOptions forest = o.forest;
  forest.seed = rng.Fork(1).seed();
  forest.start = {0.0, 0.0};
  forest.goal = {waypoints.back().x, waypoints.back().y};
  forest.goal_radius_m = o.waypoint_radius_m;
  const sim::World base = sim::MakeForestWorld(forest, MakeTerrain(o));
  std::vector<sim::Tree> trees;
  for (const auto& t : base.trees()) {
    bool clear = true;
    for (const auto& w : waypoints) clear = clear && std::hypot(t.x - w.x, t.y - w.y) >= t.radius + forest.clearance_m;
    if (clear) trees.push_back(t);
  }
  return sim::World(MakeTerrain(o), std::move(trees), std::move(waypoints));
}

std::string NavigationLabel(const NavigationOptions& options) {
  if (!options.label.empty()) return options.label;
  const std::filesystem::path p(options.model);
  std::string label = IsLearned(options.model) ? p.filename().string() : options.model;
  if (label.empty() || label == "checkpoint") label = p.parent_path().filename().string();
  if (IsLearned(options.model) && !options.reference_rollout) label += "-" + control::ToString(options.precision);
  return label;
}

control::ControllerConfig MakeControllerConfig(const NavigationOptions& o) {
  control::ControllerConfig c;
  c.mppi = o.mppi;
  if (o.model == "oracle" && o.oracle_samples > 0) c.mppi.num_samples = o.oracle_samples;
  c.critics = o.critics;
  c.engine = o.engine;
  c.engine.precision = o.precision;
  c.engine.num_threads = o.num_threads;
  c.reference_rollout = o.reference_rollout;
  c.recovery = o.recovery;
  c.adaptation = o.adaptation;
  c.adapt_online = o.adapt_online;
  c.uncertainty = o.uncertainty;
  return c;
}

void ApplyControllerConfig(const control::ControllerConfig& c, NavigationOptions* o) {
  o->mppi = c.mppi;
  o->critics = c.critics;
  o->engine = c.engine;
  o->precision = c.engine.precision;
  o->num_threads = c.engine.num_threads;
  o->reference_rollout = c.reference_rollout;
  o->recovery = c.recovery;
  o->adaptation = c.adaptation;
  o->adapt_online = c.adapt_online;
  o->uncertainty = c.uncertainty;
}

NavigationRun RunNavigation(const NavigationOptions& options, const std::filesystem::path& out_dir) {
  Validate(options);
  if (options.plot_rollouts > 0) {
    // A trial's snapshots: plot_rollouts + the best rollout, T + 1 points each.
    const auto count = static_cast<std::uint64_t>(std::ceil(options.max_time_s / options.mppi.dt_s)) /
                           static_cast<std::uint64_t>(options.plot_every_steps) + 1;
    RequireMemory(SaturatingProduct({count, static_cast<std::uint64_t>(options.plot_rollouts) + 1,
                                     static_cast<std::uint64_t>(options.mppi.horizon) + 1, 2 * sizeof(float)}),
                  "navigate", fmt::format("plot_rollouts = {} in {} snapshots per trial", options.plot_rollouts, count));
  }
  NavigationRun run;
  run.options = options;
  run.label = NavigationLabel(options);
  // One run per output folder at a time: two would mix their trials and tables.
  const FolderLock lock(out_dir);
  LearnedModel learned;
  if (IsLearned(options.model)) learned = LoadLearned(options);
  const control::ControllerConfig controller_config = MakeControllerConfig(options);
  Validate(controller_config);
  nlohmann::json config = ToJson(options);
  config["label"] = run.label;
  config["controller"] = control::ToJson(controller_config);
  if (learned.bases != nullptr) config["model_loaded_from"] = learned.loaded_from;
  if (learned.is_fe) {
    config["fe_prior"] = std::vector<double>(learned.prior.data(), learned.prior.data() + learned.prior.size());
    config["fe_prior_source"] = learned.prior_source;
  }
  adapt::BayesPrior estimator_prior;
  if (!options.estimator.empty()) {
    if (!learned.is_fe) throw Error("navigate: estimator " + options.estimator + " needs a function encoder model");
    estimator_prior = adapt::FitBayesPrior(*learned.bases, learned.prior_sets, learned.bases->config().ridge_lambda,
                                           options.bayes_prior_shrink);
    const auto& p = estimator_prior;
    config["estimator_prior"] = {
        {"mean", std::vector<double>(p.mean.data(), p.mean.data() + p.mean.size())},
        {"covariance_diagonal", p.variances()},
        {"noise_variance", std::vector<double>(p.noise_variance.data(), p.noise_variance.data() + kStateDim)},
        {"sets", p.sets},
        {"transitions", p.transitions},
        {"source", "FitBayesPrior on the logs under " + options.prior_logs.string()}};
  }
  if (learned.is_fe && std::getenv("TERRAFE_NO_PROGRESS") == nullptr) {
    std::fprintf(stderr, "navigate %s: FE prior = %s\n", run.label.c_str(), learned.prior_source.c_str());
  }
  WriteFileAtomically(out_dir / "config.json", config.dump(2) + "\n");
  WriteFileAtomically(out_dir / "controller.yaml", control::ToYaml(controller_config));
  // One set of rollout threads for every trial, shared by the engine and the oracle.
  const auto pool = std::make_shared<ThreadPool>(options.num_threads);

  ProgressBar progress("navigate " + run.label, options.trials);
  for (int trial = options.first_trial; trial < options.first_trial + options.trials; ++trial) {
    TrialResult r;
    r.trial = trial;
    r.seed = options.seed + static_cast<std::uint64_t>(trial);
    auto world = std::make_shared<const sim::World>(MakeNavigationWorld(options, r.seed));
    r.num_waypoints = static_cast<int>(world->waypoints().size());
    sim::Simulator simulator(sim::SimulatorOptions{}, world);
    const auto& w0 = world->waypoints().front();
    simulator.Reset(State{0.0, 0.0, std::atan2(w0.y, w0.x), 0.0, 0.0, 0.0});

    // One controller per trial: its MPPI noise stream is seeded from the trial's seed.
    control::ControllerConfig trial_config = controller_config;
    trial_config.mppi.seed = options.mppi.seed ^ (r.seed * 0x9e3779b97f4a7c15ULL);
    trial_config.engine.thread_pool = pool;
    std::shared_ptr<OracleRollout> oracle;
    std::unique_ptr<control::AdaptiveController> controller;
    if (learned.bases != nullptr) {
      controller = std::make_unique<control::AdaptiveController>(learned.bases, trial_config,
                                                                 learned.is_fe ? learned.prior : Eigen::VectorXd());
    } else if (options.model == "oracle") {
      oracle = std::make_shared<OracleRollout>(simulator, pool, options.oracle_physics_dt_s);
      controller = std::make_unique<control::AdaptiveController>(oracle, trial_config);
    } else {
      controller = std::make_unique<control::AdaptiveController>(std::make_shared<control::UnicycleRollout>(),
                                                                 trial_config);
    }
    if (!options.estimator.empty()) controller->SetEstimator(MakeNavigationEstimator(options, learned, estimator_prior));
    control::PlanningScene scene;
    scene.waypoints = world->waypoints();
    scene.trees = world->trees();
    scene.footprint_length_m = simulator.model().params().footprint_length_m;
    scene.footprint_width_m = simulator.model().params().footprint_width_m;
    controller->SetScene(scene);

    std::vector<std::array<double, 2>> path;
    std::vector<Snapshot> snapshots;
    const double dt = options.mppi.dt_s;
    const int max_steps = static_cast<int>(std::ceil(options.max_time_s / dt));
    StateArray previous = simulator.state().ToArray();
    double ess_sum = 0.0;
    double sigma_sum = 0.0, uncertainty_ms_sum = 0.0;
    double step_ms_sum = 0.0;
    int recovery_steps = 0;
    int steps = 0;
    Rng pick(r.seed ^ 0xabcdefULL);
    const bool debug = std::getenv("TERRAFE_NAV_DEBUG") != nullptr;
    for (int step = 0; step < max_steps; ++step) {
      const StateArray x = simulator.state().ToArray();
      path.push_back({x[kPx], x[kPy]});
      if (step > 0) r.path_length_m += std::hypot(x[kPx] - previous[kPx], x[kPy] - previous[kPy]);
      previous = x;
      r.peak_lateral_mps = std::max(r.peak_lateral_mps, std::abs(x[kVy]));
      if (std::hypot(x[kVx], x[kVy]) > 0.5) {
        r.peak_slip_angle_rad = std::max(r.peak_slip_angle_rad, std::abs(std::atan2(x[kVy], std::abs(x[kVx]))));
      }
      if (simulator.next_waypoint() >= r.num_waypoints) break;
      // The bumper: which side of the robot the touched tree is on.
      control::OdometrySample odometry;
      odometry.state = x;
      if (simulator.in_contact()) {
        const int tree = world->FindCollision({x[kPx], x[kPy], x[kPsi]}, scene.footprint_length_m,
                                              scene.footprint_width_m, 0.1);
        odometry.contact_side = 1;
        if (tree >= 0) {
          const auto& t = world->trees()[static_cast<std::size_t>(tree)];
          const double ahead = std::cos(x[kPsi]) * (t.x - x[kPx]) + std::sin(x[kPsi]) * (t.y - x[kPy]);
          odometry.contact_side = ahead >= 0.0 ? 1 : -1;
        }
      }
      if (oracle) oracle->SetVehicleState(simulator.vehicle_state());
      controller->SetNextWaypoint(simulator.next_waypoint());
      const control::ControllerStepInfo& info = controller->Step(odometry, simulator.time());
      if (info.mode == control::ControllerMode::kRecovery) {
        ++recovery_steps;
      } else {
        ++steps;
        step_ms_sum += info.mppi.timings.total_ms;
        r.max_step_ms = std::max(r.max_step_ms, info.mppi.timings.total_ms);
        ess_sum += info.mppi.effective_sample_size;
        sigma_sum += info.mppi.position_sigma_end_m;
        uncertainty_ms_sum += info.mppi.timings.uncertainty_ms;
        if (info.mode == control::ControllerMode::kSafeStop) ++r.safe_stops;
        if (debug && step % 10 == 0) {
          std::fprintf(stderr, "t %.1f x %.2f %.2f psi %.2f v %.2f %.2f %.2f wp %d | %s\n", simulator.time(), x[0], x[1],
                       x[2], x[3], x[4], x[5], simulator.next_waypoint(), info.BriefReport().c_str());
        }
        if (step % options.plot_every_steps == 0 && options.plot_rollouts > 0) {
          snapshots.push_back(TakeSnapshot(controller->mppi(), step, options.plot_rollouts, &pick));
        }
      }
      simulator.Step(Command::FromArray(info.command), dt);
    }
    r.waypoints_reached = simulator.next_waypoint();
    r.completed = r.waypoints_reached >= r.num_waypoints;
    r.collisions = static_cast<int>(simulator.collisions().size());
    r.time_s = r.completed ? simulator.waypoints_reached().back().time : simulator.time();
    r.end_reason = r.completed ? "completed" : "time limit";
    r.recoveries = controller->recovery().num_triggers();
    r.recovery_time_s = recovery_steps * dt;
    r.mean_step_ms = steps > 0 ? step_ms_sum / steps : 0.0;
    r.mean_ess = steps > 0 ? ess_sum / steps : 0.0;
    r.mean_sigma_end_m = steps > 0 ? sigma_sum / steps : 0.0;
    r.mean_uncertainty_ms = steps > 0 ? uncertainty_ms_sum / steps : 0.0;
    WritePlot(out_dir, options, run.label, *world, r, path, snapshots, simulator.collisions(), &r);
    run.trials.push_back(r);
    WriteTrialsCsv(out_dir / "trials.csv", run);
    if (options.uncertainty.enabled()) WriteUncertaintyCsv(out_dir / "uncertainty.csv", run);
    progress.Advance();
  }
  progress.Finish();
  std::string md = fmt::format("# terrafe navigate: {} on {} ({})\n\n", run.label, options.world, options.terrain);
  md += ComparisonTable({run}) + "\n";
  if (const std::string warning = NeverMovedWarning(run); !warning.empty()) {
    std::fprintf(stderr, "warning: navigate %s\n", warning.c_str());
    md += "**Warning**: " + warning + ".\n\n";
  }
  md += "| trial | seed | waypoints | collisions | time (s) | path (m) | peak \\|vy\\| (m/s) | peak slip angle (rad) | "
        "safe stops | recoveries | MPPI step (ms) | ESS | plot |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
  for (const auto& r : run.trials) {
    md += fmt::format("| {} | {} | {}/{} | {} | {:.1f}{} | {:.1f} | {:.2f} | {:.2f} | {} | {} | {:.1f} | {:.1f} | {} |\n", r.trial,
                      r.seed, r.waypoints_reached, r.num_waypoints, r.collisions, r.time_s,
                      r.completed ? "" : " (limit)", r.path_length_m, r.peak_lateral_mps, r.peak_slip_angle_rad,
                      r.safe_stops, r.recoveries, r.mean_step_ms, r.mean_ess, r.plot.empty() ? "–" : r.plot.filename().string());
  }
  WriteFileAtomically(out_dir / "summary.md", md);
  return run;
}

std::string FormatNavigationSummary(const std::vector<NavigationRun>& runs) { return ComparisonTable(runs); }

void WriteNavigationComparison(const std::filesystem::path& path, const std::vector<NavigationRun>& runs) {
  WriteFileAtomically(path, "# terrafe navigate: comparison\n\n" + ComparisonTable(runs));
}

}  // namespace terrafe::experiments
