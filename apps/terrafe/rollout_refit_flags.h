#pragma once
// The fe-rollout schedule flags shared by `compare` and `navigate` (one definition of the
// flags and of what they set).

#include <string>

#include <CLI/CLI.hpp>

#include "terrafe/adapt/rollout_fit.h"

namespace terrafe::cli {

// `step`: what one refit period counts ("transitions", "control steps").
inline void AddRolloutRefitFlags(CLI::App* cmd, adapt::RolloutRefitSchedule* schedule, const std::string& step) {
  cmd->add_option("--rollout-every", schedule->refit_every, "fe-rollout: " + step + " between refits")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--rollout-horizon", schedule->horizon_steps, "fe-rollout: longest piece rolled out, transitions")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--rollout-iterations", schedule->iterations, "fe-rollout: Gauss-Newton iterations per refit")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
}

}  // namespace terrafe::cli
