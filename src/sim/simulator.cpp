#include "terrafe/sim/simulator.h"

#include <cmath>

#include <fmt/format.h>

#include "terrafe/core/error.h"
#include "terrafe/core/options.h"

namespace terrafe::sim {
namespace {

bool Finite(const State& s) {
  return std::isfinite(s.px) && std::isfinite(s.py) && std::isfinite(s.psi) && std::isfinite(s.vx) &&
         std::isfinite(s.vy) && std::isfinite(s.wz);
}

}  // namespace

bool SimulatorOptions::IsValid(std::string* error) const {
  OptionsChecker check("SimulatorOptions");
  check.Require(std::isfinite(physics_dt_s) && physics_dt_s > 0 && physics_dt_s <= 0.005, "physics_dt_s",
                physics_dt_s, "must be in (0, 0.005]");
  check.Require(std::isfinite(contact_margin_m) && contact_margin_m >= 0, "contact_margin_m", contact_margin_m,
                "must be finite and >= 0");
  std::string vehicle_error;
  const bool vehicle_ok = vehicle.IsValid(&vehicle_error);
  std::string own_error;
  const bool own_ok = check.Finish(&own_error);
  if (error != nullptr) {
    *error = own_error;
    if (!own_error.empty() && !vehicle_error.empty()) *error += "; ";
    *error += vehicle_error;
  }
  return own_ok && vehicle_ok;
}

Simulator::Simulator(const SimulatorOptions& options, std::shared_ptr<const World> world)
    : options_((Validate(options), options)), model_(options.vehicle), world_(std::move(world)) {
  if (world_ == nullptr) throw Error("Simulator: world must not be null");
  Reset(State{});
}

Simulator::Simulator(const SimulatorOptions& options, const TerrainParams& terrain, std::string terrain_name)
    : Simulator(options, std::make_shared<const World>(TerrainMap(std::move(terrain_name), terrain))) {}

void Simulator::Reset(const State& state, double time) {
  state_ = model_.MakeState(state);
  start_time_ = time;
  steps_ = 0;
  terrain_index_ = world_->terrain().TerrainIndexAt(state.px, state.py);
  terrain_changes_.clear();
  collisions_.clear();
  const VehicleParams& v = options_.vehicle;
  in_contact_ = world_->FindCollision({state.px, state.py, state.psi}, v.footprint_length_m, v.footprint_width_m) >= 0;
  next_waypoint_ = 0;
  waypoints_reached_.clear();
  diagnostics_ = {};
  last_step_ = {};
  UpdateWaypoints();
}

std::int64_t Simulator::Step(const Command& command, double duration) {
  if (!(duration >= 0) || !std::isfinite(duration)) {
    throw Error(fmt::format("Simulator::Step: duration {} must be finite and >= 0", duration));
  }
  const auto n = static_cast<std::int64_t>(std::llround(duration / options_.physics_dt_s));
  for (std::int64_t i = 0; i < n; ++i) StepPhysics(command);
  return n;
}

void Simulator::StepPhysics(const Command& command) {
  const TerrainMap& map = world_->terrain();
  std::array<const TerrainParams*, kNumWheels> wheel_terrain{};
  const State before = state_.body;
  if (map.is_uniform()) {
    wheel_terrain.fill(&map.terrain(0).params);
  } else {
    const double c = std::cos(before.psi);
    const double s = std::sin(before.psi);
    for (int i = 0; i < kNumWheels; ++i) {
      const Vec2 w = model_.WheelPosition(i);
      wheel_terrain[i] = &map.ParamsAt(before.px + c * w.x - s * w.y, before.py + s * w.x + c * w.y);
    }
  }

  model_.Step(&state_, command, wheel_terrain, options_.physics_dt_s, &last_step_);
  ++steps_;
  State& after = state_.body;
  if (!Finite(after)) {
    throw Error(fmt::format("Simulator: non-finite state at t = {:.3f} s (x {} {} {} {} {} {}, command {} {})",
                            time(), after.px, after.py, after.psi, after.vx, after.vy, after.wz, command.v,
                            command.w));
  }

  if (!world_->trees().empty()) {
    const VehicleParams& v = options_.vehicle;
    const int hit = world_->FindCollision({after.px, after.py, after.psi}, v.footprint_length_m, v.footprint_width_m);
    if (hit >= 0) {
      if (!in_contact_) {
        collisions_.push_back({time(), after.px, after.py, after.psi, std::hypot(before.vx, before.vy), hit});
      }
      in_contact_ = true;
      if (options_.stop_on_collision) state_ = model_.MakeState({before.px, before.py, before.psi, 0.0, 0.0, 0.0});
    } else if (in_contact_) {
      in_contact_ = world_->FindCollision({after.px, after.py, after.psi}, v.footprint_length_m, v.footprint_width_m,
                                          options_.contact_margin_m) >= 0;
    }
  }

  if (!map.is_uniform()) {
    const int index = map.TerrainIndexAt(after.px, after.py);
    if (index != terrain_index_) {
      terrain_index_ = index;
      terrain_changes_.push_back({time(), map.terrain(index).name});
    }
  }
  UpdateWaypoints();

  diagnostics_.steps = steps_;
  diagnostics_.motor_work_j += last_step_.motor_power_w * options_.physics_dt_s;
  diagnostics_.max_speed_mps = std::max(diagnostics_.max_speed_mps, std::hypot(after.vx, after.vy));
  diagnostics_.max_kinetic_energy_j = std::max(diagnostics_.max_kinetic_energy_j, energy());
}

void Simulator::UpdateWaypoints() {
  const auto& waypoints = world_->waypoints();
  while (next_waypoint_ < static_cast<int>(waypoints.size())) {
    const Waypoint& w = waypoints[next_waypoint_];
    if (std::hypot(state_.body.px - w.x, state_.body.py - w.y) > w.radius) break;
    waypoints_reached_.push_back({next_waypoint_, time()});
    ++next_waypoint_;
  }
}

}  // namespace terrafe::sim
