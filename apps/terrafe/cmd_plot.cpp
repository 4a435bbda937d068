#include <iostream>
#include <memory>

#include "commands.h"
#include "terrafe/experiments/plotting.h"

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
}

}  // namespace terrafe::cli
