#include "terrafe/control/uncertainty.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "terrafe/core/error.h"
#include "terrafe/core/options.h"

namespace terrafe::control {

bool UncertaintyOptions::IsValid(std::string* error) const {
  OptionsChecker check("UncertaintyOptions");
  check.Require(std::isfinite(clearance_sigmas) && clearance_sigmas >= 0.0 && clearance_sigmas <= kMaxSigmas,
                "clearance_sigmas", clearance_sigmas, "must be in [0, 100] (0: off)");
  check.Require(std::isfinite(perturbation) && perturbation > 0.0 && perturbation <= 10.0, "perturbation",
                perturbation, "must be in (0, 10] posterior standard deviations");
  check.Require(std::isfinite(max_inflation_m) && max_inflation_m > 0.0 && max_inflation_m <= 10.0,
                "max_inflation_m", max_inflation_m, "must be in (0, 10] m");
  return check.Finish(error);
}

void to_json(nlohmann::json& j, const UncertaintyOptions& o) {
  j = {{"clearance_sigmas", o.clearance_sigmas},
       {"perturbation", o.perturbation},
       {"max_inflation_m", o.max_inflation_m}};
}

void from_json(const nlohmann::json& j, UncertaintyOptions& o) {
  if (!j.is_object()) {
    throw OptionsError(std::string("UncertaintyOptions: expected a JSON object, got ") + j.type_name());
  }
  for (const auto& [key, value] : j.items()) {
    double* field = key == "clearance_sigmas" ? &o.clearance_sigmas
                    : key == "perturbation"   ? &o.perturbation
                    : key == "max_inflation_m" ? &o.max_inflation_m
                                               : nullptr;
    if (field == nullptr) {
      throw OptionsError("UncertaintyOptions: unknown key '" + key +
                         "' (known: clearance_sigmas, perturbation, max_inflation_m)");
    }
    if (!value.is_number()) {
      throw OptionsError("UncertaintyOptions: '" + key + "' must be a number, got " + value.type_name());
    }
    *field = value.get<double>();
  }
  Validate(o);
}

void CheckCoefficientCovariance(const char* who, std::span<const double> p, int k) {
  const std::size_t n = static_cast<std::size_t>(std::max(k, 0));
  if (k < 1) throw OptionsError(fmt::format("{}: the model has {} coefficients; a covariance needs k >= 1", who, k));
  if (p.size() != n * n) {
    throw OptionsError(fmt::format("{}: coefficient covariance has {} values, expected k × k = {} × {} = {}", who,
                                   p.size(), k, k, n * n));
  }
  double scale = 0.0;
  for (std::size_t i = 0; i < n * n; ++i) {
    if (!std::isfinite(p[i])) {
      throw OptionsError(fmt::format("{}: coefficient covariance ({}, {}) = {} is not finite", who, i / n, i % n, p[i]));
    }
  }
  for (std::size_t i = 0; i < n; ++i) {
    if (p[i * n + i] < 0.0) {
      throw OptionsError(fmt::format("{}: coefficient covariance ({}, {}) = {} is negative", who, i, i, p[i * n + i]));
    }
    scale = std::max(scale, p[i * n + i]);
  }
  for (std::size_t i = 0; i < n; ++i) {
    for (std::size_t j = 0; j < i; ++j) {
      if (std::abs(p[i * n + j] - p[j * n + i]) > 1e-9 * scale) {
        throw OptionsError(fmt::format("{}: coefficient covariance is not symmetric: ({}, {}) = {}, ({}, {}) = {}", who,
                                       i, j, p[i * n + j], j, i, p[j * n + i]));
      }
    }
  }
}

std::span<const double> PositionSpread::Compute(RolloutModel& model, const StateArray& x0,
                                                std::span<const float> controls, int horizon, float dt,
                                                std::span<const double> alpha, std::span<const double> covariance,
                                                double perturbation) {
  const int k = model.num_coefficients();
  if (k < 1 || static_cast<int>(alpha.size()) != k) {
    throw OptionsError(fmt::format("PositionSpread: model '{}' takes {} coefficients, {} given", model.name(), k,
                                   alpha.size()));
  }
  CheckCoefficientCovariance("PositionSpread", covariance, k);
  if (!(perturbation > 0.0) || !std::isfinite(perturbation)) {
    throw OptionsError(fmt::format("PositionSpread: perturbation = {}: must be finite and > 0", perturbation));
  }
  const std::size_t n = static_cast<std::size_t>(k);
  const std::size_t steps = static_cast<std::size_t>(horizon) + 1;
  chol_.resize(n * n);
  spread_.resize(steps * 3);
  sigma_.resize(steps);

  // P = L Lᵀ for a semi-definite P: a pivot at round-off level leaves its column zero.
  double scale = 0.0;
  for (std::size_t i = 0; i < n; ++i) scale = std::max(scale, covariance[i * n + i]);
  const double tolerance = 1e-12 * scale;
  std::fill(chol_.begin(), chol_.end(), 0.0);
  for (std::size_t j = 0; j < n; ++j) {
    double d = covariance[j * n + j];
    for (std::size_t m = 0; m < j; ++m) d -= chol_[j * n + m] * chol_[j * n + m];
    if (d < -1e-9 * scale) {
      throw OptionsError(fmt::format("PositionSpread: coefficient covariance is not positive semi-definite (pivot {} "
                                     "of {} is {})", j, k, d));
    }
    if (d <= tolerance) continue;  // column j stays zero
    const double ljj = std::sqrt(d);
    chol_[j * n + j] = ljj;
    for (std::size_t i = j + 1; i < n; ++i) {
      double s = covariance[i * n + j];
      for (std::size_t m = 0; m < j; ++m) s -= chol_[i * n + m] * chol_[j * n + m];
      chol_[i * n + j] = s / ljj;
    }
  }

  // The nominal α and one perturbed α per non-zero column of L, rolled out in one batch
  // (RolloutPerSampleCoefficients; chunks of the model's max_samples).
  std::fill(spread_.begin(), spread_.end(), 0.0);
  columns_.reserve(n);
  columns_.clear();
  for (std::size_t j = 0; j < n; ++j) {
    bool zero = true;
    for (std::size_t i = j; i < n; ++i) zero = zero && chol_[i * n + j] == 0.0;
    if (!zero) columns_.push_back(static_cast<int>(j));
  }
  rollouts_ = columns_.empty() ? 0 : static_cast<int>(columns_.size()) + 1;
  calls_ = 0;
  if (rollouts_ > 0) {
    const std::size_t m = static_cast<std::size_t>(rollouts_);
    const std::size_t seq = static_cast<std::size_t>(horizon) * kCommandDim;
    const std::size_t traj = steps * kStateDim;
    batch_controls_.resize(m * seq);
    batch_alpha_.resize(m * n);
    batch_states_.resize(m * traj);
    for (std::size_t r = 0; r < m; ++r) {
      std::copy(controls.begin(), controls.end(), batch_controls_.begin() + static_cast<std::ptrdiff_t>(r * seq));
      for (std::size_t i = 0; i < n; ++i) {
        batch_alpha_[r * n + i] =
            r == 0 ? alpha[i]
                   : alpha[i] + perturbation * chol_[i * n + static_cast<std::size_t>(columns_[r - 1])];
      }
    }
    const std::size_t chunk = static_cast<std::size_t>(std::max(1, model.max_samples()));
    for (std::size_t first = 0; first < m; first += chunk) {
      const std::size_t count = std::min(chunk, m - first);
      model.RolloutPerSampleCoefficients(x0, std::span<const float>(batch_controls_).subspan(first * seq, count * seq),
                                         static_cast<int>(count), horizon, dt,
                                         std::span<float>(batch_states_).subspan(first * traj, count * traj),
                                         std::span<const double>(batch_alpha_).subspan(first * n, count * n));
      ++calls_;
    }
    const float* nominal = batch_states_.data();
    for (std::size_t r = 1; r < m; ++r) {
      const float* perturbed = batch_states_.data() + r * traj;
      for (std::size_t t = 1; t < steps; ++t) {
        const double dx =
            (static_cast<double>(perturbed[t * kStateDim + kPx]) - nominal[t * kStateDim + kPx]) / perturbation;
        const double dy =
            (static_cast<double>(perturbed[t * kStateDim + kPy]) - nominal[t * kStateDim + kPy]) / perturbation;
        spread_[3 * t] += dx * dx;
        spread_[3 * t + 1] += dx * dy;
        spread_[3 * t + 2] += dy * dy;
      }
    }
  }
  sigma_[0] = 0.0;
  for (std::size_t t = 1; t < steps; ++t) {
    const double a = spread_[3 * t], b = spread_[3 * t + 1], c = spread_[3 * t + 2];
    const double half_diff = 0.5 * (a - c);
    // λ_max of [[a, b], [b, c]]; NaN (a non-finite rollout) counts as an unbounded spread.
    const double lambda = 0.5 * (a + c) + std::sqrt(half_diff * half_diff + b * b);
    sigma_[t] = std::isfinite(lambda) ? std::sqrt(std::max(lambda, 0.0)) : std::numeric_limits<double>::infinity();
  }
  return sigma_;
}

}  // namespace terrafe::control
