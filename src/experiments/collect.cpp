#include "terrafe/experiments/collect.h"

#include <nlohmann/json.hpp>

#include "terrafe/core/file_io.h"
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
    const fs::path config_path = dir / "collect_config.json";
    if (fs::exists(config_path) && fs::exists(dir / data::kOdomFileName)) {
      try {
        if (nlohmann::json::parse(ReadFile(config_path)) == config) {
          if (request.show_progress) {
            std::fprintf(stderr, "collect %s: up to date in %s, skipped\n", scene.c_str(), dir.c_str());
          }
          written.push_back(dir);
          continue;
        }
      } catch (const nlohmann::json::exception&) {
        // unreadable config: collect again
      }
    }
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
    // Written last: its presence marks a complete run.
    WriteFileAtomically(config_path, config.dump(2) + "\n");
    written.push_back(dir);
  }
  return written;
}

}  // namespace terrafe::experiments
