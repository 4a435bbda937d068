#pragma once
// Shared helpers for terrafe's tests.

#include <filesystem>
#include <string>

#include <unistd.h>

namespace terrafe::testing {

// A per-process scratch folder under the system temp dir, so that two test runs on
// one machine (e.g. `make test` and `make test-sanitize`) never share files.
inline std::filesystem::path TempRoot() {
  static const std::filesystem::path root = [] {
    auto path = std::filesystem::temp_directory_path() / ("terrafe-tests-" + std::to_string(::getpid()));
    std::filesystem::create_directories(path);
    return path;
  }();
  return root;
}

}  // namespace terrafe::testing
