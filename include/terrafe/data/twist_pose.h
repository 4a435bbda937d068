#pragma once
// How far a log's twist (the logged body velocities) and its pose agree. Per transition the
// logged pose increment (dx_b, dy_b, dpsi, body frame at t) is compared with the increment
// the logged velocities of its two states imply (core::TwistPoseIncrement, trapezoid). On
// wheel odometry that slips (ice) or a pose from another source than the twist (a fused
// estimate) they disagree, so a model cannot simply integrate its pose from its velocities.

#include <cstddef>
#include <limits>
#include <string>
#include <vector>

#include "terrafe/data/transition.h"

namespace terrafe::data {

struct TwistPoseAgreement {
  // Transitions measured: those whose logged displacement is at least 1 cm.
  std::size_t transitions = 0;
  // Medians over them (NaN when none):
  double speed_ratio = std::numeric_limits<double>::quiet_NaN();         // |Δp twist| / |Δp pose|
  double direction_deg = std::numeric_limits<double>::quiet_NaN();       // |angle(Δp twist, Δp pose)|, degrees
  double displacement_error = std::numeric_limits<double>::quiet_NaN();  // |Δp twist − Δp pose| / |Δp pose|
  // Over every transition: median |dpsi twist − dpsi pose| / dt, rad/s.
  double yaw_rate_error_rps = std::numeric_limits<double>::quiet_NaN();

  // e.g. "twist/pose: speed ratio 0.89, direction 14.2°, displacement error 31 %, yaw rate 0.02 rad/s (1040 transitions)".
  std::string Describe() const;
};

TwistPoseAgreement MeasureTwistPoseAgreement(const std::vector<TransitionSet>& sets);

}  // namespace terrafe::data
