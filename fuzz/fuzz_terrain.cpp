// libFuzzer harness: the terrain JSON of `--terrain FILE.json` (sim/terrain.h,
// ParseTerrainLibrary).
//
// Properties checked beyond "no crash, no sanitizer report":
//  - bad JSON or content is rejected with terrafe::Error (InputError, OptionsError),
//    never another exception;
//  - an accepted library holds the built-in scenes plus every terrain of the file, each
//    valid, found by its name, with friction curves that are finite and odd in the slip
//    (what the simulator's tire model relies on).

#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

#include <nlohmann/json.hpp>

#include "fuzz_check.h"
#include "terrafe/core/error.h"
#include "terrafe/sim/terrain.h"

namespace {

using namespace terrafe;

void CheckCurve(const sim::FrictionCurve& curve, const std::string& name) {
  constexpr std::array<double, 9> kSlips = {0.0, 1e-9, 0.01, 0.1, 0.3, 0.5, 1.0, 3.0, 100.0};
  for (double slip : kSlips) {
    double slope = 0.0;
    const double value = curve.Evaluate(slip, &slope);
    FUZZ_CHECK(std::isfinite(value) && std::isfinite(slope), "%s: friction %g, slope %g at slip %g", name.c_str(),
               value, slope, slip);
    FUZZ_CHECK(curve.Evaluate(-slip) == -value, "%s: not odd at slip %g", name.c_str(), slip);
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* bytes, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(bytes), size);
  sim::TerrainLibrary library;
  try {
    library = sim::ParseTerrainLibrary(text, "terrain.json");
  } catch (const Error&) {
    return 0;  // a clean rejection
  }
  // Accepted: the text is a JSON object (ParseTerrainLibrary said so).
  const nlohmann::json root = nlohmann::json::parse(text);
  for (const auto& [name, node] : root.items()) {
    FUZZ_CHECK(library.Contains(name), "terrain '%s' of the file is not in the library", name.c_str());
  }
  for (const auto& scene : sim::PaperSceneNames()) {
    FUZZ_CHECK(library.Contains(scene), "built-in %s missing", scene.c_str());
  }
  for (const auto& name : library.Names()) {
    const sim::TerrainParams& params = library.Get(name);
    std::string error;
    FUZZ_CHECK(params.IsValid(name, &error), "accepted invalid terrain %s: %s", name.c_str(), error.c_str());
    CheckCurve(params.forward, name + ".forward");
    CheckCurve(params.sideways, name + ".sideways");
  }
  return 0;
}
