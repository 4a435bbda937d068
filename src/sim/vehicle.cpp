#include "terrafe/sim/vehicle.h"

#include <algorithm>
#include <cmath>

#include "terrafe/core/options.h"

namespace terrafe::sim {
namespace {

bool PositiveFinite(double x) { return std::isfinite(x) && x > 0; }

}  // namespace

bool VehicleParams::IsValid(std::string* error) const {
  OptionsChecker check("VehicleParams");
  const auto positive = [&check](double value, const char* field) {
    check.Require(PositiveFinite(value), field, value, "must be finite and > 0");
  };
  positive(mass_kg, "mass_kg");
  positive(yaw_inertia_kgm2, "yaw_inertia_kgm2");
  positive(wheel_radius_m, "wheel_radius_m");
  positive(wheelbase_m, "wheelbase_m");
  positive(track_m, "track_m");
  positive(wheel_inertia_kgm2, "wheel_inertia_kgm2");
  check.Require(std::isfinite(wheel_damping_nms) && wheel_damping_nms >= 0, "wheel_damping_nms",
                wheel_damping_nms, "must be finite and >= 0");
  positive(gravity_mps2, "gravity_mps2");
  positive(max_speed_mps, "max_speed_mps");
  positive(max_yaw_rate_radps, "max_yaw_rate_radps");
  positive(controller_track_m, "controller_track_m");
  positive(max_wheel_accel_mps2, "max_wheel_accel_mps2");
  positive(motor_torque_limit_nm, "motor_torque_limit_nm");
  check.Require(std::isfinite(motor_kp) && motor_kp >= 0, "motor_kp", motor_kp, "must be finite and >= 0");
  check.Require(std::isfinite(motor_ki) && motor_ki >= 0, "motor_ki", motor_ki, "must be finite and >= 0");
  check.Require(motor_kp > 0 || motor_ki > 0, "motor_kp", motor_kp, "motor_kp or motor_ki must be > 0");
  positive(slip_speed_epsilon_mps, "slip_speed_epsilon_mps");
  positive(footprint_length_m, "footprint_length_m");
  positive(footprint_width_m, "footprint_width_m");
  return check.Finish(error);
}

VehicleModel::VehicleModel(const VehicleParams& params) : params_(params) {
  Validate(params_);
  const double a = 0.5 * params_.wheelbase_m;
  const double b = 0.5 * params_.track_m;
  wheel_position_[kFrontLeft] = {a, b};
  wheel_position_[kFrontRight] = {a, -b};
  wheel_position_[kRearLeft] = {-a, b};
  wheel_position_[kRearRight] = {-a, -b};
  normal_load_n_ = params_.mass_kg * params_.gravity_mps2 / static_cast<double>(kNumWheels);
}

VehicleState VehicleModel::MakeState(const State& body) const {
  VehicleState state;
  state.body = body;
  for (int i = 0; i < kNumWheels; ++i) {
    state.wheel_speed[i] = (body.vx - body.wz * wheel_position_[i].y) / params_.wheel_radius_m;
    state.wheel_reference[i] = state.wheel_speed[i];
  }
  return state;
}

std::array<double, kNumWheels> VehicleModel::WheelSpeedTargets(const Command& command) const {
  const double v = std::clamp(command.v, -params_.max_speed_mps, params_.max_speed_mps);
  const double w = std::clamp(command.w, -params_.max_yaw_rate_radps, params_.max_yaw_rate_radps);
  const double half = 0.5 * params_.controller_track_m;
  const double left = (v - w * half) / params_.wheel_radius_m;
  const double right = (v + w * half) / params_.wheel_radius_m;
  return {left, right, left, right};
}

void VehicleModel::Step(VehicleState* state, const Command& command,
                        const std::array<const TerrainParams*, kNumWheels>& terrain, double h,
                        StepInfo* info) const {
  const VehicleParams& p = params_;
  State& body = state->body;
  const double r = p.wheel_radius_m;
  const double eps2 = p.slip_speed_epsilon_mps * p.slip_speed_epsilon_mps;

  // Motor controller: slew the references, then PI torque (explicit saturation decision).
  const std::array<double, kNumWheels> target = WheelSpeedTargets(command);
  const double max_delta = p.max_wheel_accel_mps2 / r * h;
  std::array<double, kNumWheels> torque{};
  std::array<bool, kNumWheels> saturated{};
  for (int i = 0; i < kNumWheels; ++i) {
    double& ref = state->wheel_reference[i];
    ref += std::clamp(target[i] - ref, -max_delta, max_delta);
    const double raw = p.motor_kp * (ref - state->wheel_speed[i]) + p.motor_ki * state->speed_error_integral[i];
    saturated[i] = std::abs(raw) > p.motor_torque_limit_nm;
    torque[i] = std::clamp(raw, -p.motor_torque_limit_nm, p.motor_torque_limit_nm);
  }

  // Tire forces and their slopes; system (M − hJ)Δq = h f with q = (vx, vy, wz | ω_i).
  // Body block A_bb (3×3, symmetric), coupling column A_bw_i (3), wheel diagonal A_ww_i.
  double a00 = p.mass_kg, a11 = p.mass_kg, a22 = p.yaw_inertia_kgm2, a01 = 0, a02 = 0, a12 = 0;
  double f0 = 0, f1 = 0, f2 = 0;
  std::array<double, kNumWheels> wheel_diag{};
  std::array<double, kNumWheels> wheel_rhs{};
  std::array<double, kNumWheels> coupling{};  // A_bw_i = coupling_i · g_i, g_i = (−1, 0, y_i)
  for (int i = 0; i < kNumWheels; ++i) {
    const TerrainParams& t = *terrain[i];
    const double xi = wheel_position_[i].x;
    const double yi = wheel_position_[i].y;
    const double u = body.vx - body.wz * yi;
    const double w = body.vy + body.wz * xi;
    const double s = r * state->wheel_speed[i];
    const double dx = std::sqrt(std::max(u * u, s * s) + eps2);
    const double dy2 = u * u + eps2;
    const double dy = std::sqrt(dy2);
    const double kappa = (s - u) / dx;
    const double alpha = std::atan2(w, dy);
    double slope_x = 0.0;
    double slope_y = 0.0;
    const double fx = normal_load_n_ * t.forward.Evaluate(kappa, &slope_x);
    const double fy = -normal_load_n_ * t.sideways.Evaluate(alpha, &slope_y);
    // Damping coefficients dF/d(slip velocity), frozen denominators; falling branches
    // of the curves are not used as negative damping in the implicit solve.
    const double kx = normal_load_n_ * std::max(slope_x, 0.0) / dx;
    const double ky = normal_load_n_ * std::max(slope_y, 0.0) * dy / (dy2 + w * w);

    f0 += fx;
    f1 += fy;
    f2 += xi * fy - yi * fx;
    const double hkx = h * kx;
    const double hky = h * ky;
    a00 += hkx;
    a02 -= hkx * yi;
    a22 += hkx * yi * yi + hky * xi * xi;
    a11 += hky;
    a12 += hky * xi;

    const double motor_gain = saturated[i] ? 0.0 : p.motor_kp;
    wheel_diag[i] = p.wheel_inertia_kgm2 + h * (motor_gain + p.wheel_damping_nms + r * r * kx);
    wheel_rhs[i] = h * (torque[i] - r * fx - p.wheel_damping_nms * state->wheel_speed[i]);
    coupling[i] = hkx * r;
    if (info != nullptr) info->wheels[i] = {kappa, alpha, fx, fy, torque[i]};
  }
  double b0 = h * f0, b1 = h * f1, b2 = h * f2;

  // Eliminate the wheel rows: S = A_bb − Σ A_bw A_bwᵀ / A_ww (Schur complement).
  for (int i = 0; i < kNumWheels; ++i) {
    const double yi = wheel_position_[i].y;
    const double c = coupling[i];
    const double inv = 1.0 / wheel_diag[i];
    // A_bw_i = c·(−1, 0, y_i)
    a00 -= c * c * inv;
    a02 -= c * c * (-yi) * inv;
    a22 -= c * c * yi * yi * inv;
    b0 -= c * (-1.0) * wheel_rhs[i] * inv;
    b2 -= c * yi * wheel_rhs[i] * inv;
  }
  // 3×3 symmetric solve by cofactors (S is SPD).
  const double c00 = a11 * a22 - a12 * a12;
  const double c01 = a02 * a12 - a01 * a22;
  const double c02 = a01 * a12 - a02 * a11;
  const double c11 = a00 * a22 - a02 * a02;
  const double c12 = a01 * a02 - a00 * a12;
  const double c22 = a00 * a11 - a01 * a01;
  const double inv_det = 1.0 / (a00 * c00 + a01 * c01 + a02 * c02);
  const double dvx = (c00 * b0 + c01 * b1 + c02 * b2) * inv_det;
  const double dvy = (c01 * b0 + c11 * b1 + c12 * b2) * inv_det;
  const double dwz = (c02 * b0 + c12 * b1 + c22 * b2) * inv_det;

  double motor_power = 0.0;
  for (int i = 0; i < kNumWheels; ++i) {
    const double yi = wheel_position_[i].y;
    const double coupled = coupling[i] * (-dvx + yi * dwz);
    const double domega = (wheel_rhs[i] - coupled) / wheel_diag[i];
    double& omega = state->wheel_speed[i];
    omega += domega;
    if (!saturated[i]) {
      state->speed_error_integral[i] += h * (state->wheel_reference[i] - omega);
      torque[i] -= p.motor_kp * domega;  // the torque the implicit step applied
    }
    motor_power += torque[i] * omega;
  }

  // Symplectic pose update in the world frame, then velocity into the new body frame.
  const double vx = body.vx + dvx;
  const double vy = body.vy + dvy;
  const double wz = body.wz + dwz;
  const double c = std::cos(body.psi);
  const double sn = std::sin(body.psi);
  body.px += h * (c * vx - sn * vy);
  body.py += h * (sn * vx + c * vy);
  const double dpsi = h * wz;
  body.psi += dpsi;
  const double cd = std::cos(dpsi);
  const double sd = std::sin(dpsi);
  body.vx = cd * vx + sd * vy;
  body.vy = -sd * vx + cd * vy;
  body.wz = wz;
  if (info != nullptr) info->motor_power_w = motor_power;
}

double VehicleModel::KineticEnergy(const VehicleState& state) const {
  const State& b = state.body;
  double wheels = 0.0;
  for (double omega : state.wheel_speed) wheels += omega * omega;
  return 0.5 * params_.mass_kg * (b.vx * b.vx + b.vy * b.vy) + 0.5 * params_.yaw_inertia_kgm2 * b.wz * b.wz +
         0.5 * params_.wheel_inertia_kgm2 * wheels;
}

}  // namespace terrafe::sim
