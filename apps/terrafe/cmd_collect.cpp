#include <iostream>
#include <memory>

#include "commands.h"
#include "terrafe/experiments/collect.h"

namespace terrafe::cli {

void RegisterCollect(CLI::App& app) {
  auto request = std::make_shared<experiments::CollectRequest>();
  request->scenes = {"scene0"};
  auto quiet = std::make_shared<bool>(false);
  auto* cmd = app.add_subcommand(
      "collect",
      "Drive the simulated Warthog through random waypoints with excitation (the paper's data collection) and write "
      "odom.csv, cmd_vel.csv (and triggers.csv when the terrain changes) in the layout of the real logs");
  cmd->add_option("--scene", request->scenes,
                  "Terrain(s): scene0..scene7 (scene0 pavement ... scene1 ice), or 'all' for the 8 paper scenes")
      ->delimiter(',')
      ->capture_default_str();
  cmd->add_option("--minutes", request->minutes, "Simulated minutes per scene")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--out", request->out, "Run folder (one scene) or parent of one folder per scene")->required();
  cmd->add_option("--seed", request->seed, "Seed (each scene derives its own from it)")->capture_default_str();
  cmd->add_option("--cross", request->cross_scene,
                  "Second terrain on the half-plane x >= 0: the robot crosses between the two (writes triggers.csv)");
  cmd->add_option("--odom-rate", request->base.odom_rate_hz, "Odometry rate, Hz")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--excitation", request->base.excitation, "Share of excitation manoeuvres, 0..1")
      ->check(CLI::Range(0.0, 1.0))
      ->capture_default_str();
  cmd->add_option("--odom-noise", request->base.odometry.velocity_noise_std_mps,
                  "Velocity noise std of the odometry, m/s (0: exact)")
      ->check(CLI::NonNegativeNumber);
  cmd->add_flag("-q,--quiet", *quiet, "No progress bar");
  cmd->callback([request, quiet] {
    request->show_progress = !*quiet;
    for (const auto& dir : experiments::CollectScenes(*request)) std::cout << "wrote " << dir.string() << "\n";
  });
}

}  // namespace terrafe::cli
