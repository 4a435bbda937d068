// libFuzzer harness: the LibTorch weights of a checkpoint (weights-<step>.pt), read the
// way train::LoadCheckpoint reads them, torch_impl::LoadNetwork, past the manifest: the
// manifest (checkpoint_pt_harness.h) is fixed and its weights hash is not checked, as an
// attacker who crafts the .pt rewrites the hash too. The input is the whole file (a zip
// of data.pkl and one record per storage).
//
// Properties checked beyond "no crash, no sanitizer report" (AddressSanitizer sees a
// read past a record's buffer: the storage sizes are checked against the records):
//  - a bad file is rejected with models::CheckpointError, never another exception;
//  - an accepted file gives every parameter of the architecture, finite.
//
// LibTorch itself is not instrumented: coverage guides the fuzzer through terrafe's
// checks only, and a sanitizer report inside LibTorch is reported as such.

#include <unistd.h>

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>

#include "checkpoint_pt_harness.h"
#include "fuzz_check.h"
#include "terrafe/core/error.h"
#include "torch_networks.h"

namespace fs = std::filesystem;
using namespace terrafe;

namespace {

const fs::path& Folder() {
  static const fs::path folder = [] {
    const fs::path dir = fs::temp_directory_path() / ("terrafe-fuzz-checkpoint-pt-" + std::to_string(getpid()));
    fs::create_directories(dir);
    return dir;
  }();
  return folder;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* bytes, std::size_t size) {
  const models::CheckpointManifest manifest = fuzz::PtHarnessManifest();
  {
    std::ofstream out(Folder() / manifest.weights_file, std::ios::binary | std::ios::trunc);
    out.write(reinterpret_cast<const char*>(bytes), static_cast<std::streamsize>(size));
  }
  models::torch_impl::BasisNetwork network{nullptr};
  try {
    network = models::torch_impl::LoadNetwork(Folder(), manifest);
  } catch (const models::CheckpointError&) {
    return 0;  // a clean rejection
  }
  const models::BasisSet bases = models::torch_impl::Export(network);
  FUZZ_CHECK(bases.config() == manifest.model, "the loaded network has another architecture");
  for (const auto& basis : bases.bases()) {
    for (const auto& layer : basis.layers) {
      FUZZ_CHECK(layer.weight.allFinite() && layer.bias.allFinite(), "accepted a non-finite weight");
    }
  }
  return 0;
}
