#pragma once
// Timing of NeuralRolloutEngine rollouts, shared by `terrafe bench rollout` and
// bench/bench_rollout_engine (which adds the LibTorch-eager baseline).

#include <cstdint>
#include <string>
#include <vector>

#include "terrafe/control/rollout_engine.h"
#include "terrafe/models/basis_set.h"

namespace terrafe::control {

struct RolloutTiming {
  std::string label;           // e.g. "engine fp32"
  std::vector<double> ms;      // one per repetition, wall clock
  std::vector<double> cpu_ms;  // one per repetition, CPU time of the whole process
  double median_ms = 0.0;
  double min_ms = 0.0;
  double median_cpu_ms = 0.0;  // on shared cores, CPU time / threads estimates unloaded wall time
  double gflop = 0.0;          // matmul work of one rollout batch
  double gflop_per_s = 0.0;    // at the median
  std::string implementation;  // oneDNN implementations, for the engine
};

// Random weights with the given architecture (U(-1/√in, 1/√in) like nn.Linear), for
// timing when no checkpoint is given.
models::BasisSet RandomBasisSet(const models::ModelConfig& config, std::uint64_t seed);

// Random [K][T][2] command sequences in the robot's range (v in [0, 4], w in [-1, 1]).
std::vector<float> RandomControlSequences(int samples, int horizon, std::uint64_t seed);

// Times `repetitions` rollouts of `engine` (after one warm-up call).
RolloutTiming TimeEngineRollouts(NeuralRolloutEngine& engine, const StateArray& x0, const std::vector<float>& controls,
                                 int samples, int horizon, float dt, int repetitions);

// CPU time consumed by this process so far (all threads), ms.
double ProcessCpuMs();

// Median and minimum of ms, GFLOP/s from gflop.
void Summarize(RolloutTiming& timing);

// One line: label, median/min wall ms, median CPU ms, GFLOP/s, rollouts per second.
std::string FormatTiming(const RolloutTiming& timing);

}  // namespace terrafe::control
