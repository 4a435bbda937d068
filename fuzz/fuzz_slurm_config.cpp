// libFuzzer harness: the Slurm configuration of `reproduce --executor slurm
// --slurm-config FILE.yaml` (experiments/job_graph.h, LoadSlurmOptions), whose values
// become lines of the bash script that sbatch runs (SlurmScript).
//
// Properties checked beyond "no crash, no sanitizer report":
//  - a bad file is rejected with terrafe::Error (InputError, IoError), never another
//    exception (a yaml-cpp one above all);
//  - for an accepted file, the script of every job kind is written without an error and
//    has exactly the lines the options imply: the #SBATCH header (one line per option,
//    each starting "#SBATCH "), then the fixed body. No value adds a line, a control
//    character or a quote to the script.

#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "fuzz_check.h"
#include "terrafe/core/error.h"
#include "terrafe/experiments/job_graph.h"

namespace fs = std::filesystem;
using namespace terrafe;

namespace {

const fs::path& File() {
  static const fs::path file = [] {
    const fs::path dir = fs::temp_directory_path() / ("terrafe-fuzz-slurm-" + std::to_string(getpid()));
    fs::create_directories(dir);
    return dir / "slurm.yaml";
  }();
  return file;
}

std::vector<std::string> Lines(const std::string& text) {
  std::vector<std::string> lines;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);) lines.push_back(line);
  return lines;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* bytes, std::size_t size) {
  {
    std::ofstream out(File(), std::ios::binary | std::ios::trunc);
    out.write(reinterpret_cast<const char*>(bytes), static_cast<std::streamsize>(size));
  }
  experiments::SlurmOptions options;
  try {
    options = experiments::LoadSlurmOptions(File());
  } catch (const Error&) {
    return 0;  // a clean rejection
  }
  experiments::GraphJob job;
  job.id = "train-fe-seed0";
  job.kind = "train";
  job.argv = {"terrafe", "train", "--out", "/out/train-fe-seed0"};
  job.log = "/out/jobs/train-fe-seed0/log.txt";
  std::vector<std::string> kinds = {"train", "no-such-kind"};
  for (const auto& [kind, resources] : options.kinds) kinds.push_back(kind);
  const std::size_t header =
      9 + !options.partition.empty() + !options.account.empty() + !options.qos.empty() + options.extra.size();
  for (const auto& kind : kinds) {
    const std::string script = experiments::SlurmScript(kind, {&job}, "/out", options, 0);
    for (const char c : script) {
      FUZZ_CHECK(c == '\n' || (static_cast<unsigned char>(c) >= ' ' && c != 0x7f), "control character %d in the script",
                 static_cast<int>(c));
    }
    const auto lines = Lines(script);
    // #!/bin/bash, the comment, 7 fixed #SBATCH lines plus one per option; then 8 lines.
    FUZZ_CHECK(lines.size() == header + 8, "%zu lines, expected %zu:\n%s", lines.size(), header + 8, script.c_str());
    for (std::size_t i = 2; i < header; ++i) {
      FUZZ_CHECK(lines[i].rfind("#SBATCH --", 0) == 0, "header line %zu is not an #SBATCH option: %s", i,
                 lines[i].c_str());
      FUZZ_CHECK(lines[i].find_first_of(" \t'\"", 8) == std::string::npos, "header line %zu: %s", i, lines[i].c_str());
    }
    FUZZ_CHECK(lines[header] == "set -euo pipefail", "body starts with: %s", lines[header].c_str());
  }
  return 0;
}
