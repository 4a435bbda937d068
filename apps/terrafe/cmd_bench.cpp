#include <algorithm>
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
#include "terrafe/bench/precision_accuracy.h"
#include "terrafe/control/rollout_engine.h"
#include "terrafe/bench/rollout_engine_benchmark.h"
#include "terrafe/control/rollout_models.h"
#include "terrafe/models/checkpoint.h"
#include "terrafe/models/runtime_model.h"
#include "terrafe/train/checkpoint_io.h"

namespace terrafe::cli {
namespace {

constexpr const char* kPrecisionHelp =
    "fp32, bf16, int8, a comma-separated list of them, both (fp32,bf16) or all (fp32,bf16,int8)";

// A bench's --precision: one name, a comma-separated list, "both" or "all", in the order given.
// Throws std::invalid_argument naming the accepted values.
std::vector<control::Precision> PrecisionList(const std::string& value) {
  using control::Precision;
  if (value == "both") return {Precision::kFp32, Precision::kBf16};
  if (value == "all") return {Precision::kFp32, Precision::kBf16, Precision::kInt8};
  std::vector<Precision> list;
  std::size_t begin = 0;
  while (true) {
    const std::size_t end = value.find(',', begin);
    const std::string name = value.substr(begin, end == std::string::npos ? std::string::npos : end - begin);
    Precision p;
    try {
      p = control::ParsePrecision(name);  // the one list of precision names
    } catch (const std::invalid_argument&) {
      throw std::invalid_argument("unknown precision '" + name + "' in '" + value + "' (accepted: " + kPrecisionHelp +
                                  ")");
    }
    if (std::find(list.begin(), list.end(), p) == list.end()) list.push_back(p);
    if (end == std::string::npos) break;
    begin = end + 1;
  }
  return list;
}

CLI::Validator PrecisionListCheck() {
  return CLI::Validator(
      [](std::string& value) {
        try {
          PrecisionList(value);
          return std::string();
        } catch (const std::invalid_argument& e) {
          return std::string(e.what());
        }
      },
      "PRECISION[,PRECISION...]");
}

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
                                   "k bases) through the oneDNN engine, fp32, bf16 and/or int8");
  cmd->add_option("--samples", args->samples, "Rollouts per batch (K)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--horizon", args->horizon, "Steps per rollout (T)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--bases", args->bases, "Basis functions k (random weights only)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--precision", args->precision, kPrecisionHelp)
      ->check(PrecisionListCheck())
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
    const std::vector<control::Precision> precisions = PrecisionList(args->precision);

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
                                   "update) at K x T, RK4, k bases [8,128,128,6]: unicycle, fp32, bf16, int8");
  cmd->add_option("--samples", args->samples, "K")->check(CLI::PositiveNumber)->capture_default_str();
  cmd->add_option("--horizon", args->horizon, "T")->check(CLI::PositiveNumber)->capture_default_str();
  cmd->add_option("--bases", args->bases, "k (random weights only)")->check(CLI::PositiveNumber)->capture_default_str();
  cmd->add_option("--precision", args->precision, kPrecisionHelp)
      ->check(PrecisionListCheck())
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
    for (control::Precision precision : PrecisionList(args->precision)) {
      const std::string name = control::ToString(precision);
      control::RolloutEngineOptions eo;
      eo.precision = precision;
      eo.num_threads = args->threads;
      eo.max_samples = args->samples;
      eo.amx_input_layer = args->amx_input;
      control::NeuralRolloutEngine engine(bases, eo);
      engine.SetCoefficients(std::vector<double>(static_cast<std::size_t>(bases.num_bases()), 1.0 / bases.num_bases()));
      const double gflop = engine.MatmulFlops(args->samples, args->horizon) * 1e-9;
      std::cout << control::FormatMppiBench(control::BenchmarkMppi(std::string("engine ") + name, &engine, options,
                                                                   args->repetitions, gflop))
                << " (" << engine.num_threads() << " threads)\n";
      if (precision == control::Precision::kInt8) std::cout << "  oneDNN: " << engine.implementation_info() << "\n";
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
  cmd->add_option("--precision", args->precision, kPrecisionHelp)
      ->check(PrecisionListCheck())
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
      for (control::Precision precision : PrecisionList(args->precision)) {
        const std::string name = control::ToString(precision);
        control::ControllerConfig config;
        config.mppi.num_samples = k;
        config.mppi.horizon = t;
        config.engine.precision = precision;
        config.engine.num_threads = args->threads;
        std::cout << control::FormatControllerBench(
                         control::BenchmarkController(name, bases, config, args->steps))
                  << std::endl;
      }
    }
  });
}

// `terrafe bench accuracy`: how far bf16 / int8 rollouts drift from fp32 on one model.
void RegisterBenchAccuracy(CLI::App& bench) {
  struct Args {
    std::string model;
    std::string precision = "all";
    std::vector<double> alpha;
    control::PrecisionAccuracyOptions options;
  };
  auto args = std::make_shared<Args>();
  auto* cmd = bench.add_subcommand(
      "accuracy",
      "Rollout error of reduced precisions against fp32 on one model: one-step relative error of dx and position "
      "error at 1/5/10 s over K MPPI-like command sequences (not a timing)");
  cmd->add_option("--model", args->model, "Runtime model or checkpoint folder; default: random paper-size weights");
  cmd->add_option("--precision", args->precision, kPrecisionHelp)->check(PrecisionListCheck())->capture_default_str();
  cmd->add_option("--alpha", args->alpha, "FE coefficients (k numbers); default: the model's prior, else 1/k");
  cmd->add_option("--samples", args->options.samples, "K")->check(CLI::Range(1, 100000))->capture_default_str();
  cmd->add_option("--horizon", args->options.horizon, "T")->check(CLI::Range(1, 10000))->capture_default_str();
  cmd->add_option("--seed", args->options.seed, "Seed of the command sequences")->capture_default_str();
  cmd->add_option("--threads", args->options.num_threads, "Engine threads (0: all cores)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->callback([args] {
    std::optional<models::RuntimeModel> loaded;
    if (!args->model.empty()) loaded.emplace(models::LoadModel(args->model));
    const models::BasisSet bases =
        loaded ? loaded->bases : control::RandomBasisSet(models::ModelConfig::PaperFunctionEncoder(), 1);
    std::vector<double> alpha = args->alpha;
    const bool fe = bases.config().kind == models::ModelKind::kFunctionEncoder;
    if (alpha.empty() && fe && loaded && !loaded->manifest.prior.alpha.empty()) alpha = loaded->manifest.prior.alpha;
    if (!fe) alpha.clear();
    if (!alpha.empty() && static_cast<int>(alpha.size()) != bases.num_bases()) {
      throw CLI::ValidationError("--alpha", "expected " + std::to_string(bases.num_bases()) + " coefficients, got " +
                                                std::to_string(alpha.size()));
    }
    args->options.at_s.clear();
    for (double s : {1.0, 5.0, 10.0}) {
      if (s <= args->options.horizon * args->options.dt + 1e-9) args->options.at_s.push_back(s);
    }
    if (args->options.at_s.empty()) args->options.at_s.push_back(args->options.horizon * args->options.dt);
    const auto results =
        control::MeasurePrecisionAccuracy(bases, alpha, PrecisionList(args->precision), args->options);
    std::cout << "model: " << (loaded ? loaded->dir.string() : std::string("random weights [8,128,128,6]")) << ", K="
              << args->options.samples << " T=" << args->options.horizon << " dt=" << args->options.dt
              << " s, seed " << args->options.seed << ", alpha " << (alpha.empty() ? "1/k" : "given/prior") << "\n"
              << control::FormatPrecisionAccuracy(results);
    for (const auto& r : results) std::cout << "  " << control::ToString(r.precision) << ": " << r.implementation << "\n";
  });
}

}  // namespace

// The control benchmarks: `terrafe bench mppi|rollout`.
void RegisterBench(CLI::App& app) {
  auto* bench = app.add_subcommand("bench", "Timing of the control hot path (numbers under load mean little: quote them from a quiet machine)");
  bench->require_subcommand(1);
  RegisterBenchRollout(*bench);
  RegisterBenchMppi(*bench);
  RegisterBenchController(*bench);
  RegisterBenchAccuracy(*bench);
  RegisterBenchTrain(*bench);
}

}  // namespace terrafe::cli
