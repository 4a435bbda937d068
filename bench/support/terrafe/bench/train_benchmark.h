#pragma once
// Seconds per training step at the paper's batch for the native engine (fp32 and bf16) and
// the LibTorch trainer, with achieved GFLOP/s and the fraction of this machine's fp32 or
// bf16 peak (`terrafe bench train`).

#include <string>
#include <vector>

namespace terrafe::train {

struct TrainBenchOptions {
  std::vector<std::string> models = {"fe", "node"};  // the paper's FE [8,128,128,6] × 8, NODE [8,362,362,6]
  int functions = 32;
  int example_points = 100;
  int query_points = 1000;
  int repetitions = 5;
  int threads = 0;               // 0: all cores
  int tile_rows = 0;             // native engine points per tile (0: its default)
  bool native_fp32 = true;       // time the native engine's fp32 mode
  bool native_bf16 = true;       // time the native engine's bf16 mode too
  bool libtorch = true;          // time the LibTorch trainer too
  bool libtorch_bf16 = false;    // and its bf16 mode
};

struct TrainBenchRow {
  std::string model;
  std::string engine;            // "native fp32", "native bf16", "libtorch fp32", "libtorch bf16"
  std::vector<double> seconds;   // per timed step, wall
  std::vector<double> cpu_seconds;  // per timed step, CPU time of the process
  double median_s = 0.0;
  double median_cpu_s = 0.0;
  double gflop = 0.0;            // the step's forward + backward matmuls, counted analytically
  double gflop_per_s = 0.0;      // gflop / median_s
};

std::vector<TrainBenchRow> BenchmarkTraining(const TrainBenchOptions& options);

// fp32 peak of the cores this process may use: cores × clock × FLOPs per cycle (two FMA
// pipes of the widest vector unit); `how` receives the formula with its numbers.
double Fp32PeakGflops(int threads, std::string* how);

// bf16 peak from the fp32 one: without AMX, avx512_bf16's vdpbf16ps does 2 bf16 multiply-adds
// per fp32 lane at the FMA rate, 2 × the fp32 peak; 0 without avx512_bf16. With AMX the
// tile units' rate is not modelled and 0 is returned too (`how` says which).
double Bf16PeakGflops(double fp32_peak_gflops, std::string* how);

// Cores the benchmark runs on (threads, capped by the process's affinity; 0: all).
int BenchCores(int threads);

// "of peak" is of the fp32 peak for fp32 rows, of the bf16 peak for bf16 rows ("-" if 0).
std::string FormatTrainBench(const std::vector<TrainBenchRow>& rows, double peak_gflops, double bf16_peak_gflops,
                             int cores);

}  // namespace terrafe::train
