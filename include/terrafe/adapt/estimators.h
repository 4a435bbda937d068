#pragma once
// The online-adaptation methods behind adapt::OnlineEstimator (online_estimator.h).
//
// FE-based methods predict dx = G(x, u, dt) α with G the 6 × k increments of the k bases
// (models::BasisSet) and differ in how α follows the stream:
//
//   FixedCoefficientsEstimator  α fixed: the FE prior, the offline solve on a whole stream
//                               (uses the future: an upper bound for one fixed α), or a
//                               neural ODE (k = 1, α = 1: the static NODE).
//   AdapterEstimator            the existing OnlineAdapter (window LS / RLS with forgetting,
//                               excitation policies, change detection), unchanged.
//   KalmanEstimator             α a random walk: α_t = α_{t−1} + w, w ~ N(0, Q), y = Gα + v,
//                               v ~ N(0, R), R = diag(r); P0 the prior covariance.
//                               Q = q I (constant), or the forgetting form Q_t = (1/ρ − 1) P_{t−1|t−1}
//                               (P ← P/ρ), which with R = I and the regulariser renewed each
//                               step as a pseudo-observation α_prior = α + N(0, λ⁻¹ I) is
//                               exactly RecursiveLs(ρ, λ) (information Λ_t = ρΛ_{t−1} + GᵀG + λI).
//                               A constant Q cannot equal forgetting (forgetting scales the
//                               uncertainty, Q adds a fixed amount); with Q = 0, R = I and no
//                               renewal it is the batch ridge with unnormalised λ.
//   NlmsEstimator               α ← α + μ Gᵀ W² e / (ε + ||W G||²_F), e = y − Gα, W = diag(w)
//                               (component weights, default 1).
//   BayesEstimator              FE-Bayes: Gaussian posterior over α in information form
//                               Λ = ρΛ + (1 − ρ)Λ0 + Gᵀ Σ⁻¹ G,  η = ρη + (1 − ρ)Λ0 α0 + Gᵀ Σ⁻¹ y,
//                               α = Λ⁻¹η; Λ0 = P0⁻¹ from the spread of the training terrains' α,
//                               Σ = diag(σ²) the per-component noise of the training fits
//                               (FitBayesPrior, cross-fitted). ρ = 1 is the exact posterior of all data
//                               seen; ρ < 1 discounts old data (a power/forgetting posterior,
//                               the prior's weight held at Λ0) so it follows terrain
//                               changes. Predictive: mean Gα, covariance G Λ⁻¹ Gᵀ + Σ.
//
// Methods without bases:
//   LinearFeatureRls            no training: dx_c = θ_cᵀ φ(v, ω, u, dt) for each component c
//                               with the hand-made features φ of HandFeatures, all 6 θ_c
//                               identified by one RecursiveLs (block-diagonal regressors),
//                               ridge toward the zero-change θ.
//   ZeroChangeEstimator         body velocities held, pose advanced by them:
//                               dx = [vx dt, vy dt, wz dt, R(wz dt)(vx, vy) − (vx, vy), 0].
//   UnicycleEstimator           models::UnicycleModel.

#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/Core>

#include "terrafe/adapt/coefficient_estimator.h"
#include "terrafe/adapt/least_squares.h"
#include "terrafe/adapt/online_estimator.h"
#include "terrafe/models/basis_set.h"

namespace terrafe::adapt {

// G (6 × k) of one (x, u, dt): each basis's model-frame increment; with `residual`, also
// the FE + Res residual increment g_res (zero for a plain FE).
BasisMatrix EvaluateBases(const models::BasisSet& bases, const StateArray& state, const CommandArray& command,
                          double dt, Vector6d* residual = nullptr);

// Shared by the FE-based methods: G of the last (x, u, dt) asked for, so that
// Predict-then-Update of one transition evaluates the bases once.
class BasisCache {
 public:
  explicit BasisCache(std::shared_ptr<const models::BasisSet> bases);
  const models::BasisSet& bases() const { return *bases_; }
  const BasisMatrix& Get(const StateArray& state, const CommandArray& command, double dt) const;
  // g_res of the same (x, u, dt) (zero for a plain FE): the FE-based methods fit α on
  // dx − g_res and predict g_res + G α.
  const Vector6d& Residual(const StateArray& state, const CommandArray& command, double dt) const;

 private:
  std::shared_ptr<const models::BasisSet> bases_;
  mutable bool valid_ = false;
  mutable StateArray state_{};
  mutable CommandArray command_{};
  mutable double dt_ = 0.0;
  mutable BasisMatrix g_;
  mutable Vector6d r_ = Vector6d::Zero();
};

class FixedCoefficientsEstimator final : public OnlineEstimator {
 public:
  // coefficients: k values (a neural ODE: [1]). Throws std::invalid_argument for a size
  // mismatch or non-finite values.
  FixedCoefficientsEstimator(std::string name, std::shared_ptr<const models::BasisSet> bases,
                             Eigen::VectorXd coefficients);
  std::string name() const override { return name_; }
  IncrementPrediction Predict(const StateArray& state, const CommandArray& command, double dt) const override;
  void Update(const data::Transition&) override {}
  void Reset() override {}
  long StateSize() const override { return 0; }
  Eigen::VectorXd coefficients() const override { return alpha_; }
  bool adapts() const override { return false; }

 private:
  std::string name_;
  BasisCache cache_;
  Eigen::VectorXd alpha_;
};

class AdapterEstimator final : public OnlineEstimator {
 public:
  AdapterEstimator(std::string name, std::shared_ptr<const models::BasisSet> bases, AdaptationOptions options,
                   Eigen::VectorXd prior);
  std::string name() const override { return name_; }
  IncrementPrediction Predict(const StateArray& state, const CommandArray& command, double dt) const override;
  void Update(const data::Transition& transition) override;
  void Reset() override { estimator_.Reset(); }
  long StateSize() const override;
  Eigen::VectorXd coefficients() const override { return estimator_.coefficients(); }
  const CoefficientEstimator& estimator() const { return estimator_; }

 private:
  std::string name_;
  BasisCache cache_;
  CoefficientEstimator estimator_;
};

struct KalmanOptions {
  double process_noise = 1e-4;   // q of Q = q I, raw coefficient units² per transition
  // > 0: the forgetting form P ← P/ρ instead of P + qI (q ignored).
  double forgetting = 0.0;
  // > 0: each update also observes α_prior with precision renew_lambda (the RLS regulariser).
  double renew_lambda = 0.0;
  bool IsValid(std::string* error) const;
};

class KalmanEstimator final : public OnlineEstimator {
 public:
  // measurement_variance: R's diagonal (6, > 0); prior_covariance: P0 (k × k, SPD).
  // Throws OptionsError / std::invalid_argument naming the bad argument.
  KalmanEstimator(std::string name, std::shared_ptr<const models::BasisSet> bases, KalmanOptions options,
                  Eigen::VectorXd prior, Eigen::MatrixXd prior_covariance, Vector6d measurement_variance);
  std::string name() const override { return name_; }
  IncrementPrediction Predict(const StateArray& state, const CommandArray& command, double dt) const override;
  void Update(const data::Transition& transition) override;
  void Reset() override;
  long StateSize() const override { return k_ + k_ * (k_ + 1) / 2; }
  Eigen::VectorXd coefficients() const override { return alpha_; }
  const Eigen::MatrixXd& covariance() const { return p_; }
  Eigen::MatrixXd coefficient_covariance() const override { return PredictedCovariance(); }

  // The filter on a regression sample (what Update does after evaluating the bases).
  void UpdateSample(const BasisRef& g, const TargetRef& y);
  // P of the next prediction (P + Q or P/ρ; P itself before the first update).
  Eigen::MatrixXd PredictedCovariance() const;

 private:
  std::string name_;
  BasisCache cache_;
  KalmanOptions options_;
  int k_;
  Eigen::VectorXd prior_, alpha_;
  Eigen::MatrixXd prior_covariance_, p_;
  Vector6d r_;
  bool first_ = true;
};

struct NlmsOptions {
  double step = 0.5;       // μ ∈ (0, 2) for stability
  double epsilon = 1e-6;   // ε, raw units²
  bool IsValid(std::string* error) const;
};

class NlmsEstimator final : public OnlineEstimator {
 public:
  // weights: W's diagonal (6, > 0; empty = ones).
  NlmsEstimator(std::string name, std::shared_ptr<const models::BasisSet> bases, NlmsOptions options,
                Eigen::VectorXd prior, Vector6d weights = Vector6d::Ones());
  std::string name() const override { return name_; }
  IncrementPrediction Predict(const StateArray& state, const CommandArray& command, double dt) const override;
  void Update(const data::Transition& transition) override;
  void Reset() override { alpha_ = prior_; }
  long StateSize() const override { return k_; }
  Eigen::VectorXd coefficients() const override { return alpha_; }
  void UpdateSample(const BasisRef& g, const TargetRef& y);

 private:
  std::string name_;
  BasisCache cache_;
  NlmsOptions options_;
  int k_;
  Eigen::VectorXd prior_, alpha_;
  Vector6d w2_;
};

// What FE-Bayes (and the Kalman filter) take from the training data.
struct BayesPrior {
  Eigen::VectorXd mean;        // α0: the mean of the training terrains' ridge fits (k)
  Eigen::MatrixXd covariance;  // P0 (k × k): their scatter + shrink·(trace/k)·I (+ floor)
  // σ_c²: mean squared residual of each set, out of sample (each half of the set predicted
  // with the other half's fit, so the drift of α within a terrain counts as noise).
  Vector6d noise_variance = Vector6d::Ones();
  int sets = 0;                // training sets used
  long transitions = 0;        // transitions the noise was measured on

  // P0's diagonal (the per-coefficient prior variances), for records.
  std::vector<double> variances() const;
};

// Per-set ridge fits (λ) on the sets with ≥ min_transitions transitions (≤ max_per_set,
// evenly subsampled); throws std::invalid_argument when none is usable. shrink > 0 keeps
// P0 positive definite with few terrains (P0 = C + shrink·max(trace C / k, floor)·I).
BayesPrior FitBayesPrior(const models::BasisSet& bases, const std::vector<data::TransitionSet>& sets, double lambda,
                         double shrink = 0.1, std::size_t min_transitions = 20, std::size_t max_per_set = 2000);

class BayesEstimator final : public OnlineEstimator {
 public:
  // forgetting ρ ∈ (0, 1]. Throws std::invalid_argument for a bad prior (sizes, P0 not
  // SPD, σ² ≤ 0) or ρ.
  BayesEstimator(std::string name, std::shared_ptr<const models::BasisSet> bases, BayesPrior prior,
                 double forgetting);
  std::string name() const override { return name_; }
  IncrementPrediction Predict(const StateArray& state, const CommandArray& command, double dt) const override;
  void Update(const data::Transition& transition) override;
  void Reset() override;
  long StateSize() const override { return k_ + k_ * (k_ + 1) / 2; }
  Eigen::VectorXd coefficients() const override { return alpha_; }

  void UpdateSample(const BasisRef& g, const TargetRef& y);
  // The predictive distribution of y for a regression matrix g.
  IncrementPrediction PredictSample(const BasisRef& g) const;
  const Eigen::MatrixXd& information() const { return lambda_; }
  Eigen::MatrixXd PosteriorCovariance() const;
  Eigen::MatrixXd coefficient_covariance() const override { return PosteriorCovariance(); }

 private:
  std::string name_;
  BasisCache cache_;
  BayesPrior prior_;
  double forgetting_;
  int k_;
  Eigen::MatrixXd prior_information_, lambda_;
  Eigen::VectorXd prior_eta_, eta_, alpha_;
  Eigen::LLT<Eigen::MatrixXd> llt_;
};

// φ (8): [dt, vx dt, vy dt, wz dt, v_cmd dt, w_cmd dt, vx wz dt, vy wz dt].
inline constexpr int kHandFeatures = 8;
Eigen::Matrix<double, kHandFeatures, 1> HandFeatures(const StateArray& state, const CommandArray& command, double dt);

class LinearFeatureRls final : public OnlineEstimator {
 public:
  LinearFeatureRls(std::string name, double forgetting, double lambda);
  std::string name() const override { return name_; }
  IncrementPrediction Predict(const StateArray& state, const CommandArray& command, double dt) const override;
  void Update(const data::Transition& transition) override;
  void Reset() override;
  long StateSize() const override;
  Eigen::VectorXd coefficients() const override { return theta_; }
  // The zero-change θ (6·8): dx_b = vx dt, dy_b = vy dt, dpsi = wz dt, the rest 0.
  static Eigen::VectorXd ZeroChangeTheta();

 private:
  BasisMatrix Regressor(const StateArray& state, const CommandArray& command, double dt) const;
  std::string name_;
  RecursiveLs rls_;
  Eigen::VectorXd theta_;
};

class ZeroChangeEstimator final : public OnlineEstimator {
 public:
  std::string name() const override { return "zero-change"; }
  IncrementPrediction Predict(const StateArray& state, const CommandArray& command, double dt) const override;
  void Update(const data::Transition&) override {}
  void Reset() override {}
  long StateSize() const override { return 0; }
  bool adapts() const override { return false; }
};

class UnicycleEstimator final : public OnlineEstimator {
 public:
  std::string name() const override { return "unicycle"; }
  IncrementPrediction Predict(const StateArray& state, const CommandArray& command, double dt) const override;
  void Update(const data::Transition&) override {}
  void Reset() override {}
  long StateSize() const override { return 0; }
  bool adapts() const override { return false; }
};

}  // namespace terrafe::adapt
