// `terrafe navigate`: closed-loop MPPI trials in a seeded forest (experiments/navigation.h).
#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "commands.h"
#include "rollout_refit_flags.h"
#include "terrafe/control/controller_config.h"
#include "terrafe/core/file_io.h"
#include "terrafe/core/folder_lock.h"
#include "terrafe/core/options.h"
#include "terrafe/experiments/collect.h"
#include "terrafe/experiments/datasets.h"
#include "terrafe/experiments/navigation.h"

namespace terrafe::cli {
namespace {

struct NavigateArgs {
  experiments::NavigationOptions options;
  std::vector<std::string> models = {"unicycle"};
  std::vector<std::string> labels;
  std::string out = "out/navigate";
  std::string precision = "fp32";
  std::string config_file;
  std::string critics_file;
  std::string mppi_file;
  // Flags that override the --config file only when given on the command line.
  CLI::Option* samples = nullptr;
  CLI::Option* horizon = nullptr;
  CLI::Option* precision_flag = nullptr;
  CLI::Option* reference = nullptr;
  CLI::Option* threads = nullptr;
  CLI::Option* adapt_method_flag = nullptr;
  CLI::Option* change_detection_flag = nullptr;
  CLI::Option* no_recovery = nullptr;
  CLI::Option* uncertainty_sigmas = nullptr;
  CLI::Option* uncertainty_perturbation = nullptr;
  std::string adapt_method = "rls";
  std::string prior_logs;
  bool change_detection = false;
  // Which flags were given, so a --mppi file's K and T win over the defaults.
  bool quiet = false;
  const CLI::Option* samples_flag = nullptr;
  const CLI::Option* horizon_flag = nullptr;
};

// An explicit --prior-logs must hold training-scene logs (checked before any work).
std::filesystem::path ResolvePriorLogs(const NavigateArgs& args) {
  if (args.prior_logs.empty()) return {};
  const std::filesystem::path dir = args.prior_logs;
  bool has_logs = false;
  for (const auto& scene : experiments::PaperTrainScenes()) {
    has_logs = has_logs || std::filesystem::exists(dir / scene / "odom.csv");
  }
  if (!has_logs) {
    ThrowUsageError("--prior-logs " + args.prior_logs + ": no training-scene logs (<dir>/scene*/odom.csv of " +
                    "scene0 scene2 scene3 scene4 scene6 scene7) there");
  }
  return dir;
}

// Issue 12 (A.5): --terrain NAME or FILE.json (a file that defines exactly one terrain).
void ResolveTerrain(experiments::NavigationOptions* options) {
  const std::filesystem::path value = options->terrain;
  if (value.extension() != ".json") return;
  if (!std::filesystem::is_regular_file(value)) ThrowUsageError("--terrain " + value.string() + ": no such file");
  const auto names = experiments::TerrainFileNames(value);
  if (names.size() != 1) {
    ThrowUsageError("--terrain " + value.string() + ": defines " + std::to_string(names.size()) +
                    " terrains; navigate drives on one, so the file must define exactly one");
  }
  options->terrain_file = value;
  options->terrain = names.front();
}

void Run(const NavigateArgs& args) {
  experiments::NavigationOptions base = args.options;
  if (!args.config_file.empty()) {
    // Defaults, then the file, then only the flags given on the command line.
    const auto config = control::LoadControllerConfig(args.config_file,
                                                      experiments::MakeControllerConfig(experiments::NavigationOptions{}));
    experiments::ApplyControllerConfig(config, &base);
    const auto& cli = args.options;
    if (args.samples->count() > 0) base.mppi.num_samples = cli.mppi.num_samples;
    if (args.horizon->count() > 0) base.mppi.horizon = cli.mppi.horizon;
    if (args.reference->count() > 0) base.reference_rollout = cli.reference_rollout;
    if (args.threads->count() > 0) base.num_threads = cli.num_threads;
    if (args.no_recovery->count() > 0) base.recovery.enabled = cli.recovery.enabled;
    if (args.uncertainty_sigmas->count() > 0) base.uncertainty.clearance_sigmas = cli.uncertainty.clearance_sigmas;
    if (args.uncertainty_perturbation->count() > 0) base.uncertainty.perturbation = cli.uncertainty.perturbation;
  }
  if (!args.mppi_file.empty()) {
    // File values first, then the explicit flags below override them again.
    const auto json = ReadJsonFile(args.mppi_file);
    control::MppiOptions from_file = args.options.mppi;  // navigate's defaults for the keys the file omits
    control::from_json(json, from_file);
    // The file's K and T win unless --samples / --horizon is given.
    if (args.samples_flag->count() > 0 || !json.contains("num_samples")) from_file.num_samples = base.mppi.num_samples;
    if (args.horizon_flag->count() > 0 || !json.contains("horizon")) from_file.horizon = base.mppi.horizon;
    base.mppi = from_file;
  }
  if (!args.critics_file.empty()) base.critics = ReadJsonFile(args.critics_file);
  const bool from_file = !args.config_file.empty();
  if (!from_file || args.precision_flag->count() > 0) base.precision = control::ParsePrecision(args.precision);
  if (!from_file || args.adapt_method_flag->count() > 0) {
    base.adaptation.method = adapt::ParseEstimatorMethod(args.adapt_method);
  }
  if (!from_file || args.change_detection_flag->count() > 0) {
    base.adaptation.change_detection.enabled = args.change_detection;
  }
  ResolveTerrain(&base);
  base.prior_logs = ResolvePriorLogs(args);
  // Every range before any output or work (OptionsError: exit 2).
  Validate(base);
  // Folders named after the terrain and the labels: each stays inside --out.
  const std::filesystem::path root = PathInside(args.out, base.world + "-" + base.terrain);
  // Every run and its folder first: a label that leaves --out stops before anything is written.
  std::vector<std::pair<experiments::NavigationOptions, std::filesystem::path>> planned;
  for (std::size_t i = 0; i < args.models.size(); ++i) {
    experiments::NavigationOptions options = base;
    options.model = args.models[i];
    if (i < args.labels.size()) options.label = args.labels[i];
    // The output folder is the run's label.
    options.label = experiments::NavigationLabel(options);
    const std::filesystem::path dir = PathInside(root, options.label);
    planned.emplace_back(std::move(options), dir);
  }
  // The models' folders and comparison.md: one navigate run at a time here.
  const FolderLock lock(root);
  std::vector<experiments::NavigationRun> runs;
  for (const auto& [options, dir] : planned) {
    if (!args.quiet) {
      std::fprintf(stderr, "navigate: %s, %d trial(s) -> %s\n", options.label.c_str(), options.trials, dir.c_str());
    }
    runs.push_back(experiments::RunNavigation(options, dir));
    std::printf("%s", experiments::FormatNavigationSummary({runs.back()}).c_str());
  }
  experiments::WriteNavigationComparison(root / "comparison.md", runs);
  std::printf("\n%s\nresults: %s\n", experiments::FormatNavigationSummary(runs).c_str(), root.c_str());
}

}  // namespace

void RegisterNavigate(CLI::App& app) {
  auto args = std::make_shared<NavigateArgs>();
  auto* cmd = app.add_subcommand("navigate",
                                 "Closed-loop MPPI navigation through a seeded random forest to three waypoints: "
                                 "per-trial waypoints, collisions, time, path length, slip; a PNG per trial; CSV + "
                                 "Markdown tables and the effective config under --out/<world>-<terrain>/<model>/.");
  auto& o = args->options;
  cmd->add_option("--world", o.world, "forest (uniform terrain) | mixed (pavement with ice bands)")
      ->check(CLI::IsMember({"forest", "mixed"}))
      ->capture_default_str();
  cmd->add_option("--terrain", o.terrain,
                  "terrain of the forest (mixed: of its bands), e.g. scene1 = ice, or a terrain JSON file defining "
                  "one terrain (configs/terrains/)")
      ->capture_default_str();
  cmd->add_option("--model", args->models,
                  "unicycle | oracle | checkpoint DIR (FE: adapted online; NODE); repeat to compare on the same seeds")
      ->capture_default_str();
  cmd->add_option("--label", args->labels, "table name per --model (default: derived)");
  cmd->add_option("--trials", o.trials, "seeded trials (forest layouts) per model")
      ->capture_default_str();
  cmd->add_option("--seed", o.seed, "seed of trial 0 (trial i uses seed + i)")->capture_default_str();
  cmd->add_option("--first-trial", o.first_trial,
                  "index of the first trial: run trials first..first+trials-1 (a block of a longer run)")
      ->capture_default_str();
  cmd->add_option("--out", args->out, "output root")->capture_default_str();
  args->samples_flag = args->samples =
      cmd->add_option("--samples", o.mppi.num_samples, "MPPI samples K (batch_size; default: --mppi's, else this)")
          ->capture_default_str();
  args->horizon_flag = args->horizon =
      cmd->add_option("--horizon", o.mppi.horizon,
                      "MPPI horizon T (time_steps of 0.1 s; default: --mppi's, else this)")
          ->capture_default_str();
  cmd->add_option("--oracle-samples", o.oracle_samples, "K for the oracle (0: --samples)")->capture_default_str();
  args->precision_flag = cmd->add_option("--precision", args->precision, "rollout engine precision for learned models (int8: AVX-512 VNNI, see docs/rollout_precision.md)")
      ->check(CLI::IsMember({"fp32", "bf16", "int8"}))
      ->capture_default_str();
  args->reference = cmd->add_flag("--reference-rollout", o.reference_rollout,
                "learned models through the Eigen reference rollout instead of the oneDNN engine (slow)");
  args->threads = cmd->add_option("--threads", o.num_threads, "rollout threads (engine, oracle)")->capture_default_str();
  cmd->add_option("--max-time", o.max_time_s, "time limit per trial, s")->capture_default_str();
  cmd->add_option("--trees", o.forest.num_trees, "trees per forest")->capture_default_str();
  cmd->add_option("--config", args->config_file,
                  "controller config YAML (configs/controller.yaml); flags given on the command line override it")
      ->check(CLI::ExistingFile);
  cmd->add_option("--critics", args->critics_file, "critic config JSON {\"critics\": [...]}");
  cmd->add_option("--mppi", args->mppi_file, "MppiOptions JSON; its K and T win unless --samples/--horizon is given")
      ->check(CLI::ExistingFile);
  args->adapt_method_flag = cmd->add_option("--adapt-method", args->adapt_method, "FE online estimator: rls | window")
      ->check(CLI::IsMember({"rls", "window"}))
      ->capture_default_str();
  args->change_detection_flag =
      cmd->add_flag("--change-detection", args->change_detection, "FE: re-adapt on detected terrain changes");
  cmd->add_option("--estimator", o.estimator,
                  "FE online estimator instead of --adapt-method's: fe-bayes (Gaussian posterior over the "
                  "coefficients) | fe-kalman | fe-rollout (the window LS of --adapt-method window's size, refitted to "
                  "the window's open-loop rollout error every --rollout-every steps); its prior is fitted on "
                  "--prior-logs (required)")
      ->check(CLI::IsMember({"fe-bayes", "fe-kalman", "fe-rollout"}));
  cli::AddRolloutRefitFlags(cmd, &o.rollout, "control steps");
  cmd->add_option("--bayes-forgetting", o.bayes_forgetting, "fe-bayes forgetting ρ in (0, 1]")->capture_default_str();
  args->uncertainty_sigmas =
      cmd->add_option("--uncertainty-sigmas", o.uncertainty.clearance_sigmas,
                      "c: tree clearance grown by c·σ_t, the position spread the estimator's coefficient covariance "
                      "predicts along the plan (control/uncertainty.h; needs --estimator; 0: the mean-only planner)")
          ->capture_default_str();
  args->uncertainty_perturbation =
      cmd->add_option("--uncertainty-perturbation", o.uncertainty.perturbation,
                      "h: the sensitivity rollouts' step, in posterior standard deviations")
          ->capture_default_str();
  args->no_recovery = cmd->add_flag("--no-recovery{false}", o.recovery.enabled,
                "disable the contact/stuck back-off (control/recovery.h) that takes over from MPPI");
  cmd->add_option("--prior-logs", args->prior_logs,
                      "FE prior from these training-scene logs (<dir>/scene*/odom.csv: mean of per-scene fits) "
                      "instead of the model's own prior (the default: computed by training from its scenes; "
                      "1/k for a model without one); the source is said on stderr and in config.json");
  cmd->add_option("--plot-rollouts", o.plot_rollouts, "sampled rollouts drawn per snapshot")->capture_default_str();
  cmd->add_option("--plot-every", o.plot_every_steps, "control steps between rollout snapshots")
      ->capture_default_str();
  AddQuietFlag(cmd, args->quiet);
  cmd->callback([args] { Run(*args); });
}

}  // namespace terrafe::cli
