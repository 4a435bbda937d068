#include "terrafe/bench/controller_benchmark.h"
#include "terrafe/core/statistics.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numeric>

#include "terrafe/core/body_frame.h"
#include "terrafe/models/batch.h"

namespace terrafe::control {

namespace {

// One step of the plant: the function encoder with coefficients `alpha`.
StateArray PlantStep(const models::BasisSet& bases, const std::vector<double>& alpha, const StateArray& x,
                     const CommandArray& u, double dt) {
  models::ModelBatch b;
  b.states.resize(1, kStateDim);
  b.commands.resize(1, kCommandDim);
  b.dt = Eigen::VectorXd::Constant(1, dt);
  const StateArray s = ModelFrameState(x);
  for (int i = 0; i < kStateDim; ++i) b.states(0, i) = s[static_cast<std::size_t>(i)];
  b.commands(0, 0) = u[kVCmd];
  b.commands(0, 1) = u[kWCmd];
  const auto g = bases.Increments(b);
  StateArray d{};
  for (std::size_t j = 0; j < g.size(); ++j) {
    for (int i = 0; i < kStateDim; ++i) d[static_cast<std::size_t>(i)] += alpha[j] * g[j](0, i);
  }
  return ApplyBodyFrameDelta(x, d);
}

}  // namespace

ControllerBenchResult BenchmarkController(const std::string& label, std::shared_ptr<const models::BasisSet> bases,
                                          const ControllerConfig& config, int steps, int warmup) {
  AdaptiveController controller(bases, config);
  PlanningScene scene;
  scene.waypoints = {{15.0, 5.0, 1.5}, {30.0, -5.0, 1.5}, {45.0, 0.0, 1.5}};
  for (int i = 0; i < 40; ++i) scene.trees.push_back({5.0 + (i % 8) * 5.0, -15.0 + (i / 8) * 7.0, 0.3});
  controller.SetScene(scene);
  // The plant: the same bases with coefficients other than the controller's start.
  const int k = bases->num_bases();
  std::vector<double> alpha(static_cast<std::size_t>(k));
  for (int j = 0; j < k; ++j) alpha[static_cast<std::size_t>(j)] = (1.0 + 0.5 * std::sin(1.7 * j)) / k;
  const double dt = config.mppi.dt_s;
  StateArray x{0.0, 0.0, 0.0, 0.5, 0.0, 0.0};
  ControllerBenchResult r;
  r.label = label;
  r.num_samples = config.mppi.num_samples;
  r.horizon = config.mppi.horizon;
  std::vector<double> plan, rollout;
  for (int step = 0; step < warmup + std::max(1, steps); ++step) {
    const ControllerStepInfo& info = controller.Step({x, 0}, step * dt);
    if (step >= warmup) {
      r.step_ms.push_back(info.timings.total_ms);
      r.adapt_ms.push_back(info.timings.adapt_ms);
      plan.push_back(info.timings.plan_ms);
      rollout.push_back(info.mppi.timings.rollout_ms);
    }
    x = PlantStep(*bases, alpha, x, info.command, dt);
  }
  r.median_ms = Median(r.step_ms);
  r.p99_ms = Quantile(r.step_ms, 0.99);
  r.median_plan_ms = Median(plan);
  r.median_rollout_ms = Median(rollout);
  r.median_adapt_ms = Median(r.adapt_ms);
  const double total = std::accumulate(r.step_ms.begin(), r.step_ms.end(), 0.0);
  const double adapt = std::accumulate(r.adapt_ms.begin(), r.adapt_ms.end(), 0.0);
  r.adapt_share = total > 0 ? adapt / total : 0.0;
  return r;
}

std::string FormatControllerBench(const ControllerBenchResult& r) {
  char buffer[384];
  std::snprintf(buffer, sizeof(buffer),
                "%-10s K=%d T=%d: Step median %.2f ms, p99 %.2f ms over %zu steps (plan %.2f, rollout %.2f, "
                "adaptation %.3f ms = %.2f %% of the step time)",
                r.label.c_str(), r.num_samples, r.horizon, r.median_ms, r.p99_ms, r.step_ms.size(), r.median_plan_ms,
                r.median_rollout_ms, r.median_adapt_ms, 100.0 * r.adapt_share);
  return buffer;
}

}  // namespace terrafe::control
