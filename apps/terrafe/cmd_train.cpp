#include <algorithm>
#include <exception>
#include <filesystem>
#include <iostream>
#include <memory>

#include <nlohmann/json.hpp>

#include "commands.h"
#include "log_options.h"
#include "terrafe/core/error.h"
#include "terrafe/core/file_io.h"
#include "terrafe/core/folder_lock.h"
#include "terrafe/experiments/datasets.h"
#include "terrafe/experiments/meta_training.h"
#include "terrafe/experiments/training.h"
#include "terrafe/train/trainer.h"

namespace terrafe::cli {
namespace {

struct TrainArgs {
  std::string model = "fe";
  std::vector<std::string> data;
  std::vector<std::string> train_scenes;
  std::string out;
  std::string config;
  std::string preset = "quick";
  std::uint64_t seed = 0;
  int steps = 0;
  int threads = 0;
  int num_bases = 0;
  bool bf16 = false;
  std::string engine;
  std::string keep_best_on;
  bool reset_optimizer = false;
  bool contiguous_split = false;
  bool quiet = false;
  int horizon_steps = 0;
  int horizon_schedule_steps = -1;
  int backprop_steps = -1;
  std::vector<double> component_weights;
  LogLoadingArgs loading;
};

// --model alpaca|maml: their own option structs (meta_trainer.h), from --config and the
// flags that apply to them (--steps, --threads, --seed).
template <typename Options>
Options MetaOptionsFor(const TrainArgs& args) {
  Options options;
  if (!args.config.empty()) {
    const auto json = ReadJsonFile(args.config);
    try {
      from_json(json, options);
    } catch (const std::invalid_argument& e) {
      ThrowUsageError(args.config + ": " + e.what());
    } catch (const nlohmann::json::exception& e) {
      ThrowUsageError(args.config + ": " + JsonErrorText(e));
    }
  }
  if (args.steps > 0) options.steps = args.steps;
  if (args.threads > 0) options.num_threads = args.threads;
  options.seed = args.seed;
  std::string error;
  if (!options.IsValid(&error)) ThrowUsageError(error);
  return options;
}

train::TrainerOptions OptionsFor(const TrainArgs& args) {
  train::TrainerOptions options = experiments::PresetTrainerOptions(args.model, args.preset);
  if (!args.config.empty()) {
    const auto json = ReadJsonFile(args.config);
    try {
      from_json(json, options);
    } catch (const std::invalid_argument& e) {
      throw InputError(args.config, 0, "", e.what());
    } catch (const nlohmann::json::exception& e) {
      throw InputError(args.config, 0, "", JsonErrorText(e));
    }
  }
  if (args.steps > 0) options.steps = args.steps;
  if (args.threads > 0) options.num_threads = args.threads;
  if (args.num_bases > 0 && args.model != "node") options.model.num_bases = args.num_bases;
  if (args.bf16) options.bf16_matmuls = true;
  if (!args.engine.empty()) options.engine = train::ParseTrainEngine(args.engine);
  if (!args.keep_best_on.empty()) options.keep_best_on = args.keep_best_on;
  if (args.horizon_steps > 0) options.loss.horizon_steps = args.horizon_steps;
  if (args.horizon_schedule_steps >= 0) options.loss.horizon_schedule_steps = args.horizon_schedule_steps;
  if (args.backprop_steps >= 0) options.loss.backprop_steps = args.backprop_steps;
  if (!args.component_weights.empty()) {
    if (args.component_weights.size() != 6) {
      ThrowUsageError("--loss-weights needs 6 numbers (dx_b, dy_b, dpsi, dvx, dvy, dwz), got " +
                      std::to_string(args.component_weights.size()));
    }
    std::copy(args.component_weights.begin(), args.component_weights.end(), options.loss.component_weights.begin());
  }
  options.seed = args.seed;
  return options;
}

// A train that fails before writing anything (a scene not in the data, a bad log) must not
// leave a new --out folder holding only its lock file: removed again as the error leaves.
// A folder that existed before is left as it was.
class RemoveNewFolderOnError {
 public:
  explicit RemoveNewFolderOnError(std::filesystem::path dir)
      : dir_(std::move(dir)), existed_(std::filesystem::exists(dir_)), exceptions_(std::uncaught_exceptions()) {}
  ~RemoveNewFolderOnError() {
    if (existed_ || std::uncaught_exceptions() == exceptions_) return;
    std::error_code ec;
    auto entries = std::filesystem::directory_iterator(dir_, ec);
    if (ec) return;
    if (std::all_of(begin(entries), end(entries), [](const auto& e) { return e.path().filename() == FolderLock::kFileName; })) {
      std::filesystem::remove_all(dir_, ec);
    }
  }

 private:
  std::filesystem::path dir_;
  bool existed_;
  int exceptions_;
};

}  // namespace

void RegisterTrain(CLI::App& app) {
  auto args = std::make_shared<TrainArgs>();
  auto* cmd = app.add_subcommand("train", "Train a function encoder (fe) or the neural-ODE baseline (node) from "
                                          "driving logs; resumes when --out already holds a checkpoint. --model "
                                          "alpaca|maml meta-trains the Bayesian-last-layer (ALPaCA) or the MAML "
                                          "NODE initialisation for `terrafe compare` (--config: their options as "
                                          "JSON, see configs/compare/)");
  cmd->add_option("--model", args->model, "Model kind")->check(CLI::IsMember({"fe", "fe-res", "node", "alpaca", "maml"}))->capture_default_str();
  cmd->add_option("--data", args->data, "Run folders or folders of runs")->required();
  cmd->add_option("--train-scenes", args->train_scenes,
                  "Scenes to train on (default: the paper's scene0 scene2 scene3 scene4 scene6 scene7)")
      ->delimiter(',');
  cmd->add_option("--out", args->out, "Output folder (checkpoint/, metrics.csv, train_config.json)")->required();
  cmd->add_option("--config", args->config, "Trainer options as JSON (fields of TrainerOptions); flags override it")
      ->check(CLI::ExistingFile);
  cmd->add_option("--preset", args->preset, "Trainer sizes, the same as reproduce's preset of that name. " +
                                                experiments::TrainerPresetHelp())
      ->check(CLI::IsMember(experiments::TrainerPresetNames()))
      ->capture_default_str();
  cmd->add_option("--seed", args->seed, "Seed of initialisation, batches and split")->capture_default_str();
  cmd->add_option("--steps", args->steps,
                  "Override the number of training steps: the total, so a resumed run continues up to it; a "
                  "checkpoint already at it is left as is, one past it is refused")
      ->check(CLI::PositiveNumber);
  cmd->add_option("--bases", args->num_bases, "Override k, the number of basis functions (fe)")
      ->check(CLI::PositiveNumber);
  cmd->add_option("--threads", args->threads, "Threads (default: all cores)")->check(CLI::PositiveNumber);
  cmd->add_option("--horizon-steps", args->horizon_steps,
                  "Multi-step loss: roll the model out H steps along the logged commands from logged states of "
                  "chained train transitions, loss on the accumulated states (loss.horizon_steps; 1 = the paper's "
                  "one-step loss, the default). A random 80/20 split keeps ~0.8^(H-1) of the windows; "
                  "--contiguous-split keeps nearly all")
      ->check(CLI::Range(1, 1000));
  cmd->add_option("--horizon-schedule-steps", args->horizon_schedule_steps,
                  "Grow the horizon linearly from 1 to --horizon-steps over this many training steps "
                  "(loss.horizon_schedule_steps; 0 = the full horizon from the start)")
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--backprop-steps", args->backprop_steps,
                  "Truncated back-propagation: detach the rolled-out state every this many steps "
                  "(loss.backprop_steps; 0 = through the whole window)")
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--loss-weights", args->component_weights,
                  "Loss weight per component dx_b,dy_b,dpsi,dvx,dvy,dwz (loss.component_weights; default all 1)")
      ->delimiter(',');
  cmd->add_flag("--contiguous-split", args->contiguous_split,
                "Split each scene's sets 80/20 in time (first part trains, the tail tests) instead of at random, so "
                "chains of consecutive transitions stay whole: nearly every window of --horizon-steps H is kept "
                "(recorded in data.json)");
  cmd->add_flag("--bf16", args->bf16, "bf16 matmuls (AMX), fp32 weights and integration");
  cmd->add_option("--engine", args->engine,
                  "Training engine (engine): libtorch (the reference, default) or native (oneDNN, hand-written "
                  "backward; fp32, one-step loss); a run may resume with either")
      ->check(CLI::IsMember({"libtorch", "native"}));
  cmd->add_option("--keep-best-on", args->keep_best_on,
                  "Also keep, in OUT/best/ (a checkpoint folder for --model), the model of the evaluation with the "
                  "lowest one-step MSE on this evaluation set: a metrics.csv column without 'mse_', e.g. a terrain "
                  "left out of --train-scenes for validation. Select on a terrain you will not report as held out");
  cmd->add_flag("--reset-optimizer", args->reset_optimizer,
                "Resume even when the checkpoint's optimizer state is missing or corrupted, with a fresh Adam state "
                "(recorded in the manifest; results differ from an uninterrupted run)");
  AddQuietFlag(cmd, args->quiet);
  args->loading.AddTo(cmd);
  cmd->callback([args] {
    const RemoveNewFolderOnError cleanup(args->out);
    if (args->model == "alpaca" || args->model == "maml") {
      if (args->bf16 || args->num_bases > 0 || !args->keep_best_on.empty() || args->horizon_steps > 0 ||
          args->horizon_schedule_steps >= 0 ||
          args->backprop_steps >= 0 || !args->component_weights.empty() || args->preset != "quick") {
        ThrowUsageError("--model " + args->model + " takes --config, --steps, --threads and --seed only");
      }
      experiments::MetaTrainRequest request;
      request.model = args->model;
      if (args->model == "alpaca") request.alpaca = MetaOptionsFor<train::AlpacaTrainerOptions>(*args);
      else request.maml = MetaOptionsFor<train::MamlTrainerOptions>(*args);
      std::vector<std::filesystem::path> paths(args->data.begin(), args->data.end());
      request.loading = args->loading.Options();
      const auto runs = experiments::LoadRuns(experiments::ExpandRunDirs(paths), request.loading);
      request.train_scenes = args->train_scenes;
      request.run_paths = args->data;
      request.out = args->out;
      request.show_progress = !args->quiet;
      request.verbose = !args->quiet;
      std::cout << experiments::TrainMetaOnRuns(request, runs.sets).BriefReport() << "\n";
      return;
    }
    const auto options = OptionsFor(*args);
    std::string error;
    if (!options.IsValid(&error)) ThrowUsageError(error);
    std::vector<std::filesystem::path> paths(args->data.begin(), args->data.end());
    const auto loading = args->loading.Options();
    const auto runs = experiments::LoadRuns(experiments::ExpandRunDirs(paths), loading);
    experiments::TrainRunRequest request;
    request.loading = loading;
    request.options = options;
    request.train_scenes = args->train_scenes;
    request.run_paths = args->data;
    request.out = args->out;
    request.show_progress = !args->quiet;
    request.reset_optimizer = args->reset_optimizer;
    request.contiguous_split = args->contiguous_split;
    request.verbose = !args->quiet;
    const auto summary = experiments::TrainOnRuns(request, runs.sets);
    std::cout << summary.BriefReport() << "\n";
  });
}

}  // namespace terrafe::cli
