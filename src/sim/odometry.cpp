#include "terrafe/sim/odometry.h"

#include <cmath>

#include "terrafe/core/options.h"
#include "terrafe/core/se2.h"

namespace terrafe::sim {

bool OdometryOptions::IsValid(std::string* error) const {
  OptionsChecker check("OdometryOptions");
  const auto nonnegative = [&check](double value, const char* field) {
    check.Require(std::isfinite(value) && value >= 0, field, value, "must be finite and >= 0");
  };
  nonnegative(position_noise_std_m, "position_noise_std_m");
  nonnegative(yaw_noise_std_rad, "yaw_noise_std_rad");
  nonnegative(velocity_noise_std_mps, "velocity_noise_std_mps");
  nonnegative(yaw_rate_noise_std_radps, "yaw_rate_noise_std_radps");
  nonnegative(stamp_jitter_s, "stamp_jitter_s");
  return check.Finish(error);
}

OdometrySensor::OdometrySensor(const OdometryOptions& options, std::uint64_t seed)
    : options_((Validate(options), options)), rng_(seed) {}

OdomSample OdometrySensor::Measure(const State& truth, double stamp) {
  // Draws only for the enabled terms, so the noise-free sensor consumes no random numbers.
  const auto noise = [this](double stddev) { return stddev > 0 ? rng_.Normal(0.0, stddev) : 0.0; };
  OdomSample sample;
  sample.stamp = stamp;
  sample.record_time = stamp + (options_.stamp_jitter_s > 0 ? rng_.Uniform(0.0, options_.stamp_jitter_s) : 0.0);
  sample.x = truth.px + noise(options_.position_noise_std_m);
  sample.y = truth.py + noise(options_.position_noise_std_m);
  const double yaw = truth.psi + noise(options_.yaw_noise_std_rad);
  sample.yaw = options_.wrap_yaw ? WrapAngle(yaw) : yaw;
  sample.vx = truth.vx + noise(options_.velocity_noise_std_mps);
  sample.vy = truth.vy + noise(options_.velocity_noise_std_mps);
  sample.wz = truth.wz + noise(options_.yaw_rate_noise_std_radps);
  return sample;
}

}  // namespace terrafe::sim
