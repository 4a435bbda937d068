#pragma once
// Online identification of function-encoder coefficients from the robot's own odometry,
// the fallback used by closed-loop navigation while no `adapt` module is available:
// ridge least squares over a sliding window of the last n transitions, shrunk towards a
// prior α₀ rather than towards zero,
//   (G_w + λI) α = F_w + λ α₀,   G_w, F_w as in models/function_encoder.h over the window.
// With few or unexciting transitions (robot at rest: G_w ≈ 0) the estimate stays at α₀,
// which makes the cold start and low excitation safe. α₀ is e.g. the mean of the
// coefficients fitted on the training scenes ("an average known terrain").

#include <deque>
#include <string>

#include <Eigen/Core>

#include "terrafe/core/types.h"
#include "terrafe/models/basis_set.h"

namespace terrafe::control {

struct WindowEstimatorOptions {
  int window = 40;            // transitions kept (4 s at 10 Hz)
  int min_transitions = 5;    // fewer: return the prior
  double ridge_lambda = 1e-3; // λ, raw units (the paper's)
  double min_speed_mps = 0.05; // transitions with |v| and |u| below this carry no information: skipped
  bool IsValid(std::string* error) const;
};

class WindowCoefficientEstimator {
 public:
  // `bases` must outlive the estimator; prior.size() == k.
  WindowCoefficientEstimator(const models::BasisSet& bases, const WindowEstimatorOptions& options,
                             Eigen::VectorXd prior);

  void Reset();
  // Adds the transition x → x_next under command u over dt (x, x_next: world pose with
  // unwrapped yaw, body velocities) and re-solves. Returns the current estimate.
  const Eigen::VectorXd& Update(const StateArray& x, const CommandArray& u, double dt, const StateArray& x_next);

  const Eigen::VectorXd& coefficients() const { return coefficients_; }
  const Eigen::VectorXd& prior() const { return prior_; }
  int size() const { return static_cast<int>(window_.size()); }
  // Smallest eigenvalue of G_w (excitation diagnostic; 0 when empty).
  double min_eigenvalue() const { return min_eigenvalue_; }

 private:
  struct Sample {
    Eigen::MatrixXd increments;  // [k, 6]
    Eigen::Matrix<double, 1, kStateDim> target;
  };
  void Solve();

  const models::BasisSet* bases_;
  WindowEstimatorOptions options_;
  Eigen::VectorXd prior_;
  Eigen::VectorXd coefficients_;
  std::deque<Sample> window_;
  double min_eigenvalue_ = 0.0;
};

}  // namespace terrafe::control
