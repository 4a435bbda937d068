#pragma once
// Terrains: a pair of friction curves (forward = along the wheel's rolling direction,
// sideways = across it), the paper's eight scenes as blends of pavement and ice, and a
// library of named terrains that user JSON files can extend.
//
// Scenes (iciness θ; params = (1 − θ)·Pavement() + θ·Ice(), parameter by parameter):
//   scene0 0 (pavement), scene6 .25, scene7 .5, scene2 .75, scene5 .812, scene3 .875,
//   scene4 .939, scene1 1 (ice).  "scene_1" etc. (the real trigger files' spelling) are
//   accepted as aliases everywhere a name is looked up.
//
// Terrain JSON file (LoadTerrainLibrary): an object name → terrain, each terrain either
//   {"forward":  {"extremum_slip": 0.4, "extremum_value": 1, "asymptote_slip": 0.8,
//                 "asymptote_value": 0.5, "stiffness": 1},
//    "sideways": {...same five fields...}}
// or {"iciness": 0.3} (a pavement/ice blend). All five curve fields are required.
// File entries are added to (and may override) the built-in scenes.

#include <filesystem>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "terrafe/sim/friction.h"

namespace terrafe::sim {

struct TerrainParams {
  FrictionCurve forward;   // longitudinal slip → coefficient
  FrictionCurve sideways;  // lateral slip → coefficient

  bool IsValid(std::string* error) const;
  bool IsValid(const std::string& name, std::string* error) const;
  bool operator==(const TerrainParams&) const = default;
};

// Curve-wise Blend: (1 − theta)·a + theta·b.
TerrainParams Blend(const TerrainParams& a, const TerrainParams& b, double theta);

// Unity's WheelCollider defaults: forward 0.4/1/0.8/0.5/1, sideways 0.2/1/0.5/0.75/1.
TerrainParams Pavement();
// The ice end point (see terrain.cpp for the values and the reasoning behind them).
TerrainParams Ice();

// "scene0" .. "scene7" in numeric order.
const std::vector<std::string>& PaperSceneNames();
// "scene_3" → "scene3"; any other name is returned unchanged.
std::string CanonicalSceneName(std::string_view name);
// θ of a paper scene; throws terrafe::Error listing the known scenes for other names.
double SceneIciness(std::string_view name);
// Blend(Pavement(), Ice(), SceneIciness(name)).
TerrainParams SceneTerrain(std::string_view name);

// A terrain name is an identifier, since runs name their folders after it: 1 to 64 of
// letters, digits, '_', '-' and '.', the first a letter, digit or '_' (so no "/", "..",
// hidden or option-like names). Returns "" for a valid name, else the reason.
std::string TerrainNameProblem(std::string_view name);

// Named terrains, in insertion order. Built-in(): the eight paper scenes plus the
// aliases "pavement" (= scene0) and "ice" (= scene1).
class TerrainLibrary {
 public:
  TerrainLibrary() = default;
  static TerrainLibrary BuiltIn();

  // Adds or replaces `name` (canonicalised). Throws OptionsError if the name
  // (TerrainNameProblem) or the params are invalid.
  void Add(std::string name, const TerrainParams& params);
  bool Contains(std::string_view name) const;
  // Throws terrafe::Error "unknown terrain 'x'; known: a, b, ..." for unknown names.
  const TerrainParams& Get(std::string_view name) const;
  std::vector<std::string> Names() const;
  std::size_t size() const { return entries_.size(); }

 private:
  const TerrainParams* Find(std::string_view name) const;
  std::vector<std::pair<std::string, TerrainParams>> entries_;
};

// BuiltIn() plus the terrains of the JSON file at `path`. Throws IoError if the file
// cannot be read and InputError naming the file (and the terrain/field) on bad content,
// a terrain name that is not an identifier (TerrainNameProblem) included.
TerrainLibrary LoadTerrainLibrary(const std::filesystem::path& path);
// Same, from JSON text; `source` names it in errors.
TerrainLibrary ParseTerrainLibrary(std::string_view json_text, const std::string& source);

}  // namespace terrafe::sim
