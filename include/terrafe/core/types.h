#pragma once
// State and command of a planar ground robot, with named indices.
//
// State x = [px, py, psi, vx, vy, wz]: pose in the world frame (m, m, rad),
// velocities in the body frame (vx forward, vy left, in m/s; wz yaw rate in rad/s).
// Command u = [v_cmd, w_cmd]: commanded forward speed (m/s) and yaw rate (rad/s),
// as a ROS geometry_msgs/Twist on cmd_vel (linear.x, angular.z).

#include <array>
#include <cstddef>

namespace terrafe {

enum StateIndex : int { kPx = 0, kPy, kPsi, kVx, kVy, kWz, kStateDim };
enum CommandIndex : int { kVCmd = 0, kWCmd, kCommandDim };

using StateArray = std::array<double, kStateDim>;
using CommandArray = std::array<double, kCommandDim>;

struct State {
  double px = 0.0;
  double py = 0.0;
  double psi = 0.0;
  double vx = 0.0;
  double vy = 0.0;
  double wz = 0.0;

  StateArray ToArray() const { return {px, py, psi, vx, vy, wz}; }
  static State FromArray(const StateArray& a) { return {a[kPx], a[kPy], a[kPsi], a[kVx], a[kVy], a[kWz]}; }
  bool operator==(const State&) const = default;
};

struct Command {
  double v = 0.0;  // forward speed, m/s
  double w = 0.0;  // yaw rate, rad/s

  CommandArray ToArray() const { return {v, w}; }
  static Command FromArray(const CommandArray& a) { return {a[kVCmd], a[kWCmd]}; }
  bool operator==(const Command&) const = default;
};

}  // namespace terrafe
