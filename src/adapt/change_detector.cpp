#include "terrafe/adapt/change_detector.h"

#include <algorithm>

#include "terrafe/core/options.h"

namespace terrafe::adapt {

bool ChangeDetectorOptions::IsValid(std::string* error) const {
  OptionsChecker check("ChangeDetectorOptions");
  check.Require(drift >= 0.0, "drift", drift, "must be >= 0");
  check.Require(threshold > 0.0, "threshold", threshold, "must be > 0");
  check.Require(clip > 1.0, "clip", clip, "must be > 1 (q has mean 1 under no change)");
  check.Require(variance_forgetting > 0.0 && variance_forgetting < 1.0, "variance_forgetting", variance_forgetting,
                "must be in (0, 1)");
  check.Require(warmup_samples >= 1, "warmup_samples", warmup_samples, "must be >= 1");
  check.Require(min_variance > 0.0, "min_variance", min_variance, "must be > 0");
  return check.Finish(error);
}

ChangeDetector::ChangeDetector(ChangeDetectorOptions options) : options_(options) { Validate(options_); }

void ChangeDetector::Reset() {
  variance_.setZero();
  cusum_ = 0.0;
  last_q_ = 0.0;
  samples_ = 0;
  alarms_ = 0;
  run_length_ = 0;
}

bool ChangeDetector::Update(const Vector6d& innovation) {
  if (!innovation.allFinite()) return false;
  const Vector6d sq = innovation.array().square();
  if (samples_ < options_.warmup_samples) {
    // Warm-up: the plain mean of the squared innovations.
    variance_ = (variance_ * static_cast<double>(samples_) + sq) / static_cast<double>(samples_ + 1);
    ++samples_;
    last_q_ = 1.0;
    return false;
  }
  const Vector6d var = variance_.cwiseMax(options_.min_variance);
  const Vector6d ratio = sq.cwiseQuotient(var);
  last_q_ = ratio.mean();
  const double b = options_.variance_forgetting;
  variance_ = b * variance_ + (1.0 - b) * sq.cwiseMin(options_.clip * var);
  ++samples_;
  const double previous = cusum_;
  cusum_ = std::max(0.0, cusum_ + std::min(last_q_, options_.clip) - (1.0 + options_.drift));
  run_length_ = cusum_ > 0.0 ? (previous > 0.0 ? run_length_ + 1 : 1) : 0;
  if (cusum_ > options_.threshold) {
    cusum_ = 0.0;
    ++alarms_;
    return true;
  }
  return false;
}

}  // namespace terrafe::adapt
