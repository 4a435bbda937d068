#pragma once
// SE(2) poses and angle utilities.
//
// A Pose2 (x, y, psi) maps points from its local frame to its parent frame:
// p_parent = R(psi) p_local + (x, y). Compose(a, b) = a ⊕ b is b expressed in a's
// parent frame; Between(a, b) = a⁻¹ ⊕ b is b expressed in a's local frame.

#include <span>
#include <vector>

namespace terrafe {

struct Vec2 {
  double x = 0.0;
  double y = 0.0;
};

struct Pose2 {
  double x = 0.0;
  double y = 0.0;
  double psi = 0.0;  // rad, not necessarily wrapped
};

// Wraps an angle to [-pi, pi).
double WrapAngle(double angle);

// Removes 2*pi jumps from a sequence of wrapped angles (in place): each step is
// replaced by its wrapped difference, so the result is continuous.
void UnwrapAngles(std::span<double> angles);
std::vector<double> UnwrapAngles(std::span<const double> angles);

// Rotates v by angle psi (counter-clockwise).
Vec2 Rotate(Vec2 v, double psi);

Pose2 Compose(const Pose2& a, const Pose2& b);
Pose2 Inverse(const Pose2& a);
Pose2 Between(const Pose2& a, const Pose2& b);

}  // namespace terrafe
