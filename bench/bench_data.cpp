// Read + preprocess throughput on a real log (rows/s).
#include <benchmark/benchmark.h>

#include <filesystem>

#include "terrafe/data/log_io.h"
#include "terrafe/data/preprocess.h"

namespace {

namespace fs = std::filesystem;

fs::path RealLog(const char* run) {
#ifdef TERRAFE_SHARED_DATA_DIR
  return fs::path(TERRAFE_SHARED_DATA_DIR) / run;
#else
  // bench/CMakeLists.txt does not define the data dir: find it from the source tree.
  return fs::path(__FILE__).parent_path().parent_path().parent_path() / "shared" / "data" / run;
#endif
}

void RunReadAndPreprocess(benchmark::State& state, const char* run) {
  const fs::path dir = RealLog(run);
  if (!fs::exists(dir / "odom.csv")) {
    state.SkipWithError(("real log not found: " + dir.string()).c_str());
    return;
  }
  std::size_t rows = 0;
  for (auto _ : state) {
    const terrafe::DrivingLog log = terrafe::data::ReadDrivingLog(dir);
    auto sets = terrafe::data::BuildTransitionSets(log);
    benchmark::DoNotOptimize(sets.data());
    rows += log.odom.size() + log.commands.size();
  }
  state.counters["rows/s"] = benchmark::Counter(static_cast<double>(rows), benchmark::Counter::kIsRate);
}

void RunReadOnly(benchmark::State& state, const char* run) {
  const fs::path dir = RealLog(run);
  if (!fs::exists(dir / "odom.csv")) {
    state.SkipWithError(("real log not found: " + dir.string()).c_str());
    return;
  }
  std::size_t rows = 0;
  for (auto _ : state) {
    const terrafe::DrivingLog log = terrafe::data::ReadDrivingLog(dir);
    benchmark::DoNotOptimize(log.odom.data());
    rows += log.odom.size() + log.commands.size();
  }
  state.counters["rows/s"] = benchmark::Counter(static_cast<double>(rows), benchmark::Counter::kIsRate);
}

void RunPreprocessOnly(benchmark::State& state, const char* run) {
  const fs::path dir = RealLog(run);
  if (!fs::exists(dir / "odom.csv")) {
    state.SkipWithError(("real log not found: " + dir.string()).c_str());
    return;
  }
  const terrafe::DrivingLog log = terrafe::data::ReadDrivingLog(dir);
  std::size_t rows = 0;
  for (auto _ : state) {
    auto sets = terrafe::data::BuildTransitionSets(log);
    benchmark::DoNotOptimize(sets.data());
    rows += log.odom.size() + log.commands.size();
  }
  state.counters["rows/s"] = benchmark::Counter(static_cast<double>(rows), benchmark::Counter::kIsRate);
}

BENCHMARK_CAPTURE(RunReadAndPreprocess, ice5, "jackal-bluebonnet/ice5")->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(RunReadAndPreprocess, phoenix, "phoenix-warthog/pavement-ice-switching")
    ->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(RunReadOnly, ice5, "jackal-bluebonnet/ice5")->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(RunPreprocessOnly, ice5, "jackal-bluebonnet/ice5")->Unit(benchmark::kMillisecond);

}  // namespace
