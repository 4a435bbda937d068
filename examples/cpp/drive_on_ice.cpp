// Drives the simulated robot 30 s through a forest on ice with terrafe's adaptive
// controller: the model's coefficients adapt online to the ice, MPPI plans through it.
// Usage: drive_on_ice <model folder (terrafe train --out)>
#include <cmath>
#include <cstdio>
#include <memory>

#include <terrafe/control/adaptive_controller.h>
#include <terrafe/models/runtime_model.h>
#include <terrafe/sim/simulator.h>

int main(int argc, char** argv) try {
  using namespace terrafe;
  if (argc != 2) return std::fprintf(stderr, "usage: drive_on_ice <model folder>\n"), 2;
  const models::RuntimeModel model = models::LoadModel(argv[1]);
  const auto& alpha = model.manifest.prior.alpha;
  control::AdaptiveController controller(std::make_shared<const models::BasisSet>(model.bases),
                                         control::ControllerConfig{},
                                         Eigen::Map<const Eigen::VectorXd>(alpha.data(), std::ssize(alpha)));
  sim::ForestOptions forest;
  forest.seed = 7;
  auto world = std::make_shared<const sim::World>(sim::MakeForestWorld(forest, sim::TerrainMap::Uniform("ice")));
  controller.SetScene({.waypoints = world->waypoints(), .trees = world->trees()});
  sim::Simulator simulator(sim::SimulatorOptions{}, world);
  simulator.Reset(State{});
  const double dt = controller.config().mppi.dt_s;
  while (simulator.time() < 30.0 && simulator.next_waypoint() < std::ssize(world->waypoints())) {
    controller.SetNextWaypoint(simulator.next_waypoint());
    // The bumper; this example treats every contact as one ahead of the robot.
    const auto& step = controller.Step({simulator.state().ToArray(), simulator.in_contact() ? 1 : 0}, simulator.time());
    simulator.Step(Command::FromArray(step.command), dt);
    if (std::lround(simulator.time() / dt) % 20 == 0) std::printf("t %4.1f s  %s\n", simulator.time(), step.BriefReport().c_str());
  }
  std::printf("x %.1f m, y %.1f m after %.1f s: %d of %zu waypoints, %zu collisions\n", simulator.state().px,
              simulator.state().py, simulator.time(), simulator.next_waypoint(), world->waypoints().size(),
              simulator.collisions().size());
} catch (const std::exception& e) {
  return std::fprintf(stderr, "drive_on_ice: %s\n", e.what()), 1;
}
