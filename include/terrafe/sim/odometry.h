#pragma once
// The simulated odometry sensor: turns the true state into an odom.csv row, optionally
// with white Gaussian noise and a random delivery delay. Noise-free by default (the
// Unity simulator of the paper logs ground truth).

#include <cstdint>
#include <string>

#include "terrafe/core/driving_log.h"
#include "terrafe/core/rng.h"
#include "terrafe/core/types.h"

namespace terrafe::sim {

struct OdometryOptions {
  double position_noise_std_m = 0.0;      // on x and y, world frame
  double yaw_noise_std_rad = 0.0;
  double velocity_noise_std_mps = 0.0;    // on vx and vy, body frame
  double yaw_rate_noise_std_radps = 0.0;  // on wz
  // record_time = stamp + U(0, stamp_jitter_s): the message arrives late by a random
  // amount, as in real logs where "Time" (recorded) trails "time" (measured).
  double stamp_jitter_s = 0.0;
  bool wrap_yaw = true;  // report yaw in [-pi, pi) as real odometry does

  bool IsValid(std::string* error) const;
};

class OdometrySensor {
 public:
  // Throws OptionsError if options are invalid.
  OdometrySensor(const OdometryOptions& options, std::uint64_t seed);

  // The sample for the true state `truth` measured at time `stamp`.
  OdomSample Measure(const State& truth, double stamp);

 private:
  OdometryOptions options_;
  Rng rng_;
};

}  // namespace terrafe::sim
