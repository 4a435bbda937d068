#include "terrafe/data/sample_times.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <fmt/format.h>

#include "terrafe/core/error.h"
#include "terrafe/core/options.h"

namespace terrafe::data {
namespace {

bool SamePayload(const OdomSample& a, const OdomSample& b) {
  return a.x == b.x && a.y == b.y && a.yaw == b.yaw && a.vx == b.vx && a.vy == b.vy && a.wz == b.wz;
}

bool SameRow(const OdomSample& a, const OdomSample& b) {
  return a.record_time == b.record_time && a.stamp == b.stamp && SamePayload(a, b);
}

double Median(std::vector<double> values) {
  if (values.empty()) return 0.0;
  const auto mid = values.begin() + static_cast<std::ptrdiff_t>(values.size() / 2);
  std::nth_element(values.begin(), mid, values.end());
  return *mid;
}

// Fraction of moving increments between consecutive distinct measurements (rows `order`)
// whose implied speed is within a factor of 2 of the logged speed; *median_error (may be
// null): the median of |log(implied / logged)| over them.
double SpeedAgreement(const std::vector<OdomSample>& odom, const std::vector<std::size_t>& order,
                      const std::vector<double>& times, double moving_speed, std::size_t* checked,
                      double* median_error = nullptr) {
  std::size_t agree = 0, total = 0;
  std::vector<double> errors;
  std::size_t prev = order.empty() ? 0 : order.front();
  for (std::size_t j = 1; j < order.size(); ++j) {
    const std::size_t i = order[j];
    if (SamePayload(odom[i], odom[prev])) continue;
    const double logged =
        0.5 * (std::hypot(odom[i].vx, odom[i].vy) + std::hypot(odom[prev].vx, odom[prev].vy));
    const double dt = times[i] - times[prev];
    if (logged >= moving_speed && dt > 0) {
      const double implied = std::hypot(odom[i].x - odom[prev].x, odom[i].y - odom[prev].y) / dt;
      ++total;
      if (implied <= 2.0 * logged && implied >= 0.5 * logged) ++agree;
      if (median_error != nullptr) errors.push_back(implied > 0 ? std::abs(std::log(implied / logged)) : 1e9);
    }
    prev = i;
  }
  if (checked != nullptr) *checked = total;
  if (median_error != nullptr) *median_error = errors.empty() ? 0.0 : Median(std::move(errors));
  return total > 0 ? static_cast<double>(agree) / static_cast<double>(total) : 0.0;
}

// Fits t_k = t_0 + k T + o(k) to the receive times r of one piece (rows in order).
void FitPiece(const std::vector<double>& r, const SampleTimeOptions& options, std::vector<double>* t, double* period) {
  const std::size_t m = r.size();
  t->assign(r.begin(), r.end());
  *period = 0.0;
  if (m < 3 || r.back() <= r.front()) return;
  const double mean_period = (r.back() - r.front()) / static_cast<double>(m - 1);
  // Rate: the median of lagged slopes.
  const std::size_t lag =
      std::clamp<std::size_t>(static_cast<std::size_t>(std::llround(options.lag_s / mean_period)), 1, m - 1);
  std::vector<double> slopes;
  slopes.reserve(m - lag);
  for (std::size_t k = 0; k + lag < m; ++k) slopes.push_back((r[k + lag] - r[k]) / static_cast<double>(lag));
  const double T = Median(std::move(slopes));
  if (!(T > 0)) return;
  *period = T;
  // Offset drift: the lower envelope of r_k - k T per block, interpolated between blocks.
  const std::size_t block =
      std::clamp<std::size_t>(static_cast<std::size_t>(std::llround(options.block_s / T)), 2, m);
  std::vector<double> centers, offsets;
  for (std::size_t b = 0; b < m; b += block) {
    // A short last block (a burst or two) joins the one before: its minimum says little.
    std::size_t end = std::min(m, b + block);
    if (m - end < block / 2) end = m;
    double low = r[b] - static_cast<double>(b) * T;
    for (std::size_t k = b + 1; k < end; ++k) low = std::min(low, r[k] - static_cast<double>(k) * T);
    centers.push_back(0.5 * static_cast<double>(b + end - 1));
    offsets.push_back(low);
    if (end == m) break;
  }
  std::size_t seg = 0;
  for (std::size_t k = 0; k < m; ++k) {
    const double x = static_cast<double>(k);
    while (seg + 2 < centers.size() && x > centers[seg + 1]) ++seg;
    double offset = offsets[seg];
    if (centers.size() > 1) {
      const double w = std::clamp((x - centers[seg]) / (centers[seg + 1] - centers[seg]), 0.0, 1.0);
      offset = (1.0 - w) * offsets[seg] + w * offsets[seg + 1];
    }
    (*t)[k] = x * T + offset;
  }
}

}  // namespace

bool SampleTimeOptions::IsValid(std::string* error) const {
  OptionsChecker check("SampleTimeOptions");
  check.Require(burst_interval_s > 0, "burst_interval_s", burst_interval_s, "must be > 0");
  check.Require(burst_fraction > 0 && burst_fraction <= 1, "burst_fraction", burst_fraction, "must be in (0, 1]");
  check.Require(max_outage_s > burst_interval_s, "max_outage_s", max_outage_s, "must be > burst_interval_s");
  check.Require(lag_s > 0, "lag_s", lag_s, "must be > 0");
  check.Require(block_s > 0, "block_s", block_s, "must be > 0");
  check.Require(moving_speed_mps >= 0, "moving_speed_mps", moving_speed_mps, "must be >= 0");
  check.Require(min_agreement >= 0 && min_agreement <= 1, "min_agreement", min_agreement, "must be in [0, 1]");
  return check.Finish(error);
}

double SampleTimeReport::bunched_fraction() const {
  return new_measurements > 0 ? static_cast<double>(bunched) / static_cast<double>(new_measurements) : 0.0;
}

bool SampleTimeReport::bunched_run(const SampleTimeOptions& options) const {
  return new_measurements > 0 && bunched_fraction() >= options.burst_fraction;
}

std::string SampleTimeReport::Describe() const {
  const std::string bunching = fmt::format("{:.0f}% of new measurements bunched", 100.0 * bunched_fraction());
  if (retimed) {
    const std::string updates =
        update_period_s > 1.5 * period_s ? fmt::format(", measurements updated every {:.1f} ms", update_period_s * 1e3)
                                         : std::string();
    return fmt::format("re-timed: {}; period {:.2f} ms ({:.1f} Hz){} in {} of {} piece(s); times moved by up to {:.0f} "
                       "ms (rms {:.0f} ms); implied speeds agree {:.0f}% -> {:.0f}% of {} moving increments",
                       bunching, period_s * 1e3, period_s > 0 ? 1.0 / period_s : 0.0, updates, pieces_retimed, pieces,
                       max_shift_s * 1e3, rms_shift_s * 1e3, 100.0 * agreement_before, 100.0 * agreement_after,
                       checked_increments);
  }
  if (!rejected.empty()) return fmt::format("kept logged times ({}): {}", bunching, rejected);
  return fmt::format("logged times kept ({})", bunching);
}

std::vector<double> RecoverSampleTimes(const std::vector<OdomSample>& odom, const std::vector<double>& logged,
                                       const SampleTimeOptions& options, SampleTimeReport* report_out) {
  Validate(options);
  if (logged.size() != odom.size()) throw Error("RecoverSampleTimes: one logged time per odometry row is required");
  SampleTimeReport report;
  std::vector<double> times = logged;
  // The rows that count as samples (exact duplicates are not), and among them the
  // measurement updates: the first row of each new payload. Re-published repeats of a
  // measurement belong to its update; the fit is over updates, so a logger that
  // re-publishes at 100 Hz what changes at 10 Hz is timed by its 10 Hz.
  std::vector<std::size_t> order;
  std::vector<std::size_t> updates;  // indices into order
  order.reserve(odom.size());
  for (std::size_t i = 0; i < odom.size(); ++i) {
    if (i > 0 && SameRow(odom[i], odom[i - 1])) continue;
    if (order.empty() || !SamePayload(odom[i], odom[order.back()])) {
      if (!order.empty()) {
        ++report.new_measurements;
        const double d = logged[i] - logged[order.back()];
        if (d >= 0 && d < options.burst_interval_s) ++report.bunched;
      }
      updates.push_back(order.size());
    }
    order.push_back(i);
  }
  const auto finish = [&](std::vector<double> result) {
    if (report_out != nullptr) *report_out = report;
    return result;
  };
  if (!options.enabled || report.bunched == 0) return finish(std::move(times));

  // Pieces of updates at long silences and backward steps. Each piece is fitted on its
  // own and re-timed only when its own evidence says so: the pose increments between its
  // updates must agree with the logged speeds clearly more often with the recovered
  // times than with the logged ones (or, in a piece with too few moving increments to
  // tell, when at least burst_fraction of its updates are bunched).
  constexpr std::size_t kMinChecked = 20;
  constexpr std::size_t kMinBunched = 3;
  std::vector<double> recovered = logged;
  std::vector<double> update_periods, row_periods;
  std::string last_rejection;
  std::size_t bunched_pieces = 0;
  for (std::size_t a = 0; a < updates.size();) {
    std::size_t b = a + 1;
    std::size_t piece_bunched = 0;
    while (b < updates.size()) {
      const double d = logged[order[updates[b]]] - logged[order[updates[b - 1]]];
      if (d < 0 || d > options.max_outage_s) break;
      // Bunched: the update arrived right after the row before it (its update's last
      // repeat, or the update before), as counted in the report.
      const double since_row = logged[order[updates[b]]] - logged[order[updates[b] - 1]];
      piece_bunched += since_row >= 0 && since_row < options.burst_interval_s ? 1 : 0;
      ++b;
    }
    ++report.pieces;
    const std::size_t first = a, count = b - a;
    a = b;
    // A bunched update or two (a hiccup of the recorder) is no reason to re-time a piece.
    if (piece_bunched < kMinBunched) continue;
    ++bunched_pieces;
    std::vector<double> r(count);
    std::vector<std::size_t> rows(count);
    for (std::size_t j = 0; j < count; ++j) {
      rows[j] = order[updates[first + j]];
      r[j] = logged[rows[j]];
    }
    std::vector<double> t;
    double period = 0.0;
    FitPiece(r, options, &t, &period);
    if (!(period > 0)) {
      last_rejection = "no piece long enough to estimate the rate";
      continue;
    }
    std::size_t checked = 0;
    double error_before = 0.0, error_after = 0.0;
    const double before = SpeedAgreement(odom, rows, logged, options.moving_speed_mps, &checked, &error_before);
    std::vector<double> candidate = logged;
    for (std::size_t j = 0; j < count; ++j) candidate[rows[j]] = t[j];
    const double after = SpeedAgreement(odom, rows, candidate, options.moving_speed_mps, &checked, &error_after);
    const double bunched_share = static_cast<double>(piece_bunched) / static_cast<double>(std::max<std::size_t>(count - 1, 1));
    // Clearly better, never worse: a quarter fewer increments out by more than a factor of
    // 2, or a tenth smaller typical (median) speed error. On the shipped logs, whose few
    // bunched rows are a recorder's hiccups, the fit gains 1-3 % at most: not re-timed.
    const bool better =
        after >= before && ((1.0 - after) < 0.75 * (1.0 - before) || error_after < 0.9 * error_before);
    const bool confirmed = checked >= kMinChecked ? after >= options.min_agreement && better
                                                  : bunched_share >= options.burst_fraction;
    if (!confirmed) {
      last_rejection = fmt::format("pose increments do not confirm the recovered times (implied speeds agree {:.0f}% "
                                   "-> {:.0f}%, need {:.0f}%)",
                                   100.0 * before, 100.0 * after, 100.0 * options.min_agreement);
      continue;
    }
    // The update rows take their recovered times; the rows of each update (its
    // re-published repeats) keep their logged offset from it, within the update's interval.
    const std::size_t end_row = b < updates.size() ? updates[b] : order.size();
    for (std::size_t j = 0; j < count; ++j) {
      const std::size_t from = updates[first + j];
      const std::size_t to = first + j + 1 < updates.size() ? updates[first + j + 1] : order.size();
      const double next = j + 1 < count ? t[j + 1] : std::numeric_limits<double>::infinity();
      recovered[rows[j]] = t[j];
      for (std::size_t k = from + 1; k < std::min(to, end_row); ++k) {
        const double offset = std::max(0.0, logged[order[k]] - r[j]);
        recovered[order[k]] = std::min(t[j] + offset, t[j] + 0.999 * (next - t[j]));
      }
    }
    update_periods.push_back(period);
    // The rows' own period, for the report: the median lagged slope of their logged times.
    std::vector<double> row_times;
    for (std::size_t k = updates[first]; k < end_row; ++k) row_times.push_back(logged[order[k]]);
    std::vector<double> ignored;
    double row_period = 0.0;
    FitPiece(row_times, options, &ignored, &row_period);
    if (row_period > 0) row_periods.push_back(row_period);
    ++report.pieces_retimed;
  }
  // Duplicates keep the time of the row they repeat.
  for (std::size_t i = 1; i < odom.size(); ++i) {
    if (SameRow(odom[i], odom[i - 1])) recovered[i] = recovered[i - 1];
  }
  std::vector<std::size_t> update_rows;
  for (std::size_t u : updates) update_rows.push_back(order[u]);
  report.agreement_before =
      SpeedAgreement(odom, update_rows, logged, options.moving_speed_mps, &report.checked_increments);
  report.agreement_after =
      SpeedAgreement(odom, update_rows, recovered, options.moving_speed_mps, &report.checked_increments);
  if (report.pieces_retimed == 0) {
    // Bunched rows that no piece could re-time: named only when the run counts as bunched.
    if (report.bunched_run(options)) report.rejected = last_rejection;
    return finish(std::move(times));
  }
  report.retimed = true;
  report.update_period_s = Median(update_periods);
  report.period_s = row_periods.empty() ? report.update_period_s : Median(row_periods);
  double sum_sq = 0.0;
  for (std::size_t i = 0; i < recovered.size(); ++i) {
    const double shift = std::abs(recovered[i] - logged[i]);
    report.max_shift_s = std::max(report.max_shift_s, shift);
    sum_sq += shift * shift;
  }
  report.rms_shift_s = recovered.empty() ? 0.0 : std::sqrt(sum_sq / static_cast<double>(recovered.size()));
  return finish(std::move(recovered));
}

}  // namespace terrafe::data
