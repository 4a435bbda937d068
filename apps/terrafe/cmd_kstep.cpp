#include <algorithm>
#include <iostream>
#include <limits>
#include <memory>

#include "commands.h"
#include "terrafe/experiments/datasets.h"
#include "terrafe/experiments/kstep_eval.h"
#include "terrafe/experiments/rollout_diagnosis.h"
#include "terrafe/models/checkpoint.h"
#include "terrafe/train/checkpoint_io.h"

namespace terrafe::cli {

void RegisterKStep(CLI::App& app) {
  struct Args {
    std::vector<std::string> models, labels, data, scenes;
    std::string out;
    std::string examples_from = "preceding";
    std::vector<std::string> estimators;
    bool diagnose = false;
    experiments::KStepOptions options;
  };
  auto args = std::make_shared<Args>();
  auto& o = args->options;
  auto* cmd = app.add_subcommand(
      "kstep",
      "The paper's multi-step error: open-loop rollouts over the logged commands from random logged states, "
      "accumulated MSE against the log over the horizon (median, 10-90 % band), per scene and label; an FE fits its "
      "coefficients per rollout from example transitions first. Reports position (m) and heading (rad) errors at 1, 5 "
      "and 10 s beside the accumulated MSE. Writes kstep.md, kstep_summary.csv, kstep.csv/.png, kstep_rollouts.csv, "
      "config.json");
  cmd->add_option("--model", args->models,
                  "Trained model folders (train --out) or checkpoint folders, and the baselines 'zero-change' (body "
                  "velocity held) and 'unicycle' (the commanded arc), scored on the windows of the first model of "
                  "each label")
      ->required();
  cmd->add_option("--label", args->labels,
                  "A label per model folder (default: folder names; baselines are labelled by their names); models "
                  "sharing a label (seeds) are pooled, each contributing --rollouts rollouts");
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
  cmd->add_option("--estimators", args->estimators,
                  "FE coefficient estimators, each scored on the same windows: ls (the ridge fit, default), rollout "
                  "(Gauss-Newton on the rollout error of the example transitions, started from the ridge fit; "
                  "labelled '<label>+rollout'), map (the ridge fit shrunk toward the training terrains' prior: MAP "
                  "with its mean and covariance, '<label>+map'), prior-ridge (ridge toward the prior mean, "
                  "'<label>+prior-ridge'), affine (the ridge fit constrained to sum(alpha) = 1, '<label>+affine')")
      ->delimiter(',')
      ->check(CLI::IsMember({"ls", "rollout", "map", "prior-ridge", "affine"}));
  cmd->add_option("--prior-weights", o.prior_weights,
                  "map / prior-ridge: weights w of the pull toward the training terrains' prior (each scored on its "
                  "own; several are labelled '<label>+map@<w>'); map: w = 1 is the Gaussian posterior, prior-ridge: w "
                  "in lambda's units; 0 = the plain ridge, inf = the prior itself")
      ->delimiter(',')
      ->check(CLI::Range(0.0, std::numeric_limits<double>::infinity()))
      ->capture_default_str();
  cmd->add_option("--prior-scenes", o.prior_scenes,
                  "map / prior-ridge: the scenes the prior is fitted on (default: the models' training scenes from "
                  "their data.json); the evaluated scene is always left out")
      ->delimiter(',');
  cmd->add_option("--prior-shrink", o.prior_shrink, "map: FitBayesPrior's shrink of the prior covariance P0")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--fit-horizon", o.rollout_fit.horizon_steps,
                  "Rollout fit: longest piece of the examples rolled out, steps")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--fit-iterations", o.rollout_fit.iterations, "Rollout fit: Gauss-Newton iterations")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->add_flag("--diagnose", args->diagnose,
                "Also write diagnosis.md, diagnosis_components.{csv,png}: per-component errors, errors by speed, FE "
                "coefficient norms and Gram conditioning, single-basis rollouts (one model per label: the first)");
  cmd->callback([args] {
    auto options = args->options;
    if (!args->scenes.empty()) options.scenes = args->scenes;
    options.examples = experiments::ParseKStepExamples(args->examples_from);
    if (!args->estimators.empty()) {
      options.estimators.clear();
      for (const auto& name : args->estimators) options.estimators.push_back(experiments::ParseKStepEstimator(name));
    }
    std::vector<std::filesystem::path> models;
    for (const auto& name : args->models) {
      experiments::KStepBaseline baseline;
      if (experiments::ParseKStepBaseline(name, &baseline)) {
        options.baselines.push_back(baseline);
      } else {
        models.emplace_back(name);
      }
    }
    std::vector<std::filesystem::path> data(args->data.begin(), args->data.end());
    if (!args->diagnose) {
      experiments::RunKStepCommand(models, args->labels, data, args->out, options);
      return;
    }
    const auto runs = experiments::LoadRuns(experiments::ExpandRunDirs(data), data::PreprocessOptions{});
    experiments::RunKStepCommand(models, args->labels, runs.sets, data, args->out, options);
    // One learned model per label: the first of each.
    std::vector<models::BasisSet> first;
    std::vector<std::string> labels;
    for (std::size_t m = 0; m < models.size(); ++m) {
      const std::string label = args->labels.empty() ? models[m].filename().string() : args->labels[m];
      if (std::find(labels.begin(), labels.end(), label) != labels.end()) continue;
      labels.push_back(label);
      first.push_back(train::LoadCheckpoint(models::ResolveCheckpointDir(models[m])).bases);
    }
    const auto diagnosis = experiments::DiagnoseRollouts(first, labels, runs.sets, options);
    std::string error;
    if (!experiments::WriteRolloutDiagnosis(args->out, diagnosis, &error)) std::cerr << "warning: " << error << "\n";
    std::cout << experiments::FormatRolloutDiagnosis(diagnosis);
  });
}

}  // namespace terrafe::cli
