#pragma once
// Sample-time recovery for odometry logged at its *receive* time.
//
// Some logs receive odometry in bursts: rows microseconds apart that still advance a full
// sample period each (~1 cm at 1 m/s and 100 Hz). Taken at face value those rows imply
// speeds of kilometres per second; the sample time is not the receive time. Wherever
// measurements arrive bunched like that, their sample times are recovered as follows:
//  0. updates: the fit is over measurement updates (the first row of each new payload),
//     not rows: a re-published repeat of a measurement is part of its update, so a logger
//     that re-publishes at 100 Hz what changes at 10 Hz, stalls and flushes both, is
//     timed by its updates. Repeats keep their logged offset from their update (within
//     the update's interval);
//  1. pieces: the updates are cut at silences longer than max_outage_s (and where time
//     goes backwards);
//  2. rate: per piece, the updates' own period T is the median of lagged slopes
//     (r[k+L] - r[k]) / L over ~lag_s of updates: robust to bursts and to a few outages;
//  3. dejittering fit: t_k = t_0 + k T + o(k), where o is the slow drift of the offset:
//     the lower envelope of r_k - k T per block of ~block_s (the freshest row of a burst is
//     the one received closest to its sampling), linearly interpolated between blocks;
//  4. the decision, per piece (with at least 3 bunched updates), from the evidence:
//     between consecutive updates while moving, the implied speed |dp|/dt must agree with
//     the logged speed (within a factor of 2) for at least min_agreement of them after
//     re-timing, never less often than before, and either a quarter fewer of them may
//     disagree or the median speed error |log(implied / logged)| must be a tenth smaller;
//     a piece with fewer than 20 moving increments is
//     re-timed when at least burst_fraction of its updates are bunched. Otherwise the
//     piece keeps its receive times, and when the run is bunched (burst_fraction of all
//     its new measurements) the reason is reported.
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
  double burst_fraction = 0.2;     // a run this bunched is reported; a piece too still to check is re-timed at it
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
  bool retimed = false;              // at least one piece re-timed
  std::size_t pieces = 0;
  std::size_t pieces_retimed = 0;
  double period_s = 0.0;             // the rows' period (median over re-timed pieces), when retimed
  double update_period_s = 0.0;      // the measurement updates' period (what the fit recovers)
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
