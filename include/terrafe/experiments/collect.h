#pragma once
// `terrafe collect`: simulated driving logs written in the layout of the real logs
// (odom.csv, cmd_vel.csv, triggers.csv when the terrain changes), with the effective
// configuration and seed written beside them (collect_config.json).

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include <nlohmann/json_fwd.hpp>

#include "terrafe/sim/collect.h"

namespace terrafe::experiments {

struct CollectRequest {
  std::vector<std::string> scenes;  // "all" expands to the 8 paper scenes
  double minutes = 15.0;
  std::uint64_t seed = 0;
  std::filesystem::path out;        // one scene: the run folder; several: out/<scene>/
  // Optional second terrain: the half-plane x >= 0 is `cross_scene`, so runs
  // cross between the two terrains (and write triggers.csv).
  std::string cross_scene;
  sim::CollectOptions base;         // everything else (rates, excitation, noise...)
  bool show_progress = true;
};

// The seed used for one scene of a request: depends on the request seed and the scene name only.
std::uint64_t SceneSeed(std::uint64_t seed, const std::string& scene);

// Runs the collections; returns the run folders written. A run folder whose
// collect_config.json matches the effective config is skipped (resumable).
std::vector<std::filesystem::path> CollectScenes(const CollectRequest& request);

nlohmann::json CollectOptionsToJson(const sim::CollectOptions& options);

}  // namespace terrafe::experiments
