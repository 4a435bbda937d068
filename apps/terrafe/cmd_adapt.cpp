#include <iostream>
#include <memory>

#include "commands.h"
#include "log_options.h"
#include "terrafe/experiments/adapt_curve.h"
#include "terrafe/experiments/adapt_switch.h"

namespace terrafe::cli {
namespace {

void RegisterAdaptCurve(CLI::App& app) {
  struct Args {
    std::string model, node, out;
    std::vector<std::string> data;
    std::vector<int> windows;
    std::vector<std::string> prior_scenes;
    int max_queries = 2000;
    double lambda = 1e-3;
  };
  auto args = std::make_shared<Args>();
  auto* cmd = app.add_subcommand("adapt-curve",
                                 "The paper's online experiment: walk each scene's log, fit the FE coefficients from the "
                                 "previous n transitions, predict the next; one-step MSE vs n for FE (window LS, RLS) "
                                 "and NODE; CSV + PNG");
  cmd->add_option("--model", args->model, "Trained FE folder (train --out) or checkpoint folder")->required();
  cmd->add_option("--node", args->node, "Trained NODE folder, the baseline (optional)");
  cmd->add_option("--data", args->data, "Run folders or folders of runs")->required();
  cmd->add_option("--out", args->out, "Output folder (adapt_curve.csv/.gp/.png, config.json)")->required();
  cmd->add_option("--n", args->windows, "Window sizes n (default 1 2 3 5 10 20 50 100)")->delimiter(',');
  cmd->add_option("--max-queries", args->max_queries, "Evaluated steps per scene, evenly spaced (0 = all)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->add_option("--lambda", args->lambda, "Ridge lambda")->check(CLI::PositiveNumber)->capture_default_str();
  cmd->add_option("--prior-scenes", args->prior_scenes,
                  "Fit the prior of fe-window-prior / fe-rls on these scenes of --data (they are evaluated too, and "
                  "the output says so); default: the model's stored prior, from its training scenes")
      ->delimiter(',');
  cmd->callback([args] {
    experiments::AdaptCurveOptions options;
    options.prior_scenes = args->prior_scenes;
    if (!args->windows.empty()) options.window_sizes = args->windows;
    options.max_queries_per_scene = args->max_queries;
    options.ridge_lambda = args->lambda;
    std::vector<std::filesystem::path> data(args->data.begin(), args->data.end());
    experiments::RunAdaptCurveCommand(args->model, args->node, data, args->out, options);
  });
}

void RegisterAdaptSwitch(CLI::App& app) {
  struct Args {
    std::string log, out;
    std::vector<std::string> models;
    double train_until = 270.0;
    experiments::SwitchExperimentOptions experiment;
    LogLoadingArgs loading;
    int steps = 0;
    int threads = 0;
    bool quiet = false;
  };
  auto args = std::make_shared<Args>();
  auto* cmd = app.add_subcommand(
      "adapt-switch",
      "Terrain switching: train a small FE on a triggered log's segments up to --train-until, then walk the log with "
      "fixed coefficients, window LS, RLS and RLS/window with change detection; recovery time after each switch");
  cmd->add_option("--log", args->log, "Run folder with triggers.csv (e.g. ../shared/data/phoenix-warthog/"
                                      "pavement-ice-switching)")
      ->required()
      ->check(CLI::ExistingDirectory);
  cmd->add_option("--model", args->models, "Extra FE bases to evaluate (e.g. out/models/quick-fe: simulator transfer)");
  cmd->add_option("--out", args->out, "Output folder")->required();
  cmd->add_option("--train-until", args->train_until, "Segments ending by this time (s) train the log's FE")
      ->capture_default_str();
  cmd->add_option("--steps", args->steps, "Training steps of the log's FE (default 2000)")->check(CLI::PositiveNumber);
  cmd->add_option("--threads", args->threads, "Training threads (default 2)")->check(CLI::PositiveNumber);
  cmd->add_option("--settle", args->experiment.settle_s,
                  "Seconds after a switch before the settled error level is measured; a switch needs settle + "
                  "smoothing seconds to the next one to be measurable")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->add_option("--smoothing", args->experiment.smoothing_s, "Window of the recovered-error test, s")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--recovery-factor", args->experiment.recovery_factor,
                  "Recovered: the smoothed error is within this factor of the settled level")
      ->capture_default_str();
  args->loading.AddTo(cmd);
  cmd->add_flag("-q,--quiet", args->quiet, "No progress bar");
  cmd->callback([args] {
    experiments::SwitchPipelineOptions options;
    options.log_dir = args->log;
    options.out_dir = args->out;
    options.extra_models.assign(args->models.begin(), args->models.end());
    options.experiment = args->experiment;
    options.experiment.train_until_s = args->train_until;
    options.loading = args->loading.Options();
    if (args->steps > 0) options.trainer.steps = args->steps;
    if (args->threads > 0) options.trainer.num_threads = args->threads;
    options.show_progress = !args->quiet;
    experiments::RunSwitchPipeline(options);
  });
}

}  // namespace

// `terrafe adapt-curve`, `terrafe adapt-switch`.
void RegisterAdapt(CLI::App& app) {
  RegisterAdaptCurve(app);
  RegisterAdaptSwitch(app);
}

}  // namespace terrafe::cli
