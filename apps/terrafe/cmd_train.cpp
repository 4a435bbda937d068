#include <iostream>
#include <memory>

#include <nlohmann/json.hpp>

#include "commands.h"
#include "terrafe/core/file_io.h"
#include "terrafe/experiments/datasets.h"
#include "terrafe/train/trainer.h"

namespace terrafe::cli {
namespace {

struct TrainArgs {
  std::string model = "fe";
  std::vector<std::string> data;
  std::vector<std::string> train_scenes;
  std::string out;
  std::string config;
  std::string preset = "paper";
  std::uint64_t seed = 0;
  int steps = 0;
  int threads = 0;
  int num_bases = 0;
  bool bf16 = false;
  bool quiet = false;
};

train::TrainerOptions OptionsFor(const TrainArgs& args) {
  train::TrainerOptions options;
  options.model = args.model == "node" ? models::ModelConfig::PaperNeuralOde() : models::ModelConfig::PaperFunctionEncoder();
  if (args.preset == "quick") {
    // Small enough for a laptop-minute per model: same method, smaller batches.
    options.steps = 1500;
    options.functions_per_batch = 8;
    options.query_points = 200;
    options.eval_every = 100;
    options.checkpoint_every = 250;
  }
  if (!args.config.empty()) {
    const auto json = nlohmann::json::parse(ReadFile(args.config));
    from_json(json, options);
  }
  if (args.steps > 0) options.steps = args.steps;
  if (args.threads > 0) options.num_threads = args.threads;
  if (args.num_bases > 0 && args.model == "fe") options.model.num_bases = args.num_bases;
  if (args.bf16) options.bf16_matmuls = true;
  options.seed = args.seed;
  return options;
}

}  // namespace

void RegisterTrain(CLI::App& app) {
  auto args = std::make_shared<TrainArgs>();
  auto* cmd = app.add_subcommand("train", "Train a function encoder (fe) or the neural-ODE baseline (node) from "
                                          "driving logs; resumes when --out already holds a checkpoint");
  cmd->add_option("--model", args->model, "Model kind")->check(CLI::IsMember({"fe", "node"}))->capture_default_str();
  cmd->add_option("--data", args->data, "Run folders or folders of runs")->required();
  cmd->add_option("--train-scenes", args->train_scenes,
                  "Scenes to train on (default: the paper's scene0 scene2 scene3 scene4 scene6 scene7)")
      ->delimiter(',');
  cmd->add_option("--out", args->out, "Output folder (checkpoint/, metrics.csv, train_config.json)")->required();
  cmd->add_option("--config", args->config, "Trainer options as JSON (fields of TrainerOptions); flags override it")
      ->check(CLI::ExistingFile);
  cmd->add_option("--preset", args->preset, "paper: the paper's sizes (10k steps, 32 functions x 1100 points); "
                                            "quick: 1.5k steps, 8 functions x 300 points")
      ->check(CLI::IsMember({"paper", "quick"}))
      ->capture_default_str();
  cmd->add_option("--seed", args->seed, "Seed of initialisation, batches and split")->capture_default_str();
  cmd->add_option("--steps", args->steps, "Override the number of training steps")->check(CLI::PositiveNumber);
  cmd->add_option("--bases", args->num_bases, "Override k, the number of basis functions (fe)")
      ->check(CLI::PositiveNumber);
  cmd->add_option("--threads", args->threads, "Threads (default: all cores)")->check(CLI::PositiveNumber);
  cmd->add_flag("--bf16", args->bf16, "bf16 matmuls (AMX), fp32 weights and integration");
  cmd->add_flag("-q,--quiet", args->quiet, "No progress bar");
  cmd->callback([args] {
    const auto options = OptionsFor(*args);
    const auto scenes = args->train_scenes.empty() ? experiments::PaperTrainScenes() : args->train_scenes;
    std::vector<std::filesystem::path> paths(args->data.begin(), args->data.end());
    const auto runs = experiments::LoadRuns(experiments::ExpandRunDirs(paths), data::PreprocessOptions{});
    data::SplitOptions split;
    split.seed = args->seed;
    const auto learning = experiments::BuildLearningData(runs.sets, scenes, split);
    std::cout << "training " << models::ToString(options.model.kind) << " (k=" << options.model.num_bases << ", "
              << options.model.NumParameters() << " parameters) on";
    for (const auto& s : learning.train_scenes) std::cout << " " << s.scene << " (" << s.train.size() << ")";
    std::cout << "; evaluating on";
    for (const auto& e : learning.eval_sets) std::cout << " " << e.name << "/" << e.role;
    std::cout << "\n";
    experiments::TrainingProvenance provenance{scenes, split, {}};
    for (const auto& p : paths) provenance.runs.push_back(p.string());
    experiments::WriteTrainingProvenance(std::filesystem::path(args->out) / "data.json", provenance);
    const auto summary = train::Train(options, learning.train_scenes, learning.eval_sets, args->out, !args->quiet);
    std::cout << summary.BriefReport() << "\n";
  });
}

}  // namespace terrafe::cli
