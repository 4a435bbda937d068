#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include <fmt/format.h>

#include "commands.h"
#include "rollout_refit_flags.h"
#include "terrafe/core/error.h"
#include "terrafe/core/options.h"
#include "terrafe/experiments/compare.h"

namespace terrafe::cli {

void RegisterCompare(CLI::App& app) {
  struct Args {
    std::vector<std::string> fe, node, nf, alpaca, maml, data, prior_data, prior_scenes, methods;
    std::vector<std::string> fe_res;
    std::vector<double> horizons;
    std::string out, initial_scene;
    double train_until = -1.0;
    experiments::CompareOptions options;
  };
  auto args = std::make_shared<Args>();
  auto& o = args->options;
  auto* cmd = app.add_subcommand(
      "compare",
      "Every online-adaptation method on the same logged streams, predict-before-update: one-step MSE, k-step error "
      "from the current estimate (position, heading, accumulated MSE), recovery after terrain switches, update cost "
      "and state size; calibration of the predictive distributions (fe-bayes, fe-kalman, alpaca). Writes compare.md/.csv, "
      "calibration.csv, trace.csv, figures and config.json");
  cmd->add_option("--fe", args->fe, "Trained FE folders (train --out), one per seed (fe-* methods)");
  cmd->add_option("--fe-res", args->fe_res,
                  "Trained FE + Res folders (train --model fe-res), one per seed (method fe-res-rls, added to the "
                  "default methods when given)");
  cmd->add_option("--node", args->node, "Trained NODE folders, one per seed (node)");
  cmd->add_option("--nf", args->nf,
                  "FE folders trained with the Euler integrator, one per seed: features linear in the coefficients, "
                  "per-terrain LS in the loss (Neural-Fly-style, no adversarial term) (nf-rls)");
  cmd->add_option("--alpaca", args->alpaca,
                  "ALPaCA models (train --model alpaca), one per seed: Bayesian last layer over learned features, "
                  "closed-form posterior online (alpaca)");
  cmd->add_option("--maml", args->maml,
                  "MAML NODE initialisations (train --model maml), one per seed: a few gradient steps on the recent "
                  "window at every update (maml)");
  cmd->add_option("--data", args->data, "Run folders or folders of runs: each run is one stream")->required();
  cmd->add_option("--prior-data", args->prior_data,
                  "Training runs: the FE prior (mean terrain coefficients) and the noise model of fe-bayes/fe-kalman/"
                  "fe-nlms. Default: each model's own training data (the runs, scenes and split of its data.json), "
                  "or, where those runs cannot be read, the prior the model stores (fe-bayes, fe-kalman and fe-nlms "
                  "are then left out). A prior holding an evaluated scene the models were not trained on is refused");
  cmd->add_option("--prior-scenes", args->prior_scenes,
                  "Only these scenes of --prior-data (default: the models' training scenes, from their data.json)")
      ->delimiter(',');
  cmd->add_option("--train-until", args->train_until,
                  "Also use the segments of --data ending by this time (s) as prior data, and score only after it")
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--initial-scene", args->initial_scene,
                  "Terrain of the rows before the first trigger (default: those rows are dropped)");
  cmd->add_option("--out", args->out, "Output folder")->required();
  cmd->add_option("--methods", args->methods,
                  "Methods (default: every one whose models are given, and alpaca, maml and fe-res-rls when --alpaca / --maml / --fe-res are): zero-change, unicycle, linear-rls, node, fe-prior, fe-offline (uses the "
                  "future: the best fixed coefficients), fe-window, fe-rls, fe-rls+cd, fe-kalman, fe-nlms, fe-bayes, "
                  "nf-rls, fe-rollout (the fe-window LS refitted to the window's rollout error; not in the default set)")
      ->delimiter(',');
  cmd->add_option("--horizons", args->horizons, "k-step horizons, s (default 1,5,10)")->delimiter(',');
  cmd->add_option("--kstep-every", o.kstep_every_s, "Seconds between k-step origins")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--lambda", o.ridge_lambda, "Ridge lambda of every FE fit")->check(CLI::PositiveNumber)->capture_default_str();
  cmd->add_option("--forgetting", o.rls_forgetting, "RLS forgetting (fe-rls, nf-rls, linear-rls)")->capture_default_str();
  cmd->add_option("--window", o.window_size, "fe-window size, transitions")->check(CLI::PositiveNumber)->capture_default_str();
  cli::AddRolloutRefitFlags(cmd, &o.rollout, "transitions");
  cmd->add_option("--bayes-forgetting", o.bayes_forgetting, "fe-bayes forgetting rho (1: exact posterior)")
      ->capture_default_str();
  cmd->add_option("--kalman-q", o.kalman_process_fraction,
                  "fe-kalman process noise per transition as a fraction of the prior variance trace(P0)/k")
      ->capture_default_str();
  cmd->add_option("--nlms-step", o.nlms_step, "fe-nlms step mu in (0, 2)")->capture_default_str();
  cmd->add_option("--alpaca-forgetting", o.alpaca_forgetting, "alpaca forgetting rho (1: the exact posterior)")
      ->capture_default_str();
  cmd->add_option("--maml-steps", o.maml_inner_steps, "maml inner gradient steps per update (default: as meta-trained; 0: the meta-learned "
                  "initialisation, not adapted)")
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--maml-lr", o.maml_inner_lr, "maml inner step size (0: as meta-trained)")
      ->check(CLI::NonNegativeNumber);
  cmd->add_flag("--maml-safeguard", o.maml_safeguard,
                "maml: keep the initialisation when the adapted parameters do not lower the window loss (not part of "
                "MAML; one more forward pass per update)");
  cmd->add_option("--maml-window", o.maml_window, "maml window, transitions (0: as meta-trained)")
      ->check(CLI::NonNegativeNumber);
  cmd->callback([args] {
    experiments::CompareCommand c;
    for (const auto& p : args->fe) c.fe.emplace_back(p);
    for (const auto& p : args->node) c.node.emplace_back(p);
    for (const auto& p : args->nf) c.nf.emplace_back(p);
    for (const auto& p : args->alpaca) c.alpaca.emplace_back(p);
    for (const auto& p : args->maml) c.maml.emplace_back(p);
    for (const auto& p : args->fe_res) c.fe_res.emplace_back(p);
    for (const auto& p : args->data) c.data.emplace_back(p);
    for (const auto& p : args->prior_data) c.prior_data.emplace_back(p);
    c.prior_scenes = args->prior_scenes;
    c.initial_scene = args->initial_scene;
    c.train_until_s = args->train_until;
    c.out_dir = args->out;
    auto options = args->options;
    c.drop_methods_without_prior_data = args->methods.empty();
    if (!args->methods.empty()) {
      options.methods = args->methods;
    } else {
      // The default: every method whose models are given (and the model-free ones), so
      // `--fe A --node B` compares what A and B feed instead of asking for --nf models.
      std::vector<std::string> left_out;
      options.methods = experiments::CompareMethodsWithModels(c, &left_out);
      if (!left_out.empty()) {
        std::cerr << fmt::format("compare: left out for want of models (--fe, --node, --nf): {}\n", fmt::join(left_out, ", "));
      }
    }
    if (!args->horizons.empty()) options.horizons_s = args->horizons;
    try {
      experiments::CheckCompareMethods(options.methods);
    } catch (const Error& e) {
      ThrowUsageError(e.what());
    }
    Validate(options);
    c.options = options;
    experiments::RunCompareCommand(c);
  });
}

}  // namespace terrafe::cli
