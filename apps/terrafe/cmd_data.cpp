#include <iostream>
#include <memory>

#include "commands.h"
#include "log_options.h"
#include "terrafe/core/options.h"
#include "terrafe/data/log_io.h"
#include "terrafe/data/stats.h"
#include "terrafe/experiments/datasets.h"

namespace terrafe::cli {

void RegisterData(CLI::App& app) {
  auto* data = app.add_subcommand("data", "Inspect driving logs");
  data->require_subcommand(1);
  auto* stats = data->add_subcommand("stats", "Per-run statistics: duration, rates, transitions kept, speed and "
                                              "yaw-rate ranges, lateral-velocity RMS, and what was dropped");
  auto dirs = std::make_shared<std::vector<std::string>>();
  auto verbose = std::make_shared<bool>(false);
  auto loading = std::make_shared<LogLoadingArgs>();
  stats->add_option("DIR", *dirs, "Run folders (odom.csv, cmd_vel.csv[, triggers.csv]) or folders of runs")
      ->required();
  stats->add_flag("-v,--verbose", *verbose, "Also print the full preprocessing report of each run");
  loading->AddTo(stats);
  stats->callback([dirs, verbose, loading] {
    const data::PreprocessOptions options = loading->Options();
    Validate(options);
    std::vector<std::filesystem::path> paths(dirs->begin(), dirs->end());
    std::vector<data::RunStats> all;
    std::vector<std::string> skipped;
    const auto runs = experiments::ExpandRunDirs(paths, &skipped);
    for (const auto& why : skipped) std::cerr << "skipped " << why << "\n";
    for (const auto& run : runs) {
      // Read and preprocess once; the table and the verbose report share the result.
      const auto log = data::ReadDrivingLog(run, nullptr, options.command_limits);
      data::PreprocessReport report;
      const auto sets = data::BuildTransitionSets(log, options, &report);
      all.push_back(data::ComputeRunStats(log, report, sets));
      if (*verbose) std::cout << run.string() << ":\n" << report.Summary() << "\n";
    }
    std::cout << data::FormatRunStatsTable(all);
  });
}

}  // namespace terrafe::cli
