#pragma once
// Coefficients for rollouts: the α of a function encoder that minimises the error of
// open-loop rollouts over a recent window of transitions, beside the one-step ridge
// LS (least_squares.h), which minimises the one-step increment error only.
//
// The window is cut into chains (ChainWindowStarts' rule: each transition starts where
// the previous one ended) and every chain into pieces of at most `horizon_steps`
// transitions. From each piece's logged first state the model Σ_j α_j G_j is rolled out
// along the logged commands and dt, composing increments with ApplyBodyFrameDelta (the
// k-step evaluation's protocol), and compared with the logged states:
//   r_k = (p̂x − px, p̂y − py, wrap(ψ̂ − ψ), v̂x − vx, v̂y − vy, ŵz − wz)   (k-th state of a piece)
//   C(α) = mean over every piece, step and component of r², + prior_weight ‖α − α_0‖²/k
// (C without the prior is the mean of the k-step e_k over the window's steps). α_0 is the
// start (the LS fit). C is minimised by damped Gauss–Newton (Levenberg–Marquardt): the
// Jacobian by forward finite differences (k extra rollouts of every piece per
// iteration, all in one batch), a step accepted only when it lowers C, so the result
// never has a higher window cost than the start. Deterministic; no allocation-free
// guarantee (this is an off-line/slow-rate estimator).
//
// Cost per update (counted in the result): iterations × (k + 1 + rejected steps)
// rollouts of every piece, each step of a rollout one evaluation of the k bases.

#include <cstddef>
#include <deque>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json_fwd.hpp>

#include "terrafe/adapt/coefficient_estimator.h"
#include "terrafe/adapt/estimators.h"
#include "terrafe/adapt/online_estimator.h"
#include "terrafe/data/transition.h"
#include "terrafe/models/basis_set.h"

namespace terrafe::adapt {

// The starts i of the windows [i, i + horizon) of `transitions` that are one chain:
// transition j + 1 follows j (its time is j's time + dt within 1 µs and its state is j's
// state composed with j's delta within 1e-6 per component, relative above 1) for every j
// in the window. horizon 1: every index.
std::vector<std::size_t> ChainWindowStarts(const std::vector<data::Transition>& transitions, int horizon);

struct RolloutFitOptions {
  int horizon_steps = 20;       // longest piece rolled out, transitions
  int iterations = 3;           // Gauss–Newton iterations (each: k + 1 batched rollouts, + rejected tries)
  double initial_damping = 1e-3;  // μ of (JᵀJ + μ diag(JᵀJ)) δ = −Jᵀr, adapted (÷3 on success, ×4 on failure)
  int max_rejections = 4;       // failed tries per iteration before giving up
  double fd_step = 1e-4;        // finite-difference step on α_j: fd_step · max(1, |α_j|)
  double prior_weight = 0.0;    // weight of ‖α − α_0‖² / k in C

  bool IsValid(std::string* error) const;
};

struct RolloutFitResult {
  Eigen::VectorXd coefficients;   // α
  double initial_cost = 0.0;      // C(α_0)
  double final_cost = 0.0;        // C(α) ≤ initial_cost
  int iterations = 0;             // accepted Gauss–Newton steps
  long rollouts = 0;              // piece rollouts run (batched), the cost of the update
  long basis_evaluations = 0;     // rows × steps × k MLP evaluations of those rollouts
  std::size_t pieces = 0;         // pieces rolled out per candidate
  std::size_t steps = 0;          // transitions covered by the pieces
};

// The window cost C(α) of `coefficients` (prior term with α_0 = coefficients: none).
double RolloutCost(const models::BasisSet& bases, const std::vector<data::Transition>& window,
                   const Eigen::VectorXd& coefficients, int horizon_steps);

// Minimises C from `start` (e.g. the ridge LS fit on the same window). Throws
// std::invalid_argument for an empty window, a start of the wrong size or non-finite,
// or invalid options. A neural ODE (k = 1) is fitted too (its single scale).
RolloutFitResult FitRolloutCoefficients(const models::BasisSet& bases, const std::vector<data::Transition>& window,
                                        const Eigen::VectorXd& start, const RolloutFitOptions& options = {});

// ---------------------------------------------------------------- streamed

// The rollout fit as an online method (`terrafe compare` method fe-rollout): the window
// LS of AdapterEstimator (the start), refitted for rollouts at a slower rate, as a
// controller would run it between plans.
//   every usable Update: the sliding-window ridge LS takes the transition, the window of
//     the last `window.window_size` transitions takes it too;
//   until the first refit: α = the window LS (as fe-window);
//   every `refit_every` usable updates once the window holds `min_transitions`:
//     start = whichever of the window LS and the α in force has the lower window cost C,
//     α ← FitRolloutCoefficients(window, start, fit), held until the next refit.
// A refit never raises C above the window LS's (the fit accepts only descents).
struct RolloutRefitOptions {
  AdaptationOptions window = [] {
    AdaptationOptions a;
    a.method = EstimatorMethod::kSlidingWindow;
    return a;
  }();
  int refit_every = 10;       // usable updates between refits (1 s at 10 Hz)
  int min_transitions = 20;   // no refit before the window holds this many
  RolloutFitOptions fit;

  bool IsValid(std::string* error) const;
};

// What a user chooses of fe-rollout (the --rollout-every, --rollout-horizon and
// --rollout-iterations flags of compare and navigate); the window is the method's window LS.
struct RolloutRefitSchedule {
  int refit_every = 10;    // usable updates between refits, >= 1
  int horizon_steps = 20;  // longest piece rolled out, transitions, >= 1
  int iterations = 3;      // Gauss–Newton iterations per refit, >= 0

  bool IsValid(std::string* error) const;
  // The estimator's options over `window` (set to the sliding window): no refit before the
  // window holds min(window_size, horizon_steps) transitions.
  RolloutRefitOptions With(const AdaptationOptions& window) const;
};
// {"refit_every", "horizon_steps", "iterations"}, for records.
void to_json(nlohmann::json& j, const RolloutRefitSchedule& schedule);

class RolloutFitEstimator final : public OnlineEstimator {
 public:
  // prior: k values (the window LS's prior and the α before any data; empty: zeros). Throws
  // OptionsError / std::invalid_argument naming the bad argument.
  RolloutFitEstimator(std::string name, std::shared_ptr<const models::BasisSet> bases, RolloutRefitOptions options,
                      Eigen::VectorXd prior);
  std::string name() const override { return name_; }
  IncrementPrediction Predict(const StateArray& state, const CommandArray& command, double dt) const override;
  void Update(const data::Transition& transition) override;
  void Reset() override;
  long StateSize() const override;
  Eigen::VectorXd coefficients() const override { return alpha_; }

  // The window LS α (the start of the next refit).
  const Eigen::VectorXd& window_coefficients() const { return window_ls_.coefficients(); }
  const std::deque<data::Transition>& window() const { return window_; }
  long refits() const { return refits_; }
  // The last refit's result (empty coefficients before the first).
  const RolloutFitResult& last_fit() const { return last_fit_; }

 private:
  std::string name_;
  BasisCache cache_;
  RolloutRefitOptions options_;
  Eigen::VectorXd prior_;
  CoefficientEstimator window_ls_;
  std::deque<data::Transition> window_;
  Eigen::VectorXd alpha_;
  int since_refit_ = 0;
  long refits_ = 0;
  RolloutFitResult last_fit_;
};

}  // namespace terrafe::adapt
