#pragma once
// Bursty logs from clean ones: the odometry is sampled at its own rate but the recorder
// receives it in bursts, so the logged times (both "Time" and "time") are receive times:
// rows microseconds apart that still advance a full sample period each. This is what
// some real robots' logs look like when odometry crosses a congested link.
//
// Each odometry row sampled at t is delivered with the first burst at or after t; bursts
// leave every burst_period_s (+- jitter), and the rows of one burst are logged
// row_spacing_s apart. Commands and triggers (recorded on the recorder's own clock) are
// unchanged. Deterministic for a given seed.

#include <algorithm>
#include <cmath>
#include <cstdint>

#include "terrafe/core/driving_log.h"
#include "terrafe/core/rng.h"

namespace terrafe::data::testing {

struct BurstSpec {
  double burst_period_s = 0.2;     // mean time between bursts
  double burst_jitter_s = 0.05;    // uniform +- on each burst's departure
  double row_spacing_s = 2e-6;     // receive-time spacing of the rows in one burst
  double latency_s = 0.003;        // transport delay of a burst
  std::uint64_t seed = 7;
};

inline DrivingLog MakeBurstyLog(const DrivingLog& clean, const BurstSpec& spec = {}) {
  DrivingLog out = clean;
  if (clean.odom.empty()) return out;
  Rng rng(spec.seed);
  double burst_time = clean.odom.front().stamp;  // the first burst carries the first row
  std::size_t in_burst = 0;
  for (OdomSample& s : out.odom) {
    while (s.stamp > burst_time) {
      const double jitter = spec.burst_jitter_s > 0 ? rng.Uniform(-spec.burst_jitter_s, spec.burst_jitter_s) : 0.0;
      burst_time += std::max(spec.burst_period_s + jitter, 1e-3);
      in_burst = 0;
    }
    const double received = burst_time + spec.latency_s + static_cast<double>(in_burst++) * spec.row_spacing_s;
    s.record_time = received;
    s.stamp = received;
  }
  out.name = clean.name + "-bursty";
  return out;
}

}  // namespace terrafe::data::testing
