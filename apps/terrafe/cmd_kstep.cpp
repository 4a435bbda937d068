#include <iostream>
#include <memory>

#include "commands.h"
#include "terrafe/experiments/kstep_eval.h"

namespace terrafe::cli {

void RegisterKStep(CLI::App& app) {
  struct Args {
    std::vector<std::string> models, labels, data, scenes;
    std::string out;
    std::string examples_from = "preceding";
    experiments::KStepOptions options;
  };
  auto args = std::make_shared<Args>();
  auto& o = args->options;
  auto* cmd = app.add_subcommand(
      "kstep",
      "The paper's multi-step error: open-loop rollouts over the logged commands from random logged states, "
      "accumulated MSE against the log over the horizon (median, 10-90 % band), per scene and label; an FE fits its "
      "coefficients per rollout from example transitions first. Writes kstep.csv/.png, kstep_rollouts.csv, "
      "config.json");
  cmd->add_option("--model", args->models, "Trained model folders (train --out) or checkpoint folders")->required();
  cmd->add_option("--label", args->labels,
                  "A label per --model (default: folder names); models sharing a label (seeds) are pooled, each "
                  "contributing --rollouts rollouts");
  cmd->add_option("--data", args->data, "Run folders or folders of runs")->required();
  cmd->add_option("--out", args->out, "Output folder")->required();
  cmd->add_option("--scenes", args->scenes, "Scenes to evaluate (default scene5,scene1: the held-out ones)")
      ->delimiter(',');
  cmd->add_option("--horizon-steps", o.horizon_steps, "Rollout length H in steps (100 = 10 s at 10 Hz)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--rollouts", o.rollouts_per_model, "Rollouts per model and scene")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--examples", o.example_transitions, "Example transitions of each FE coefficient fit")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--examples-from", args->examples_from,
                  "preceding: the transitions just before each rollout window (online-like); elsewhere: a random "
                  "subset of the scene outside the window")
      ->check(CLI::IsMember({"preceding", "elsewhere"}))
      ->capture_default_str();
  cmd->add_option("--lambda", o.ridge_lambda, "Ridge lambda of the FE fit")->check(CLI::PositiveNumber)->capture_default_str();
  cmd->add_option("--seed", o.seed, "Seed of the window draws")->capture_default_str();
  cmd->callback([args] {
    auto options = args->options;
    if (!args->scenes.empty()) options.scenes = args->scenes;
    options.examples = experiments::ParseKStepExamples(args->examples_from);
    std::vector<std::filesystem::path> models(args->models.begin(), args->models.end());
    std::vector<std::filesystem::path> data(args->data.begin(), args->data.end());
    experiments::RunKStepCommand(models, args->labels, data, args->out, options);
  });
}

}  // namespace terrafe::cli
