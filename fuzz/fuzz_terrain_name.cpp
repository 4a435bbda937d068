// libFuzzer harness: terrain names (sim/terrain.h, TerrainNameProblem), which become
// folder names of runs (navigate's <out>/<world>-<terrain>, collect's <out>/<terrain>).
// The input is one name, as a terrain file would give it.
//
// Properties checked beyond "no crash, no sanitizer report":
//  - a terrain file defining the name is accepted exactly when TerrainNameProblem accepts
//    the name, and rejected with InputError otherwise; TerrainLibrary::Add agrees
//    (OptionsError otherwise);
//  - an accepted name is found by that name, and the run folders named after it stay
//    inside the output folder (core/file_io.h, PathInside) as one component below it.

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <string>

#include <nlohmann/json.hpp>

#include "fuzz_check.h"
#include "terrafe/core/error.h"
#include "terrafe/core/file_io.h"
#include "terrafe/sim/terrain.h"

namespace fs = std::filesystem;
using namespace terrafe;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* bytes, std::size_t size) {
  const std::string name(reinterpret_cast<const char*>(bytes), size);
  const bool valid = sim::TerrainNameProblem(name).empty();

  // The name as a terrain file holds it (JSON strings are UTF-8: other bytes cannot be named).
  std::string text;
  try {
    text = nlohmann::json{{name, {{"iciness", 0.5}}}}.dump();
  } catch (const nlohmann::json::exception&) {
    FUZZ_CHECK(!valid, "accepted a name that is not UTF-8");
    return 0;
  }
  bool parsed = false;
  try {
    const sim::TerrainLibrary library = sim::ParseTerrainLibrary(text, "terrains.json");
    parsed = true;
    FUZZ_CHECK(library.Contains(name), "accepted terrain '%s' is not in the library", name.c_str());
  } catch (const InputError&) {
  }
  FUZZ_CHECK(parsed == valid, "file with name '%s': parsed %d, TerrainNameProblem says valid %d", name.c_str(), parsed,
             valid);
  bool added = false;
  try {
    sim::TerrainLibrary library;
    library.Add(name, sim::Pavement());
    added = true;
  } catch (const OptionsError&) {
  }
  FUZZ_CHECK(added == valid, "Add('%s'): added %d, valid %d", name.c_str(), added, valid);
  if (!valid) return 0;

  const fs::path root = "/out/root";
  for (const std::string& folder : {"forest-" + name, sim::CanonicalSceneName(name)}) {
    const fs::path path = PathInside(root, folder);  // must not throw for a valid name
    FUZZ_CHECK(path.parent_path() == root, "folder '%s' is not one level below the output folder: %s", folder.c_str(),
               path.c_str());
    FUZZ_CHECK(path.filename() == folder, "folder '%s' changed to '%s'", folder.c_str(), path.filename().c_str());
  }
  return 0;
}
