#pragma once
// The meta-learned methods behind adapt::OnlineEstimator (online_estimator.h):
//
//   AlpacaEstimator  ALPaCA (models/alpaca_model.h): a Gaussian posterior over the last
//                    layer K of learned features ψ, closed form. Each transition (ψ, y):
//                      ρ = 1:  Λ ← Λ + ψψᵀ (a rank-1 update of Λ's Cholesky factor) and
//                              K ← K + Λ⁻¹ψ (yᵀ − ψᵀK)  (= Λ⁻¹(Λ0K̄ + ΨᵀY), exactly);
//                      ρ < 1:  Λ ← ρΛ + (1 − ρ)Λ0 + ψψᵀ, ΛK ← ρΛK + (1 − ρ)Λ0K̄ + ψyᵀ
//                              (old data discounted, the prior's weight held, as fe-bayes;
//                              Λ refactored, O(m³)).
//                    Predictive: mean Kᵀψ, covariance (1 + ψᵀΛ⁻¹ψ) Σε (diagonal).
//                    State: Λ (m(m+1)/2) and K (6m).
//   MamlEstimator    MAML on a NODE (models/maml_model.h): keeps the last `window`
//                    transitions; after each Update, θ = θ0 and `inner_steps` plain gradient
//                    steps θ ← θ − lr ∇L_window(θ) on the weighted one-step loss
//                    (models/node_gradient.h, torch-free), exactly the inner loop it was
//                    meta-trained with. Predict: the NODE increment with θ.
//                    State: θ (the NODE's parameters) and the window (15 values each).
//                    safeguard (not part of MAML, off by default): keep θ0 when the adapted
//                    θ's window loss is not below θ0's (a diverged inner loop), at the cost of
//                    one more forward pass per update.

#include <deque>
#include <memory>
#include <string>

#include <Eigen/Cholesky>
#include <Eigen/Core>

#include "terrafe/adapt/online_estimator.h"
#include "terrafe/models/alpaca_model.h"
#include "terrafe/models/maml_model.h"
#include "terrafe/models/node_gradient.h"

namespace terrafe::adapt {

class AlpacaEstimator final : public OnlineEstimator {
 public:
  // forgetting ρ ∈ (0, 1]. Throws std::invalid_argument for a null or inconsistent model or ρ.
  AlpacaEstimator(std::string name, std::shared_ptr<const models::AlpacaModel> model, double forgetting = 1.0);
  std::string name() const override { return name_; }
  IncrementPrediction Predict(const StateArray& state, const CommandArray& command, double dt) const override;
  void Update(const data::Transition& transition) override;
  void Reset() override;
  long StateSize() const override;

  // The posterior on a feature vector ψ (m) and target y: what Update does after ψ.
  void UpdateSample(const Eigen::VectorXd& psi, const Vector6d& y);
  IncrementPrediction PredictSample(const Eigen::VectorXd& psi) const;
  const Eigen::MatrixXd& mean() const { return k_; }         // K (m × 6)
  Eigen::MatrixXd information() const;                         // Λ (m × m)
  const models::AlpacaModel& model() const { return *model_; }

 private:
  std::string name_;
  std::shared_ptr<const models::AlpacaModel> model_;
  double forgetting_;
  Eigen::MatrixXd k_;
  Eigen::LLT<Eigen::MatrixXd> llt_;  // of Λ
  Eigen::MatrixXd prior_info_mean_;  // Λ0 K̄
};

struct MamlRunOptions {
  int inner_steps = 3;
  double inner_lr = 0.1;
  int window = 40;
  bool safeguard = false;
  bool IsValid(std::string* error) const;
};

class MamlEstimator final : public OnlineEstimator {
 public:
  // node: a NODE (k = 1); loss_weights: w_c of the inner loss. Throws std::invalid_argument
  // for a model that is not a NODE, bad weights or options.
  MamlEstimator(std::string name, std::shared_ptr<const models::BasisSet> node, MamlRunOptions options,
                Vector6d loss_weights);
  std::string name() const override { return name_; }
  IncrementPrediction Predict(const StateArray& state, const CommandArray& command, double dt) const override;
  void Update(const data::Transition& transition) override;
  void Reset() override;
  long StateSize() const override { return theta_.size() + static_cast<long>(options_.window) * 15; }

  const Eigen::VectorXd& parameters() const { return theta_; }
  const Eigen::VectorXd& initial_parameters() const { return theta0_; }
  // The window loss at the current parameters (and at θ0).
  double WindowLoss(const Eigen::VectorXd& theta) const;
  // Updates whose adapted θ the safeguard rejected (θ0 kept instead).
  long rejected_updates() const { return rejected_; }

 private:
  models::NodeBatch WindowBatch() const;
  std::string name_;
  models::MlpShape shape_;
  models::Integrator integrator_;
  MamlRunOptions options_;
  Vector6d weights_;
  Eigen::VectorXd theta0_, theta_;
  std::deque<data::Transition> window_;
  long rejected_ = 0;
};

}  // namespace terrafe::adapt
