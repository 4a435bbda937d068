#include "terrafe/sim/simulator.h"

#include <gtest/gtest.h>

#include <cmath>
#include <memory>

#include "terrafe/core/error.h"
#include "terrafe/core/rng.h"

namespace terrafe::sim {
namespace {

// Drives a fixed pseudo-random command sequence for `seconds`.
void DriveRandom(Simulator& sim, std::uint64_t seed, double seconds) {
  Rng rng(seed);
  for (double t = 0; t < seconds; t += 0.5) sim.Step({rng.Uniform(-2, 5), rng.Uniform(-1.5, 1.5)}, 0.5);
}

TEST(Simulator, DeterministicAndCopyable) {
  Simulator a(SimulatorOptions{}, SceneTerrain("scene2"), "scene2");
  Simulator b(SimulatorOptions{}, SceneTerrain("scene2"), "scene2");
  DriveRandom(a, 9, 60);
  Simulator copy = a;  // a snapshot that evolves independently
  DriveRandom(b, 9, 60);
  EXPECT_EQ(a.state(), b.state());
  EXPECT_EQ(a.vehicle_state().wheel_speed, b.vehicle_state().wheel_speed);
  DriveRandom(a, 10, 10);
  DriveRandom(copy, 10, 10);
  EXPECT_EQ(a.state(), copy.state());
  EXPECT_DOUBLE_EQ(a.time(), 70.0);
}

TEST(Simulator, StepRoundsToWholePhysicsSteps) {
  Simulator sim(SimulatorOptions{}, Pavement());
  EXPECT_EQ(sim.Step({1, 0}, 0.1), 50);
  EXPECT_EQ(sim.Step({1, 0}, 0.0031), 2);
  EXPECT_EQ(sim.Step({1, 0}, 0.0), 0);
  EXPECT_DOUBLE_EQ(sim.time(), 0.104);
  EXPECT_THROW(sim.Step({1, 0}, -1.0), Error);
  sim.Reset(State{1, 2, 3, 0, 0, 0}, 100.0);
  EXPECT_DOUBLE_EQ(sim.time(), 100.0);
  EXPECT_EQ(sim.state().px, 1.0);
  EXPECT_EQ(sim.diagnostics().steps, 0);
}

TEST(Simulator, StableAtTheLargestStepAndConvergesWithSmallerSteps) {
  // Stiff pavement tires at 5 ms must not blow up, and 2 ms must agree with 0.5 ms.
  auto run = [](double dt) {
    SimulatorOptions options;
    options.physics_dt_s = dt;
    Simulator sim(options, Pavement());
    for (int k = 0; k < 200; ++k) sim.Step({k % 40 < 20 ? 4.0 : 0.5, k % 30 < 15 ? 0.8 : -0.8}, 0.1);
    return sim.state();
  };
  const State coarse = run(0.005);
  const State medium = run(0.002);
  const State fine = run(0.0005);
  EXPECT_TRUE(std::isfinite(coarse.px) && std::abs(coarse.vx) < 6.0);
  EXPECT_NEAR(medium.vx, fine.vx, 0.02);
  EXPECT_NEAR(medium.wz, fine.wz, 0.02);
  EXPECT_NEAR(medium.px, fine.px, 0.5);
  EXPECT_NEAR(medium.py, fine.py, 0.5);
}

TEST(Simulator, RejectsInvalidOptionsNamingTheField) {
  SimulatorOptions options;
  options.physics_dt_s = 0.01;
  options.vehicle.mass_kg = -280;
  std::string error;
  EXPECT_FALSE(options.IsValid(&error));
  EXPECT_NE(error.find("SimulatorOptions.physics_dt_s = 0.01"), std::string::npos) << error;
  EXPECT_NE(error.find("VehicleParams.mass_kg = -280"), std::string::npos) << error;
  EXPECT_THROW(Simulator(options, Pavement()), OptionsError);
  EXPECT_THROW(Simulator(SimulatorOptions{}, std::shared_ptr<const World>()), Error);
}

std::shared_ptr<const World> OneTreeWorld() {
  // Tree 5 m ahead; the footprint's front is 0.76 m ahead of the centre.
  return std::make_shared<const World>(TerrainMap("scene0", Pavement()), std::vector<Tree>{{5.0, 0.0, 0.3}});
}

TEST(Simulator, CollisionStopsTheRobotAndIsRecordedOncePerEpisode) {
  Simulator sim(SimulatorOptions{}, OneTreeWorld());
  sim.Step({2.0, 0.0}, 10.0);  // drive into the tree and keep pushing
  ASSERT_EQ(sim.collisions().size(), 1u);
  const CollisionEvent& hit = sim.collisions()[0];
  EXPECT_EQ(hit.tree, 0);
  EXPECT_NEAR(hit.x, 5.0 - 0.3 - 0.76, 0.02);
  EXPECT_NEAR(hit.speed, 2.0, 0.1);
  EXPECT_GT(hit.time, 1.0);
  EXPECT_TRUE(sim.in_contact());
  // Stopped against it, never inside it.
  EXPECT_LT(sim.state().px, 5.0 - 0.3 - 0.76 + 1e-9);
  EXPECT_NEAR(sim.state().px, 5.0 - 0.3 - 0.76, 0.05);
  // Back off, which ends the episode, then drive in again: a second event.
  sim.Step({-1.0, 0.0}, 2.0);
  EXPECT_FALSE(sim.in_contact());
  EXPECT_EQ(sim.collisions().size(), 1u);
  sim.Step({1.5, 0.0}, 5.0);
  EXPECT_EQ(sim.collisions().size(), 2u);
}

TEST(Simulator, PassThroughModeRecordsEpisodesWithoutStopping) {
  SimulatorOptions options;
  options.stop_on_collision = false;
  Simulator sim(options, OneTreeWorld());
  sim.Step({2.0, 0.0}, 8.0);
  EXPECT_GT(sim.state().px, 10.0);
  EXPECT_EQ(sim.collisions().size(), 1u);
  EXPECT_FALSE(sim.in_contact());
}

TEST(Simulator, ReachesWaypointsInOrder) {
  auto world = std::make_shared<const World>(TerrainMap("scene0", Pavement()), std::vector<Tree>{},
                                             std::vector<Waypoint>{{10, 0, 1.0}, {20, 0, 1.0}, {0, 0, 1.0}});
  Simulator sim(SimulatorOptions{}, world);
  EXPECT_EQ(sim.next_waypoint(), 0);
  sim.Step({2.0, 0.0}, 6.0);  // ~11 m
  ASSERT_EQ(sim.next_waypoint(), 1);
  EXPECT_NEAR(sim.waypoints_reached()[0].time, 9.0 / 2.0 + 0.4, 0.3);  // at x = 9, plus the ramp-up lag
  sim.Step({2.0, 0.0}, 5.0);
  EXPECT_EQ(sim.next_waypoint(), 2);
  EXPECT_EQ(sim.waypoints_reached().size(), 2u);
}

TEST(Simulator, TerrainUnderEachWheelAndCrossingsRecorded) {
  TerrainMap map("scene0", Pavement());
  map.AddHalfPlane(1.0, 0.0, 10.0, map.AddTerrain("scene1", Ice()));
  Simulator sim(SimulatorOptions{}, std::make_shared<const World>(map));
  EXPECT_EQ(sim.terrain_name(), "scene0");
  sim.Step({3.0, 0.0}, 6.0);
  EXPECT_EQ(sim.terrain_name(), "scene1");
  ASSERT_EQ(sim.terrain_changes().size(), 1u);
  EXPECT_EQ(sim.terrain_changes()[0].scene, "scene1");
  // Reached x = 10 at about (10 + ramp lag) / 3 s.
  EXPECT_NEAR(sim.terrain_changes()[0].time, 10.0 / 3.0 + 0.6, 0.3);
  // On ice the same command accelerates far less: compare with pure pavement.
  Simulator paved(SimulatorOptions{}, Pavement());
  paved.Reset(sim.state(), sim.time());
  paved.Step({5.0, 0.0}, 1.0);
  sim.Step({5.0, 0.0}, 1.0);
  EXPECT_LT(sim.state().vx, paved.state().vx - 0.5);
}

TEST(Simulator, EnergyAndDiagnostics) {
  Simulator sim(SimulatorOptions{}, Pavement());
  EXPECT_EQ(sim.energy(), 0.0);
  sim.Step({3.0, 0.0}, 5.0);
  const double expected = 0.5 * 280 * 9 + 0.5 * 1.0 * 4 * std::pow(3.0 / 0.3, 2);
  EXPECT_NEAR(sim.energy(), expected, 0.03 * expected);
  // The motors delivered at least the kinetic energy (the rest went into slip and losses).
  EXPECT_GT(sim.diagnostics().motor_work_j, sim.energy());
  EXPECT_EQ(sim.diagnostics().steps, 2500);
  EXPECT_NEAR(sim.diagnostics().max_speed_mps, 3.0, 0.1);
}

}  // namespace
}  // namespace terrafe::sim
