#include "terrafe/data/sample_times.h"

#include <algorithm>
#include <cmath>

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
// whose implied speed is within a factor of 2 of the logged speed.
double SpeedAgreement(const std::vector<OdomSample>& odom, const std::vector<std::size_t>& order,
                      const std::vector<double>& times, double moving_speed, std::size_t* checked) {
  std::size_t agree = 0, total = 0;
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
    }
    prev = i;
  }
  if (checked != nullptr) *checked = total;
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
    return fmt::format("re-timed: {}; period {:.2f} ms ({:.1f} Hz) in {} piece(s); times moved by up to {:.0f} ms "
                       "(rms {:.0f} ms); implied speeds agree {:.0f}% -> {:.0f}% of {} moving increments",
                       bunching, period_s * 1e3, period_s > 0 ? 1.0 / period_s : 0.0, pieces, max_shift_s * 1e3,
                       rms_shift_s * 1e3, 100.0 * agreement_before, 100.0 * agreement_after, checked_increments);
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
  // The rows that count as samples: exact duplicates are not a new sample.
  std::vector<std::size_t> order;
  order.reserve(odom.size());
  for (std::size_t i = 0; i < odom.size(); ++i) {
    if (i > 0 && SameRow(odom[i], odom[i - 1])) continue;
    if (!order.empty() && !SamePayload(odom[i], odom[order.back()])) {
      ++report.new_measurements;
      const double d = logged[i] - logged[order.back()];
      if (d >= 0 && d < options.burst_interval_s) ++report.bunched;
    }
    order.push_back(i);
  }
  const auto finish = [&](std::vector<double> result) {
    if (report_out != nullptr) *report_out = report;
    return result;
  };
  if (!options.enabled || !report.bunched_run(options)) return finish(std::move(times));

  // Pieces at long silences and backward steps, each fitted on its own.
  std::vector<double> recovered = logged;
  std::vector<double> periods;
  for (std::size_t a = 0; a < order.size();) {
    std::size_t b = a + 1;
    while (b < order.size()) {
      const double d = logged[order[b]] - logged[order[b - 1]];
      if (d < 0 || d > options.max_outage_s) break;
      ++b;
    }
    std::vector<double> r;
    r.reserve(b - a);
    for (std::size_t j = a; j < b; ++j) r.push_back(logged[order[j]]);
    std::vector<double> t;
    double period = 0.0;
    FitPiece(r, options, &t, &period);
    for (std::size_t j = a; j < b; ++j) recovered[order[j]] = t[j - a];
    if (period > 0) periods.push_back(period);
    ++report.pieces;
    a = b;
  }
  // Duplicates keep the time of the row they repeat.
  for (std::size_t i = 1; i < odom.size(); ++i) {
    if (SameRow(odom[i], odom[i - 1])) recovered[i] = recovered[i - 1];
  }

  report.agreement_before =
      SpeedAgreement(odom, order, logged, options.moving_speed_mps, &report.checked_increments);
  report.agreement_after =
      SpeedAgreement(odom, order, recovered, options.moving_speed_mps, &report.checked_increments);
  if (periods.empty()) {
    report.rejected = "no piece long enough to estimate the rate";
    return finish(std::move(times));
  }
  constexpr std::size_t kMinChecked = 20;
  if (report.checked_increments >= kMinChecked &&
      (report.agreement_after < options.min_agreement || report.agreement_after <= report.agreement_before)) {
    report.rejected = fmt::format("pose increments do not confirm the recovered times (implied speeds agree {:.0f}% "
                                  "-> {:.0f}%, need {:.0f}%)",
                                  100.0 * report.agreement_before, 100.0 * report.agreement_after,
                                  100.0 * options.min_agreement);
    return finish(std::move(times));
  }
  report.retimed = true;
  report.period_s = Median(periods);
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
