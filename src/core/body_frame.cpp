#include "terrafe/core/body_frame.h"

#include "terrafe/core/se2.h"

namespace terrafe {

StateArray BodyFrameDelta(const StateArray& x_t, const StateArray& x_next) {
  const Pose2 rel = Between({x_t[kPx], x_t[kPy], x_t[kPsi]}, {x_next[kPx], x_next[kPy], x_next[kPsi]});
  const double dpsi = x_next[kPsi] - x_t[kPsi];
  const Vec2 v_next_in_t = Rotate({x_next[kVx], x_next[kVy]}, dpsi);
  return {rel.x, rel.y, dpsi, v_next_in_t.x - x_t[kVx], v_next_in_t.y - x_t[kVy], x_next[kWz] - x_t[kWz]};
}

StateArray ApplyBodyFrameDelta(const StateArray& x_t, const StateArray& delta) {
  const Pose2 next = Compose({x_t[kPx], x_t[kPy], x_t[kPsi]}, {delta[kPx], delta[kPy], delta[kPsi]});
  const Vec2 v_next = Rotate({x_t[kVx] + delta[kVx], x_t[kVy] + delta[kVy]}, -delta[kPsi]);
  return {next.x, next.y, next.psi, v_next.x, v_next.y, x_t[kWz] + delta[kWz]};
}

StateArray ModelFrameState(const StateArray& x_t) { return {0.0, 0.0, 0.0, x_t[kVx], x_t[kVy], x_t[kWz]}; }

Pose2 TwistPoseIncrement(const StateArray& x_t, const StateArray& x_next, double dt) {
  const double dpsi = 0.5 * (x_t[kWz] + x_next[kWz]) * dt;
  const Vec2 v_next_in_t = Rotate({x_next[kVx], x_next[kVy]}, dpsi);
  return {0.5 * (x_t[kVx] + v_next_in_t.x) * dt, 0.5 * (x_t[kVy] + v_next_in_t.y) * dt, dpsi};
}

StateArray WithTwistIntegratedPose(const StateArray& x_t, const StateArray& x_next, double dt) {
  const Pose2 pose = Compose({x_t[kPx], x_t[kPy], x_t[kPsi]}, TwistPoseIncrement(x_t, x_next, dt));
  return {pose.x, pose.y, pose.psi, x_next[kVx], x_next[kVy], x_next[kWz]};
}

}  // namespace terrafe
