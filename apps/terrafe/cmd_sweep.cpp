// `terrafe sweep CONFIG.yaml`: a grid of training runs as a job graph (experiments/sweep.h).
#include <iostream>
#include <memory>

#include "commands.h"
#include "executor_options.h"
#include "terrafe/experiments/sweep.h"

namespace terrafe::cli {

void RegisterSweep(CLI::App& app) {
  struct Args {
    std::string config;
    std::string out = "out/sweep";
    int threads = 0;
    bool quiet = false;
    ExecutorArgs exec;
  };
  auto args = std::make_shared<Args>();
  auto* cmd = app.add_subcommand(
      "sweep",
      "Train a grid of runs (models x trainer-option variants x seeds, from a YAML file: data, train_scenes, preset, "
      "models, seeds, grid) as one job per run on the local or the Slurm executor, then sweep.csv with every run's "
      "final loss and MSE. Resumable: finished runs are skipped (stages/<job>.json).");
  cmd->add_option("config", args->config, "Sweep configuration (YAML; see experiments/sweep.h)")->check(CLI::ExistingFile);
  cmd->add_option("--out", args->out, "Output folder (models/<variant>/<model>-seed<s>, sweep.csv, stages/, jobs/)")
      ->capture_default_str();
  cmd->add_option("--threads", args->threads, "Threads per job at most (default: cores / jobs)")
      ->check(CLI::PositiveNumber);
  AddExecutorOptions(cmd, args->exec);
  AddQuietFlag(cmd, args->quiet, "No progress lines");
  cmd->callback([args] {
    if (!args->exec.job.empty()) {
      experiments::RunSweepJob(args->out, args->exec.job, args->exec.job_threads);
      return;
    }
    if (args->config.empty()) ThrowUsageError("sweep: the configuration file is required");
    const auto config = experiments::LoadSweepConfig(args->config);
    const auto executor = MakeExecutorOptions(args->exec, args->threads, args->quiet);
    if (args->exec.print_graph || args->exec.list_jobs) {
      const auto graph = experiments::SweepJobGraph(config, args->out, ThisBinary());
      args->exec.list_jobs ? PrintJobList(graph, std::cout) : PrintJobGraph(graph, std::cout);
      return;
    }
    const auto report = experiments::RunSweep(config, args->out, ThisBinary(), executor);
    if (args->exec.dry_run) return;
    std::cout << "sweep: " << report.ran << " job(s) ran, " << report.skipped << " done before; table: "
              << (std::filesystem::path(args->out) / "sweep.csv").string() << "\n";
  });
}

}  // namespace terrafe::cli
