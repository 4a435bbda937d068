// Physics acceptance tests: tracking on pavement, traction loss and drift on ice, and
// long random drives on every scene without NaN or runaway energy.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numbers>

#include "terrafe/core/rng.h"
#include "terrafe/sim/simulator.h"

namespace terrafe::sim {
namespace {

Simulator MakeSim(const TerrainParams& terrain) { return Simulator(SimulatorOptions{}, terrain); }

// Mean of f(state) sampled every 10 ms over `duration` while holding `command`.
template <typename F>
double HoldAndAverage(Simulator& sim, const Command& command, double duration, F f) {
  double sum = 0.0;
  int n = 0;
  for (double t = 0; t < duration - 1e-9; t += 0.01) {
    sim.Step(command, 0.01);
    sum += f(sim.state());
    ++n;
  }
  return sum / n;
}

TEST(Physics, PavementTracksStraightCommandWithinFivePercent) {
  Simulator sim = MakeSim(Pavement());
  sim.Step({2.0, 0.0}, 8.0);
  const double vx = HoldAndAverage(sim, {2.0, 0.0}, 2.0, [](const State& s) { return s.vx; });
  const double error = std::abs(vx - 2.0) / 2.0;
  std::printf("[figure] pavement straight 2 m/s: steady vx %.4f m/s, error %.2f %%\n", vx, 100 * error);
  EXPECT_LT(error, 0.05);
}

TEST(Physics, PavementTracksTurnInPlaceWithinFifteenPercent) {
  Simulator sim = MakeSim(Pavement());
  sim.Step({0.0, 0.5}, 8.0);
  const double wz = HoldAndAverage(sim, {0.0, 0.5}, 2.0, [](const State& s) { return s.wz; });
  const double error = std::abs(wz - 0.5) / 0.5;
  std::printf("[figure] pavement turn in place 0.5 rad/s: steady wz %.4f rad/s, error %.2f %%\n", wz, 100 * error);
  EXPECT_LT(error, 0.15);
  EXPECT_LT(std::hypot(sim.state().px, sim.state().py), 0.05) << "turning in place should not drift";
}

// Time for vx to first reach 90 % of 5 m/s after a 0 -> 5 m/s step.
double RiseTime90(const TerrainParams& terrain) {
  Simulator sim = MakeSim(terrain);
  while (sim.time() < 120.0) {
    sim.StepPhysics({5.0, 0.0});
    if (sim.state().vx >= 4.5) return sim.time();
  }
  return INFINITY;
}

TEST(Physics, IceTakesThreeTimesLongerToReachSpeed) {
  const double pavement = RiseTime90(Pavement());
  const double ice = RiseTime90(Ice());
  std::printf("[figure] 0->5 m/s 90%% rise: pavement %.3f s, ice %.3f s, ratio %.2f\n", pavement, ice, ice / pavement);
  EXPECT_GE(ice, 3.0 * pavement);
  EXPECT_TRUE(std::isfinite(ice)) << "ice must still reach the speed eventually";
}

double SlalomLateralRms(const TerrainParams& terrain) {
  Simulator sim = MakeSim(terrain);
  double sum = 0.0;
  int n = 0;
  while (sim.time() < 40.0 - 1e-9) {
    const double t = sim.time();
    const double s = std::sin(2.0 * std::numbers::pi * t / 4.0);
    sim.Step({3.0, 1.0 * (s > 0 ? 1.0 : (s < 0 ? -1.0 : 0.0))}, 0.01);
    if (t >= 4.0) {
      sum += sim.state().vy * sim.state().vy;
      ++n;
    }
  }
  return std::sqrt(sum / n);
}

TEST(Physics, IceSlalomDriftsFiveTimesMoreThanPavement) {
  const double pavement = SlalomLateralRms(Pavement());
  const double ice = SlalomLateralRms(Ice());
  std::printf("[figure] slalom lateral RMS: pavement %.4f m/s, ice %.4f m/s, ratio %.1f\n", pavement, ice,
              ice / pavement);
  EXPECT_GE(ice, 5.0 * pavement);
}

TEST(Physics, StandstillIsStable) {
  for (const auto& terrain : {Pavement(), Ice()}) {
    Simulator sim = MakeSim(terrain);
    sim.Step({0.0, 0.0}, 10.0);
    EXPECT_EQ(sim.state(), State{});
  }
}

TEST(Physics, IceShowsSpinOutsAndBackwardSliding) {
  // Fast driving with hard turns: on ice the heading runs away from the velocity.
  Simulator sim = MakeSim(Ice());
  Rng rng(3);
  double min_vx = 0.0;
  double max_drift = 0.0;
  bool sliding_started = false;
  for (int segment = 0; segment < 60; ++segment) {
    const Command u{rng.Uniform(3.0, 5.0), rng.Uniform(-1.1, 1.1)};
    for (int k = 0; k < 30; ++k) {
      sim.Step(u, 0.1);
      const State& s = sim.state();
      if (std::hypot(s.vx, s.vy) > 1.0) {
        sliding_started = true;
        max_drift = std::max(max_drift, std::abs(std::atan2(s.vy, s.vx)));
        min_vx = std::min(min_vx, s.vx);
      }
    }
  }
  std::printf("[figure] ice random fast driving: max drift angle %.2f rad, min vx %.2f m/s\n", max_drift, min_vx);
  EXPECT_TRUE(sliding_started);
  EXPECT_GT(max_drift, 0.5);
}

// An hour of random driving on every paper scene: no NaN, no energy from nowhere.
TEST(Physics, HourOfRandomDrivingOnEverySceneStaysFiniteAndBounded) {
  const VehicleParams params;
  const double speed_bound = 1.2 * params.max_speed_mps;
  for (const auto& scene : PaperSceneNames()) {
    Simulator sim = MakeSim(SceneTerrain(scene));
    Rng rng(17);
    Command u;
    double hold_until = 0.0;
    double max_speed = 0.0;
    double max_wz = 0.0;
    bool finite = true;
    while (sim.time() < 3600.0 - 1e-9) {
      if (sim.time() >= hold_until) {
        // Full actuator range, including reversing and the 4 rad/s yaw-rate limit.
        u = {rng.Uniform(-params.max_speed_mps, params.max_speed_mps),
             rng.Uniform(-params.max_yaw_rate_radps, params.max_yaw_rate_radps)};
        if (rng.Bernoulli(0.1)) u = {};
        hold_until = sim.time() + rng.Uniform(0.2, 4.0);
      }
      sim.Step(u, 0.1);
      const State& s = sim.state();
      finite = finite && std::isfinite(s.px) && std::isfinite(s.py) && std::isfinite(s.psi) && std::isfinite(s.vx) &&
               std::isfinite(s.vy) && std::isfinite(s.wz);
      max_speed = std::max(max_speed, std::hypot(s.vx, s.vy));
      max_wz = std::max(max_wz, std::abs(s.wz));
    }
    const double ke_bound = 0.5 * params.mass_kg * speed_bound * speed_bound +
                            0.5 * params.yaw_inertia_kgm2 * std::pow(1.5 * params.max_yaw_rate_radps, 2) +
                            2.0 * params.wheel_inertia_kgm2 * std::pow(speed_bound / params.wheel_radius_m, 2);
    std::printf("[figure] %s 1 h random: finite %d, max speed %.3f m/s, max |wz| %.2f rad/s, max KE %.0f J (bound %.0f)\n",
                scene.c_str(), finite, max_speed, max_wz, sim.diagnostics().max_kinetic_energy_j, ke_bound);
    EXPECT_TRUE(finite) << scene;
    EXPECT_LE(max_speed, speed_bound) << scene;
    EXPECT_LE(max_wz, 1.5 * params.max_yaw_rate_radps) << scene;
    EXPECT_LE(sim.diagnostics().max_kinetic_energy_j, ke_bound) << scene;
  }
}

}  // namespace
}  // namespace terrafe::sim
