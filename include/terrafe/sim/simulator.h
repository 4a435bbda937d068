#pragma once
// The simulator: a VehicleModel stepped at a fixed physics rate in a World, with the
// terrain looked up under each wheel, tree collisions and waypoint progress.
//
// Time: the physics step is fixed (options.physics_dt_s, default 2 ms); commands are
// held constant over Step(command, duration), so a 10 Hz controller calls
// Step(u, 0.1) and gets 50 physics steps. time() is start + steps·dt (no drift).
//
// Collision response (stop_on_collision, default): when a physics step would make the
// footprint overlap a tree, the step's motion is undone (pose restored to the last
// collision-free pose) and the vehicle is stopped dead — body and wheel speeds, wheel
// references and motor integrators set to zero — as a bumper/e-stop would. The command
// then has to drive it away. No contact forces are modelled. With stop_on_collision off,
// the robot passes through trees and contacts are only recorded.
// A contact episode starts when the footprint first overlaps a tree and lasts until the
// footprint grown by contact_margin_m is clear of every tree; one CollisionEvent is
// recorded per episode, at its start.
//
// Copyable and cheap to copy (the World is shared, immutable); no globals, deterministic.

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "terrafe/core/driving_log.h"
#include "terrafe/core/types.h"
#include "terrafe/sim/vehicle.h"
#include "terrafe/sim/world.h"

namespace terrafe::sim {

struct SimulatorOptions {
  double physics_dt_s = 0.002;  // (0, 0.005]
  VehicleParams vehicle;
  bool stop_on_collision = true;
  double contact_margin_m = 0.05;  // hysteresis that ends a contact episode, >= 0

  bool IsValid(std::string* error) const;
};

struct SimDiagnostics {
  std::int64_t steps = 0;
  double motor_work_j = 0.0;          // ∫ Σ τ·ω dt (net energy the motors put in)
  double max_speed_mps = 0.0;         // max |(vx, vy)| seen
  double max_kinetic_energy_j = 0.0;  // max of VehicleModel::KineticEnergy
};

struct WaypointReached {
  int index = 0;
  double time = 0.0;
};

class Simulator {
 public:
  // Throws OptionsError if options are invalid; world must not be null.
  Simulator(const SimulatorOptions& options, std::shared_ptr<const World> world);
  // A world without trees or waypoints whose whole plane is `terrain`.
  Simulator(const SimulatorOptions& options, const TerrainParams& terrain, std::string terrain_name = "terrain");

  // Restarts at `state` (wheels rolling without slip) at time `time`; clears collisions,
  // waypoint progress, terrain changes and diagnostics.
  void Reset(const State& state, double time = 0.0);

  // Holds `command` for `duration` seconds, rounded to a whole number of physics steps
  // (>= 0). Returns the number of steps taken.
  std::int64_t Step(const Command& command, double duration);
  // One physics step.
  void StepPhysics(const Command& command);

  const State& state() const { return state_.body; }
  const VehicleState& vehicle_state() const { return state_; }
  double time() const { return start_time_ + static_cast<double>(steps_) * options_.physics_dt_s; }
  double physics_dt() const { return options_.physics_dt_s; }

  // Terrain under the robot's centre.
  int terrain_index() const { return terrain_index_; }
  const std::string& terrain_name() const { return world_->terrain().terrain(terrain_index_).name; }
  // Each time the terrain under the centre changed (not including the start).
  const std::vector<TerrainTrigger>& terrain_changes() const { return terrain_changes_; }

  const std::vector<CollisionEvent>& collisions() const { return collisions_; }
  bool in_contact() const { return in_contact_; }

  // Waypoints are visited in order; next_waypoint() == world().waypoints().size() when done.
  int next_waypoint() const { return next_waypoint_; }
  const std::vector<WaypointReached>& waypoints_reached() const { return waypoints_reached_; }

  // Kinetic energy of the vehicle now, J.
  double energy() const { return model_.KineticEnergy(state_); }
  const SimDiagnostics& diagnostics() const { return diagnostics_; }
  const StepInfo& last_step() const { return last_step_; }

  const World& world() const { return *world_; }
  const std::shared_ptr<const World>& shared_world() const { return world_; }
  const VehicleModel& model() const { return model_; }
  const SimulatorOptions& options() const { return options_; }

 private:
  void UpdateWaypoints();

  SimulatorOptions options_;
  VehicleModel model_;
  std::shared_ptr<const World> world_;
  VehicleState state_;
  double start_time_ = 0.0;
  std::int64_t steps_ = 0;
  int terrain_index_ = 0;
  std::vector<TerrainTrigger> terrain_changes_;
  std::vector<CollisionEvent> collisions_;
  bool in_contact_ = false;
  int next_waypoint_ = 0;
  std::vector<WaypointReached> waypoints_reached_;
  SimDiagnostics diagnostics_;
  StepInfo last_step_;
};

}  // namespace terrafe::sim
