#include <cstdio>
#include <iostream>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "commands.h"
#include "terrafe/bench/controller_benchmark.h"
#include "terrafe/bench/mppi_benchmark.h"
#include "terrafe/control/rollout_engine.h"
#include "terrafe/bench/rollout_engine_benchmark.h"
#include "terrafe/control/rollout_models.h"
#include "terrafe/models/checkpoint.h"
#include "terrafe/models/runtime_model.h"
#include "terrafe/train/checkpoint_io.h"

namespace terrafe::cli {
namespace {

// `terrafe bench rollout`: the rollout engine alone (bench/bench_rollout_engine adds the
// LibTorch-eager baseline and the speed-up ratio).
void RegisterBenchRollout(CLI::App& bench) {
  struct Args {
    int samples = 1000;
    int horizon = 100;
    int bases = 8;
    std::string precision = "both";
    std::string model;
    int repetitions = 5;
    int threads = 0;
    std::string threading = "partition";
    bool amx_input = false;
    float dt = 0.1f;
    std::uint64_t seed = 1;
  };
  auto args = std::make_shared<Args>();
  auto* cmd = bench.add_subcommand("rollout",
                                   "Median wall time of one batched rollout (K samples x T steps, RK4, "
                                   "k bases) through the oneDNN engine, fp32 and/or bf16");
  cmd->add_option("--samples", args->samples, "Rollouts per batch (K)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--horizon", args->horizon, "Steps per rollout (T)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--bases", args->bases, "Basis functions k (random weights only)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--precision", args->precision, "fp32, bf16 or both")
      ->check(CLI::IsMember({"fp32", "bf16", "both"}))
      ->capture_default_str();
  cmd->add_option("--model", args->model,
                  "Checkpoint folder; default: random weights of the paper's size [8,128,128,6]");
  cmd->add_option("--repetitions", args->repetitions, "Timed rollouts per precision (after one warm-up)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--threads", args->threads, "Threads (0: all cores)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->add_option("--threading", args->threading, "partition (samples split over threads) or openmp (oneDNN's)")
      ->check(CLI::IsMember({"partition", "openmp"}))
      ->capture_default_str();
  cmd->add_option("--dt", args->dt, "Step (s)")->check(CLI::PositiveNumber)->capture_default_str();
  cmd->add_flag("--amx-input", args->amx_input,
                "bf16: the input layer as a split-bf16 AMX matmul (RolloutEngineOptions::amx_input_layer)");
  cmd->add_option("--seed", args->seed, "Seed of the random weights and commands")->capture_default_str();
  cmd->callback([args] {
    std::optional<models::LoadedModel> loaded;
    if (!args->model.empty()) loaded.emplace(train::LoadCheckpoint(args->model));
    models::ModelConfig config = models::ModelConfig::PaperFunctionEncoder();
    config.num_bases = args->bases;
    const models::BasisSet bases = loaded ? loaded->bases : control::RandomBasisSet(config, args->seed);
    const std::vector<float> controls = control::RandomControlSequences(args->samples, args->horizon, args->seed + 1);
    const StateArray x0 = {0.0, 0.0, 0.0, 1.0, 0.0, 0.0};
    std::vector<control::Precision> precisions;
    if (args->precision != "bf16") precisions.push_back(control::Precision::kFp32);
    if (args->precision != "fp32") precisions.push_back(control::Precision::kBf16);

    std::cout << "rollout batch: K=" << args->samples << " T=" << args->horizon << " k=" << bases.num_bases()
              << " hidden=[";
    for (std::size_t i = 0; i < bases.config().hidden.size(); ++i) {
      std::cout << (i ? "," : "") << bases.config().hidden[i];
    }
    std::cout << "] " << (loaded ? "model " + args->model : "random weights") << ", " << args->repetitions
              << " repetitions\n";
    for (control::Precision precision : precisions) {
      control::RolloutEngineOptions options;
      options.precision = precision;
      options.num_threads = args->threads;
      options.max_samples = args->samples;
      options.amx_input_layer = args->amx_input;
      options.threading =
          args->threading == "openmp" ? control::Threading::kOneDnnOpenMp : control::Threading::kPartitionSamples;
      control::NeuralRolloutEngine engine(bases, options);
      if (bases.config().kind == models::ModelKind::kFunctionEncoder) {
        engine.SetCoefficients(
            std::vector<double>(static_cast<std::size_t>(bases.num_bases()), 1.0 / bases.num_bases()));
      }
      const control::RolloutTiming timing =
          control::TimeEngineRollouts(engine, x0, controls, args->samples, args->horizon, args->dt, args->repetitions);
      std::cout << control::FormatTiming(timing) << "  (" << timing.gflop << " GFLOP, " << engine.num_threads()
                << " threads)\n  oneDNN: " << timing.implementation << "\n";
    }
  });
}

// `terrafe bench mppi` (control work): whole MPPI iterations at the paper's size through
// the unicycle and the oneDNN engine (fp32, bf16), with the default critics.
void RegisterBenchMppi(CLI::App& bench) {
  struct Args {
    int samples = 1000;
    int horizon = 100;
    int bases = 8;
    std::string precision = "both";
    std::string model;
    int repetitions = 5;
    int threads = 0;
    bool amx_input = false;
  };
  auto args = std::make_shared<Args>();
  auto* cmd = bench.add_subcommand("mppi",
                                   "Median wall time of one MPPI iteration (sample, rollout, critics, "
                                   "update) at K x T, RK4, k bases [8,128,128,6]: unicycle, fp32, bf16");
  cmd->add_option("--samples", args->samples, "K")->check(CLI::PositiveNumber)->capture_default_str();
  cmd->add_option("--horizon", args->horizon, "T")->check(CLI::PositiveNumber)->capture_default_str();
  cmd->add_option("--bases", args->bases, "k (random weights only)")->check(CLI::PositiveNumber)->capture_default_str();
  cmd->add_option("--precision", args->precision, "fp32, bf16 or both")
      ->check(CLI::IsMember({"fp32", "bf16", "both"}))
      ->capture_default_str();
  cmd->add_option("--model", args->model, "Checkpoint folder; default: random weights of the paper's size");
  cmd->add_option("--repetitions", args->repetitions, "Timed iterations (after one warm-up)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--threads", args->threads, "Engine threads (0: all cores)")->capture_default_str();
  cmd->add_flag("--amx-input", args->amx_input,
                "bf16: the input layer as a split-bf16 AMX matmul (RolloutEngineOptions::amx_input_layer)");
  cmd->callback([args] {
    std::optional<models::LoadedModel> loaded;
    if (!args->model.empty()) loaded.emplace(train::LoadCheckpoint(args->model));
    models::ModelConfig config = models::ModelConfig::PaperFunctionEncoder();
    config.num_bases = args->bases;
    const models::BasisSet bases = loaded ? loaded->bases : control::RandomBasisSet(config, 1);
    control::MppiOptions options;
    options.num_samples = args->samples;
    options.horizon = args->horizon;
    control::UnicycleRollout unicycle;
    std::cout << control::FormatMppiBench(control::BenchmarkMppi("unicycle", &unicycle, options, args->repetitions))
              << "\n";
    for (const char* name : {"fp32", "bf16"}) {
      if (args->precision != "both" && args->precision != name) continue;
      control::RolloutEngineOptions eo;
      eo.precision = control::ParsePrecision(name);
      eo.num_threads = args->threads;
      eo.max_samples = args->samples;
      eo.amx_input_layer = args->amx_input;
      control::NeuralRolloutEngine engine(bases, eo);
      engine.SetCoefficients(std::vector<double>(static_cast<std::size_t>(bases.num_bases()), 1.0 / bases.num_bases()));
      const double gflop = engine.MatmulFlops(args->samples, args->horizon) * 1e-9;
      std::cout << control::FormatMppiBench(control::BenchmarkMppi(std::string("engine ") + name, &engine, options,
                                                                   args->repetitions, gflop))
                << " (" << engine.num_threads() << " threads)\n";
    }
  });
}

// `terrafe bench controller`: whole AdaptiveController::Step() calls (FE adapted online).
void RegisterBenchController(CLI::App& bench) {
  struct Args {
    std::vector<std::string> sizes = {"256x60", "1000x100"};
    std::string precision = "both";
    std::string model;
    int steps = 50;
    int threads = 2;
  };
  auto args = std::make_shared<Args>();
  auto* cmd = bench.add_subcommand("controller",
                                   "Latency of one AdaptiveController::Step (online adaptation + MPPI) for a function "
                                   "encoder: median and p99 per size KxT and precision, and the share spent adapting");
  cmd->add_option("--size", args->sizes, "KxT, repeatable")->capture_default_str();
  cmd->add_option("--precision", args->precision, "fp32, bf16 or both")
      ->check(CLI::IsMember({"fp32", "bf16", "both"}))
      ->capture_default_str();
  cmd->add_option("--model", args->model, "FE checkpoint folder; default: random weights of the paper's size");
  cmd->add_option("--steps", args->steps, "Timed steps per case (after 3 warm-up steps)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--threads", args->threads, "Engine threads (0: all cores)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->callback([args] {
    std::shared_ptr<const models::BasisSet> bases;
    if (!args->model.empty()) {
      bases = std::make_shared<const models::BasisSet>(models::LoadModel(args->model).bases);
    } else {
      bases = std::make_shared<const models::BasisSet>(
          control::RandomBasisSet(models::ModelConfig::PaperFunctionEncoder(), 1));
    }
    if (bases->config().kind != models::ModelKind::kFunctionEncoder) {
      throw std::runtime_error("bench controller: --model " + args->model + " is not a function encoder (the bench measures its adaptation)");
    }
    for (const std::string& size : args->sizes) {
      int k = 0, t = 0;
      char extra = 0;
      if (std::sscanf(size.c_str(), "%dx%d%c", &k, &t, &extra) != 2 || k < 1 || t < 1) {
        throw CLI::ValidationError("--size", "'" + size + "' is not KxT with K, T >= 1 (e.g. 256x60)");
      }
      for (const char* name : {"fp32", "bf16"}) {
        if (args->precision != "both" && args->precision != name) continue;
        control::ControllerConfig config;
        config.mppi.num_samples = k;
        config.mppi.horizon = t;
        config.engine.precision = control::ParsePrecision(name);
        config.engine.num_threads = args->threads;
        std::cout << control::FormatControllerBench(
                         control::BenchmarkController(name, bases, config, args->steps))
                  << std::endl;
      }
    }
  });
}

}  // namespace

// Owned by the control work (issue 5): `terrafe bench mppi|rollout`.
void RegisterBench(CLI::App& app) {
  auto* bench = app.add_subcommand("bench", "Timing of the control hot path (numbers under load mean little: quote them from a quiet machine)");
  bench->require_subcommand(1);
  RegisterBenchRollout(*bench);
  RegisterBenchMppi(*bench);
  RegisterBenchController(*bench);
  RegisterBenchTrain(*bench);
}

}  // namespace terrafe::cli
