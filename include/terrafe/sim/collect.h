#pragma once
// Data collection as in the paper: a simple waypoint-following driver (kinematic
// unicycle heading controller) drives the simulated robot through random waypoints in
// an open area, with random excitation so the data covers accelerations, turns and
// braking; the result is a DrivingLog (odom rows, command rows, terrain triggers).
//
// The driver issues one command per command tick (1/command_rate_hz), always within
// v ∈ [0, max_speed_mps], ω ∈ [−max_yaw_rate_radps, max_yaw_rate_radps]. Each few seconds
// it picks a mode at random:
//   follow  steer to the waypoint (ω = 1.5·heading error, v = segment speed·cos(error)),
//           plus smooth (Ornstein–Uhlenbeck) noise on v and ω;
//   hold    a random constant (v, ω) for 0.5–3 s;
//   brake   (0, 0) for 1–3 s, from whatever speed;
//   sweep   ω a sinusoid (amplitude up to max, period 1.5–5 s) at the segment speed;
//   sprint  a high speed step (3 m/s to max) while steering to the waypoint.
// `excitation` scales the share of non-follow modes and the noise (0: follow only).
// Far outside the area the driver always follows, which brings the robot back.
// Nothing is written to disk.

#include <cstdint>
#include <functional>
#include <string>

#include "terrafe/core/driving_log.h"
#include "terrafe/core/types.h"
#include "terrafe/sim/odometry.h"
#include "terrafe/sim/vehicle.h"
#include "terrafe/sim/world.h"

namespace terrafe::sim {

struct CollectOptions {
  static constexpr double kMaxDurationS = 86400.0;  // one simulated day per run

  std::string scene = "scene0";  // terrain of the whole plane when no map is given
  std::string terrain_config;    // optional terrain JSON (see terrain.h) that defines `scene`
  double duration_s = 900.0;      // in (0, kMaxDurationS]
  std::uint64_t seed = 0;
  double command_rate_hz = 10.0;
  double odom_rate_hz = 50.0;
  double physics_dt_s = 0.002;
  double max_speed_mps = 5.0;       // commands v ∈ [0, max_speed_mps]
  double max_yaw_rate_radps = 1.1;  // commands |ω| <= max_yaw_rate_radps
  double area_half_size_m = 50.0;   // waypoints uniform in start ± area_half_size_m
  double waypoint_radius_m = 2.0;
  double excitation = 1.0;          // [0, 1]
  State start;
  OdometryOptions odometry;
  VehicleParams vehicle;

  bool IsValid(std::string* error) const;
};

// Runs one collection. `map` (optional) is the terrain; nullptr: the whole plane is
// options.scene. `progress` (optional) is called with the simulated time about once per
// simulated second.
//
// Log: odom rows every 1/odom_rate_hz from t = 0 (stamp = simulated time; record_time =
// stamp unless stamp_jitter_s > 0), command rows every 1/command_rate_hz from t = 0
// (linear_x = v, angular_z = ω), triggers whenever the terrain under the robot's centre
// changes, plus one at t = 0 naming the start terrain when the map has several terrains.
// Throws OptionsError for invalid options and terrafe::Error for an unknown scene.
DrivingLog CollectDrivingLog(const CollectOptions& options, const TerrainMap* map = nullptr,
                             const std::function<void(double sim_time)>& progress = {});

}  // namespace terrafe::sim
