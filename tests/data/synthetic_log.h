#pragma once
// Synthetic driving logs for the data tests: exact unicycle motion sampled at a given
// rate, with wrapped yaw, and commands on their own clock.

#include <cmath>
#include <filesystem>
#include <string>
#include <vector>

#include "terrafe/core/driving_log.h"
#include "terrafe/core/rng.h"
#include "terrafe/core/se2.h"

namespace terrafe::data::testing {

struct SyntheticSpec {
  double duration_s = 20.0;
  double odom_rate_hz = 100.0;
  double time_jitter_s = 0.0;   // uniform +- jitter on each stamp (kept increasing)
  double command_rate_hz = 20.0;
  double command_start_s = -0.05;
  double speed = 1.0;           // m/s
  double yaw_rate = 2.0;        // rad/s, modulated so yaw wraps many times
  double start_time = 0.0;
  std::uint64_t seed = 1;
};

// A log whose pose is the exact integral of (vx, vy, wz) in the body frame.
inline DrivingLog MakeSyntheticLog(const SyntheticSpec& spec = {}) {
  DrivingLog log;
  log.name = "synthetic";
  Rng rng(spec.seed);
  const double period = 1.0 / spec.odom_rate_hz;
  const auto n = static_cast<std::size_t>(spec.duration_s * spec.odom_rate_hz) + 1;
  double x = 3.0, y = -2.0, psi = 3.0;  // start close to +pi so yaw wraps immediately
  double t_prev = spec.start_time;
  for (std::size_t i = 0; i < n; ++i) {
    double t = spec.start_time + static_cast<double>(i) * period;
    if (spec.time_jitter_s > 0 && i > 0) t += rng.Uniform(-spec.time_jitter_s, spec.time_jitter_s);
    const double vx = spec.speed * (1.0 + 0.3 * std::sin(0.5 * t));
    const double vy = 0.05 * std::cos(1.3 * t);
    const double wz = spec.yaw_rate * (1.0 + 0.5 * std::sin(0.2 * t));
    if (i > 0) {
      // Integrate over [t_prev, t] with small Euler steps (any smooth path will do).
      const int steps = 20;
      const double h = (t - t_prev) / steps;
      for (int k = 0; k < steps; ++k) {
        x += h * (vx * std::cos(psi) - vy * std::sin(psi));
        y += h * (vx * std::sin(psi) + vy * std::cos(psi));
        psi += h * wz;
      }
    }
    t_prev = t;
    OdomSample s;
    s.record_time = t;
    s.stamp = t;
    s.x = x;
    s.y = y;
    s.yaw = WrapAngle(psi);
    s.vx = vx;
    s.vy = vy;
    s.wz = wz;
    log.odom.push_back(s);
  }
  const double end = log.odom.back().stamp;
  for (double t = spec.start_time + spec.command_start_s; t <= end; t += 1.0 / spec.command_rate_hz) {
    CommandSample c;
    c.time = t;
    c.linear_x = spec.speed * (1.0 + 0.3 * std::sin(0.5 * t)) + 0.01;
    c.angular_z = spec.yaw_rate * (1.0 + 0.5 * std::sin(0.2 * t));
    log.commands.push_back(c);
  }
  return log;
}

inline std::filesystem::path SharedDataDir() { return std::filesystem::path(TERRAFE_SHARED_DATA_DIR); }

}  // namespace terrafe::data::testing
