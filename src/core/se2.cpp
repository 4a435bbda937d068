#include "terrafe/core/se2.h"

#include <cmath>
#include <numbers>

namespace terrafe {

double WrapAngle(double angle) {
  constexpr double kTwoPi = 2.0 * std::numbers::pi;
  double wrapped = std::fmod(angle + std::numbers::pi, kTwoPi);
  if (wrapped < 0.0) wrapped += kTwoPi;
  return wrapped - std::numbers::pi;
}

void UnwrapAngles(std::span<double> angles) {
  if (angles.empty()) return;
  double previous_raw = angles[0];
  for (std::size_t i = 1; i < angles.size(); ++i) {
    const double raw = angles[i];
    angles[i] = angles[i - 1] + WrapAngle(raw - previous_raw);
    previous_raw = raw;
  }
}

std::vector<double> UnwrapAngles(std::span<const double> angles) {
  std::vector<double> out(angles.begin(), angles.end());
  UnwrapAngles(std::span<double>(out));
  return out;
}

Vec2 Rotate(Vec2 v, double psi) {
  const double c = std::cos(psi);
  const double s = std::sin(psi);
  return {c * v.x - s * v.y, s * v.x + c * v.y};
}

Pose2 Compose(const Pose2& a, const Pose2& b) {
  const Vec2 t = Rotate({b.x, b.y}, a.psi);
  return {a.x + t.x, a.y + t.y, a.psi + b.psi};
}

Pose2 Inverse(const Pose2& a) {
  const Vec2 t = Rotate({-a.x, -a.y}, -a.psi);
  return {t.x, t.y, -a.psi};
}

Pose2 Between(const Pose2& a, const Pose2& b) {
  const Vec2 t = Rotate({b.x - a.x, b.y - a.y}, -a.psi);
  return {t.x, t.y, b.psi - a.psi};
}

}  // namespace terrafe
