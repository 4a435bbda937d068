#include "terrafe/bench/train_benchmark.h"

#include <sched.h>

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <thread>

#include "terrafe/models/model_config.h"
#include "terrafe/train/step_timing.h"

namespace terrafe::train {
namespace {

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 == 1 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

int UsableCores() {
  cpu_set_t set;
  CPU_ZERO(&set);
  if (sched_getaffinity(0, sizeof(set), &set) == 0) return std::max(1, CPU_COUNT(&set));
  return std::max(1u, std::thread::hardware_concurrency());
}

}  // namespace

std::vector<TrainBenchRow> BenchmarkTraining(const TrainBenchOptions& bench) {
  std::vector<TrainBenchRow> rows;
  for (const auto& model : bench.models) {
    TrainerOptions options;
    options.model = model == "node" ? models::ModelConfig::PaperNeuralOde() : models::ModelConfig::PaperFunctionEncoder();
    options.functions_per_batch = bench.functions;
    options.example_points = bench.example_points;
    options.query_points = bench.query_points;
    options.num_threads = bench.threads;
    options.seed = 1;
    struct Variant {
      const char* name;
      TrainEngine engine;
      bool bf16;
    };
    std::vector<Variant> variants{{"native fp32", TrainEngine::kNative, false}};
    if (bench.libtorch) variants.push_back({"libtorch fp32", TrainEngine::kLibTorch, false});
    if (bench.libtorch && bench.libtorch_bf16) variants.push_back({"libtorch bf16", TrainEngine::kLibTorch, true});
    for (const auto& variant : variants) {
      options.engine = variant.engine;
      options.bf16_matmuls = variant.bf16;
      TrainBenchRow row;
      row.model = model;
      row.engine = variant.name;
      const auto times = TimeTrainingSteps(options, bench.repetitions);
      row.seconds = times.wall_s;
      row.cpu_seconds = times.cpu_s;
      row.median_s = Median(row.seconds);
      row.median_cpu_s = Median(row.cpu_seconds);
      row.gflop = TrainingStepFlops(options) * 1e-9;
      row.gflop_per_s = row.gflop / row.median_s;
      rows.push_back(row);
    }
  }
  return rows;
}

double Fp32PeakGflops(int threads, std::string* how) {
  const int cores = threads > 0 ? std::min(threads, UsableCores()) : UsableCores();
  double mhz = 0.0;
  bool avx512 = false, avx2 = false;
  std::ifstream cpuinfo("/proc/cpuinfo");
  for (std::string line; std::getline(cpuinfo, line);) {
    if (mhz == 0.0 && line.rfind("cpu MHz", 0) == 0) mhz = std::stod(line.substr(line.find(':') + 1));
    if (line.rfind("flags", 0) == 0) {
      avx512 = line.find(" avx512f") != std::string::npos;
      avx2 = line.find(" fma") != std::string::npos;
    }
  }
  // Two FMA pipes: 2 × (16 | 8 | 1 lanes) × 2 FLOPs per FMA.
  const int lanes = avx512 ? 16 : (avx2 ? 8 : 1);
  const double per_cycle = 2.0 * lanes * 2.0;
  const double peak = cores * mhz * 1e-3 * per_cycle;
  if (how != nullptr) {
    std::ostringstream out;
    out << cores << " cores x " << mhz * 1e-3 << " GHz (/proc/cpuinfo) x " << per_cycle
        << " FLOP/cycle (2 FMA pipes x " << lanes << " fp32 lanes" << (avx512 ? ", AVX-512" : "") << " x 2) = " << peak
        << " GFLOP/s";
    *how = out.str();
  }
  return peak;
}

std::string FormatTrainBench(const std::vector<TrainBenchRow>& rows, double peak_gflops) {
  std::ostringstream out;
  char line[256];
  std::snprintf(line, sizeof(line), "%-5s %-14s %10s %10s %8s %9s %9s %9s\n", "model", "engine", "wall s", "CPU s",
                "GFLOP", "GFLOP/s", "of peak", "vs torch");
  out << line;
  for (const auto& row : rows) {
    double torch_s = 0.0;
    for (const auto& other : rows) {
      if (other.model == row.model && other.engine == "libtorch fp32") torch_s = other.median_s;
    }
    char speedup[32] = "-";
    if (torch_s > 0.0) std::snprintf(speedup, sizeof(speedup), "%.2fx", torch_s / row.median_s);
    std::snprintf(line, sizeof(line), "%-5s %-14s %10.4f %10.4f %8.1f %9.1f %8.1f%% %9s\n", row.model.c_str(),
                  row.engine.c_str(), row.median_s, row.median_cpu_s, row.gflop, row.gflop_per_s,
                  100.0 * row.gflop_per_s / peak_gflops, speedup);
    out << line;
  }
  return out.str();
}

}  // namespace terrafe::train
