#pragma once
// A torch-free reverse-mode gradient of a neural ODE's one-step loss with respect to its
// parameters: the run-time inner loop of MAML (adapt::MamlEstimator) takes gradient steps
// on the recent window without LibTorch. Evaluated in double.
//
// The NODE is one MLP vector field f(x, u; θ) (widths [8, hidden..., 6], activation after
// every layer but the last) integrated by one Euler or RK4 step over dt with u held, from
// the model-frame state s (pose zeroed) — exactly models::BasisSet with k = 1:
//   Euler: G = dt f(s);  RK4: k1 = f(s), k2 = f(s + dt/2 k1), k3 = f(s + dt/2 k2),
//          k4 = f(s + dt k3), G = dt/6 (k1 + 2 k2 + 2 k3 + k4).
// Loss over N transitions with component weights w (6):
//   L(θ) = (1 / 6N) Σ_i Σ_c w_c (G_c(s_i, u_i, dt_i; θ) − y_ic)².
// θ is flat, in the order of the runtime weights file: for each layer its weight
// [out, in] row-major, then its bias [out].

#include <vector>

#include <Eigen/Core>

#include "terrafe/core/types.h"
#include "terrafe/models/basis_set.h"
#include "terrafe/models/model_config.h"

namespace terrafe::models {

using Vector6d = Eigen::Matrix<double, 6, 1>;  // the same type as adapt::Vector6d

struct MlpShape {
  std::vector<int> widths;  // [in, hidden..., out]
  Activation activation = Activation::kRelu;
  long NumParameters() const;
};

// The shape and flat θ of an MLP (float weights widened to double) and back.
MlpShape ShapeOf(const MlpWeights& mlp);
Eigen::VectorXd FlattenMlp(const MlpWeights& mlp);
MlpWeights UnflattenMlp(const MlpShape& shape, const Eigen::VectorXd& theta);

// N rows each: states [N, 6] (pose columns are zeroed here), commands [N, 2], dt [N],
// targets [N, 6] (the logged increments).
struct NodeBatch {
  Eigen::MatrixXd states, commands, targets;
  Eigen::VectorXd dt;
};

// L(θ); with gradient != nullptr also ∂L/∂θ (resized to θ's size). Throws
// std::invalid_argument for a θ of the wrong size, a shape that is not [8, ..., 6] or
// inconsistent batch sizes.
double NodeOneStepLoss(const MlpShape& shape, const Eigen::VectorXd& theta, Integrator integrator,
                       const NodeBatch& batch, const Vector6d& weights, Eigen::VectorXd* gradient);

// G of one (s, u, dt) with parameters θ.
Vector6d NodeIncrement(const MlpShape& shape, const Eigen::VectorXd& theta, Integrator integrator,
                       const StateArray& state, const CommandArray& command, double dt);

}  // namespace terrafe::models
