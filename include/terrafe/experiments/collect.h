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
#include "terrafe/sim/terrain.h"

namespace terrafe::experiments {

struct CollectRequest {
  // Terrain names: the 8 paper scenes ("all" expands to them) and, with
  // base.terrain_config (a terrain JSON file, sim/terrain.h), the file's terrains.
  std::vector<std::string> scenes;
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

// The scene list of a request ("all" expanded, names canonical), every name checked
// against the terrains known (built-in + base.terrain_config) before anything runs.
// Throws terrafe::Error naming an unknown terrain and listing the known ones, and
// IoError / InputError for an unreadable or invalid terrain file.
std::vector<std::string> ResolveCollectScenes(const CollectRequest& request);

// Runs the collections; returns the run folders written. Every scene is checked first
// (ResolveCollectScenes), so a bad name fails before any output. Holds the lock of
// request.out (core/folder_lock.h) throughout. collect_config.json is a run's completion
// record: removed before a run writes its first file, written last with the effective
// config and "files" (the SHA-256 of each log file). A run folder whose record matches the
// effective config (terrain parameters included) and whose files have those hashes is
// skipped (resumable); one cut short (disk full, a kill) or altered is collected again.
std::vector<std::filesystem::path> CollectScenes(const CollectRequest& request);

// The terrains a terrain JSON file defines (canonical names, in file order). Throws like
// sim::LoadTerrainLibrary for an unreadable or invalid file.
std::vector<std::string> TerrainFileNames(const std::filesystem::path& file);
// Built-in terrains, plus those of `file` when it is not empty.
sim::TerrainLibrary TerrainsWithFile(const std::filesystem::path& file);
// The friction parameters of a terrain, as the JSON a terrain file would hold.
nlohmann::json TerrainParamsToJson(const sim::TerrainParams& params);

nlohmann::json CollectOptionsToJson(const sim::CollectOptions& options);

}  // namespace terrafe::experiments
