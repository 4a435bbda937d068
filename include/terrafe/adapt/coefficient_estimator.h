#pragma once
// Online identification of a function encoder's coefficients from odometry, with
// excitation safety and terrain-change handling.
//
//   CoefficientEstimator  works on regression samples (G 6 × k, y 6): sliding-window LS
//                         or RLS with forgetting (terrafe/adapt/least_squares.h), plus
//                         - an excitation check of the windowed / forgotten Gram
//                           matrix: below threshold the output holds its last good
//                           value or shrinks toward the prior or the last good value,
//                           and the summary says so;
//                         - a guard: the output is always finite and within
//                           max_coefficient_deviation of the prior;
//                         - change detection on the innovations (ChangeDetector): on an
//                           alarm the RLS forgets the information before the change
//                           (a burst of forgetting) / the window is cut back to the
//                           samples since the change, so a new terrain is identified
//                           from its own data only.
//   OnlineAdapter         the same, fed with data::Transition (odometry) through a
//                         BasisSet: what a controller calls.
//
// Typical use by a controller (10 Hz odometry):
//   adapt::OnlineAdapter adapter(bases, options, prior);   // prior: MeanTerrainCoefficients
//   on each odometry step:  adapter.Update(x, u, dt, x_next);  // or Update(data::Transition)
//   before planning:        const auto& a = adapter.coefficients();
//                           engine.SetCoefficients({a.data(), size_t(a.size())});
//                           adapter.summary(): status / reason / diagnostics / alarms

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "terrafe/adapt/change_detector.h"
#include "terrafe/adapt/least_squares.h"
#include "terrafe/data/transition.h"
#include "terrafe/models/basis_set.h"

namespace terrafe::adapt {

enum class EstimatorMethod { kSlidingWindow, kRecursive };
// What the output does while excitation is below threshold.
enum class LowExcitationPolicy {
  kNone,               // report only; output the plain fit (the paper's behaviour)
  kHoldLastGood,       // keep the last well-excited coefficients
  kShrinkToPrior,      // extra ridge (min_eigenvalue) toward the prior
  kShrinkToLastGood,   // extra ridge (min_eigenvalue) toward the last good coefficients:
                       // excited directions keep adapting, unexcited ones hold
};

std::string ToString(EstimatorMethod method);
std::string ToString(LowExcitationPolicy policy);
// Throw std::invalid_argument listing the accepted names ("window", "rls";
// "none", "hold", "prior", "last-good").
EstimatorMethod ParseEstimatorMethod(const std::string& name);
LowExcitationPolicy ParseLowExcitationPolicy(const std::string& name);

struct AdaptationOptions {
  // The longest sliding window: 100,000 transitions (2.8 h at 10 Hz; ~45 MB for k = 8).
  static constexpr int kMaxWindowSize = 100'000;

  EstimatorMethod method = EstimatorMethod::kRecursive;
  double ridge_lambda = 1e-3;       // λ, raw units, the paper's value
  int window_size = 50;             // sliding window: transitions (5 s at 10 Hz), <= kMaxWindowSize
  int refresh_interval = 0;         // sliding window: exact recompute period, 0 = window_size
  double forgetting = 0.98;         // RLS ρ: memory 1/(1 − ρ) = 50 transitions

  // Excitation: the fit is "good" when the effective sample count and the smallest
  // eigenvalue of Γ = (1/n) Σ w GᵀG reach these.
  double min_effective_samples = 2.0;
  double min_eigenvalue = 1e-7;     // raw units²
  LowExcitationPolicy low_excitation = LowExcitationPolicy::kShrinkToLastGood;
  // Guard: coefficients farther than this (Euclidean) from the prior are rejected.
  double max_coefficient_deviation = 1e3;

  ChangeDetectorOptions change_detection;  // disabled by default
  // On an alarm the estimator forgets what preceded the change: the samples since the
  // CUSUM onset (at most max_onset_samples) are kept at full weight; the RLS keeps
  // alarm_retain of its older information (a one-off burst of forgetting), the window
  // drops its older samples (and regrows to window_size).
  double alarm_retain = 0.01;
  int max_onset_samples = 10;
  // Alarms within this many samples of the last acted-on alarm are ignored (the
  // estimate is still settling on the new terrain's few samples).
  int alarm_refractory_samples = 10;

  bool IsValid(std::string* error) const;
};

enum class AdaptStatus {
  kPrior,          // no data yet: the prior
  kOk,             // well excited: the fitted coefficients
  kLowExcitation,  // below the excitation threshold: the low_excitation policy's output
  kRejected,       // the fit was non-finite or beyond max_coefficient_deviation: last good
  kBadSample,      // the sample was non-finite and was ignored: unchanged
};
std::string ToString(AdaptStatus status);

struct AdaptSummary {
  AdaptStatus status = AdaptStatus::kPrior;
  std::string message;             // why (names the failing threshold)
  long samples_seen = 0;           // accepted samples
  long bad_samples = 0;
  GramDiagnostics diagnostics;
  int window_in_force = 0;           // window: samples held
  // Change detection (of the last update).
  bool change_detected = false;
  long changes_detected = 0;
  double normalised_innovation = 0.0;  // q
  double change_statistic = 0.0;       // CUSUM S
  // Prediction error of the last sample before it was used (raw units, mean of squares).
  double innovation_mse = 0.0;

  // One line: status, reason, n, λmin, cond, alarms.
  std::string BriefReport() const;
};

class CoefficientEstimator {
 public:
  // prior: k coefficients (e.g. the mean of the training terrains'); empty means 0.
  // Throws OptionsError (invalid options, naming the field) or std::invalid_argument
  // (num_bases < 1, prior of the wrong size or non-finite).
  CoefficientEstimator(int num_bases, AdaptationOptions options, Eigen::VectorXd prior = Eigen::VectorXd());

  int num_bases() const { return k_; }
  const AdaptationOptions& options() const { return options_; }
  const Eigen::VectorXd& prior() const { return prior_; }

  // One transition's regression sample. Throws std::invalid_argument when g does not
  // have num_bases() columns; a non-finite sample is skipped (status kBadSample).
  const AdaptSummary& Update(const BasisRef& g, const TargetRef& y);
  void Reset();  // back to the prior, all data forgotten

  // The coefficients to use now: always finite.
  const Eigen::VectorXd& coefficients() const { return output_; }
  const AdaptSummary& summary() const { return summary_; }
  // G α with the current coefficients (6).
  Vector6d Predict(const BasisRef& g) const;

 private:
  void Solve();

  int k_;
  AdaptationOptions options_;
  Eigen::VectorXd prior_;
  std::optional<SlidingWindowLs> window_;
  std::optional<RecursiveLs> rls_;
  ChangeDetector detector_;
  // The newest max_onset_samples samples, oldest first at history_head_.
  std::vector<BasisMatrix> history_g_;
  std::vector<Vector6d> history_y_;
  int history_head_ = 0;
  int history_size_ = 0;
  long last_alarm_sample_ = -1;
  Eigen::VectorXd output_, last_good_;
  AdaptSummary summary_;
};

// Regression samples of transitions: G_i from the bases (one batched evaluation), y_i = delta.
std::vector<RegressionSample> MakeSamples(const models::BasisSet& bases, const std::vector<data::Transition>& transitions);

class OnlineAdapter {
 public:
  // Throws as CoefficientEstimator; bases must be a function encoder's.
  OnlineAdapter(std::shared_ptr<const models::BasisSet> bases, AdaptationOptions options,
                Eigen::VectorXd prior = Eigen::VectorXd());

  // Evaluates the k bases on the transition (x_t, u_t, dt) and updates with its delta.
  const AdaptSummary& Update(const data::Transition& transition);
  // The same from raw odometry: x → x_next under command u over dt (world pose with
  // unwrapped yaw, body velocities), as the body-frame transitions of data::BuildTransitionSets.
  const AdaptSummary& Update(const StateArray& x, const CommandArray& u, double dt, const StateArray& x_next);
  void Reset() { estimator_.Reset(); }

  const Eigen::VectorXd& coefficients() const { return estimator_.coefficients(); }
  const AdaptSummary& summary() const { return estimator_.summary(); }
  const CoefficientEstimator& estimator() const { return estimator_; }
  const models::BasisSet& bases() const { return *bases_; }

 private:
  std::shared_ptr<const models::BasisSet> bases_;
  CoefficientEstimator estimator_;
};

// At most max_count transitions spread evenly over the set (index i·n/max_count); all of
// them when max_count is 0 or the set is not larger. Used by the per-terrain fits.
std::vector<data::Transition> EvenlySpaced(const std::vector<data::Transition>& transitions, std::size_t max_count);

// The mean of per-terrain batch fits (one per set, ridge λ): the usual prior.
// Sets with fewer than min_transitions transitions are skipped; throws
// std::invalid_argument when none is left. max_per_set > 0 subsamples evenly.
Eigen::VectorXd MeanTerrainCoefficients(const models::BasisSet& bases, const std::vector<data::TransitionSet>& sets,
                                        double lambda, std::size_t min_transitions = 20, std::size_t max_per_set = 2000);

}  // namespace terrafe::adapt
