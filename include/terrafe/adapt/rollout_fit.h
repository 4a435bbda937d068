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
#include <vector>

#include <Eigen/Core>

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

}  // namespace terrafe::adapt
