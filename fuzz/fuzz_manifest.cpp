// libFuzzer harness: the checkpoint manifest (models/checkpoint.h), read the way a
// loader reads it: ReadManifest on a folder whose manifest.json is the input.
//
// The folder (one per process, under $TMPDIR) also holds what a crafted manifest could
// point at: weights-0.pt (a regular file holding "fuzz weights\n"; the seeds carry its
// hash), a sub-folder "sub", and "outside.pt", a symlink to a copy of the weights outside
// the folder.
//
// Properties checked beyond "no crash, no sanitizer report":
//  - a bad manifest is rejected with terrafe::Error (CheckpointError, IoError), never
//    another exception;
//  - an accepted manifest names a regular file inside the folder, has a valid model
//    config whose parameter count is computed without overflow, and survives
//    ToJson -> ManifestFromJson unchanged; CheckCompatible with its own config passes.

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include "fuzz_check.h"
#include "terrafe/core/error.h"
#include "terrafe/models/checkpoint.h"

namespace {

namespace fs = std::filesystem;
using namespace terrafe;

constexpr const char* kWeightsContent = "fuzz weights\n";

void WriteText(const fs::path& path, std::string_view text) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(text.data(), static_cast<std::streamsize>(text.size()));
}

// The checkpoint folder, made once per process.
const fs::path& Folder() {
  static const fs::path folder = [] {
    const fs::path root = fs::temp_directory_path() / ("terrafe-fuzz-manifest-" + std::to_string(getpid()));
    fs::remove_all(root);
    const fs::path dir = root / "checkpoint";
    fs::create_directories(dir / "sub");
    WriteText(dir / "weights-0.pt", kWeightsContent);
    WriteText(root / "elsewhere.pt", kWeightsContent);
    fs::create_symlink(root / "elsewhere.pt", dir / "outside.pt");
    return dir;
  }();
  return folder;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* bytes, std::size_t size) {
  const fs::path& dir = Folder();
  WriteText(dir / "manifest.json", std::string_view(reinterpret_cast<const char*>(bytes), size));
  models::CheckpointManifest manifest;
  try {
    manifest = models::ReadManifest(dir);
  } catch (const Error&) {
    return 0;  // a clean rejection
  }
  const fs::path weights = dir / manifest.weights_file;
  FUZZ_CHECK(fs::is_regular_file(fs::symlink_status(weights)), "accepted weights_file '%s' is not a regular file",
             manifest.weights_file.c_str());
  FUZZ_CHECK(fs::weakly_canonical(weights).parent_path() == fs::weakly_canonical(dir),
             "accepted weights_file '%s' is outside the checkpoint folder", manifest.weights_file.c_str());
  std::string error;
  FUZZ_CHECK(manifest.model.IsValid(&error), "accepted an invalid model config: %s", error.c_str());
  FUZZ_CHECK(manifest.model.NumParameters() > 0, "accepted a model with %ld parameters",
             manifest.model.NumParameters());

  const nlohmann::json json = models::ToJson(manifest);
  const models::CheckpointManifest again = models::ManifestFromJson(json, "round trip");
  FUZZ_CHECK(models::ToJson(again) == json, "the manifest changed in a round trip: %s", json.dump().c_str());
  FUZZ_CHECK(again.model == manifest.model, "the model config changed in a round trip");
  models::CheckCompatible(manifest, manifest.model);
  return 0;
}
