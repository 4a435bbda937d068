#include "terrafe/bench/rollout_engine_benchmark.h"
#include "terrafe/core/statistics.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <ctime>

#include "terrafe/core/rng.h"

namespace terrafe::control {


models::BasisSet RandomBasisSet(const models::ModelConfig& config, std::uint64_t seed) {
  Rng rng(seed);
  std::vector<models::MlpWeights> nets;
  std::vector<int> widths = config.hidden;
  widths.push_back(models::ModelConfig::kOutputDim);
  for (int j = 0; j < config.num_bases; ++j) {
    models::MlpWeights mlp;
    mlp.activation = config.activation;
    int in = models::ModelConfig::kInputDim;
    for (int width : widths) {
      const double bound = 1.0 / std::sqrt(static_cast<double>(in));
      models::DenseLayer layer;
      layer.weight.resize(width, in);
      layer.bias.resize(width);
      for (int r = 0; r < width; ++r) {
        for (int c = 0; c < in; ++c) layer.weight(r, c) = static_cast<float>(rng.Uniform(-bound, bound));
        layer.bias[r] = static_cast<float>(rng.Uniform(-bound, bound));
      }
      mlp.layers.push_back(std::move(layer));
      in = width;
    }
    nets.push_back(std::move(mlp));
  }
  return models::BasisSet(config, std::move(nets));
}

std::vector<float> RandomControlSequences(int samples, int horizon, std::uint64_t seed) {
  Rng rng(seed);
  std::vector<float> u(static_cast<std::size_t>(samples) * static_cast<std::size_t>(horizon) * 2);
  for (std::size_t i = 0; i < u.size(); i += 2) {
    u[i] = static_cast<float>(rng.Uniform(0.0, 4.0));
    u[i + 1] = static_cast<float>(rng.Uniform(-1.0, 1.0));
  }
  return u;
}

double ProcessCpuMs() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) * 1e3 + static_cast<double>(ts.tv_nsec) * 1e-6;
}

void Summarize(RolloutTiming& timing) {
  if (timing.ms.empty()) return;
  timing.median_cpu_ms = Median(timing.cpu_ms);
  std::vector<double> sorted = timing.ms;
  std::sort(sorted.begin(), sorted.end());
  timing.median_ms = MedianOfSorted(sorted);
  timing.min_ms = sorted.front();
  timing.gflop_per_s = timing.median_ms > 0.0 ? timing.gflop / (timing.median_ms * 1e-3) : 0.0;
}

RolloutTiming TimeEngineRollouts(NeuralRolloutEngine& engine, const StateArray& x0, const std::vector<float>& controls,
                                 int samples, int horizon, float dt, int repetitions) {
  RolloutTiming timing;
  timing.label = "engine " + ToString(engine.options().precision);
  timing.gflop = engine.MatmulFlops(samples, horizon) * 1e-9;
  std::vector<float> states(static_cast<std::size_t>(samples) * static_cast<std::size_t>(horizon + 1) * 6);
  engine.Rollout(x0, controls, samples, horizon, dt, states);  // warm-up
  for (int r = 0; r < repetitions; ++r) {
    const double cpu = ProcessCpuMs();
    const auto start = std::chrono::steady_clock::now();
    engine.Rollout(x0, controls, samples, horizon, dt, states);
    timing.ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count());
    timing.cpu_ms.push_back(ProcessCpuMs() - cpu);
  }
  timing.implementation = engine.implementation_info();
  Summarize(timing);
  return timing;
}

std::string FormatTiming(const RolloutTiming& timing) {
  char line[256];
  std::snprintf(line, sizeof(line),
                "%-22s median %8.1f ms  min %8.1f ms  cpu %8.1f ms  %7.1f GFLOP/s  %6.2f rollout batches/s",
                timing.label.c_str(), timing.median_ms, timing.min_ms, timing.median_cpu_ms, timing.gflop_per_s,
                timing.median_ms > 0 ? 1000.0 / timing.median_ms : 0.0);
  return line;
}

}  // namespace terrafe::control
