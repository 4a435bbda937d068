#pragma once
// Latency of whole AdaptiveController::Step() calls (adaptation + recovery check + MPPI),
// shared by `terrafe bench controller`: a function encoder adapted online while it drives
// through a small forest, the plant being the model itself with other coefficients.

#include <memory>
#include <string>
#include <vector>

#include "terrafe/control/adaptive_controller.h"
#include "terrafe/models/basis_set.h"

namespace terrafe::control {

struct ControllerBenchResult {
  std::string label;
  int num_samples = 0;
  int horizon = 0;
  std::vector<double> step_ms;   // per timed Step(), wall clock
  std::vector<double> adapt_ms;  // its adaptation part
  double median_ms = 0.0;
  double p99_ms = 0.0;           // nearest-rank 99th percentile
  double median_plan_ms = 0.0;
  double median_rollout_ms = 0.0;
  double median_adapt_ms = 0.0;
  double adapt_share = 0.0;      // Σ adapt / Σ step over the timed steps
};

// Runs `warmup` untimed and `steps` timed control periods of a controller built from
// `bases` and `config` (config.mppi sets K and T).
ControllerBenchResult BenchmarkController(const std::string& label, std::shared_ptr<const models::BasisSet> bases,
                                          const ControllerConfig& config, int steps, int warmup = 3);

// One line: label, K×T, median and p99 ms per step, plan/rollout/adaptation, adaptation share.
std::string FormatControllerBench(const ControllerBenchResult& result);

}  // namespace terrafe::control
