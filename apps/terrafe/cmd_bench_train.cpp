// `terrafe bench train`: seconds per training step, native engine vs the LibTorch trainer.
#include <iostream>
#include <memory>

#include "commands.h"
#include "terrafe/bench/train_benchmark.h"

namespace terrafe::cli {

void RegisterBenchTrain(CLI::App& bench) {
  struct Args {
    std::string model = "both";
    train::TrainBenchOptions options;
    bool no_libtorch = false;
    bool no_native_fp32 = false;
    bool no_native_bf16 = false;
    bool libtorch_bf16 = false;
    bool quiet = false;
  };
  auto args = std::make_shared<Args>();
  auto* cmd = bench.add_subcommand(
      "train",
      "Median seconds per training step (forward, backward, clipping, Adam; no sampling or evaluation) at the paper's "
      "batch for the native engine (fp32 and bf16) and the LibTorch trainer, with GFLOP/s (forward + backward matmuls, "
      "counted analytically) and the fraction of the fp32 peak (bf16 rows: of the bf16 peak)");
  cmd->add_option("--model", args->model, "fe, node or both")
      ->check(CLI::IsMember({"fe", "node", "both"}))
      ->capture_default_str();
  cmd->add_option("--functions", args->options.functions, "Functions per batch")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--example-points", args->options.example_points, "Example points per function")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--query-points", args->options.query_points, "Query points per function")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--repetitions", args->options.repetitions, "Timed steps per engine (after one warm-up step)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--threads", args->options.threads, "Threads (0: all cores)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->add_option("--tile-rows", args->options.tile_rows, "Native engine: points per tile (0: its default)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->add_flag("--no-libtorch", args->no_libtorch, "Time the native engine only");
  cmd->add_flag("--no-native-fp32", args->no_native_fp32, "Do not time the native engine's fp32 mode");
  cmd->add_flag("--no-native-bf16", args->no_native_bf16, "Do not time the native engine's bf16 mode");
  cmd->add_flag("--libtorch-bf16", args->libtorch_bf16, "Also time the LibTorch trainer's bf16 mode");
  AddQuietFlag(cmd, args->quiet, "Only the table (no batch and peak lines)");
  cmd->callback([args] {
    auto options = args->options;
    if (args->model != "both") options.models = {args->model};
    options.libtorch = !args->no_libtorch;
    options.native_fp32 = !args->no_native_fp32;
    options.native_bf16 = !args->no_native_bf16;
    options.libtorch_bf16 = args->libtorch_bf16;
    std::string how;
    const double peak = train::Fp32PeakGflops(options.threads, &how);
    std::string bf16_how;
    const double bf16_peak = train::Bf16PeakGflops(peak, &bf16_how);
    const auto rows = train::BenchmarkTraining(options);
    if (!args->quiet) {
      std::cout << "batch " << options.functions << " functions x (" << options.example_points << " + "
              << options.query_points << ") points, RK4, median of " << options.repetitions
              << " steps\n"
                << "fp32 peak: " << how << "\n"
                << "bf16 peak: " << bf16_how << "\n";
    }
    std::cout << train::FormatTrainBench(rows, peak, bf16_peak, train::BenchCores(options.threads));
  });
}

}  // namespace terrafe::cli
