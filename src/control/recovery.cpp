#include "terrafe/control/recovery.h"

#include <algorithm>
#include <cmath>

#include "terrafe/core/error.h"
#include "terrafe/core/options.h"

namespace terrafe::control {

bool RecoveryOptions::IsValid(std::string* error) const {
  OptionsChecker check("RecoveryOptions");
  check.Require(std::isfinite(backoff_speed_mps) && backoff_speed_mps > 0, "backoff_speed_mps", backoff_speed_mps,
                "must be > 0");
  check.Require(std::isfinite(backoff_time_s) && backoff_time_s > 0, "backoff_time_s", backoff_time_s, "must be > 0");
  check.Require(std::isfinite(stuck_time_s) && stuck_time_s > 0, "stuck_time_s", stuck_time_s, "must be > 0");
  check.Require(std::isfinite(stuck_distance_m) && stuck_distance_m >= 0, "stuck_distance_m", stuck_distance_m,
                "must be >= 0");
  check.Require(std::isfinite(rate_limit_mps2) && rate_limit_mps2 > 0, "rate_limit_mps2", rate_limit_mps2,
                "must be > 0");
  return check.Finish(error);
}

ContactRecovery::ContactRecovery(const RecoveryOptions& options, double dt_s) : options_(options), dt_(dt_s) {
  Validate(options_);
  if (!(std::isfinite(dt_s) && dt_s > 0)) throw OptionsError("ContactRecovery: dt_s must be > 0");
  backoff_steps_ = std::max(1, static_cast<int>(std::lround(options_.backoff_time_s / dt_)));
  window_ = std::max(2, static_cast<int>(std::lround(options_.stuck_time_s / dt_)) + 1);
  history_.assign(2 * static_cast<std::size_t>(window_), 0.0);
}

void ContactRecovery::Reset() {
  history_count_ = history_head_ = 0;
  remaining_steps_ = 0;
  finished_ = false;
  num_triggers_ = 0;
  reason_ = "none";
}

bool ContactRecovery::Update(const StateArray& state, int obstacle_side, const CommandArray& last_command,
                             CommandArray* command) {
  finished_ = false;
  if (!options_.enabled) return false;
  // Position history for the stuck test (ring buffer; the oldest entry at history_head_).
  // A non-finite position is no observation of progress (NaN distances compare false, so it
  // would read as "stuck"): the window starts again.
  if (!(std::isfinite(state[kPx]) && std::isfinite(state[kPy]))) {
    RestartStuckWindow();
  } else {
    std::size_t write = 0;
    if (history_count_ < window_) {
      write = static_cast<std::size_t>((history_head_ + history_count_) % window_);
      ++history_count_;
    } else {
      write = static_cast<std::size_t>(history_head_);
      history_head_ = (history_head_ + 1) % window_;
    }
    history_[2 * write] = state[kPx];
    history_[2 * write + 1] = state[kPy];
  }

  if (remaining_steps_ == 0) {
    bool stuck = false;
    if (options_.stuck_distance_m > 0 && history_count_ == window_) {
      // Moved less than stuck_distance_m from the window's first position at every step.
      const double x0 = history_[2 * history_head_], y0 = history_[2 * history_head_ + 1];
      double farthest = 0.0;
      for (int i = 0; i < window_; ++i) {
        const std::size_t j = static_cast<std::size_t>((history_head_ + i) % window_);
        farthest = std::max(farthest, std::hypot(history_[2 * j] - x0, history_[2 * j + 1] - y0));
      }
      stuck = farthest < options_.stuck_distance_m;
    }
    if (obstacle_side == 0 && !stuck) return false;
    ++num_triggers_;
    reason_ = obstacle_side != 0 ? "contact" : "stuck";
    direction_ = obstacle_side < 0 ? 1.0 : -1.0;
    remaining_steps_ = backoff_steps_;
    history_count_ = history_head_ = 0;  // a fresh window after the manoeuvre
  } else if (obstacle_side != 0) {
    // Still touching: keep moving away from where the obstacle is now.
    direction_ = obstacle_side < 0 ? 1.0 : -1.0;
  }
  const double target = direction_ * options_.backoff_speed_mps;
  const double step = options_.rate_limit_mps2 * dt_;
  const double previous = std::isfinite(last_command[kVCmd]) ? last_command[kVCmd] : 0.0;
  (*command)[kVCmd] = std::clamp(target, previous - step, previous + step);
  (*command)[kWCmd] = 0.0;
  if (--remaining_steps_ == 0) finished_ = true;
  return true;
}

}  // namespace terrafe::control
