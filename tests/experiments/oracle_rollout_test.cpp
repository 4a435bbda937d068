#include "terrafe/experiments/oracle_rollout.h"

#include <cmath>
#include <memory>
#include <stdexcept>
#include <vector>

#include <gtest/gtest.h>

#include "../control/rollout_engine_test_util.h"

#include "terrafe/core/rng.h"
#include "terrafe/sim/terrain.h"

namespace terrafe::experiments {
namespace {

TEST(OracleRollout, MatchesTheSimulator) {
  sim::Simulator simulator(sim::SimulatorOptions{}, sim::SceneTerrain("scene1"), "ice");
  simulator.Reset(State{0, 0, 0.3, 0, 0, 0});
  simulator.Step(Command{1.5, 0.2}, 1.0);  // moving, with wheel states away from rolling
  OracleRollout oracle(simulator, 2);
  oracle.SetVehicleState(simulator.vehicle_state());
  Rng rng(3);
  const int k = 3, t = 10;
  const auto u = control::test::StepwiseRandomControls(rng, k, t);
  std::vector<float> states(k * (t + 1) * 6);
  oracle.Rollout(simulator.state().ToArray(), u, k, t, 0.1f, states);
  for (int s = 0; s < k; ++s) {
    sim::Simulator copy = simulator;
    for (int i = 0; i < t; ++i) {
      copy.Step(Command{u[(s * t + i) * 2], u[(s * t + i) * 2 + 1]}, 0.1);
      const StateArray x = copy.state().ToArray();
      for (int c = 0; c < 6; ++c) EXPECT_NEAR(states[(s * (t + 1) + i + 1) * 6 + c], x[c], 1e-4 * (1 + std::abs(x[c])));
    }
  }
}

TEST(OracleRollout, SharedPoolGivesTheSameRolloutsAndNullIsRejected) {
  sim::Simulator simulator(sim::SimulatorOptions{}, sim::SceneTerrain("scene3"), "s3");
  simulator.Reset(State{0, 0, 0.0, 0, 0, 0});
  simulator.Step(Command{1.0, -0.3}, 0.5);
  Rng rng(5);
  const int k = 5, t = 6;
  const auto u = control::test::StepwiseRandomControls(rng, k, t);
  auto run = [&](OracleRollout& oracle) {
    oracle.SetVehicleState(simulator.vehicle_state());
    std::vector<float> states(k * (t + 1) * 6);
    oracle.Rollout(simulator.state().ToArray(), u, k, t, 0.1f, states);
    return states;
  };
  OracleRollout own(simulator, 2);
  OracleRollout shared(simulator, std::make_shared<ThreadPool>(2));
  EXPECT_EQ(run(shared), run(own));
  EXPECT_THROW(OracleRollout(simulator, std::shared_ptr<ThreadPool>()), std::invalid_argument);
}

}  // namespace
}  // namespace terrafe::experiments
