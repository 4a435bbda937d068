#pragma once
// The adaptive controller: odometry in, command out (DESIGN.md, "Runtime vs training").
//
// It composes, for one robot:
//   - the dynamics MPPI plans through: a learned model (function encoder or neural ODE,
//     models::BasisSet) rolled out by the oneDNN NeuralRolloutEngine (or the Eigen
//     ReferenceNeuralRollout), or any other RolloutModel (unicycle, the simulator oracle);
//   - for a function encoder, online adaptation of its coefficients α from the robot's own
//     transitions (adapt::OnlineAdapter: RLS or sliding-window LS with excitation checks),
//     starting from the prior α (the mean terrain coefficients) or, without one, 1/k each;
//   - Mppi with its critics (built by name from the config);
//   - ContactRecovery, which takes over while the bumper reports a contact or the robot
//     is stuck, and hands back to MPPI with a fresh plan.
//
// Life cycle (Nav2 controller server style):
//   AdaptiveController controller(bases, config, prior);   // every cross-object check here
//   controller.SetScene(scene);                             // trees, route, footprint
//   each control period:
//     controller.SetNextWaypoint(i);                         // progress along the route
//     const auto& step = controller.Step(odometry, time_s);  // command + diagnostics
//   controller.Reset();                                      // new run: plan, α, recovery
//
// The transition (x_prev, u_prev, dt, x) that adaptation learns from is formed inside
// Step() from consecutive odometry samples and the command the controller returned for
// the previous one; samples taken while the bumper is pressed are not terrain dynamics and
// are skipped. dt is the difference of the time stamps; a difference within 1 ns of the
// control period counts as exactly one period (the rounding of an accumulated clock).
// Nor does it learn across a gap: a time stamp not after the previous one, or a dt longer
// than adapt_max_gap_periods control periods (a dropped odometry message, a pause, an
// e-stop or a teleoperated interlude, when the command that acted is not the one the
// controller returned), is skipped with the reason in ControllerStepInfo::adaptation_error,
// as the offline pipeline splits its logs there (data/preprocess.h, max_gap_s).
//
// Not thread-safe; one instance per robot. After the first Step() the MPPI part does not
// allocate; adaptation works on small Eigen objects.

#include <array>
#include <cstdint>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "terrafe/adapt/coefficient_estimator.h"
#include "terrafe/adapt/online_estimator.h"
#include "terrafe/control/critics.h"
#include "terrafe/control/mppi.h"
#include "terrafe/control/recovery.h"
#include "terrafe/control/rollout_engine.h"
#include "terrafe/control/rollout_model.h"
#include "terrafe/control/uncertainty.h"
#include "terrafe/models/basis_set.h"

namespace terrafe::control {

class ReferenceNeuralRollout;

// The MPPI settings that worked best in closed loop on ice within 10 Hz on 2 cores:
// MppiOptions defaults with K = 256, T = 60 (6 s) and temperature λ = 1.0 (λ = 0.3 with
// these critics' costs leaves an effective sample size of ~1 of 256).
MppiOptions DefaultControllerMppi();

// Everything the controller needs besides the model. Defaults: the tuned closed-loop
// settings. One YAML file per controller holds it (controller_config.h).
struct ControllerConfig {
  MppiOptions mppi = DefaultControllerMppi();
  nlohmann::json critics = CriticSet::DefaultConfig();  // {"critics": [...]} (critics.h)
  // Learned models: the rollout engine. max_samples = 0 sizes it for mppi.num_samples.
  RolloutEngineOptions engine = DefaultControllerEngine();
  bool reference_rollout = false;  // learned models through ReferenceNeuralRollout (slow, exact)
  RecoveryOptions recovery;
  bool adapt_online = true;            // function encoders: adapt α from odometry
  // Longest transition adapted from, in control periods (mppi.dt_s); longer ones are
  // skipped (see the class comment). 1.5: the offline pipeline's 0.15 s at 10 Hz. >= 1.
  double adapt_max_gap_periods = 1.5;
  adapt::AdaptationOptions adaptation;  // function encoders only
  // The uncertainty-aware tree clearance (control/uncertainty.h). clearance_sigmas > 0
  // needs a function encoder whose estimator (SetEstimator) keeps a coefficient
  // covariance (FE-Bayes, FE-Kalman); 0 (the default): the mean-only planner.
  UncertaintyOptions uncertainty;

  // Engine defaults of the controller: fp32, 2 threads, sized from mppi.num_samples.
  static RolloutEngineOptions DefaultControllerEngine();
  // Checks every part (names the failing field, e.g. "ControllerConfig: mppi: ...").
  bool IsValid(std::string* error) const;
};

nlohmann::json ToJson(const ControllerConfig& config);

// Which behaviour produced the command of a step.
enum class ControllerMode {
  kMppi,      // MPPI planned it (MppiStatus kOk)
  kRecovery,  // the contact / stuck back-off drove
  kSafeStop,  // MPPI could not plan (see reason): braking at the rate bounds
};
std::string ToString(ControllerMode mode);

// One odometry sample as a robot provides it.
struct OdometrySample {
  StateArray state{};  // [px, py, psi (unwrapped), vx, vy, wz]: world pose, body velocities
  // The bumper: +1 touching an obstacle ahead of the robot's centre, −1 behind, 0 free.
  int contact_side = 0;
};

struct ControllerTimings {  // wall time of the last Step(), ms
  double adapt_ms = 0.0;     // basis evaluation + estimator update + coefficients to the model
  double recovery_ms = 0.0;
  double plan_ms = 0.0;      // Mppi::Step (its own parts in mppi.timings)
  double total_ms = 0.0;
};

struct ControllerStepInfo {
  CommandArray command{};  // to apply for the next control period: [v (m/s), w (rad/s)]
  ControllerMode mode = ControllerMode::kMppi;
  // "ok", "recovery: contact", "recovery: stuck", or MPPI's reason for a safe stop
  // (e.g. "rollout model failed: ..."). Points into the controller; valid until the next Step().
  std::string_view reason = "ok";
  MppiStepInfo mppi;             // of this step's plan (default when the recovery drove)
  bool adapted = false;          // this step's transition updated α
  std::span<const double> coefficients;  // α in force for this step's plan (FE; empty otherwise)
  const adapt::AdaptSummary* adaptation = nullptr;  // FE with adaptation; null otherwise
  // Why this step's transition was not learned from (α kept its last value): the
  // estimator refused it ("adaptation failed: ...") or it spans a gap ("transition
  // skipped: ..."); empty otherwise (also for the first sample and while in contact).
  std::string_view adaptation_error;
  ControllerTimings timings;

  // One line: mode, reason, command, ESS, adaptation status, timings.
  std::string BriefReport() const;
};

class AdaptiveController {
 public:
  // A learned model (function encoder or neural ODE). prior: the FE's starting α (k
  // finite values, e.g. the runtime model's mean terrain coefficients); empty: 1/k each.
  // Throws OptionsError naming the field for an invalid config or a mismatch between
  // config and model (prior size, engine capacity below batch_size, ...).
  AdaptiveController(std::shared_ptr<const models::BasisSet> bases, const ControllerConfig& config,
                     Eigen::VectorXd prior = Eigen::VectorXd());
  // Any other rollout model (unicycle, oracle): no adaptation. `model` must not be null.
  AdaptiveController(std::shared_ptr<RolloutModel> model, const ControllerConfig& config);
  ~AdaptiveController();
  AdaptiveController(const AdaptiveController&) = delete;
  AdaptiveController& operator=(const AdaptiveController&) = delete;

  // The static world the critics see (trees, the route's waypoints, footprint). May allocate.
  void SetScene(const PlanningScene& scene);
  // The route alone (replaces the scene's waypoints, back to the first). May allocate.
  void SetGoal(const std::vector<Waypoint>& route);
  // The waypoint the robot heads for now (index into the route).
  void SetNextWaypoint(int index);

  // One control period: learns from the transition since the previous sample (FE), then
  // plans (or lets the recovery drive). time_s: the sample's time stamp, increasing.
  const ControllerStepInfo& Step(const OdometrySample& odometry, double time_s);

  // Back to the state after construction: α = prior, empty plan, recovery and
  // adaptation history forgotten, the MPPI noise stream restarted from its seed.
  void Reset();

  const ControllerConfig& config() const { return config_; }
  bool adapts() const { return adapter_ != nullptr || estimator_ != nullptr; }
  // Replaces the built-in estimator (the config's window LS / RLS) by any online estimator
  // (adapt/online_estimator.h: Kalman, NLMS, FE-Bayes, ...) over the same function
  // encoder: each odometry step it is updated with the transition and its coefficients()
  // (k values) are planned with. Throws OptionsError for a model without coefficients, a
  // null estimator or one with another coefficient count. Its diagnostics are its own
  // (ControllerStepInfo::adaptation is null then). Resets the estimator and the plan.
  // With config().uncertainty enabled, the estimator's coefficient_covariance() (k × k)
  // goes with α to each plan; an estimator without one is refused (OptionsError).
  void SetEstimator(std::unique_ptr<adapt::OnlineEstimator> estimator);
  const adapt::OnlineEstimator* estimator() const { return estimator_.get(); }
  bool is_learned() const { return bases_ != nullptr; }
  // α the model rolls out with now (FE; empty otherwise).
  std::span<const double> coefficients() const { return {coefficients_.data(), coefficients_.size()}; }
  const Eigen::VectorXd& prior() const { return prior_; }
  const adapt::OnlineAdapter* adapter() const { return adapter_.get(); }
  const ContactRecovery& recovery() const { return *recovery_; }
  const Mppi& mppi() const { return *mppi_; }
  RolloutModel& model() { return *model_; }
  // The effective configuration (for writing next to results).
  nlohmann::json ToJson() const;

 private:
  void Build();
  void SetModelCoefficients(const Eigen::VectorXd& alpha);
  // The estimator's covariance into covariance_ (row-major, symmetrised).
  void SetModelCovariance();
  std::unique_ptr<Mppi> MakeMppi() const;

  ControllerConfig config_;
  std::shared_ptr<const models::BasisSet> bases_;  // learned models only
  std::shared_ptr<RolloutModel> model_;
  NeuralRolloutEngine* engine_ = nullptr;             // == model_ when the engine rolls out
  ReferenceNeuralRollout* reference_ = nullptr;       // == model_ for the reference rollout
  Eigen::VectorXd prior_;
  std::vector<double> coefficients_;
  std::vector<double> covariance_;  // [k][k] of coefficients_ (uncertainty on), else empty
  std::unique_ptr<adapt::OnlineAdapter> adapter_;
  std::unique_ptr<adapt::OnlineEstimator> estimator_;  // SetEstimator: replaces adapter_
  std::unique_ptr<Mppi> mppi_;
  std::unique_ptr<ContactRecovery> recovery_;
  PlanningScene scene_;
  int next_waypoint_ = 0;
  std::optional<StateArray> previous_state_;
  double previous_time_ = 0.0;
  CommandArray previous_command_{0.0, 0.0};
  ControllerStepInfo info_;
  std::string adaptation_error_;
};

}  // namespace terrafe::control
