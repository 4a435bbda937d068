// libFuzzer harness: the controller's YAML configuration, as `navigate --config FILE`, the
// Python Controller and the examples read it (control/controller_config.h,
// ParseControllerConfig).
//
// Properties checked beyond "no crash, no sanitizer report":
//  - bad content is rejected with terrafe::Error, never another exception (yaml-cpp's own
//    exceptions name no key), and the message names the source;
//  - an accepted config survives ToYaml -> ParseControllerConfig to the same YAML (the
//    effective config a run records reads back as the config that ran).
#include <cstddef>
#include <cstdint>
#include <string>

#include "fuzz_check.h"
#include "terrafe/control/controller_config.h"
#include "terrafe/core/error.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  terrafe::control::ControllerConfig config;
  try {
    config = terrafe::control::ParseControllerConfig(text, "fuzz.yaml");
  } catch (const terrafe::Error& e) {
    FUZZ_CHECK(std::string(e.what()).find("fuzz.yaml") != std::string::npos, "error without its source: %s",
               e.what());
    return 0;
  } catch (const std::exception& e) {
    FUZZ_CHECK(false, "not a terrafe::Error: %s", e.what());
  }
  const std::string yaml = terrafe::control::ToYaml(config);
  try {
    const auto again = terrafe::control::ParseControllerConfig(yaml, "round-trip");
    FUZZ_CHECK(terrafe::control::ToYaml(again) == yaml, "ToYaml -> Parse -> ToYaml changed the config:\n%s",
               yaml.c_str());
  } catch (const std::exception& e) {
    FUZZ_CHECK(false, "the effective config does not read back: %s\n%s", e.what(), yaml.c_str());
  }
  return 0;
}
