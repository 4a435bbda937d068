#pragma once
// One interface for every online-adaptation method, used by the streaming
// benchmark (`terrafe compare`) and meant for the controller:
//
//   for each transition of a log, in time order:
//     p = estimator.Predict(x_t, u_t, dt)   // with the estimate of the past only
//     score p against the logged increment
//     estimator.Update(transition)          // then learn from it (predict-before-update)
//
// Predict returns the model-frame increment dx (DESIGN.md: [dx_b, dy_b, dpsi, dvx, dvy,
// dwz], raw units, applied with ApplyBodyFrameDelta) and, for methods that carry one, its
// predictive covariance (6 × 6, raw units²). Predict is const: a k-step rollout from the
// current estimate calls it on predicted states without changing the estimate.
//
// Implementations (terrafe/adapt/estimators.h): FE + window LS / RLS (the existing
// OnlineAdapter, unchanged), FE + Kalman filter, FE + NLMS, FE-Bayes, FE / NODE with fixed
// coefficients (static NODE, FE prior, offline solve), linear RLS on hand-made features,
// the zero-change baseline and the unicycle; ALPaCA and MAML (terrafe/adapt/meta_estimators.h).

#include <string>

#include <Eigen/Core>

#include "terrafe/adapt/least_squares.h"
#include "terrafe/core/types.h"
#include "terrafe/data/transition.h"

namespace terrafe::adapt {

using Matrix6d = Eigen::Matrix<double, kStateDim, kStateDim>;

struct IncrementPrediction {
  Vector6d mean = Vector6d::Zero();     // dx, raw units
  bool has_covariance = false;
  Matrix6d covariance = Matrix6d::Zero();  // of the true increment around `mean` (noise included)
};

class OnlineEstimator {
 public:
  virtual ~OnlineEstimator() = default;

  // Short method name, e.g. "fe-rls".
  virtual std::string name() const = 0;
  // The increment of (x_t, u_t, dt) predicted with the current estimate. `state` is a
  // world-frame state (only its body velocities matter: every method is pose-invariant).
  // Throws std::invalid_argument for dt <= 0 or non-finite inputs.
  virtual IncrementPrediction Predict(const StateArray& state, const CommandArray& command, double dt) const = 0;
  // Learns from one transition (after predicting it). Non-finite transitions are
  // ignored by every method (the estimate stays as it was).
  virtual void Update(const data::Transition& transition) = 0;
  // Back to the state before any Update.
  virtual void Reset() = 0;
  // Number of floating-point values the method keeps between updates (its adapted state:
  // coefficients, covariance/information factors, windows), 0 for fixed models.
  virtual long StateSize() const = 0;
  // The coefficients in force (FE-based methods); empty when the method has none.
  virtual Eigen::VectorXd coefficients() const { return {}; }
  // The covariance (k × k, raw coefficient units²) of the belief over coefficients() for
  // the next prediction, for methods that keep one (FE-Bayes: the posterior Λ⁻¹; the
  // Kalman filter: P + Q); empty otherwise. The planner's uncertainty-aware clearance
  // (control/uncertainty.h) reads it.
  virtual Eigen::MatrixXd coefficient_covariance() const { return {}; }
  // False for methods that never change (Update is a no-op).
  virtual bool adapts() const { return true; }
};

// Throws std::invalid_argument naming `who` when dt is not > 0 and finite or an input is
// not finite.
void CheckPredictInputs(const char* who, const StateArray& state, const CommandArray& command, double dt);
// True when every value of the transition is finite and dt > 0.
bool IsUsableTransition(const data::Transition& transition);

}  // namespace terrafe::adapt
