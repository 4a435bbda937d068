#pragma once
// Sample-time recovery for odometry logged at its *receive* time.
//
// Some logs receive odometry in bursts: rows microseconds apart that still advance a full
// sample period each (~1 cm at 1 m/s and 100 Hz). Taken at face value those rows imply
// speeds of kilometres per second; the sample time is not the receive time. When a run is
// bunched like that, its sample times are recovered as follows:
//  1. pieces: the run is cut at silences longer than max_outage_s (and where time goes
//     backwards), each piece fitted on its own;
//  2. rate: per piece, the odometry's own period T is the median of lagged slopes
//     (r[k+L] - r[k]) / L over ~lag_s of rows: robust to bursts and to a few outages;
//  3. dejittering fit: t_k = t_0 + k T + o(k), where o is the slow drift of the offset:
//     the lower envelope of r_k - k T per block of ~block_s (the freshest row of a burst is
//     the one received closest to its sampling), linearly interpolated between blocks;
//  4. cross-check against the pose increments: between consecutive distinct measurements
//     while moving, the implied speed |dp|/dt must agree with the logged speed (within a
//     factor of 2) more often after re-timing than before, and for at least
//     min_agreement of them; otherwise the receive times are kept and the reason reported.
// Exact duplicates (a row identical to the previous one, time included) share the time of
// the row they repeat.

#include <cstddef>
#include <string>
#include <vector>

#include "terrafe/core/driving_log.h"

namespace terrafe::data {

struct SampleTimeOptions {
  bool enabled = true;             // false: always use the logged times
  double burst_interval_s = 1e-3;  // a new measurement closer than this to the previous row is bunched
  double burst_fraction = 0.2;     // re-time a run when at least this fraction of new measurements are bunched
  double max_outage_s = 1.0;       // a longer silence cuts the fit into pieces
  double lag_s = 2.0;              // span of the lagged slopes of the rate estimate
  double block_s = 2.0;            // span of one block of the offset envelope
  double moving_speed_mps = 0.1;   // increments at lower logged speeds are not cross-checked
  double min_agreement = 0.6;      // fraction of moving increments that must agree after re-timing

  bool IsValid(std::string* error) const;
};

struct SampleTimeReport {
  std::size_t new_measurements = 0;  // intervals to a row with a new payload
  std::size_t bunched = 0;           // of those, closer than burst_interval_s
  bool retimed = false;
  std::size_t pieces = 0;
  double period_s = 0.0;             // recovered period (median over pieces), when retimed
  double max_shift_s = 0.0;          // max |sample time - logged time|
  double rms_shift_s = 0.0;
  double agreement_before = 0.0;     // fraction of moving increments whose implied speed agrees
  double agreement_after = 0.0;
  std::size_t checked_increments = 0;
  std::string rejected;              // why a bunched run was not re-timed (empty otherwise)

  double bunched_fraction() const;
  bool bunched_run(const SampleTimeOptions& options) const;
  // One line: "re-timed: 48% of new measurements bunched (< 1 ms apart); period 10.00 ms
  // (100.0 Hz) in 1 piece; times moved by up to 203 ms (rms 101 ms); speeds agree 12% -> 99%",
  // or "not bunched (2% < 1 ms apart)", or "bunched ... but kept: <reason>".
  std::string Describe() const;
};

// The sample time of every row of `odom` (same size), given the logged times `logged`
// (one per row, on the clock the caller uses). Returns `logged` unchanged when the run is
// not bunched, recovery is disabled or rejected. Throws OptionsError for invalid options.
std::vector<double> RecoverSampleTimes(const std::vector<OdomSample>& odom, const std::vector<double>& logged,
                                       const SampleTimeOptions& options = {}, SampleTimeReport* report = nullptr);

}  // namespace terrafe::data
