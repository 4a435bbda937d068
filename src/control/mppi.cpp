#include "terrafe/control/mppi.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <type_traits>
#include <cstdio>
#include <exception>
#include <limits>

#include <nlohmann/json.hpp>

#include "terrafe/control/savitzky_golay.h"
#include "terrafe/core/memory.h"
#include "terrafe/core/options.h"
#include "terrafe/models/rollout.h"

namespace terrafe::control {
namespace {

using Clock = std::chrono::steady_clock;
double Ms(Clock::time_point a, Clock::time_point b) { return std::chrono::duration<double, std::milli>(b - a).count(); }

}  // namespace

bool MppiOptions::IsValid(std::string* error) const {
  OptionsChecker check("MppiOptions");
  check.Require(num_samples >= 1 && num_samples <= kMaxSamples, "num_samples", num_samples,
                "must be in [1, " + std::to_string(kMaxSamples) + "]");
  check.Require(horizon >= 1 && horizon <= kMaxHorizon, "horizon", horizon,
                "must be in [1, " + std::to_string(kMaxHorizon) + "]");
  check.Require(std::isfinite(dt_s) && dt_s >= kMinDt && dt_s <= kMaxDt, "dt_s", dt_s, "must be in [1e-4, 10] s");
  check.Require(num_iterations >= 1 && num_iterations <= kMaxIterations, "num_iterations", num_iterations,
                "must be in [1, " + std::to_string(kMaxIterations) + "] (passes per control step)");
  check.Require(std::isfinite(temperature) && temperature > 0, "temperature", temperature, "must be > 0");
  check.Require(std::isfinite(control_cost_gamma) && control_cost_gamma >= 0, "control_cost_gamma",
                control_cost_gamma, "must be >= 0");
  check.Require(std::isfinite(noise_std[0]) && noise_std[0] > 0, "noise_std[0]", noise_std[0], "must be > 0");
  check.Require(std::isfinite(noise_std[1]) && noise_std[1] > 0, "noise_std[1]", noise_std[1], "must be > 0");
  check.Require(zero_mean_fraction >= 0 && zero_mean_fraction <= 0.5, "zero_mean_fraction", zero_mean_fraction,
                "must be in [0, 0.5]");
  check.Require(savgol_window == 0 || (savgol_window >= 3 && savgol_window <= kMaxSavgolWindow && savgol_window % 2 == 1),
                "savgol_window", savgol_window, "must be 0 (off) or odd and in [3, 1001]");
  check.Require(savgol_window == 0 || (savgol_order >= 0 && savgol_order < savgol_window), "savgol_order",
                savgol_order, "must be in [0, savgol_window)");
  check.Require(std::isfinite(v_min_mps) && v_min_mps <= 0, "v_min_mps", v_min_mps, "must be <= 0");
  check.Require(std::isfinite(v_max_mps) && v_max_mps >= 0, "v_max_mps", v_max_mps, "must be >= 0");
  check.Require(v_max_mps > v_min_mps, "v_max_mps", v_max_mps, "must be > v_min_mps");
  check.Require(std::isfinite(w_max_radps) && w_max_radps > 0, "w_max_radps", w_max_radps, "must be > 0");
  check.Require(std::isfinite(v_rate_max_mps2) && v_rate_max_mps2 > 0, "v_rate_max_mps2", v_rate_max_mps2,
                "must be > 0");
  check.Require(std::isfinite(w_rate_max_radps2) && w_rate_max_radps2 > 0, "w_rate_max_radps2",
                w_rate_max_radps2, "must be > 0");
  return check.Finish(error);
}

std::uint64_t MppiBufferBytes(const MppiOptions& o) {
  const auto k = static_cast<std::uint64_t>(std::max(o.num_samples, 0));
  const auto t = static_cast<std::uint64_t>(std::max(o.horizon, 0));
  const std::uint64_t window = o.savgol_window > 0 ? static_cast<std::uint64_t>(o.savgol_window) : 0;
  const std::uint64_t m = window / 2;
  constexpr std::uint64_t kD = sizeof(double), kF = sizeof(float), kU = kCommandDim, kS = kStateDim;
  // The members the constructor sizes, in its order.
  const std::uint64_t parts[] = {
      SaturatingProduct({t, kU, kD}),         // mean_ [T][2]
      SaturatingProduct({k, t, kU, kD}),      // noise_ [K][T][2]
      SaturatingProduct({t, kU, kD}),         // scratch_ [T][2]
      SaturatingProduct({k, t, kU, kF}),      // controls_ [K][T][2]
      SaturatingProduct({k, t + 1, kS, kF}),  // states_ [K][T+1][6]
      SaturatingProduct({k, kF}),             // costs_ [K]
      SaturatingProduct({k, kD}),             // weights_ [K]
      SaturatingProduct({window, kD}),        // savgol_ [2m+1]
      SaturatingProduct({m, kU, kD}),         // history_ [m][2]
      SaturatingProduct({t + 2 * m, kU, kD}), // padded_ [T+2m][2]
  };
  std::uint64_t total = 0;
  for (std::uint64_t part : parts) total = SaturatingSum(total, part);
  return total;
}

void to_json(nlohmann::json& j, const MppiOptions& o) {
  j = {{"num_samples", o.num_samples},
       {"horizon", o.horizon},
       {"dt_s", o.dt_s},
       {"num_iterations", o.num_iterations},
       {"temperature", o.temperature},
       {"control_cost_gamma", o.control_cost_gamma},
       {"noise_std", o.noise_std},
       {"zero_mean_fraction", o.zero_mean_fraction},
       {"savgol_window", o.savgol_window},
       {"savgol_order", o.savgol_order},
       {"v_min_mps", o.v_min_mps},
       {"v_max_mps", o.v_max_mps},
       {"w_max_radps", o.w_max_radps},
       {"v_rate_max_mps2", o.v_rate_max_mps2},
       {"w_rate_max_radps2", o.w_rate_max_radps2},
       {"seed", o.seed}};
}

namespace {

// One MppiOptions field from JSON, with the key and the expected type in the error
// (nlohmann's own type errors name neither, and it silently truncates 3.7 to an int).
template <typename T>
void ReadField(const nlohmann::json& j, const char* key, T& field) {
  if (!j.contains(key)) return;
  const nlohmann::json& v = j.at(key);
  const auto fail = [&](const char* expected) {
    throw OptionsError(std::string("MppiOptions: '") + key + "' must be " + expected + ", got " + v.dump());
  };
  if constexpr (std::is_same_v<T, double>) {
    if (!v.is_number()) fail("a number");
    field = v.get<double>();
  } else if constexpr (std::is_same_v<T, std::uint64_t>) {
    if (!v.is_number_integer() || (v.is_number_integer() && !v.is_number_unsigned() && v.get<std::int64_t>() < 0)) {
      fail("a non-negative integer");
    }
    field = v.get<std::uint64_t>();
  } else if constexpr (std::is_same_v<T, std::array<double, kCommandDim>>) {
    if (!v.is_array() || v.size() != field.size()) fail("an array of 2 numbers (v: m/s, w: rad/s)");
    for (std::size_t i = 0; i < field.size(); ++i) {
      if (!v[i].is_number()) fail("an array of 2 numbers (v: m/s, w: rad/s)");
      field[i] = v[i].get<double>();
    }
  } else {
    static_assert(std::is_same_v<T, int>);
    if (!v.is_number_integer()) fail("an integer");
    const bool fits = v.is_number_unsigned()
                          ? v.get<std::uint64_t>() <= static_cast<std::uint64_t>(std::numeric_limits<int>::max())
                          : (v.get<std::int64_t>() >= std::numeric_limits<int>::min() &&
                             v.get<std::int64_t>() <= std::numeric_limits<int>::max());
    if (!fits) fail("an integer in the int range");
    field = static_cast<int>(v.get<std::int64_t>());
  }
}

}  // namespace

void from_json(const nlohmann::json& j, MppiOptions& o) {
  if (!j.is_object()) throw OptionsError(std::string("MppiOptions: expected a JSON object, got ") + j.type_name());
  nlohmann::json defaults;
  to_json(defaults, o);
  for (const auto& [key, value] : j.items()) {
    if (!defaults.contains(key)) throw OptionsError("MppiOptions: unknown key '" + key + "'");
  }
  ReadField(j, "num_samples", o.num_samples);
  ReadField(j, "horizon", o.horizon);
  ReadField(j, "dt_s", o.dt_s);
  ReadField(j, "num_iterations", o.num_iterations);
  ReadField(j, "temperature", o.temperature);
  ReadField(j, "control_cost_gamma", o.control_cost_gamma);
  ReadField(j, "noise_std", o.noise_std);
  ReadField(j, "zero_mean_fraction", o.zero_mean_fraction);
  ReadField(j, "savgol_window", o.savgol_window);
  ReadField(j, "savgol_order", o.savgol_order);
  ReadField(j, "v_min_mps", o.v_min_mps);
  ReadField(j, "v_max_mps", o.v_max_mps);
  ReadField(j, "w_max_radps", o.w_max_radps);
  ReadField(j, "v_rate_max_mps2", o.v_rate_max_mps2);
  ReadField(j, "w_rate_max_radps2", o.w_rate_max_radps2);
  ReadField(j, "seed", o.seed);
}

std::string MppiStepInfo::BriefReport(int num_samples) const {
  char buffer[256];
  std::snprintf(buffer, sizeof(buffer), "%.*s: cost min %.3g mean %.3g, finite %d/%d, diverged %d, ESS %.1f, %.1f ms (rollout %.1f)",
                static_cast<int>(reason.size()), reason.data(), cost_min, cost_mean, num_finite, num_samples,
                num_diverged, effective_sample_size, timings.total_ms, timings.rollout_ms);
  return buffer;
}

Mppi::Mppi(const MppiOptions& options, RolloutModel* model, CriticSet critics)
    : options_(options), model_(model), critics_(std::move(critics)), rng_(options.seed) {
  Validate(options_);
  if (model_ == nullptr) throw OptionsError("Mppi: model must not be null");
  RequireMemory(MppiBufferBytes(options_), "MPPI",
                "K×T = " + std::to_string(options_.num_samples) + "×" + std::to_string(options_.horizon));
  const std::size_t k = static_cast<std::size_t>(options_.num_samples);
  const std::size_t t = static_cast<std::size_t>(options_.horizon);
  mean_.assign(t * kCommandDim, 0.0);
  noise_.assign(k * t * kCommandDim, 0.0);
  scratch_.assign(t * kCommandDim, 0.0);
  controls_.assign(k * t * kCommandDim, 0.0f);
  states_.assign(k * (t + 1) * kStateDim, 0.0f);
  costs_.assign(k, 0.0f);
  weights_.assign(k, 0.0);
  if (options_.savgol_window > 0) savgol_ = SavitzkyGolayCoefficients(options_.savgol_window, options_.savgol_order);
  const std::size_t m = savgol_.size() / 2;
  history_.assign(m * kCommandDim, 0.0);
  padded_.assign((t + 2 * m) * kCommandDim, 0.0);
  for (int c = 0; c < kCommandDim; ++c) inv_variance_[c] = 1.0 / (options_.noise_std[c] * options_.noise_std[c]);
}

void Mppi::SetScene(const PlanningScene& scene) { critics_.SetScene(scene); }

void Mppi::SetUncertainty(const UncertaintyOptions& options) {
  Validate(options);
  uncertainty_ = options;
  critics_.SetMaxClearanceInflation(options.enabled() ? options.max_inflation_m : 0.0);
}

void Mppi::ComputeInflation(std::span<const double> coefficients, std::span<const double> covariance) {
  const int k = model_->num_coefficients();
  if (static_cast<int>(coefficients.size()) != k || k < 1) {
    throw OptionsError("Mppi::Step: a coefficient covariance needs the " + std::to_string(k) +
                       " coefficients of model '" + model_->name() + "'; " + std::to_string(coefficients.size()) +
                       " given");
  }
  const std::size_t seq = static_cast<std::size_t>(options_.horizon) * kCommandDim;
  nominal_.resize(seq);
  nominal_controls_.resize(seq);
  inflation_.resize(static_cast<std::size_t>(options_.horizon) + 1);
  std::copy(mean_.begin(), mean_.end(), nominal_.begin());
  ClipSequence(nominal_);
  for (std::size_t i = 0; i < seq; ++i) nominal_controls_[i] = static_cast<float>(nominal_[i]);
  const std::span<const double> sigma =
      spread_.Compute(*model_, state_, nominal_controls_, options_.horizon, static_cast<float>(options_.dt_s),
                      coefficients, covariance, uncertainty_.perturbation);
  for (std::size_t t = 0; t < inflation_.size(); ++t) {
    inflation_[t] = std::min(uncertainty_.clearance_sigmas * sigma[t], uncertainty_.max_inflation_m);
  }
  inflation_active_ = true;
}

void Mppi::Reset(const CommandArray& last_command) {
  std::fill(mean_.begin(), mean_.end(), 0.0);
  last_command_ = {std::clamp(last_command[kVCmd], options_.v_min_mps, options_.v_max_mps),
                   std::clamp(last_command[kWCmd], -options_.w_max_radps, options_.w_max_radps)};
  for (std::size_t i = 0; i < history_.size(); ++i) history_[i] = last_command_[i % kCommandDim];
}

// Control bounds, then rate bounds sequentially from the last applied command.
void Mppi::ClipSequence(std::span<double> u) const {
  const double dv = options_.v_rate_max_mps2 * options_.dt_s;
  const double dw = options_.w_rate_max_radps2 * options_.dt_s;
  double prev_v = last_command_[kVCmd], prev_w = last_command_[kWCmd];
  for (int t = 0; t < options_.horizon; ++t) {
    double& v = u[2 * t];
    double& w = u[2 * t + 1];
    if (!std::isfinite(v)) v = prev_v;
    if (!std::isfinite(w)) w = prev_w;
    v = std::clamp(std::clamp(v, options_.v_min_mps, options_.v_max_mps), prev_v - dv, prev_v + dv);
    w = std::clamp(std::clamp(w, -options_.w_max_radps, options_.w_max_radps), prev_w - dw, prev_w + dw);
    prev_v = v;
    prev_w = w;
  }
}

void Mppi::Sample() {
  const int k_total = options_.num_samples;
  const int t_total = options_.horizon;
  const std::size_t seq = static_cast<std::size_t>(t_total) * kCommandDim;
  const int num_zero_mean = static_cast<int>(std::floor(options_.zero_mean_fraction * k_total));
  std::span<double> v(scratch_);
  for (int k = 0; k < k_total; ++k) {
    // Sample 0: the mean itself; the last num_zero_mean samples: noise around u = 0.
    const bool around_zero = k >= k_total - num_zero_mean && k > 0;
    for (int t = 0; t < t_total; ++t) {
      for (int c = 0; c < kCommandDim; ++c) {
        const double base = around_zero ? 0.0 : mean_[2 * t + c];
        v[2 * t + c] = k == 0 ? base : base + options_.noise_std[c] * rng_.Normal();
      }
    }
    ClipSequence(v);
    double* eps = noise_.data() + k * seq;
    float* out = controls_.data() + k * seq;
    for (std::size_t i = 0; i < seq; ++i) {
      eps[i] = v[i] - mean_[i];
      out[i] = static_cast<float>(v[i]);
    }
  }
}

bool Mppi::Evaluate() {
  const int k_total = options_.num_samples;
  const int t_total = options_.horizon;
  std::fill(costs_.begin(), costs_.end(), 0.0f);
  CriticData data;
  data.states = states_;
  data.controls = controls_;
  data.costs = costs_;
  data.num_samples = k_total;
  data.horizon = t_total;
  data.dt = static_cast<float>(options_.dt_s);
  data.previous_command = last_command_;
  data.next_waypoint = next_waypoint_;
  if (inflation_active_) data.clearance_inflation = inflation_;
  critics_.Score(data);
  const std::size_t seq = static_cast<std::size_t>(t_total) * kCommandDim;
  const std::size_t traj = static_cast<std::size_t>(t_total + 1) * kStateDim;
  bool any_finite = false;
  num_diverged_ = 0;
  for (int k = 0; k < k_total; ++k) {
    // Affine control cost γ Σ_t Uᵀ Σ⁻¹ ε.
    const double* eps = noise_.data() + k * seq;
    double control = 0.0;
    for (std::size_t i = 0; i < seq; ++i) control += mean_[i] * inv_variance_[i % kCommandDim] * eps[i];
    double cost = static_cast<double>(costs_[k]) + options_.control_cost_gamma * control;
    const float* s = states_.data() + k * traj;
    // The rollouts' one divergence rule (models/rollout.h) on every state of the trajectory.
    bool diverged = false;
    for (std::size_t i = 0; i < traj && !diverged; i += kStateDim) diverged = models::HasDiverged(s + i);
    num_diverged_ += diverged ? 1 : 0;
    const bool finite = std::isfinite(cost) && !diverged;
    costs_[k] = finite ? static_cast<float>(cost) : std::numeric_limits<float>::infinity();
    any_finite = any_finite || finite;
  }
  return any_finite;
}

void Mppi::UpdateMean() {
  const int k_total = options_.num_samples;
  const std::size_t seq = static_cast<std::size_t>(options_.horizon) * kCommandDim;
  // Importance weights with the minimum-cost baseline ρ.
  float rho = std::numeric_limits<float>::infinity();
  for (float c : costs_) rho = std::min(rho, c);
  double eta = 0.0;
  for (int k = 0; k < k_total; ++k) {
    weights_[k] = std::isfinite(costs_[k]) ? std::exp(-(static_cast<double>(costs_[k]) - rho) / options_.temperature)
                                           : 0.0;
    eta += weights_[k];
  }
  for (double& w : weights_) w /= eta;  // eta >= 1: the minimum's own weight is exp(0)
  std::fill(scratch_.begin(), scratch_.end(), 0.0);
  for (int k = 0; k < k_total; ++k) {
    const double w = weights_[k];
    if (w < 1e-12) continue;
    const double* eps = noise_.data() + k * seq;
    for (std::size_t i = 0; i < seq; ++i) scratch_[i] += w * eps[i];
  }
  for (std::size_t i = 0; i < seq; ++i) mean_[i] += scratch_[i];

  if (!savgol_.empty()) {
    // Pad: the m commands applied before, the sequence, the last step repeated m times.
    const int m = static_cast<int>(savgol_.size() / 2);
    const int t_total = options_.horizon;
    for (int i = 0; i < m; ++i) {
      for (int c = 0; c < kCommandDim; ++c) {
        padded_[2 * i + c] = history_[2 * i + c];
        padded_[2 * (m + t_total + i) + c] = mean_[2 * (t_total - 1) + c];
      }
    }
    std::copy(mean_.begin(), mean_.end(), padded_.begin() + 2 * m);
    for (int t = 0; t < t_total; ++t) {
      for (int c = 0; c < kCommandDim; ++c) {
        double y = 0.0;
        for (int j = 0; j < 2 * m + 1; ++j) y += savgol_[j] * padded_[2 * (t + j) + c];
        mean_[2 * t + c] = y;
      }
    }
  }
  ClipSequence(mean_);
}

MppiStepInfo Mppi::SafeStop(std::string_view reason, MppiStepInfo info) {
  info.status = MppiStatus::kSafeStop;
  info.reason = reason;
  const double dv = options_.v_rate_max_mps2 * options_.dt_s;
  const double dw = options_.w_rate_max_radps2 * options_.dt_s;
  const double v = std::clamp(0.0, last_command_[kVCmd] - dv, last_command_[kVCmd] + dv);
  const double w = std::clamp(0.0, last_command_[kWCmd] - dw, last_command_[kWCmd] + dw);
  info.command = {v, w};
  std::fill(mean_.begin(), mean_.end(), 0.0);
  // No sample carries weight: nothing of this step's samples may be read as a plan.
  std::fill(weights_.begin(), weights_.end(), 0.0);
  return info;
}

MppiStepInfo Mppi::Step(const StateArray& state, std::span<const double> coefficients,
                        std::span<const double> coefficient_covariance) {
  const auto t0 = Clock::now();
  MppiStepInfo info;
  state_ = state;
  inflation_active_ = false;
  const bool uncertain = uncertainty_.enabled() && !coefficient_covariance.empty();
  if (uncertain) {
    // A wrong-sized or malformed P is the caller's bug: refused before anything is planned.
    CheckCoefficientCovariance("Mppi::Step", coefficient_covariance, static_cast<int>(coefficients.size()));
  }
  bool finite_state = true;
  for (double x : state) finite_state = finite_state && std::isfinite(x);
  if (!finite_state) {
    info = SafeStop("state is not finite", info);
  } else {
    if (uncertain) {
      const auto u0 = Clock::now();
      bool model_failed = false;
      try {
        ComputeInflation(coefficients, coefficient_covariance);
      } catch (const OptionsError&) {
        throw;
      } catch (const std::exception& e) {
        std::snprintf(failure_reason_.data(), failure_reason_.size(), "rollout model failed: %s", e.what());
        model_failed = true;
      }
      info.timings.uncertainty_ms = Ms(u0, Clock::now());
      if (model_failed) {
        inflation_active_ = false;
        info = SafeStop(std::string_view(failure_reason_.data()), info);
      } else {
        info.position_sigma_end_m = spread_.sigma().back();
        info.max_clearance_inflation_m = *std::max_element(inflation_.begin(), inflation_.end());
      }
    }
  }
  if (finite_state && info.status == MppiStatus::kOk) {
    for (int iteration = 0; iteration < options_.num_iterations; ++iteration) {
      const auto a = Clock::now();
      Sample();
      const auto b = Clock::now();
      bool model_failed = false;
      try {
        model_->Rollout(state, controls_, options_.num_samples, options_.horizon,
                        static_cast<float>(options_.dt_s), states_, coefficients);
      } catch (const std::exception& e) {
        // The reason keeps the model's message (truncated to the buffer, no allocation).
        std::snprintf(failure_reason_.data(), failure_reason_.size(), "rollout model failed: %s", e.what());
        model_failed = true;
      } catch (...) {
        std::snprintf(failure_reason_.data(), failure_reason_.size(), "rollout model failed: unknown exception");
        model_failed = true;
      }
      const auto c = Clock::now();
      const bool any_finite = !model_failed && Evaluate();
      const auto d = Clock::now();
      info.num_diverged = model_failed ? 0 : num_diverged_;
      info.timings.sample_ms += Ms(a, b);
      info.timings.rollout_ms += Ms(b, c);
      info.timings.cost_ms += Ms(c, d);
      if (model_failed) {
        info = SafeStop(std::string_view(failure_reason_.data()), info);
        break;
      }
      if (!any_finite) {
        info = SafeStop("every rollout is non-finite", info);
        break;
      }
      UpdateMean();
      info.timings.update_ms += Ms(d, Clock::now());
    }
    if (info.status == MppiStatus::kOk) {
      // Statistics of the last iteration.
      double sum = 0.0, sum_w2 = 0.0, min = std::numeric_limits<double>::infinity();
      int finite = 0;
      for (int k = 0; k < options_.num_samples; ++k) {
        if (!std::isfinite(costs_[k])) continue;
        ++finite;
        sum += costs_[k];
        min = std::min(min, static_cast<double>(costs_[k]));
        sum_w2 += weights_[k] * weights_[k];
      }
      info.num_finite = finite;
      info.cost_min = min;
      info.cost_mean = sum / finite;
      info.effective_sample_size = 1.0 / sum_w2;
      info.command = {mean_[kVCmd], mean_[kWCmd]};
    }
  }
  // Last line of defence: the emitted command is finite and within the bounds.
  CommandArray& u = info.command;
  const double dv = options_.v_rate_max_mps2 * options_.dt_s;
  const double dw = options_.w_rate_max_radps2 * options_.dt_s;
  if (!std::isfinite(u[kVCmd]) || !std::isfinite(u[kWCmd])) {
    info = SafeStop("planned command is not finite", info);
  }
  u[kVCmd] = std::clamp(std::clamp(u[kVCmd], options_.v_min_mps, options_.v_max_mps), last_command_[kVCmd] - dv,
                        last_command_[kVCmd] + dv);
  u[kWCmd] = std::clamp(std::clamp(u[kWCmd], -options_.w_max_radps, options_.w_max_radps),
                        last_command_[kWCmd] - dw, last_command_[kWCmd] + dw);
  last_command_ = u;
  if (!history_.empty()) {
    std::copy(history_.begin() + kCommandDim, history_.end(), history_.begin());
    history_[history_.size() - 2] = u[kVCmd];
    history_[history_.size() - 1] = u[kWCmd];
  }
  // Warm start: shift by one step, repeat the last.
  std::copy(mean_.begin() + kCommandDim, mean_.end(), mean_.begin());
  info.timings.total_ms = Ms(t0, Clock::now());
  return info;
}

}  // namespace terrafe::control
