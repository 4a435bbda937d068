#include "terrafe/control/adaptive_controller.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <exception>
#include <utility>

#include <fmt/format.h>

#include "terrafe/control/rollout_models.h"
#include "terrafe/core/body_frame.h"
#include "terrafe/core/error.h"
#include "terrafe/core/options.h"

namespace terrafe::control {
namespace {

using Clock = std::chrono::steady_clock;
double Ms(Clock::time_point a, Clock::time_point b) { return std::chrono::duration<double, std::milli>(b - a).count(); }

// Time stamps closer than this to one control period are one period (clock rounding).
constexpr double kPeriodTolerance = 1e-9;

bool IsFunctionEncoder(const models::BasisSet& bases) {
  return bases.config().kind == models::ModelKind::kFunctionEncoder;
}

}  // namespace

MppiOptions DefaultControllerMppi() {
  MppiOptions o;
  o.num_samples = 256;
  o.horizon = 60;
  o.temperature = 1.0;
  return o;
}

RolloutEngineOptions ControllerConfig::DefaultControllerEngine() {
  RolloutEngineOptions o;
  o.precision = Precision::kFp32;
  o.num_threads = 2;
  o.max_samples = 0;
  return o;
}

bool ControllerConfig::IsValid(std::string* error) const {
  OptionsChecker check("ControllerConfig");
  std::string sub;
  check.Require(mppi.IsValid(&sub), "mppi", sub, "must be valid");
  RolloutEngineOptions resolved = engine;
  if (resolved.max_samples == 0) resolved.max_samples = mppi.num_samples;
  check.Require(resolved.IsValid(&sub), "engine", sub, "must be valid");
  check.Require(resolved.max_samples >= mppi.num_samples, "engine.max_samples", resolved.max_samples,
                "must be >= mppi.num_samples = " + std::to_string(mppi.num_samples) +
                    " (the engine's workspaces hold max_samples rollouts; 0 sizes them for num_samples)");
  check.Require(recovery.IsValid(&sub), "recovery", sub, "must be valid");
  check.Require(adaptation.IsValid(&sub), "adaptation", sub, "must be valid");
  check.Require(std::isfinite(adapt_max_gap_periods) && adapt_max_gap_periods >= 1.0, "adapt_max_gap_periods",
                adapt_max_gap_periods, "must be >= 1 (control periods; a one-period transition must be learned from)");
  check.Require(uncertainty.IsValid(&sub), "uncertainty", sub, "must be valid");
  try {
    (void)CriticSet::FromJson(critics);
  } catch (const std::exception& e) {
    check.Require(false, "critics", e.what(), "must be a valid critic list");
  }
  return check.Finish(error);
}

nlohmann::json ToJson(const ControllerConfig& c) {
  nlohmann::json critics;
  try {
    critics = CriticSet::FromJson(c.critics).ToJson();
  } catch (const std::exception&) {
    critics = c.critics;
  }
  const auto& a = c.adaptation;
  const auto& cd = a.change_detection;
  return {{"mppi", c.mppi},
          {"critics", critics},
          {"engine",
           {{"precision", ToString(c.engine.precision)},
            {"num_threads", c.engine.num_threads},
            {"max_samples", c.engine.max_samples},
            {"threading", c.engine.threading == Threading::kPartitionSamples ? "partition" : "openmp"},
            {"fused_input_layer", c.engine.fused_input_layer},
            {"amx_input_layer", c.engine.amx_input_layer}}},
          {"reference_rollout", c.reference_rollout},
          {"recovery",
           {{"enabled", c.recovery.enabled},
            {"backoff_speed_mps", c.recovery.backoff_speed_mps},
            {"backoff_time_s", c.recovery.backoff_time_s},
            {"stuck_time_s", c.recovery.stuck_time_s},
            {"stuck_distance_m", c.recovery.stuck_distance_m},
            {"rate_limit_mps2", c.recovery.rate_limit_mps2}}},
          {"uncertainty", c.uncertainty},
          {"adapt_online", c.adapt_online},
          {"adapt_max_gap_periods", c.adapt_max_gap_periods},
          {"adaptation",
           {{"method", adapt::ToString(a.method)},
            {"ridge_lambda", a.ridge_lambda},
            {"window_size", a.window_size},
            {"refresh_interval", a.refresh_interval},
            {"forgetting", a.forgetting},
            {"min_effective_samples", a.min_effective_samples},
            {"min_eigenvalue", a.min_eigenvalue},
            {"low_excitation", adapt::ToString(a.low_excitation)},
            {"max_coefficient_deviation", a.max_coefficient_deviation},
            {"alarm_retain", a.alarm_retain},
            {"max_onset_samples", a.max_onset_samples},
            {"alarm_refractory_samples", a.alarm_refractory_samples},
            {"change_detection",
             {{"enabled", cd.enabled},
              {"drift", cd.drift},
              {"threshold", cd.threshold},
              {"clip", cd.clip},
              {"variance_forgetting", cd.variance_forgetting},
              {"warmup_samples", cd.warmup_samples},
              {"min_variance", cd.min_variance}}}}}};
}

std::string ToString(ControllerMode mode) {
  switch (mode) {
    case ControllerMode::kMppi: return "mppi";
    case ControllerMode::kRecovery: return "recovery";
    case ControllerMode::kSafeStop: return "safe-stop";
  }
  return "?";
}

std::string ControllerStepInfo::BriefReport() const {
  char buffer[512];
  std::snprintf(buffer, sizeof(buffer), "%s (%.*s): u = [%.2f, %.2f], ESS %.1f, adapt %s, %.1f ms (adapt %.2f, plan %.1f)",
                ToString(mode).c_str(), static_cast<int>(reason.size()), reason.data(), command[kVCmd],
                command[kWCmd], mppi.effective_sample_size,
                adaptation == nullptr ? "off" : adapt::ToString(adaptation->status).c_str(), timings.total_ms,
                timings.adapt_ms, timings.plan_ms);
  std::string out = buffer;
  if (!adaptation_error.empty()) out += " | " + std::string(adaptation_error);
  return out;
}

AdaptiveController::AdaptiveController(std::shared_ptr<const models::BasisSet> bases, const ControllerConfig& config,
                                       Eigen::VectorXd prior)
    : config_(config), bases_(std::move(bases)), prior_(std::move(prior)) {
  if (bases_ == nullptr) throw OptionsError("AdaptiveController: the model (bases) must not be null");
  Build();
}

AdaptiveController::AdaptiveController(std::shared_ptr<RolloutModel> model, const ControllerConfig& config)
    : config_(config), model_(std::move(model)) {
  if (model_ == nullptr) throw OptionsError("AdaptiveController: the rollout model must not be null");
  Build();
}

AdaptiveController::~AdaptiveController() = default;

void AdaptiveController::Build() {
  Validate(config_);
  if (bases_ != nullptr) {
    const int k = bases_->num_bases();
    if (IsFunctionEncoder(*bases_)) {
      // Without a prior, every basis weighs the same: the mean of the bases, never a zero model.
      if (prior_.size() == 0) prior_ = Eigen::VectorXd::Constant(k, 1.0 / k);
      if (prior_.size() != k) {
        throw OptionsError("AdaptiveController: prior has " + std::to_string(prior_.size()) +
                           " coefficients, the function encoder has k = " + std::to_string(k) + " bases");
      }
      for (Eigen::Index j = 0; j < prior_.size(); ++j) {
        if (!std::isfinite(prior_[j])) {
          throw OptionsError("AdaptiveController: prior coefficient " + std::to_string(j) + " is not finite");
        }
      }
    } else if (prior_.size() != 0) {
      throw OptionsError("AdaptiveController: a prior (" + std::to_string(prior_.size()) +
                         " coefficients) was given for a neural ODE, which has none");
    }
    if (config_.reference_rollout) {
      auto reference = std::make_shared<ReferenceNeuralRollout>(*bases_);
      reference_ = reference.get();
      model_ = std::move(reference);
    } else {
      RolloutEngineOptions eo = config_.engine;
      if (eo.max_samples == 0) eo.max_samples = config_.mppi.num_samples;
      if (eo.precision == Precision::kInt8) {
        // The int8 calibration box covers every command this controller can send (and
        // the speeds they reach, with the default's margins), at its own step.
        Int8Calibration& c = eo.int8_calibration;
        const auto v_min = static_cast<float>(config_.mppi.v_min_mps), v_max = static_cast<float>(config_.mppi.v_max_mps);
        const auto w_max = static_cast<float>(config_.mppi.w_max_radps);
        c.low[0] = std::min(c.low[0], v_min - 0.5f);
        c.high[0] = std::max(c.high[0], v_max + 0.5f);
        c.low[2] = std::min(c.low[2], -w_max - 1.0f);
        c.high[2] = std::max(c.high[2], w_max + 1.0f);
        c.low[3] = std::min(c.low[3], v_min);
        c.high[3] = std::max(c.high[3], v_max);
        c.low[4] = std::min(c.low[4], -w_max);
        c.high[4] = std::max(c.high[4], w_max);
        c.dt = static_cast<float>(config_.mppi.dt_s);
      }
      auto engine = std::make_shared<NeuralRolloutEngine>(*bases_, eo);
      engine_ = engine.get();
      model_ = std::move(engine);
    }
    if (IsFunctionEncoder(*bases_) && config_.adapt_online) {
      adapter_ = std::make_unique<adapt::OnlineAdapter>(bases_, config_.adaptation, prior_);
    }
    if (IsFunctionEncoder(*bases_)) SetModelCoefficients(prior_);
  }
  if (config_.uncertainty.enabled() && (bases_ == nullptr || !IsFunctionEncoder(*bases_))) {
    throw OptionsError("AdaptiveController: uncertainty.clearance_sigmas = " +
                       std::to_string(config_.uncertainty.clearance_sigmas) + " needs a function encoder (model '" +
                       model_->name() + "' has no coefficients to be uncertain about); set it to 0");
  }
  recovery_ = std::make_unique<ContactRecovery>(config_.recovery, config_.mppi.dt_s);
  mppi_ = MakeMppi();
}

std::unique_ptr<Mppi> AdaptiveController::MakeMppi() const {
  auto mppi = std::make_unique<Mppi>(config_.mppi, model_.get(), CriticSet::FromJson(config_.critics));
  mppi->SetUncertainty(config_.uncertainty);
  mppi->SetScene(scene_);
  return mppi;
}

void AdaptiveController::SetModelCovariance() {
  covariance_.clear();
  if (!config_.uncertainty.enabled() || estimator_ == nullptr) return;
  const Eigen::MatrixXd p = estimator_->coefficient_covariance();
  const Eigen::Index k = p.rows();
  covariance_.resize(static_cast<std::size_t>(k * p.cols()));
  if (p.rows() != p.cols()) return;  // Mppi::Step refuses the size
  for (Eigen::Index i = 0; i < k; ++i) {
    for (Eigen::Index j = 0; j < k; ++j) covariance_[static_cast<std::size_t>(i * k + j)] = 0.5 * (p(i, j) + p(j, i));
  }
}

void AdaptiveController::SetModelCoefficients(const Eigen::VectorXd& alpha) {
  // Held here and passed with every planning step (Mppi::Step): the model stays const.
  coefficients_.assign(alpha.data(), alpha.data() + alpha.size());
}

void AdaptiveController::SetEstimator(std::unique_ptr<adapt::OnlineEstimator> estimator) {
  if (estimator == nullptr) throw OptionsError("AdaptiveController::SetEstimator: the estimator is null");
  if (bases_ == nullptr || !IsFunctionEncoder(*bases_)) {
    throw OptionsError("AdaptiveController::SetEstimator: estimator '" + estimator->name() +
                       "' needs a function encoder; this controller's model has no coefficients");
  }
  estimator->Reset();
  const Eigen::VectorXd alpha = estimator->coefficients();
  if (alpha.size() != bases_->num_bases()) {
    throw OptionsError("AdaptiveController::SetEstimator: estimator '" + estimator->name() + "' has " +
                       std::to_string(alpha.size()) + " coefficients, the model has k = " +
                       std::to_string(bases_->num_bases()));
  }
  if (config_.uncertainty.enabled()) {
    const Eigen::MatrixXd p = estimator->coefficient_covariance();
    if (p.rows() != alpha.size() || p.cols() != alpha.size()) {
      throw OptionsError("AdaptiveController::SetEstimator: uncertainty.clearance_sigmas = " +
                         std::to_string(config_.uncertainty.clearance_sigmas) + " needs a coefficient covariance " +
                         std::to_string(alpha.size()) + " × " + std::to_string(alpha.size()) + "; estimator '" +
                         estimator->name() + "' gives " + std::to_string(p.rows()) + " × " + std::to_string(p.cols()) +
                         " (use fe-bayes or fe-kalman, or clearance_sigmas = 0)");
    }
  }
  estimator_ = std::move(estimator);
  adapter_.reset();
  Reset();
}

void AdaptiveController::SetScene(const PlanningScene& scene) {
  scene_ = scene;
  mppi_->SetScene(scene_);
}

void AdaptiveController::SetGoal(const std::vector<Waypoint>& route) {
  scene_.waypoints = route;
  next_waypoint_ = 0;
  mppi_->SetScene(scene_);
}

void AdaptiveController::SetNextWaypoint(int index) { next_waypoint_ = index; }

void AdaptiveController::Reset() {
  if (adapter_ != nullptr) adapter_->Reset();
  if (estimator_ != nullptr) {
    estimator_->Reset();
    SetModelCoefficients(estimator_->coefficients());
    SetModelCovariance();
  } else if (bases_ != nullptr && IsFunctionEncoder(*bases_)) {
    SetModelCoefficients(prior_);
  }
  recovery_->Reset();
  mppi_ = MakeMppi();
  next_waypoint_ = 0;
  previous_state_.reset();
  previous_time_ = 0.0;
  previous_command_ = {0.0, 0.0};
  info_ = ControllerStepInfo{};
  adaptation_error_.clear();
}

const ControllerStepInfo& AdaptiveController::Step(const OdometrySample& odometry, double time_s) {
  const auto t0 = Clock::now();
  info_ = ControllerStepInfo{};
  const StateArray& x = odometry.state;

  // Learn from the transition since the last sample (not while pressed against a tree).
  // Not learned from: α keeps its last value, the step still plans, and the info says why.
  const auto not_learned = [this](std::string why) {
    adaptation_error_ = std::move(why);
    info_.adaptation_error = adaptation_error_;
  };
  if ((adapter_ != nullptr || estimator_ != nullptr) && previous_state_.has_value() && odometry.contact_side == 0) {
    double dt = time_s - previous_time_;
    if (std::abs(dt - config_.mppi.dt_s) <= kPeriodTolerance) dt = config_.mppi.dt_s;
    const double max_dt = config_.adapt_max_gap_periods * config_.mppi.dt_s;
    if (!(dt > 0.0) || !std::isfinite(dt)) {
      not_learned(fmt::format("transition skipped: time stamp {:.9g} s is not after the previous one, {:.9g} s", time_s,
                              previous_time_));
    } else if (dt > max_dt + kPeriodTolerance) {
      not_learned(fmt::format("transition skipped: odometry gap of {:.6g} s > adapt_max_gap_periods {:.6g} x {:.6g} s "
                              "(the command in force over it is unknown)",
                              dt, config_.adapt_max_gap_periods, config_.mppi.dt_s));
    } else {
      try {
        data::Transition t;
        t.time = previous_time_;
        t.state = *previous_state_;
        t.command = previous_command_;
        t.dt = dt;
        t.delta = BodyFrameDelta(*previous_state_, x);
        if (estimator_ != nullptr) {
          estimator_->Update(t);
          SetModelCoefficients(estimator_->coefficients());
          SetModelCovariance();
        } else {
          adapter_->Update(t);
          SetModelCoefficients(adapter_->coefficients());
        }
        info_.adapted = true;
      } catch (const std::exception& e) {
        not_learned(std::string("adaptation failed: ") + e.what());
      }
    }
  }
  const auto t1 = Clock::now();
  if (config_.uncertainty.enabled() && estimator_ == nullptr) {
    throw OptionsError("AdaptiveController::Step: uncertainty.clearance_sigmas = " +
                       std::to_string(config_.uncertainty.clearance_sigmas) +
                       " needs an estimator with a coefficient covariance (SetEstimator: fe-bayes, fe-kalman); the "
                       "built-in window LS / RLS has none");
  }

  CommandArray command{0.0, 0.0};
  const bool recovering = recovery_->Update(x, odometry.contact_side, previous_command_, &command);
  const auto t2 = Clock::now();
  if (recovering) {
    // The planner takes over from the back-off's last command, without a stale plan.
    if (recovery_->finished()) mppi_->Reset(command);
    info_.mode = ControllerMode::kRecovery;
    info_.reason = recovery_->last_reason() == "stuck" ? "recovery: stuck" : "recovery: contact";
  } else {
    mppi_->SetNextWaypoint(next_waypoint_);
    info_.mppi = mppi_->Step(x, coefficients_, covariance_);
    command = info_.mppi.command;
    info_.mode = info_.mppi.status == MppiStatus::kOk ? ControllerMode::kMppi : ControllerMode::kSafeStop;
    info_.reason = info_.mppi.reason;
    // Stopped because it cannot plan, not stuck: the blind back-off must not start from it.
    if (info_.mode == ControllerMode::kSafeStop) recovery_->RestartStuckWindow();
  }
  const auto t3 = Clock::now();

  previous_state_ = x;
  previous_time_ = time_s;
  previous_command_ = command;
  info_.command = command;
  info_.coefficients = coefficients();
  info_.adaptation = adapter_ != nullptr ? &adapter_->summary() : nullptr;
  info_.timings.adapt_ms = Ms(t0, t1);
  info_.timings.recovery_ms = Ms(t1, t2);
  info_.timings.plan_ms = Ms(t2, t3);
  info_.timings.total_ms = Ms(t0, Clock::now());
  return info_;
}

nlohmann::json AdaptiveController::ToJson() const {
  nlohmann::json j = control::ToJson(config_);
  j["model"] = model_->name();
  if (prior_.size() > 0) j["prior"] = std::vector<double>(prior_.data(), prior_.data() + prior_.size());
  return j;
}

}  // namespace terrafe::control
