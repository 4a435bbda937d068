#include <iostream>
#include <memory>

#include "commands.h"
#include "terrafe/core/error.h"
#include "terrafe/experiments/datasets.h"
#include "terrafe/experiments/plotting.h"
#include "terrafe/experiments/timelapse.h"

namespace terrafe::cli {

void RegisterPlot(CLI::App& app) {
  auto* plot = app.add_subcommand("plot", "Figures from finished runs (PNG, with the gnuplot script and data beside it)");
  plot->require_subcommand(1);
  struct Args {
    std::vector<std::string> runs;
    std::vector<std::string> labels;
    std::string out;
  };
  auto args = std::make_shared<Args>();
  auto* training = plot->add_subcommand(
      "training", "Training curves (one-step MSE on in-distribution, interpolation, extrapolation data) of "
                  "`terrafe train` runs; runs sharing a --label (seeds) are drawn as median with a min-max band");
  training->add_option("--run", args->runs, "Training output folders (with metrics.csv)")->required();
  training->add_option("--label", args->labels, "A label per --run (default: folder names)");
  training->add_option("--out", args->out, "PNG to write")->required();
  training->callback([args] {
    std::vector<std::filesystem::path> runs(args->runs.begin(), args->runs.end());
    experiments::PlotTrainingCurves(runs, args->labels, args->out);
    std::cout << "wrote " << args->out << "\n";
  });

  struct TimelapseArgs {
    std::vector<std::string> models, labels, data;
    std::string out;
    experiments::TimelapseOptions options;
  };
  auto tl = std::make_shared<TimelapseArgs>();
  auto* timelapse = plot->add_subcommand(
      "timelapse",
      "Predicted rollouts during the scene's fastest turn (highest mean speed x |yaw rate|): the logged path in the "
      "world x-y plane and, every --every s, each model's open-loop rollout over --horizon s on the logged commands "
      "(FE coefficients from the --examples preceding transitions); one panel per label");
  timelapse->add_option("--model", tl->models, "Trained model folders (train --out) or checkpoint folders")->required();
  timelapse->add_option("--label", tl->labels, "A label per --model (default: folder names); one panel per label");
  timelapse->add_option("--data", tl->data, "Run folders or folders of runs")->required();
  timelapse->add_option("--out", tl->out, "PNG to write (.dat and .gp beside it)")->required();
  timelapse->add_option("--scene", tl->options.scene, "Scene to search for the turn")->capture_default_str();
  timelapse->add_option("--horizon", tl->options.horizon_s, "Length of each predicted rollout, s")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  timelapse->add_option("--snapshots", tl->options.snapshots, "Number of rollouts drawn")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  timelapse->add_option("--every", tl->options.snapshot_every_s, "Time between rollout starts, s")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  timelapse->add_option("--examples", tl->options.example_transitions, "Example transitions of each FE fit")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  timelapse->callback([tl] {
    std::vector<std::filesystem::path> data(tl->data.begin(), tl->data.end());
    const auto runs = experiments::LoadRuns(experiments::ExpandRunDirs(data), data::PreprocessOptions{});
    std::vector<std::filesystem::path> models(tl->models.begin(), tl->models.end());
    std::string error;
    if (!experiments::PlotRolloutTimelapse(models, tl->labels, runs.sets, tl->options, tl->out, &error)) {
      throw Error(error);
    }
    std::cout << "wrote " << tl->out << "\n";
  });

  struct PerSceneArgs {
    std::string summary, out;
  };
  auto ps = std::make_shared<PerSceneArgs>();
  auto* per_scene = plot->add_subcommand(
      "error-per-scene",
      "One-step MSE per scene from `terrafe eval` output: scenes ordered by iciness, median with a min-max bar per "
      "label, log y");
  per_scene->add_option("--summary", ps->summary,
                        "eval's <out>.summary.csv (labels with several models) or its per-model CSV")
      ->required()
      ->check(CLI::ExistingFile);
  per_scene->add_option("--out", ps->out, "PNG to write (.dat and .gp beside it)")->required();
  per_scene->callback([ps] {
    experiments::PlotErrorPerScene(experiments::ReadOneStepSummaryCsv(ps->summary), ps->out);
    std::cout << "wrote " << ps->out << "\n";
  });
}

}  // namespace terrafe::cli
