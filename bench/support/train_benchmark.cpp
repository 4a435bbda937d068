#include "terrafe/bench/train_benchmark.h"

#include <sched.h>

#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <ctime>
#include <fstream>
#include <sstream>
#include <thread>

#include "terrafe/core/statistics.h"
#include "terrafe/models/model_config.h"
#include "terrafe/train/step_timing.h"

namespace terrafe::train {
namespace {

int UsableCores() {
  cpu_set_t set;
  CPU_ZERO(&set);
  if (sched_getaffinity(0, sizeof(set), &set) == 0) return std::max(1, CPU_COUNT(&set));
  return std::max(1u, std::thread::hardware_concurrency());
}

double ThreadCpuSeconds() {
  timespec t{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

// The core clock while this thread runs, in GHz: a chain of dependent 64-bit multiplies
// (3 cycles each on current x86 cores) over thread CPU time, so time the thread spends
// descheduled on a loaded machine does not count. 0 off x86-64.
double MeasuredClockGhz() {
#if defined(__x86_64__)
  constexpr long kIterations = 2000000;
  constexpr int kMultipliesPerIteration = 20;
  std::uint64_t x = 3;
  double best = 0.0;
  for (int trial = 0; trial < 3; ++trial) {
    const double start = ThreadCpuSeconds();
    for (long i = 0; i < kIterations; ++i) {
      asm volatile(
          "imul %0, %0\n\timul %0, %0\n\timul %0, %0\n\timul %0, %0\n\timul %0, %0\n\t"
          "imul %0, %0\n\timul %0, %0\n\timul %0, %0\n\timul %0, %0\n\timul %0, %0\n\t"
          "imul %0, %0\n\timul %0, %0\n\timul %0, %0\n\timul %0, %0\n\timul %0, %0\n\t"
          "imul %0, %0\n\timul %0, %0\n\timul %0, %0\n\timul %0, %0\n\timul %0, %0"
          : "+r"(x));
    }
    const double seconds = ThreadCpuSeconds() - start;
    if (seconds > 0) best = std::max(best, 3.0 * kMultipliesPerIteration * kIterations / seconds * 1e-9);
  }
  return best;
#else
  return 0.0;
#endif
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
    std::vector<Variant> variants;
    if (bench.native_fp32) variants.push_back({"native fp32", TrainEngine::kNative, false});
    if (bench.native_bf16) variants.push_back({"native bf16", TrainEngine::kNative, true});
    if (bench.libtorch) variants.push_back({"libtorch fp32", TrainEngine::kLibTorch, false});
    if (bench.libtorch && bench.libtorch_bf16) variants.push_back({"libtorch bf16", TrainEngine::kLibTorch, true});
    for (const auto& variant : variants) {
      options.engine = variant.engine;
      options.bf16_matmuls = variant.bf16;
      TrainBenchRow row;
      row.model = model;
      row.engine = variant.name;
      StepTimes times;
      try {
        times = TimeTrainingSteps(options, bench.repetitions, bench.tile_rows);
      } catch (const TrainingError& error) {
        // The native bf16 mode on a CPU where oneDNN has only reference bf16 kernels.
        if (!(variant.engine == TrainEngine::kNative && variant.bf16)) throw;
        std::fprintf(stderr, "%s %s: skipped (%s)\n", model.c_str(), variant.name, error.what());
        continue;
      }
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

int BenchCores(int threads) { return threads > 0 ? std::min(threads, UsableCores()) : UsableCores(); }

double Fp32PeakGflops(int threads, std::string* how) {
  const int cores = BenchCores(threads);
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
  // The clock a core actually runs at (boost) when it can be measured, else the nominal one.
  const double measured = MeasuredClockGhz();
  const double ghz = measured > 0 ? measured : mhz * 1e-3;
  const double peak = cores * ghz * per_cycle;
  if (how != nullptr) {
    std::ostringstream out;
    out.precision(3);
    out << cores << " cores x " << ghz << " GHz (measured: dependent imul chain; /proc/cpuinfo says " << mhz * 1e-3
        << ") x " << per_cycle << " FLOP/cycle (2 FMA pipes x " << lanes << " fp32 lanes" << (avx512 ? ", AVX-512" : "")
        << " x 2) = " << peak << " GFLOP/s";
    *how = out.str();
  }
  return peak;
}

double Bf16PeakGflops(double fp32_peak_gflops, std::string* how) {
  bool avx512_bf16 = false, amx = false;
  std::ifstream cpuinfo("/proc/cpuinfo");
  for (std::string line; std::getline(cpuinfo, line);) {
    if (line.rfind("flags", 0) == 0) {
      avx512_bf16 = line.find(" avx512_bf16") != std::string::npos;
      amx = line.find(" amx_bf16") != std::string::npos;
      break;
    }
  }
  std::ostringstream out;
  out.precision(3);
  double peak = 0.0;
  if (amx) {
    out << "AMX: the tile units' bf16 rate is not modelled (no bf16 fraction of peak)";
  } else if (avx512_bf16) {
    peak = 2.0 * fp32_peak_gflops;
    out << "no AMX; avx512_bf16 vdpbf16ps: 2 bf16 multiply-adds per fp32 lane at the FMA rate = 2 x fp32 peak = "
        << peak << " GFLOP/s";
  } else {
    out << "no avx512_bf16 (no bf16 fraction of peak)";
  }
  if (how != nullptr) *how = out.str();
  return peak;
}

std::string FormatTrainBench(const std::vector<TrainBenchRow>& rows, double peak_gflops, double bf16_peak_gflops,
                             int cores) {
  std::ostringstream out;
  char line[320];
  std::snprintf(line, sizeof(line), "%-5s %-14s %8s %8s %7s %8s %8s %9s %8s %9s %9s\n", "model", "engine", "wall s",
                "CPU s", "GFLOP", "GFLOP/s", "of peak", "GFLOP/cs", "of core", "vs torch", "(CPU)");
  out << line;
  for (const auto& row : rows) {
    double torch_s = 0.0, torch_cpu = 0.0;
    for (const auto& other : rows) {
      if (other.model == row.model && other.engine == "libtorch fp32") {
        torch_s = other.median_s;
        torch_cpu = other.median_cpu_s;
      }
    }
    char speedup[32] = "-", speedup_cpu[32] = "-";
    if (torch_s > 0.0) std::snprintf(speedup, sizeof(speedup), "%.2fx", torch_s / row.median_s);
    if (torch_cpu > 0.0) std::snprintf(speedup_cpu, sizeof(speedup_cpu), "%.2fx", torch_cpu / row.median_cpu_s);
    const double per_cpu_s = row.gflop / row.median_cpu_s;
    const double peak = row.engine.find("bf16") != std::string::npos ? bf16_peak_gflops : peak_gflops;
    char of_peak[32] = "-", of_core[32] = "-";
    if (peak > 0.0) {
      std::snprintf(of_peak, sizeof(of_peak), "%.1f%%", 100.0 * row.gflop_per_s / peak);
      std::snprintf(of_core, sizeof(of_core), "%.1f%%", 100.0 * per_cpu_s / (peak / cores));
    }
    std::snprintf(line, sizeof(line), "%-5s %-14s %8.3f %8.3f %7.1f %8.1f %8s %9.1f %8s %9s %9s\n",
                  row.model.c_str(), row.engine.c_str(), row.median_s, row.median_cpu_s, row.gflop, row.gflop_per_s,
                  of_peak, per_cpu_s, of_core, speedup, speedup_cpu);
    out << line;
  }
  out << "GFLOP/s, of peak: per wall second, of the " << cores << "-core peak (bf16 rows: the bf16 peak); GFLOP/cs, of core: per CPU second "
      << "(all threads), of one core's peak (the efficiency of the cycles the process got, steadier under load)\n";
  return out.str();
}

}  // namespace terrafe::train
