#pragma once
// Timing of whole MPPI iterations (sample, rollout, critics, update), shared by
// `terrafe bench mppi` and bench/bench_mppi.

#include <string>
#include <vector>

#include "terrafe/control/mppi.h"

namespace terrafe::control {

struct MppiBenchResult {
  std::string label;
  int num_samples = 0;
  int horizon = 0;
  std::vector<double> total_ms;  // per timed Step()
  double median_ms = 0.0;
  double median_rollout_ms = 0.0;
  double median_cost_ms = 0.0;   // critics + control cost
  double median_other_ms = 0.0;  // sampling + update
  double gflop = 0.0;            // matmul work of one iteration (0 for non-neural models)
  double gflop_per_s = 0.0;      // gflop / median_ms
};

// Runs one warm-up Step() and `repetitions` timed ones of a single-iteration MPPI with
// the default critics in a small forest scene, from a moving state.
MppiBenchResult BenchmarkMppi(const std::string& label, RolloutModel* model, MppiOptions options, int repetitions,
                              double gflop_per_iteration = 0.0);

std::string FormatMppiBench(const MppiBenchResult& result);

}  // namespace terrafe::control
