#include <algorithm>
#include <iostream>
#include <memory>

#include "commands.h"
#include "log_options.h"
#include "terrafe/core/error.h"
#include "terrafe/experiments/datasets.h"
#include "terrafe/experiments/one_step_eval.h"

namespace terrafe::cli {

void RegisterEval(CLI::App& app) {
  struct Args {
    std::vector<std::string> models;
    std::vector<std::string> labels;
    std::vector<std::string> data;
    std::string out;
    int examples = 100;
    std::uint64_t seed = 0;
    bool consecutive = false;
    LogLoadingArgs loading;
    std::vector<std::string> heldout;
    bool quiet = false;
  };
  auto args = std::make_shared<Args>();
  auto* cmd = app.add_subcommand("eval", "One-step MSE per scene; an FE identifies its coefficients from "
                                         "--examples transitions of each scene first (the paper's protocol)");
  cmd->add_option("--model", args->models, "Trained model folders (train --out) or checkpoint folders")->required();
  cmd->add_option("--label", args->labels,
                  "A column label per --model (default: folder names); models sharing a label (e.g. seeds) are "
                  "summarised as median [min, max]");
  cmd->add_option("--data", args->data, "Run folders or folders of runs")->required();
  cmd->add_option("--examples", args->examples, "Example transitions for the FE coefficients")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--seed", args->seed, "Seed of the example/query draw")->capture_default_str();
  cmd->add_flag("--consecutive", args->consecutive,
                "Examples are consecutive transitions (a stretch of driving) instead of a random subset");
  cmd->add_option("--out", args->out,
                  "CSV output (and <out>.summary.csv when labels repeat); default: the table on stdout only, no file "
                  "written (never into a model folder)");
  args->loading.AddTo(cmd);
  cmd->add_option("--heldout", args->heldout,
                  "Scenes (any names) to report as held out; every other untrained scene is 'other'. A scene is "
                  "in-distribution only if the model was trained on it (its data.json). Default: the paper's "
                  "names (scene5 interpolation, scene1 extrapolation, other untrained scenes heldout)")
      ->delimiter(',');
  AddQuietFlag(cmd, args->quiet);
  cmd->callback([args] {
    // Held-out scenes no model was trained on, checked before the logs are read.
    for (const auto& model : args->models) {
      for (const auto& scene : experiments::TrainedScenes(model)) {
        if (std::find(args->heldout.begin(), args->heldout.end(), scene) != args->heldout.end()) {
          ThrowUsageError("--heldout " + scene + ": " + model + " was trained on it (its data.json)");
        }
      }
    }
    std::vector<std::filesystem::path> paths(args->data.begin(), args->data.end());
    const auto runs = experiments::LoadRuns(experiments::ExpandRunDirs(paths), args->loading.Options());
    // Runs that gave nothing (time running backwards, all rows dropped) are named, not skipped silently.
    std::vector<std::string> not_evaluated;
    for (const auto& report : runs.reports) {
      if (report.transitions == 0) {
        not_evaluated.push_back("run " + report.source + ": no transitions (" + std::to_string(report.odom_rows_read) +
                                " odometry rows, dropped: " + report.BriefDrops() + ")");
      }
    }
    train::OneStepOptions options;
    options.num_examples = args->examples;
    options.seed = args->seed;
    options.consecutive_examples = args->consecutive;
    std::vector<std::filesystem::path> models(args->models.begin(), args->models.end());
    std::vector<std::string> labels = args->labels;
    if (labels.empty()) {
      for (const auto& m : models) labels.push_back(m.filename().string());
    }
    const auto table = experiments::EvaluateCheckpoints(models, labels, runs.sets, options, args->heldout);
    not_evaluated.insert(not_evaluated.end(), table.dropped.begin(), table.dropped.end());
    for (const auto& why : not_evaluated) std::cerr << "not evaluated: " << why << "\n";
    if (table.scenes.empty()) {
      throw Error("nothing was evaluated (" + std::to_string(not_evaluated.size()) +
                  " scene(s)/run(s) not evaluable, listed above)");
    }
    std::cout << "one-step MSE (raw units, mean over the 6 increment components)\n"
              << experiments::FormatOneStepTable(table);
    if (args->out.empty()) return;
    const std::filesystem::path out = args->out;
    experiments::WriteOneStepCsv(out, table);
    const auto summary = experiments::SummarizeByLabel(table);
    if (summary.labels.size() < table.models.size()) {
      auto summary_path = out;
      summary_path.replace_extension(".summary.csv");
      experiments::WriteOneStepSummaryCsv(summary_path, summary);
      std::cout << "wrote " << summary_path.string() << "\n";
    }
    std::cout << "wrote " << out.string() << "\n";
  });
}

}  // namespace terrafe::cli
