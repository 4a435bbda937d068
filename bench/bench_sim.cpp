// Simulator throughput: simulated seconds per wall-clock second, single thread.
//   bench_sim --benchmark_repetitions=3 --benchmark_report_aggregates_only=true

#include <benchmark/benchmark.h>

#include <memory>
#include <vector>

#include "terrafe/core/rng.h"
#include "terrafe/sim/collect.h"
#include "terrafe/sim/simulator.h"

namespace terrafe::sim {
namespace {

// 10 simulated seconds of piecewise-constant random commands at 10 Hz per iteration.
std::vector<Command> RandomCommands() {
  Rng rng(1);
  std::vector<Command> commands;
  Command u;
  for (int k = 0; k < 100; ++k) {
    if (k % 10 == 0) u = {rng.Uniform(0.0, 5.0), rng.Uniform(-1.1, 1.1)};
    commands.push_back(u);
  }
  return commands;
}

void RunDrive(benchmark::State& state, Simulator sim) {
  const std::vector<Command> commands = RandomCommands();
  double simulated = 0.0;
  for (auto _ : state) {
    for (const Command& u : commands) sim.Step(u, 0.1);
    simulated += 10.0;
    benchmark::DoNotOptimize(sim.state());
  }
  state.counters["sim_s_per_wall_s"] = benchmark::Counter(simulated, benchmark::Counter::kIsRate);
  state.counters["physics_steps_per_s"] =
      benchmark::Counter(simulated / sim.physics_dt(), benchmark::Counter::kIsRate);
}

void BM_SimulatePavement(benchmark::State& state) { RunDrive(state, Simulator(SimulatorOptions{}, Pavement())); }
void BM_SimulateIce(benchmark::State& state) { RunDrive(state, Simulator(SimulatorOptions{}, Ice())); }

// Ice with a 60-tree forest and a pavement/ice terrain map (per-wheel lookups, collision
// queries every step); pass-through contacts so the run never gets stuck.
void BM_SimulateForestMap(benchmark::State& state) {
  TerrainMap map("scene0", Pavement());
  map.AddHalfPlane(1.0, 0.0, 10.0, map.AddTerrain("scene1", Ice()));
  ForestOptions forest;
  forest.x_min = -50;
  forest.x_max = 50;
  forest.y_min = -50;
  forest.y_max = 50;
  forest.num_trees = 400;
  SimulatorOptions options;
  options.stop_on_collision = false;
  RunDrive(state, Simulator(options, std::make_shared<const World>(MakeForestWorld(forest, map))));
}

// The whole data-collection path (driver + odometry at 50 Hz) for 60 simulated seconds.
void BM_CollectDrivingLog(benchmark::State& state) {
  CollectOptions options;
  options.duration_s = 60.0;
  double simulated = 0.0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(CollectDrivingLog(options));
    simulated += options.duration_s;
  }
  state.counters["sim_s_per_wall_s"] = benchmark::Counter(simulated, benchmark::Counter::kIsRate);
}

BENCHMARK(BM_SimulatePavement)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_SimulateIce)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_SimulateForestMap)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_CollectDrivingLog)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace
}  // namespace terrafe::sim
