#include "terrafe/sim/terrain.h"

#include <array>
#include <cmath>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "terrafe/core/error.h"
#include "terrafe/core/file_io.h"
#include "terrafe/core/options.h"

namespace terrafe::sim {
namespace {

struct SceneEntry {
  const char* name;
  double iciness;
};
// Numeric order; the iciness values are the paper's.
constexpr std::array<SceneEntry, 8> kScenes{{{"scene0", 0.0},
                                             {"scene1", 1.0},
                                             {"scene2", 0.75},
                                             {"scene3", 0.875},
                                             {"scene4", 0.939},
                                             {"scene5", 0.812},
                                             {"scene6", 0.25},
                                             {"scene7", 0.5}}};

std::string JoinNames(const std::vector<std::string>& names) {
  std::string out;
  for (const auto& name : names) {
    if (!out.empty()) out += ", ";
    out += name;
  }
  return out;
}

}  // namespace

bool TerrainParams::IsValid(const std::string& name, std::string* error) const {
  std::string forward_error;
  std::string sideways_error;
  const bool ok = forward.IsValid(name + ".forward", &forward_error) &
                  sideways.IsValid(name + ".sideways", &sideways_error);
  if (error != nullptr) {
    *error = forward_error;
    if (!forward_error.empty() && !sideways_error.empty()) *error += "; ";
    *error += sideways_error;
  }
  return ok;
}

bool TerrainParams::IsValid(std::string* error) const { return IsValid("TerrainParams", error); }

TerrainParams Blend(const TerrainParams& a, const TerrainParams& b, double theta) {
  return {Blend(a.forward, b.forward, theta), Blend(a.sideways, b.sideways, theta)};
}

TerrainParams Pavement() {
  return {FrictionCurve{0.4, 1.0, 0.8, 0.5, 1.0}, FrictionCurve{0.2, 1.0, 0.5, 0.75, 1.0}};
}

// Ice: forward (0.5, 0.07, 1.0, 0.035, 1), sideways (0.3, 0.06, 0.7, 0.035, 1): peak
// forward grip 0.07 falling to 0.035 when the wheel spins, peak sideways grip 0.06 falling
// to 0.035 when sliding. Why these values:
//  - traction loss when accelerating: the motor controller ramps the wheels at 2.5 m/s²,
//    far above the ~0.3–0.7 m/s² ice can transmit, so the wheels spin up past the
//    forward extremum onto the weak asymptote; the 0 → 5 m/s rise takes ~4× as long as
//    on pavement, and the initial ~0.3 m/s² matches the Unity scene_1 logs;
//  - large lateral drift: sideways grip 0.06 caps lateral acceleration near 0.6 m/s²,
//    so a 3 m/s turn at 0.3–1 rad/s (0.9–3 m/s² needed) slides by metres per second;
//  - spin-outs and backward sliding: the drive can still produce a yaw moment
//    (forward grip × half-track 0.56 m > sideways asymptote × half-wheelbase 0.46 m)
//    while the sideways curve falls once sliding, so the heading runs away from the
//    velocity; past 90° of drift the body-frame vx turns negative (~12 % of the time in
//    collected ice data, ~8 % in the Unity log);
//  - slips are wider than pavement's (extremum 0.5/0.3 vs 0.4/0.2): ice reaches its
//    small peak only after more slip.
// Replaying the Unity log's commands open loop (../shared/data/phoenix-warthog) gives
// lateral-velocity RMS of the same order on its ice segments (sim 0.2–1.9 m/s, log
// 0.9–1.3 m/s); lower sideways grips fitted those replays no better.
TerrainParams Ice() {
  return {FrictionCurve{0.5, 0.07, 1.0, 0.035, 1.0}, FrictionCurve{0.3, 0.06, 0.7, 0.035, 1.0}};
}

const std::vector<std::string>& PaperSceneNames() {
  static const std::vector<std::string> names = [] {
    std::vector<std::string> out;
    for (const auto& scene : kScenes) out.emplace_back(scene.name);
    return out;
  }();
  return names;
}

std::string CanonicalSceneName(std::string_view name) {
  if (name.size() == 7 && name.substr(0, 6) == "scene_" && name[6] >= '0' && name[6] <= '9') {
    return "scene" + std::string(1, name[6]);
  }
  return std::string(name);
}

double SceneIciness(std::string_view name) {
  const std::string canonical = CanonicalSceneName(name);
  for (const auto& scene : kScenes) {
    if (canonical == scene.name) return scene.iciness;
  }
  throw Error(fmt::format("unknown scene '{}'; known: {}", name, JoinNames(PaperSceneNames())));
}

TerrainParams SceneTerrain(std::string_view name) { return Blend(Pavement(), Ice(), SceneIciness(name)); }

TerrainLibrary TerrainLibrary::BuiltIn() {
  TerrainLibrary library;
  for (const auto& name : PaperSceneNames()) library.Add(name, SceneTerrain(name));
  library.Add("pavement", Pavement());
  library.Add("ice", Ice());
  return library;
}

std::string TerrainNameProblem(std::string_view name) {
  constexpr std::size_t kMaxLength = 64;
  auto word = [](char c) {
    return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_';
  };
  if (name.empty() || name.size() > kMaxLength) return fmt::format("must have 1 to {} characters", kMaxLength);
  if (!word(name.front())) return "must start with a letter, a digit or '_'";
  for (const char c : name) {
    if (!word(c) && c != '-' && c != '.') return "may hold only letters, digits, '_', '-' and '.'";
  }
  return "";
}

void TerrainLibrary::Add(std::string name, const TerrainParams& params) {
  name = CanonicalSceneName(name);
  if (const std::string problem = TerrainNameProblem(name); !problem.empty()) {
    throw OptionsError(fmt::format("terrain name '{}': {}", name, problem));
  }
  std::string error;
  if (!params.IsValid(name, &error)) throw OptionsError(error);
  for (auto& entry : entries_) {
    if (entry.first == name) {
      entry.second = params;
      return;
    }
  }
  entries_.emplace_back(std::move(name), params);
}

const TerrainParams* TerrainLibrary::Find(std::string_view name) const {
  const std::string canonical = CanonicalSceneName(name);
  for (const auto& entry : entries_) {
    if (entry.first == canonical) return &entry.second;
  }
  return nullptr;
}

bool TerrainLibrary::Contains(std::string_view name) const { return Find(name) != nullptr; }

const TerrainParams& TerrainLibrary::Get(std::string_view name) const {
  if (const TerrainParams* params = Find(name)) return *params;
  throw Error(fmt::format("unknown terrain '{}'; known: {}", name, JoinNames(Names())));
}

std::vector<std::string> TerrainLibrary::Names() const {
  std::vector<std::string> names;
  names.reserve(entries_.size());
  for (const auto& entry : entries_) names.push_back(entry.first);
  return names;
}

namespace {

FrictionCurve ParseCurve(const nlohmann::json& node, const std::string& source, const std::string& path) {
  if (!node.is_object()) throw InputError(source, 0, path, "must be an object with the five curve fields");
  FrictionCurve curve;
  const std::array<std::pair<const char*, double*>, 5> fields{{{"extremum_slip", &curve.extremum_slip},
                                                               {"extremum_value", &curve.extremum_value},
                                                               {"asymptote_slip", &curve.asymptote_slip},
                                                               {"asymptote_value", &curve.asymptote_value},
                                                               {"stiffness", &curve.stiffness}}};
  for (const auto& [key, target] : fields) {
    const auto it = node.find(key);
    if (it == node.end()) throw InputError(source, 0, path + "." + key, "missing");
    if (!it->is_number()) throw InputError(source, 0, path + "." + key, "must be a number");
    *target = it->get<double>();
  }
  for (const auto& item : node.items()) {
    bool known = false;
    for (const auto& field : fields) known = known || item.key() == field.first;
    if (!known) throw InputError(source, 0, path + "." + item.key(), "unknown field");
  }
  return curve;
}

}  // namespace

TerrainLibrary ParseTerrainLibrary(std::string_view json_text, const std::string& source) {
  nlohmann::json root;
  try {
    root = nlohmann::json::parse(json_text);
  } catch (const nlohmann::json::exception& e) {  // parse_error, and out_of_range for 1e999
    throw InputError(source, 0, "", fmt::format("invalid JSON: {}", e.what()));
  }
  if (!root.is_object()) throw InputError(source, 0, "", "must be a JSON object: terrain name -> terrain");
  // Each Add looks its name up among those before it: bounded, a file of hundreds of
  // thousands of terrains would take minutes (a real one defines a handful).
  constexpr std::size_t kMaxTerrainsPerFile = 1000;
  if (root.size() > kMaxTerrainsPerFile) {
    throw InputError(source, 0, "",
                     fmt::format("defines {} terrains; a terrain file holds at most {}", root.size(), kMaxTerrainsPerFile));
  }
  TerrainLibrary library = TerrainLibrary::BuiltIn();
  for (const auto& [name, node] : root.items()) {
    if (const std::string problem = TerrainNameProblem(name); !problem.empty()) {
      // Shown JSON-escaped: the name may hold control characters.
      const std::string shown = nlohmann::json(name).dump(-1, ' ', true, nlohmann::json::error_handler_t::replace);
      throw InputError(source, 0, shown.substr(1, shown.size() - 2), "not a terrain name: " + problem);
    }
    if (!node.is_object()) throw InputError(source, 0, name, "must be an object");
    TerrainParams params;
    if (node.contains("iciness")) {
      const auto& theta = node["iciness"];
      if (!theta.is_number() || theta.get<double>() < 0 || theta.get<double>() > 1) {
        throw InputError(source, 0, name + ".iciness", "must be a number in [0, 1]");
      }
      if (node.size() != 1) throw InputError(source, 0, name, "'iciness' excludes other fields");
      params = Blend(Pavement(), Ice(), theta.get<double>());
    } else {
      for (const auto& item : node.items()) {
        if (item.key() != "forward" && item.key() != "sideways") {
          throw InputError(source, 0, name + "." + item.key(), "unknown field (expected forward, sideways or iciness)");
        }
      }
      if (!node.contains("forward")) throw InputError(source, 0, name + ".forward", "missing");
      if (!node.contains("sideways")) throw InputError(source, 0, name + ".sideways", "missing");
      params.forward = ParseCurve(node["forward"], source, name + ".forward");
      params.sideways = ParseCurve(node["sideways"], source, name + ".sideways");
    }
    std::string error;
    if (!params.IsValid(name, &error)) throw InputError(source, 0, name, error);
    library.Add(name, params);
  }
  return library;
}

TerrainLibrary LoadTerrainLibrary(const std::filesystem::path& path) {
  return ParseTerrainLibrary(ReadFile(path), path.string());
}

}  // namespace terrafe::sim
