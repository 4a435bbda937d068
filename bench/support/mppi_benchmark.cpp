#include "terrafe/bench/mppi_benchmark.h"
#include "terrafe/core/statistics.h"

#include <algorithm>
#include <cstdio>

namespace terrafe::control {

MppiBenchResult BenchmarkMppi(const std::string& label, RolloutModel* model, MppiOptions options, int repetitions,
                              double gflop_per_iteration) {
  options.num_iterations = 1;
  Mppi mppi(options, model, CriticSet::FromJson(CriticSet::DefaultConfig()));
  PlanningScene scene;
  scene.waypoints = {{15.0, 5.0, 1.5}, {30.0, -5.0, 1.5}, {45.0, 0.0, 1.5}};
  for (int i = 0; i < 40; ++i) scene.trees.push_back({5.0 + (i % 8) * 5.0, -15.0 + (i / 8) * 7.0, 0.3});
  mppi.SetScene(scene);
  mppi.Reset({1.0, 0.0});
  const StateArray x{0.0, 0.0, 0.0, 1.0, 0.0, 0.0};
  mppi.Step(x);
  MppiBenchResult r;
  r.label = label;
  r.num_samples = options.num_samples;
  r.horizon = options.horizon;
  std::vector<double> rollout, cost, other;
  for (int i = 0; i < std::max(1, repetitions); ++i) {
    const MppiStepInfo info = mppi.Step(x);
    r.total_ms.push_back(info.timings.total_ms);
    rollout.push_back(info.timings.rollout_ms);
    cost.push_back(info.timings.cost_ms);
    other.push_back(info.timings.sample_ms + info.timings.update_ms);
  }
  r.median_ms = Median(r.total_ms);
  r.median_rollout_ms = Median(rollout);
  r.median_cost_ms = Median(cost);
  r.median_other_ms = Median(other);
  r.gflop = gflop_per_iteration;
  r.gflop_per_s = r.median_ms > 0 ? gflop_per_iteration / (r.median_ms * 1e-3) : 0.0;
  return r;
}

std::string FormatMppiBench(const MppiBenchResult& r) {
  char buffer[320];
  std::snprintf(buffer, sizeof(buffer),
                "%-14s K=%d T=%d: median %.1f ms/iteration (rollout %.1f, critics %.1f, sample+update %.1f), "
                "%.1f it/s%s",
                r.label.c_str(), r.num_samples, r.horizon, r.median_ms, r.median_rollout_ms, r.median_cost_ms,
                r.median_other_ms, r.median_ms > 0 ? 1000.0 / r.median_ms : 0.0, "");
  std::string out = buffer;
  if (r.gflop > 0) {
    std::snprintf(buffer, sizeof(buffer), ", %.1f GFLOP -> %.0f GFLOP/s", r.gflop, r.gflop_per_s);
    out += buffer;
  }
  return out;
}

}  // namespace terrafe::control
