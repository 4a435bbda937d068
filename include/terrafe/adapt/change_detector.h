#pragma once
// Terrain-change detection from one-step prediction errors (innovations).
//
// The innovation of a transition is e = y − G α̂, computed with the coefficients in
// force *before* the transition is used. Each component is normalised by a running
// estimate of its own variance (the 6 components have very different scales), giving
//   q = (1/6) Σ_c e_c² / σ_c²,   E[q] ≈ 1 while the model fits.
// A one-sided CUSUM on q raises an alarm when the errors stay large:
//   S ← max(0, S + min(q, clip) − (1 + drift));   alarm when S > threshold, then S ← 0.
// The variance estimate is an exponentially weighted mean of min(e_c², clip·σ_c²), so
// one outlier cannot inflate it, and a noisier terrain is learned within a few
// 1/(1 − variance_forgetting) samples.

#include <string>

#include "terrafe/adapt/least_squares.h"

namespace terrafe::adapt {

struct ChangeDetectorOptions {
  bool enabled = false;
  double drift = 1.0;                 // allowance above E[q] = 1 per sample
  double threshold = 7.0;             // CUSUM alarm level
  double clip = 6.0;                  // per-sample cap on q (an alarm needs >= 2 large errors)
  double variance_forgetting = 0.98;  // memory of σ_c² (~50 samples)
  int warmup_samples = 10;            // no alarms until σ_c² has this many samples
  double min_variance = 1e-12;        // floor of σ_c², raw units²

  bool IsValid(std::string* error) const;
};

class ChangeDetector {
 public:
  explicit ChangeDetector(ChangeDetectorOptions options = {});  // throws OptionsError

  const ChangeDetectorOptions& options() const { return options_; }

  // Feeds one innovation; returns true on an alarm (the CUSUM is then reset).
  // Non-finite innovations are ignored (false).
  bool Update(const Vector6d& innovation);
  void Reset();

  double statistic() const { return cusum_; }      // S
  // Samples in the current CUSUM excursion (since S last was 0), this one included;
  // at an alarm, the estimated number of samples since the change (the CUSUM onset).
  long run_length() const { return run_length_; }
  double last_normalised() const { return last_q_; }  // q of the last innovation
  long samples() const { return samples_; }
  long alarms() const { return alarms_; }

 private:
  ChangeDetectorOptions options_;
  Vector6d variance_ = Vector6d::Zero();
  double cusum_ = 0.0;
  double last_q_ = 0.0;
  long samples_ = 0;
  long alarms_ = 0;
  long run_length_ = 0;
};

}  // namespace terrafe::adapt
