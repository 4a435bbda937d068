// One MPPI iteration (sample, rollout, critics, update) per model, and each critic alone.
// Paper size: K = 1000, T = 100; the learned model is random weights of [8,128,128,6], k = 8.
#include <benchmark/benchmark.h>

#include <vector>

#include "terrafe/bench/mppi_benchmark.h"
#include "terrafe/control/rollout_engine.h"
#include "terrafe/bench/rollout_engine_benchmark.h"
#include "terrafe/control/rollout_models.h"

namespace terrafe::control {
namespace {

PlanningScene BenchScene() {
  PlanningScene scene;
  scene.waypoints = {{15.0, 5.0, 1.5}, {30.0, -5.0, 1.5}, {45.0, 0.0, 1.5}};
  for (int i = 0; i < 40; ++i) scene.trees.push_back({5.0 + (i % 8) * 5.0, -15.0 + (i / 8) * 7.0, 0.3});
  return scene;
}

void RunMppi(benchmark::State& state, RolloutModel* model, double gflop) {
  MppiOptions options;
  options.num_samples = static_cast<int>(state.range(0));
  options.horizon = static_cast<int>(state.range(1));
  Mppi mppi(options, model, CriticSet::FromJson(CriticSet::DefaultConfig()));
  mppi.SetScene(BenchScene());
  mppi.Reset({1.0, 0.0});
  const StateArray x{0.0, 0.0, 0.0, 1.0, 0.0, 0.0};
  mppi.Step(x);
  for (auto _ : state) benchmark::DoNotOptimize(mppi.Step(x));
  if (gflop > 0) state.counters["GFLOP/s"] = benchmark::Counter(gflop * 1e9, benchmark::Counter::kIsIterationInvariantRate);
}

void BM_MppiUnicycle(benchmark::State& state) {
  UnicycleRollout model;
  RunMppi(state, &model, 0.0);
}
BENCHMARK(BM_MppiUnicycle)->Args({1000, 100})->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_MppiEngine(benchmark::State& state) {
  const models::BasisSet bases = RandomBasisSet(models::ModelConfig::PaperFunctionEncoder(), 1);
  RolloutEngineOptions eo;
  eo.precision = state.range(2) == 0 ? Precision::kFp32 : Precision::kBf16;
  eo.max_samples = static_cast<int>(state.range(0));
  NeuralRolloutEngine engine(bases, eo);
  engine.SetCoefficients(std::vector<double>(8, 0.125));
  state.SetLabel(state.range(2) == 0 ? "fp32" : "bf16");
  RunMppi(state, &engine, engine.MatmulFlops(static_cast<int>(state.range(0)), static_cast<int>(state.range(1))) * 1e-9);
}
BENCHMARK(BM_MppiEngine)->Args({1000, 100, 0})->Args({1000, 100, 1})->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(3);

void BM_Critic(benchmark::State& state, const char* name) {
  const int k = 1000, t = 100;
  std::vector<float> controls(static_cast<std::size_t>(k) * t * 2, 1.0f), states(static_cast<std::size_t>(k) * (t + 1) * 6);
  UnicycleRollout model;
  model.Rollout({0, 0, 0, 1, 0, 0}, controls, k, t, 0.1f, states);
  std::vector<float> costs(k);
  auto critic = MakeCritic(name);
  critic->Initialize(nlohmann::json::object());
  critic->SetScene(BenchScene());
  CriticData data{states, controls, costs, k, t, 0.1f, {1.0, 0.0}, 0};
  for (auto _ : state) {
    critic->Score(data);
    benchmark::DoNotOptimize(costs.data());
  }
}
BENCHMARK_CAPTURE(BM_Critic, goal, "goal")->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Critic, waypoint_progress, "waypoint_progress")->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Critic, tree_clearance, "tree_clearance")->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Critic, speed, "speed")->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Critic, limits, "limits")->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Critic, smoothness, "smoothness")->Unit(benchmark::kMicrosecond);

}  // namespace
}  // namespace terrafe::control
