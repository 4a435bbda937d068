#pragma once
// Bursty logs from clean ones: the odometry is sampled at its own rate but the recorder
// receives it in bursts, so the logged times (both "Time" and "time") are receive times:
// rows microseconds apart that still advance a full sample period each. This is what
// some real robots' logs look like when odometry crosses a congested link.
//
// Three patterns (BurstSpec):
//  - a congested link (the default): each odometry row sampled at t is delivered with the
//    first burst at or after t; bursts leave every burst_period_s (+- jitter), and the
//    rows of one burst are logged row_spacing_s apart;
//  - congestion now and then (congested_fraction < 1): time is cut into episodes of
//    episode_s, that share of them congested (spread evenly); outside them rows are received
//    latency_s after they were sampled (and never before the row received before them);
//  - a logger that stalls and flushes every flush_every_updates measurement updates
//    (flush_every_updates > 0, instead of timed bursts): the rows of those updates,
//    re-published repeats of a measurement included, are logged together, row_spacing_s
//    apart, when the next update after them arrives.
// Commands and triggers (recorded on the recorder's own clock) are unchanged.
// Deterministic for a given seed.

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include "terrafe/core/driving_log.h"
#include "terrafe/core/rng.h"

namespace terrafe::data::testing {

struct BurstSpec {
  double burst_period_s = 0.2;     // mean time between bursts
  double burst_jitter_s = 0.05;    // uniform +- on each burst's departure
  double row_spacing_s = 2e-6;     // receive-time spacing of the rows in one burst
  double latency_s = 0.003;        // transport delay of a burst
  std::uint64_t seed = 7;
  double congested_fraction = 1.0;  // share of episodes received in bursts
  double episode_s = 5.0;           // length of one congested or clear episode
  int flush_every_updates = 0;      // > 0: the stalling logger instead of timed bursts
};

inline bool SameMeasurement(const OdomSample& a, const OdomSample& b) {
  return a.x == b.x && a.y == b.y && a.yaw == b.yaw && a.vx == b.vx && a.vy == b.vy && a.wz == b.wz;
}

inline DrivingLog MakeBurstyLog(const DrivingLog& clean, const BurstSpec& spec = {}) {
  DrivingLog out = clean;
  out.name = clean.name + "-bursty";
  if (clean.odom.empty()) return out;
  Rng rng(spec.seed);
  if (spec.flush_every_updates > 0) {
    // The first row of each measurement update; the rows of updates [bN, (b+1)N) are
    // flushed when update (b+1)N arrives (the last block one period after its last row).
    std::vector<std::size_t> update_of(clean.odom.size(), 0), first_row{0};
    for (std::size_t i = 1; i < clean.odom.size(); ++i) {
      const bool fresh = !SameMeasurement(clean.odom[i], clean.odom[i - 1]);
      update_of[i] = update_of[i - 1] + (fresh ? 1 : 0);
      if (fresh) first_row.push_back(i);
    }
    const auto n = static_cast<std::size_t>(spec.flush_every_updates);
    std::size_t in_burst = 0, block = 0;
    for (std::size_t i = 0; i < out.odom.size(); ++i) {
      const std::size_t b = update_of[i] / n;
      if (b != block) in_burst = 0;
      block = b;
      const std::size_t flush_update = (b + 1) * n;
      const double flush = flush_update < first_row.size()
                               ? clean.odom[first_row[flush_update]].stamp
                               : clean.odom.back().stamp + spec.burst_period_s;
      const double received = flush + spec.latency_s + static_cast<double>(in_burst++) * spec.row_spacing_s;
      out.odom[i].record_time = out.odom[i].stamp = received;
    }
    return out;
  }
  double burst_time = clean.odom.front().stamp;  // the first burst carries the first row
  std::size_t in_burst = 0;
  double previous = -1e300;
  bool congested = true;
  for (OdomSample& s : out.odom) {
    while (s.stamp > burst_time) {
      const double jitter = spec.burst_jitter_s > 0 ? rng.Uniform(-spec.burst_jitter_s, spec.burst_jitter_s) : 0.0;
      burst_time += std::max(spec.burst_period_s + jitter, 1e-3);
      in_burst = 0;
    }
    if (spec.congested_fraction < 1.0) {
      const long e = static_cast<long>(std::floor((s.stamp - clean.odom.front().stamp) / spec.episode_s));
      // Episode e is congested when (e + 1) f passes an integer: a share f of them, spread out.
      congested = std::floor(static_cast<double>(e + 1) * spec.congested_fraction) >
                  std::floor(static_cast<double>(e) * spec.congested_fraction);
    }
    double received = burst_time + spec.latency_s + static_cast<double>(in_burst++) * spec.row_spacing_s;
    if (!congested) received = std::max(s.stamp + spec.latency_s, previous + spec.row_spacing_s);
    previous = received;
    s.record_time = received;
    s.stamp = received;
  }
  return out;
}

}  // namespace terrafe::data::testing
