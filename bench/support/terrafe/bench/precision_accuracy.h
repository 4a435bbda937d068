#pragma once
// How far the rollout engine's reduced precisions (bf16, int8) drift from fp32 on one
// model: one-step relative error of dx and position error after 1, 5, 10 s over many
// MPPI-like command sequences. Shared by `terrafe bench accuracy`.

#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "terrafe/control/rollout_engine.h"
#include "terrafe/models/basis_set.h"

namespace terrafe::control {

struct PrecisionAccuracyOptions {
  int samples = 1000;  // command sequences K
  int horizon = 100;   // steps T
  float dt = 0.1f;     // s
  std::uint64_t seed = 1;
  std::vector<double> at_s = {1.0, 5.0, 10.0};  // report times, s (<= horizon · dt)
  int num_threads = 0;
};

struct PrecisionAccuracy {
  Precision precision = Precision::kFp32;
  // ||dx − dx_fp32|| / ||dx_fp32|| over one step from states the fp32 rollouts visit.
  double one_step_relative = 0.0;
  std::vector<double> at_s;         // as requested
  std::vector<double> median_m;     // position error vs fp32 at each time, over samples
  std::vector<double> p95_m;
  std::vector<double> max_m;
  std::vector<double> mean_path_m;  // fp32 path length up to each time (for scale)
  std::string implementation;
};

// MPPI-like commands: per sample a nominal (v ∈ U[0, 2.5] m/s, w ∈ U[-1, 1] rad/s) plus
// N(0, 0.5²) noise per step (MPPI's default noise), clipped to MPPI's bounds
// (v ∈ [-1, 3], |w| <= 1.5); x0 = (0, 0, 0, 1 m/s, 0, 0); α as given (empty: 1/k).
// Returns fp32 first (zero errors), then each other precision in `precisions`.
std::vector<PrecisionAccuracy> MeasurePrecisionAccuracy(const models::BasisSet& bases, std::span<const double> alpha,
                                                        const std::vector<Precision>& precisions,
                                                        const PrecisionAccuracyOptions& options);

// A Markdown table: precision, one-step error, then median / p95 / max position error at
// each time.
std::string FormatPrecisionAccuracy(const std::vector<PrecisionAccuracy>& results);

}  // namespace terrafe::control
