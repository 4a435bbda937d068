#include "terrafe/data/twist_pose.h"

#include <cmath>

#include <fmt/format.h>

#include "terrafe/core/body_frame.h"
#include "terrafe/core/statistics.h"

namespace terrafe::data {

namespace {

constexpr double kMinDisplacement = 0.01;  // m: below it a direction and a ratio mean nothing

}  // namespace

TwistPoseAgreement MeasureTwistPoseAgreement(const std::vector<TransitionSet>& sets) {
  std::vector<double> ratio, direction, error, yaw_rate;
  for (const auto& set : sets) {
    for (const auto& t : set.transitions) {
      const StateArray next = ApplyBodyFrameDelta(t.state, t.delta);
      const Pose2 twist = TwistPoseIncrement(t.state, next, t.dt);
      yaw_rate.push_back(std::abs(twist.psi - t.delta[kPsi]) / t.dt);
      const double pose = std::hypot(t.delta[kPx], t.delta[kPy]);
      if (pose < kMinDisplacement) continue;
      ratio.push_back(std::hypot(twist.x, twist.y) / pose);
      const double cross = t.delta[kPx] * twist.y - t.delta[kPy] * twist.x;
      const double dot = t.delta[kPx] * twist.x + t.delta[kPy] * twist.y;
      direction.push_back(std::abs(std::atan2(cross, dot)) * 180.0 / M_PI);
      error.push_back(std::hypot(twist.x - t.delta[kPx], twist.y - t.delta[kPy]) / pose);
    }
  }
  TwistPoseAgreement out;
  out.transitions = ratio.size();
  if (!yaw_rate.empty()) out.yaw_rate_error_rps = Median(yaw_rate);
  if (ratio.empty()) return out;
  out.speed_ratio = Median(ratio);
  out.direction_deg = Median(direction);
  out.displacement_error = Median(error);
  return out;
}

std::string TwistPoseAgreement::Describe() const {
  if (transitions == 0) return "twist/pose: not measurable (no transition moved 1 cm)";
  return fmt::format(
      "twist/pose: speed ratio {:.2f}, direction {:.1f}°, displacement error {:.0f} %, yaw rate {:.3f} rad/s ({} "
      "transitions)",
      speed_ratio, direction_deg, 100.0 * displacement_error, yaw_rate_error_rps, transitions);
}

}  // namespace terrafe::data
