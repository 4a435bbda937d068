#include <iostream>
#include <memory>

#include "commands.h"
#include "terrafe/core/error.h"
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
  auto* scene_option =
      cmd->add_option("--scene", request->scenes,
                      "Terrain(s): scene0..scene7 (scene0 pavement ... scene1 ice), 'all' for the 8 paper scenes, or "
                      "names defined in --terrain")
          ->delimiter(',')
          ->capture_default_str();
  cmd->add_option("--terrain", request->base.terrain_config,
                  "Terrain JSON file (format: sim/terrain.h, example: configs/terrains/) adding terrains to the "
                  "built-in ones; without --scene, every terrain of the file is collected")
      ->check(CLI::ExistingFile);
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
  AddQuietFlag(cmd, *quiet);
  cmd->callback([request, quiet, scene_option] {
    request->show_progress = !*quiet;
    if (!request->base.terrain_config.empty() && scene_option->count() == 0) {
      request->scenes = experiments::TerrainFileNames(request->base.terrain_config);
    }
    // Every name is checked before the first progress bar.
    try {
      experiments::ResolveCollectScenes(*request);
    } catch (const IoError&) {
      throw;
    } catch (const InputError&) {
      throw;
    } catch (const Error& e) {
      ThrowUsageError(std::string("--scene/--cross: ") + e.what());
    }
    sim::CollectOptions check = request->base;
    check.duration_s = request->minutes * 60.0;
    std::string error;
    if (!check.IsValid(&error)) ThrowUsageError(error);
    for (const auto& dir : experiments::CollectScenes(*request)) std::cout << "wrote " << dir.string() << "\n";
  });
}

}  // namespace terrafe::cli
