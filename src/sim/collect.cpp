#include "terrafe/sim/collect.h"

#include <algorithm>
#include <cmath>
#include <memory>
#include <numbers>

#include <fmt/format.h>

#include "terrafe/core/memory.h"
#include "terrafe/core/options.h"
#include "terrafe/core/rng.h"
#include "terrafe/core/se2.h"
#include "terrafe/sim/simulator.h"

namespace terrafe::sim {

bool CollectOptions::IsValid(std::string* error) const {
  OptionsChecker check("CollectOptions");
  check.Require(!scene.empty(), "scene", "\"\"", "must name a terrain");
  check.Require(std::isfinite(duration_s) && duration_s > 0 && duration_s <= kMaxDurationS, "duration_s", duration_s,
                "must be in (0, 86400] s (one day; --minutes <= 1440)");
  check.Require(std::isfinite(physics_dt_s) && physics_dt_s > 0 && physics_dt_s <= 0.005, "physics_dt_s",
                physics_dt_s, "must be in (0, 0.005]");
  check.Require(std::isfinite(command_rate_hz) && command_rate_hz > 0 && command_rate_hz * physics_dt_s <= 1.0,
                "command_rate_hz", command_rate_hz, "must be > 0 and <= 1/physics_dt_s");
  check.Require(std::isfinite(odom_rate_hz) && odom_rate_hz > 0 && odom_rate_hz * physics_dt_s <= 1.0,
                "odom_rate_hz", odom_rate_hz, "must be > 0 and <= 1/physics_dt_s");
  check.Require(std::isfinite(max_speed_mps) && max_speed_mps > 0 && max_speed_mps <= vehicle.max_speed_mps,
                "max_speed_mps", max_speed_mps, "must be in (0, vehicle.max_speed_mps]");
  check.Require(std::isfinite(max_yaw_rate_radps) && max_yaw_rate_radps > 0 &&
                    max_yaw_rate_radps <= vehicle.max_yaw_rate_radps,
                "max_yaw_rate_radps", max_yaw_rate_radps, "must be in (0, vehicle.max_yaw_rate_radps]");
  check.Require(std::isfinite(area_half_size_m) && area_half_size_m >= 10, "area_half_size_m", area_half_size_m,
                "must be >= 10");
  check.Require(std::isfinite(waypoint_radius_m) && waypoint_radius_m > 0, "waypoint_radius_m", waypoint_radius_m,
                "must be > 0");
  check.Require(excitation >= 0 && excitation <= 1, "excitation", excitation, "must be in [0, 1]");
  std::string own, odom_error, vehicle_error;
  const bool ok = check.Finish(&own) & odometry.IsValid(&odom_error) & vehicle.IsValid(&vehicle_error);
  if (error != nullptr) {
    *error = own;
    for (const std::string* part : {&odom_error, &vehicle_error}) {
      if (part->empty()) continue;
      if (!error->empty()) *error += "; ";
      *error += *part;
    }
  }
  return ok;
}

namespace {

// The waypoint-following driver with random excitation (see collect.h).
class ExcitationDriver {
 public:
  ExcitationDriver(const CollectOptions& options, Rng rng)
      : options_(options), rng_(std::move(rng)), dt_(1.0 / options.command_rate_hz) {}

  Command Next(const State& s, double t) {
    const double v_max = options_.max_speed_mps;
    const double w_max = options_.max_yaw_rate_radps;
    if (!has_waypoint_ || t > waypoint_deadline_ ||
        std::hypot(waypoint_.x - s.px, waypoint_.y - s.py) <= options_.waypoint_radius_m) {
      NewWaypoint(s, t);
    }
    if (t >= mode_end_) NewMode(s, t);

    // Kinematic unicycle heading controller towards the waypoint.
    const double heading_error = WrapAngle(std::atan2(waypoint_.y - s.py, waypoint_.x - s.px) - s.psi);
    const double follow_w = std::clamp(1.5 * heading_error, -w_max, w_max);
    const double follow_v = segment_speed_ * std::max(0.2, std::cos(heading_error));

    // Ornstein–Uhlenbeck noise, time constant 1 s.
    const double decay = std::exp(-dt_);
    const double spread = std::sqrt(1.0 - decay * decay);
    noise_v_ = decay * noise_v_ + spread * rng_.Normal(0.0, 0.5 * options_.excitation);
    noise_w_ = decay * noise_w_ + spread * rng_.Normal(0.0, 0.3 * options_.excitation);

    Command u;
    switch (mode_) {
      case Mode::kFollow:
        u = {follow_v + noise_v_, follow_w + noise_w_};
        break;
      case Mode::kHold:
        u = held_;
        break;
      case Mode::kBrake:
        u = {0.0, 0.0};
        break;
      case Mode::kSweep:
        u = {segment_speed_, sweep_amplitude_ * std::sin(2.0 * std::numbers::pi * (t - mode_start_) / sweep_period_)};
        break;
      case Mode::kSprint:
        u = {held_.v, follow_w};
        break;
    }
    u.v = std::clamp(u.v, 0.0, v_max);
    u.w = std::clamp(u.w, -w_max, w_max);
    return u;
  }

 private:
  enum class Mode { kFollow, kHold, kBrake, kSweep, kSprint };

  void NewWaypoint(const State& s, double t) {
    const double a = options_.area_half_size_m;
    const State& c = options_.start;
    for (int attempt = 0; attempt < 100; ++attempt) {
      waypoint_ = {c.px + rng_.Uniform(-a, a), c.py + rng_.Uniform(-a, a)};
      if (std::hypot(waypoint_.x - s.px, waypoint_.y - s.py) >= std::min(10.0, a)) break;
    }
    has_waypoint_ = true;
    waypoint_deadline_ = t + 60.0;
    segment_speed_ = rng_.Uniform(0.5, options_.max_speed_mps);
  }

  void NewMode(const State& s, double t) {
    const double a = options_.area_half_size_m;
    const bool outside = std::abs(s.px - options_.start.px) > 1.2 * a || std::abs(s.py - options_.start.py) > 1.2 * a;
    const double e = options_.excitation;
    const double pick = rng_.Uniform();
    // Shares at full excitation: follow .35, hold .2, brake .1, sweep .2, sprint .15.
    if (outside || pick >= 0.65 * e) {
      mode_ = Mode::kFollow;
    } else if (pick < 0.20 * e) {
      mode_ = Mode::kHold;
    } else if (pick < 0.30 * e) {
      mode_ = Mode::kBrake;
    } else if (pick < 0.50 * e) {
      mode_ = Mode::kSweep;
    } else {
      mode_ = Mode::kSprint;
    }
    double duration = 0.0;
    switch (mode_) {
      case Mode::kFollow:
        duration = rng_.Uniform(3.0, 10.0);
        break;
      case Mode::kHold:
        held_ = {rng_.Uniform(0.0, options_.max_speed_mps),
                 rng_.Uniform(-options_.max_yaw_rate_radps, options_.max_yaw_rate_radps)};
        duration = rng_.Uniform(0.5, 3.0);
        break;
      case Mode::kBrake:
        duration = rng_.Uniform(1.0, 3.0);
        break;
      case Mode::kSweep:
        sweep_amplitude_ = rng_.Uniform(0.3, 1.0) * options_.max_yaw_rate_radps;
        sweep_period_ = rng_.Uniform(1.5, 5.0);
        duration = rng_.Uniform(3.0, 8.0);
        break;
      case Mode::kSprint:
        held_ = {rng_.Uniform(std::min(3.0, options_.max_speed_mps), options_.max_speed_mps), 0.0};
        duration = rng_.Uniform(2.0, 5.0);
        break;
    }
    if (mode_ != Mode::kSprint) segment_speed_ = rng_.Uniform(0.5, options_.max_speed_mps);
    mode_start_ = t;
    mode_end_ = t + duration;
  }

  const CollectOptions& options_;
  Rng rng_;
  double dt_;
  bool has_waypoint_ = false;
  Vec2 waypoint_;
  double waypoint_deadline_ = 0.0;
  double segment_speed_ = 1.0;
  Mode mode_ = Mode::kFollow;
  double mode_start_ = 0.0;
  double mode_end_ = -1.0;
  Command held_;
  double sweep_amplitude_ = 0.0;
  double sweep_period_ = 1.0;
  double noise_v_ = 0.0;
  double noise_w_ = 0.0;
};

}  // namespace

DrivingLog CollectDrivingLog(const CollectOptions& options, const TerrainMap* map,
                             const std::function<void(double sim_time)>& progress) {
  Validate(options);
  std::shared_ptr<const World> world;
  if (map != nullptr) {
    world = std::make_shared<const World>(*map);
  } else {
    const TerrainLibrary library =
        options.terrain_config.empty() ? TerrainLibrary::BuiltIn() : LoadTerrainLibrary(options.terrain_config);
    world = std::make_shared<const World>(TerrainMap::Uniform(options.scene, library));
  }
  SimulatorOptions sim_options;
  sim_options.physics_dt_s = options.physics_dt_s;
  sim_options.vehicle = options.vehicle;
  Simulator sim(sim_options, world);
  sim.Reset(options.start);

  const Rng root(options.seed);
  ExcitationDriver driver(options, root.Fork(1));
  OdometrySensor sensor(options.odometry, root.Fork(2).seed());

  DrivingLog log;
  log.name = fmt::format("sim_{}_seed{}", map != nullptr ? std::string("map") : CanonicalSceneName(options.scene),
                         options.seed);
  const double dt = options.physics_dt_s;
  const auto total_steps = static_cast<std::int64_t>(std::llround(options.duration_s / dt));
  const auto odom_rows = static_cast<std::uint64_t>(options.duration_s * options.odom_rate_hz) + 2;
  const auto command_rows = static_cast<std::uint64_t>(options.duration_s * options.command_rate_hz) + 2;
  RequireMemory(SaturatingSum(SaturatingProduct({odom_rows, sizeof(OdomSample)}),
                              SaturatingProduct({command_rows, sizeof(CommandSample)})),
                "collect", fmt::format("duration_s = {} at odom_rate_hz = {}", options.duration_s, options.odom_rate_hz));
  log.odom.reserve(static_cast<std::size_t>(options.duration_s * options.odom_rate_hz) + 2);
  log.commands.reserve(static_cast<std::size_t>(options.duration_s * options.command_rate_hz) + 2);
  if (world->terrain().num_terrains() > 1) log.triggers.push_back({0.0, sim.terrain_name()});

  // Due times are k/rate on exact integer counters; a row is taken at the first physics
  // step at or after its due time (half a step of tolerance for rounding).
  std::int64_t odom_count = 0;
  std::int64_t command_count = 0;
  double next_progress = 1.0;
  Command command;
  for (std::int64_t step = 0; step <= total_steps; ++step) {
    const double t = sim.time();
    if (t + 0.5 * dt >= static_cast<double>(odom_count) / options.odom_rate_hz) {
      log.odom.push_back(sensor.Measure(sim.state(), t));
      ++odom_count;
    }
    if (step == total_steps) break;
    if (t + 0.5 * dt >= static_cast<double>(command_count) / options.command_rate_hz) {
      command = driver.Next(sim.state(), t);
      log.commands.push_back({t, command.v, 0.0, 0.0, 0.0, 0.0, command.w});
      ++command_count;
    }
    const std::size_t changes = sim.terrain_changes().size();
    sim.StepPhysics(command);
    if (sim.terrain_changes().size() != changes) log.triggers.push_back(sim.terrain_changes().back());
    if (progress && sim.time() >= next_progress) {
      progress(sim.time());
      next_progress += 1.0;
    }
  }
  return log;
}

}  // namespace terrafe::sim
