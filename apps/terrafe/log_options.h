#pragma once
// The log-loading options shared by every command that reads driving logs (data stats,
// train, eval, reproduce): one definition of the flags, of what they set and of how they
// are recorded in a command's effective configuration.

#include <string>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "terrafe/data/preprocess.h"

namespace terrafe::cli {

struct LogLoadingArgs {
  std::string initial_scene;
  double max_command_speed_mps = data::CommandLimits{}.max_linear_mps;
  double max_command_yaw_rate_rps = data::CommandLimits{}.max_angular_rps;
  bool keep_receive_times = false;

  void AddTo(CLI::App* cmd) {
    cmd->add_option("--initial-scene", initial_scene,
                    "Terrain of the rows before the first trigger of logs with triggers.csv (default: those rows "
                    "are dropped as unlabelled)");
    cmd->add_option("--max-command-speed", max_command_speed_mps,
                    "Plausible bound of |linear.*| in cmd_vel.csv, m/s; a larger value is an error")
        ->check(CLI::PositiveNumber)
        ->capture_default_str();
    cmd->add_option("--max-command-yaw-rate", max_command_yaw_rate_rps,
                    "Plausible bound of |angular.*| in cmd_vel.csv, rad/s; a larger value is an error")
        ->check(CLI::PositiveNumber)
        ->capture_default_str();
    cmd->add_flag("--keep-receive-times", keep_receive_times,
                  "Never recover sample times of odometry received in bursts (use the logged times)");
  }

  data::PreprocessOptions Options() const {
    data::PreprocessOptions options;
    options.initial_scene = initial_scene;
    options.command_limits.max_linear_mps = max_command_speed_mps;
    options.command_limits.max_angular_rps = max_command_yaw_rate_rps;
    options.sample_times.enabled = !keep_receive_times;
    return options;
  }

  // For the effective configuration a command writes next to its outputs.
  nlohmann::json ToJson() const {
    return {{"initial_scene", initial_scene},
            {"max_command_speed_mps", max_command_speed_mps},
            {"max_command_yaw_rate_rps", max_command_yaw_rate_rps},
            {"recover_sample_times", !keep_receive_times}};
  }
};

}  // namespace terrafe::cli
