#pragma once
// A four-wheel skid-steer vehicle (defaults: Clearpath Warthog) as a planar rigid body
// with one spin state per wheel, driven by a per-wheel motor speed controller.
//
// Frames and signs: the body frame has x forward, y left, origin at the centre of mass,
// which sits at the centre of the wheel rectangle. Wheel i is at (x_i, y_i) =
// (±wheelbase/2, ±track/2), order WheelIndex. Body velocities (vx, vy, wz) as in
// terrafe::State; wheel spin ω_i in rad/s, positive rolling forward.
//
// Drive (what the robot's own velocity controller does): the command (v, ω) is clamped to
// |v| <= max_speed, |ω| <= max_yaw_rate and turned into differential-drive wheel speeds
//   ω_left = (v − ω·controller_track/2)/r,  ω_right = (v + ω·controller_track/2)/r;
// each wheel's reference slews towards its target at <= max_wheel_accel/r (rad/s²), and a
// PI controller (gains motor_kp, motor_ki, conditional-integration anti-windup) produces
// a torque clamped to ±motor_torque_limit.
//
// Slip (Unity-like, per wheel, from the contact-patch velocity in the body frame):
//   u_i = vx − wz·y_i   ground speed along the wheel,   w_i = vy + wz·x_i   across it,
//   s_i = r·ω_i          wheel surface speed.
//   longitudinal slip κ = (s − u) / sqrt(max(u², s²) + ε²)
//       the slip ratio normalised by the larger of the two speeds: 0 when rolling,
//       +1 for a wheel spinning on the spot, −1 for a locked wheel sliding; within [−2, 2].
//   lateral slip      α = atan2(w, sqrt(u² + ε²))
//       the slip angle (rad) of the contact-patch velocity.
// ε = slip_speed_epsilon regularises both at standstill: below ~ε the slips become
// proportional to the slip velocities (a stiff viscous contact) instead of dividing by
// zero, so a vehicle at rest stays at rest and small speeds do not chatter.
// Forces on the body at wheel i: Fx_i = N_i·forward(κ_i) along the wheel (pushes in the
// direction of s − u), Fy_i = −N_i·sideways(α_i) across it, with static loads
// N_i = m·g/4 (no load transfer). Curves from the terrain under each wheel.
//
// Integrator: a fixed step h (the Simulator's physics step, default 2 ms) of linearly
// implicit Euler on the 7 velocities q = (vx, vy, wz, ω_1..ω_4):
//   (M − h·J) Δq = h·f(q),  J ≈ ∂f/∂q from the tire-curve slopes and the motor P gain,
// solved in closed form (4 wheel rows eliminated, then a 3×3 SPD solve), then the pose
// is advanced with the new velocities (symplectic Euler) and the velocity is rotated into
// the new body frame exactly. Why: at low speed the tire contact is very stiff (rates up
// to ~1e4 1/s through the wheel inertia), which explicit Euler or RK4 could only follow
// with steps below ~0.1 ms; the implicit solve is unconditionally stable for that stiff
// (dissipative) part, costs one tiny linear solve, and stays accurate at 2 ms.

#include <array>
#include <string>

#include "terrafe/core/se2.h"
#include "terrafe/core/types.h"
#include "terrafe/sim/terrain.h"

namespace terrafe::sim {

enum WheelIndex : int { kFrontLeft = 0, kFrontRight, kRearLeft, kRearRight, kNumWheels };

struct VehicleParams {
  double mass_kg = 280.0;
  double yaw_inertia_kgm2 = 100.0;     // about the vertical axis through the CoM
  double wheel_radius_m = 0.3;
  double wheelbase_m = 0.92;           // front–rear axle distance
  double track_m = 1.12;               // left–right wheel distance
  double wheel_inertia_kgm2 = 1.0;     // wheel + reflected drivetrain, per wheel
  double wheel_damping_nms = 0.5;      // bearing/drivetrain viscous loss, N·m per rad/s
  double gravity_mps2 = 9.81;
  double max_speed_mps = 5.0;          // command clamp |v|
  double max_yaw_rate_radps = 4.0;     // command clamp |ω|
  double controller_track_m = 1.12;    // wheel separation used to turn (v, ω) into wheel speeds
  double max_wheel_accel_mps2 = 2.5;   // slew limit of each wheel's surface-speed reference
  double motor_torque_limit_nm = 200.0;
  double motor_kp = 200.0;             // N·m per rad/s
  double motor_ki = 2000.0;            // N·m per rad
  double slip_speed_epsilon_mps = 0.1; // ε in the slip definitions
  double footprint_length_m = 1.52;    // collision rectangle, centred on the CoM
  double footprint_width_m = 1.38;

  bool IsValid(std::string* error) const;
};

struct VehicleState {
  State body;                                    // pose (world) + velocities (body)
  std::array<double, kNumWheels> wheel_speed{};  // ω_i, rad/s
  std::array<double, kNumWheels> wheel_reference{};  // slew-limited target, rad/s
  std::array<double, kNumWheels> speed_error_integral{};  // PI integrator, rad
};

// Per-wheel contact quantities of the last step (evaluated at the start of the step).
struct WheelContact {
  double longitudinal_slip = 0.0;  // κ
  double lateral_slip = 0.0;       // α, rad
  double force_x = 0.0;            // N, body x
  double force_y = 0.0;            // N, body y
  double motor_torque = 0.0;       // N·m
};

struct StepInfo {
  std::array<WheelContact, kNumWheels> wheels{};
  double motor_power_w = 0.0;  // Σ τ_i·ω_i after the step
};

// Immutable model: share one between threads; the state is passed in.
class VehicleModel {
 public:
  // Throws OptionsError if params are invalid.
  explicit VehicleModel(const VehicleParams& params = {});

  const VehicleParams& params() const { return params_; }
  // Wheel contact point in the body frame.
  Vec2 WheelPosition(int wheel) const { return wheel_position_[wheel]; }

  // A state moving with `body` and wheels rolling without slip at that motion.
  VehicleState MakeState(const State& body) const;

  // Advances *state by one step h (seconds) under command `command` with wheel i on
  // terrain *terrain[i]. `info` (optional) receives the contact quantities.
  void Step(VehicleState* state, const Command& command,
            const std::array<const TerrainParams*, kNumWheels>& terrain, double h,
            StepInfo* info = nullptr) const;

  // Targets (rad/s) of the wheel speed controller for a command, after clamping.
  std::array<double, kNumWheels> WheelSpeedTargets(const Command& command) const;

  // ½m(vx²+vy²) + ½Iz·wz² + ½Iw·Σω², J.
  double KineticEnergy(const VehicleState& state) const;

 private:
  VehicleParams params_;
  std::array<Vec2, kNumWheels> wheel_position_{};
  double normal_load_n_ = 0.0;
};

}  // namespace terrafe::sim
