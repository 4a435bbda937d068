#include "terrafe/experiments/collect.h"

#include <cstdio>
#include <string_view>

#include <nlohmann/json.hpp>

#include "terrafe/core/file_io.h"
#include "terrafe/core/folder_lock.h"
#include "terrafe/core/hash.h"
#include "terrafe/core/progress.h"
#include "terrafe/data/log_io.h"
#include "terrafe/models/checkpoint.h"
#include "terrafe/sim/terrain.h"
#include "terrafe/sim/world.h"

namespace terrafe::experiments {
namespace fs = std::filesystem;

std::uint64_t SceneSeed(std::uint64_t seed, const std::string& scene) {
  const std::string key = std::to_string(seed) + "/" + scene;
  return std::stoull(models::HashBytes(key.data(), key.size()), nullptr, 16);
}

nlohmann::json CollectOptionsToJson(const sim::CollectOptions& o) {
  return nlohmann::json{{"scene", o.scene},
                        {"terrain_config", o.terrain_config},
                        {"duration_s", o.duration_s},
                        {"seed", o.seed},
                        {"command_rate_hz", o.command_rate_hz},
                        {"odom_rate_hz", o.odom_rate_hz},
                        {"physics_dt_s", o.physics_dt_s},
                        {"max_speed_mps", o.max_speed_mps},
                        {"max_yaw_rate_radps", o.max_yaw_rate_radps},
                        {"area_half_size_m", o.area_half_size_m},
                        {"waypoint_radius_m", o.waypoint_radius_m},
                        {"excitation", o.excitation},
                        {"odometry",
                         {{"position_noise_std_m", o.odometry.position_noise_std_m},
                          {"yaw_noise_std_rad", o.odometry.yaw_noise_std_rad},
                          {"velocity_noise_std_mps", o.odometry.velocity_noise_std_mps},
                          {"yaw_rate_noise_std_radps", o.odometry.yaw_rate_noise_std_radps},
                          {"stamp_jitter_s", o.odometry.stamp_jitter_s},
                          {"wrap_yaw", o.odometry.wrap_yaw}}}};
}

std::vector<std::string> TerrainFileNames(const fs::path& file) {
  sim::LoadTerrainLibrary(file);  // validates the file: names, fields, values
  const auto json = nlohmann::ordered_json::parse(ReadFile(file));  // keeps the file's order
  std::vector<std::string> names;
  for (const auto& item : json.items()) names.push_back(sim::CanonicalSceneName(item.key()));
  return names;
}

sim::TerrainLibrary TerrainsWithFile(const fs::path& file) {
  return file.empty() ? sim::TerrainLibrary::BuiltIn() : sim::LoadTerrainLibrary(file);
}

nlohmann::json TerrainParamsToJson(const sim::TerrainParams& params) {
  const auto curve = [](const sim::FrictionCurve& c) {
    return nlohmann::json{{"extremum_slip", c.extremum_slip},   {"extremum_value", c.extremum_value},
                          {"asymptote_slip", c.asymptote_slip}, {"asymptote_value", c.asymptote_value},
                          {"stiffness", c.stiffness}};
  };
  return {{"forward", curve(params.forward)}, {"sideways", curve(params.sideways)}};
}

namespace {

// The completion record of a run folder: its configuration, then (written last) "files",
// the SHA-256 of every log file the run wrote.
constexpr const char* kCollectRecordName = "collect_config.json";

nlohmann::json LogFileHashes(const fs::path& dir) {
  nlohmann::json files = nlohmann::json::object();
  for (const std::string_view name : {data::kOdomFileName, data::kCommandFileName, data::kTriggerFileName}) {
    if (fs::exists(dir / name)) files[std::string(name)] = Sha256HexOfFile(dir / name);
  }
  return files;
}

// Empty when `dir` holds a complete run of `config`: its record has this configuration and
// every log file there has the hash the record lists (and none is there that it does not
// list); otherwise why it must be collected again.
std::string WhyNotUpToDate(const fs::path& dir, const nlohmann::json& config) {
  const fs::path record_path = dir / kCollectRecordName;
  if (!fs::exists(record_path)) return "";  // nothing there (or an interrupted run): no note
  nlohmann::json record;
  try {
    record = nlohmann::json::parse(ReadFile(record_path));
  } catch (const nlohmann::json::exception&) {
    return record_path.string() + " is unreadable";
  }
  if (!record.is_object() || !record.contains("files")) {
    return record_path.string() + " records no file hashes (an older terrafe wrote it)";
  }
  const nlohmann::json files = record["files"];
  record.erase("files");
  if (record != config) return "";  // another configuration: collected again, as always
  const nlohmann::json now = LogFileHashes(dir);
  if (!now.contains(std::string(data::kOdomFileName))) return (dir / data::kOdomFileName).string() + " is missing";
  if (now != files) {
    for (const auto& [name, hash] : files.items()) {
      if (!now.contains(name)) return (dir / name).string() + " is missing";
      if (now[name] != hash) return (dir / name).string() + " is not the file this run wrote (SHA-256 differs)";
    }
    return "a log file is there that this run did not write";
  }
  return "up to date";
}

}  // namespace

std::vector<std::string> ResolveCollectScenes(const CollectRequest& request) {
  const sim::TerrainLibrary library = TerrainsWithFile(request.base.terrain_config);
  std::vector<std::string> scenes;
  for (const auto& s : request.scenes) {
    if (s == "all") {
      for (const auto& name : sim::PaperSceneNames()) scenes.push_back(name);
    } else {
      scenes.push_back(sim::CanonicalSceneName(s));
    }
  }
  if (scenes.empty()) throw std::invalid_argument("collect: no scene given");
  for (const auto& scene : scenes) library.Get(scene);  // throws "unknown terrain 'x'; known: ..."
  if (!request.cross_scene.empty()) library.Get(request.cross_scene);
  return scenes;
}

std::vector<fs::path> CollectScenes(const CollectRequest& request) {
  const std::vector<std::string> scenes = ResolveCollectScenes(request);
  const sim::TerrainLibrary library = TerrainsWithFile(request.base.terrain_config);
  const bool single = scenes.size() == 1;
  // One collection per output folder at a time: two would interleave their files.
  const FolderLock lock(request.out);
  std::vector<fs::path> written;
  for (const auto& scene : scenes) {
    sim::CollectOptions options = request.base;
    options.scene = scene;
    options.duration_s = request.minutes * 60.0;
    options.seed = SceneSeed(request.seed, scene);
    const fs::path dir = single ? request.out : PathInside(request.out, scene);
    nlohmann::json config = CollectOptionsToJson(options);
    config["cross_scene"] = request.cross_scene;
    config["request_seed"] = request.seed;
    // A user terrain file can change under the same name: the parameters decide a rerun.
    if (!options.terrain_config.empty()) {
      config["terrain_params"] = TerrainParamsToJson(library.Get(scene));
      if (!request.cross_scene.empty()) config["cross_terrain_params"] = TerrainParamsToJson(library.Get(request.cross_scene));
    }
    const fs::path config_path = dir / kCollectRecordName;
    const std::string state = WhyNotUpToDate(dir, config);
    if (state == "up to date") {
      if (request.show_progress) std::fprintf(stderr, "collect %s: up to date in %s, skipped\n", scene.c_str(), dir.c_str());
      written.push_back(dir);
      continue;
    }
    if (!state.empty()) std::fprintf(stderr, "collect %s: collecting again: %s\n", scene.c_str(), state.c_str());
    // The completion record goes before any new file is written, so that a run cut short
    // (disk full, a kill) leaves none and a rerun collects again instead of trusting a mix of
    // old and new files.
    std::error_code ec;
    fs::remove(config_path, ec);
    if (ec) throw IoError("cannot remove " + config_path.string() + ": " + ec.message());
    std::unique_ptr<sim::TerrainMap> map;
    if (!request.cross_scene.empty()) {
      map = std::make_unique<sim::TerrainMap>(scene, library.Get(scene));
      const std::string other = sim::CanonicalSceneName(request.cross_scene);
      map->AddHalfPlane(1.0, 0.0, 0.0, map->AddTerrain(other, library.Get(other)));
      if (options.start.px >= 0.0) options.start.px = -request.base.area_half_size_m / 2;
    }
    DrivingLog log;
    {
      std::unique_ptr<ProgressBar> progress;
      if (request.show_progress) progress = std::make_unique<ProgressBar>("collect " + scene, static_cast<long>(options.duration_s));
      log = sim::CollectDrivingLog(options, map.get(), [&](double t) {
        if (progress) progress->Update(static_cast<long>(t));
      });
    }
    log.name = scene;
    data::WriteDrivingLog(dir, log);
    // Written last: its presence (with the hashes of the files) marks a complete run.
    nlohmann::json record = config;
    record["files"] = LogFileHashes(dir);
    WriteFileAtomically(config_path, record.dump(2) + "\n");
    written.push_back(dir);
  }
  return written;
}

}  // namespace terrafe::experiments
