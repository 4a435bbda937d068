#include "terrafe/adapt/coefficient_estimator.h"
#include "terrafe/models/transition_batch.h"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>

#include "terrafe/core/body_frame.h"
#include "terrafe/core/options.h"

namespace terrafe::adapt {

std::string ToString(EstimatorMethod method) {
  return method == EstimatorMethod::kSlidingWindow ? "window" : "rls";
}

std::string ToString(LowExcitationPolicy policy) {
  switch (policy) {
    case LowExcitationPolicy::kNone: return "none";
    case LowExcitationPolicy::kHoldLastGood: return "hold";
    case LowExcitationPolicy::kShrinkToPrior: return "prior";
    case LowExcitationPolicy::kShrinkToLastGood: return "last-good";
  }
  return "?";
}

EstimatorMethod ParseEstimatorMethod(const std::string& name) {
  if (name == "window") return EstimatorMethod::kSlidingWindow;
  if (name == "rls") return EstimatorMethod::kRecursive;
  throw std::invalid_argument("unknown estimator method '" + name + "' (accepted: window, rls)");
}

LowExcitationPolicy ParseLowExcitationPolicy(const std::string& name) {
  for (auto p : {LowExcitationPolicy::kNone, LowExcitationPolicy::kHoldLastGood, LowExcitationPolicy::kShrinkToPrior,
                 LowExcitationPolicy::kShrinkToLastGood}) {
    if (ToString(p) == name) return p;
  }
  throw std::invalid_argument("unknown low-excitation policy '" + name + "' (accepted: none, hold, prior, last-good)");
}

std::string ToString(AdaptStatus status) {
  switch (status) {
    case AdaptStatus::kPrior: return "prior";
    case AdaptStatus::kOk: return "ok";
    case AdaptStatus::kLowExcitation: return "low-excitation";
    case AdaptStatus::kRejected: return "rejected";
    case AdaptStatus::kBadSample: return "bad-sample";
  }
  return "?";
}

bool AdaptationOptions::IsValid(std::string* error) const {
  OptionsChecker check("AdaptationOptions");
  check.Require(ridge_lambda > 0.0 && std::isfinite(ridge_lambda), "ridge_lambda", ridge_lambda, "must be > 0");
  check.Require(window_size >= 1 && window_size <= kMaxWindowSize, "window_size", window_size,
                "must be in [1, " + std::to_string(kMaxWindowSize) + "]");
  check.Require(refresh_interval >= 0, "refresh_interval", refresh_interval, "must be >= 0 (0 = window_size)");
  check.Require(forgetting >= 0.0 && forgetting <= 1.0, "forgetting", forgetting, "must be in [0, 1]");
  check.Require(min_effective_samples >= 0.0, "min_effective_samples", min_effective_samples, "must be >= 0");
  check.Require(min_eigenvalue >= 0.0 && std::isfinite(min_eigenvalue), "min_eigenvalue", min_eigenvalue,
                "must be >= 0");
  check.Require(max_coefficient_deviation > 0.0, "max_coefficient_deviation", max_coefficient_deviation,
                "must be > 0");
  std::string detector_error;
  const bool detector_ok = change_detection.IsValid(&detector_error);
  check.Require(detector_ok, "change_detection", "{...}", detector_error);
  check.Require(alarm_retain > 0.0 && alarm_retain <= 1.0, "alarm_retain", alarm_retain, "must be in (0, 1]");
  check.Require(max_onset_samples >= 1, "max_onset_samples", max_onset_samples, "must be >= 1");
  check.Require(alarm_refractory_samples >= 0, "alarm_refractory_samples", alarm_refractory_samples, "must be >= 0");
  return check.Finish(error);
}

std::string AdaptSummary::BriefReport() const {
  std::ostringstream out;
  out << ToString(status);
  if (!message.empty()) out << " (" << message << ")";
  out << ": n_eff " << diagnostics.effective_samples << ", eig_min " << diagnostics.min_eigenvalue << ", cond "
      << diagnostics.condition_number << ", changes " << changes_detected;
  if (change_detected) out << " [change detected]";
  return out.str();
}

CoefficientEstimator::CoefficientEstimator(int num_bases, AdaptationOptions options, Eigen::VectorXd prior)
    : k_(num_bases), options_(std::move(options)), detector_(options_.change_detection) {
  Validate(options_);
  if (num_bases < 1) {
    throw std::invalid_argument("CoefficientEstimator: num_bases = " + std::to_string(num_bases) + ", must be >= 1");
  }
  if (prior.size() == 0) prior = Eigen::VectorXd::Zero(k_);
  if (prior.size() != k_) {
    throw std::invalid_argument("CoefficientEstimator: prior has " + std::to_string(prior.size()) +
                                " coefficients, expected k = " + std::to_string(k_));
  }
  if (!prior.allFinite()) throw std::invalid_argument("CoefficientEstimator: prior is not finite");
  prior_ = std::move(prior);
  if (options_.method == EstimatorMethod::kSlidingWindow) {
    window_.emplace(k_, options_.window_size, options_.ridge_lambda, prior_, options_.refresh_interval);
  } else {
    rls_.emplace(k_, options_.forgetting, options_.ridge_lambda, prior_);
  }
  history_g_.assign(static_cast<std::size_t>(options_.max_onset_samples), BasisMatrix::Zero(kStateDim, k_));
  history_y_.assign(static_cast<std::size_t>(options_.max_onset_samples), Vector6d::Zero());
  Reset();
}

void CoefficientEstimator::Reset() {
  if (window_) window_->Clear();
  if (rls_) rls_->Clear();
  detector_.Reset();
  history_head_ = 0;
  history_size_ = 0;
  last_alarm_sample_ = -1;
  output_ = prior_;
  last_good_ = prior_;
  summary_ = AdaptSummary{};
  summary_.status = AdaptStatus::kPrior;
  summary_.message = "no data yet";
}

Vector6d CoefficientEstimator::Predict(const BasisRef& g) const {
  CheckBasisColumns("CoefficientEstimator::Predict", g, k_);
  return g * output_;
}

const AdaptSummary& CoefficientEstimator::Update(const BasisRef& g, const TargetRef& y) {
  CheckBasisColumns("CoefficientEstimator::Update", g, k_);
  summary_.change_detected = false;
  if (!g.allFinite() || !y.allFinite()) {
    ++summary_.bad_samples;
    summary_.status = AdaptStatus::kBadSample;
    summary_.message = "non-finite sample ignored";
    return summary_;
  }
  // Innovation with the coefficients in force before this sample.
  const Vector6d innovation = y - g * output_;
  summary_.innovation_mse = innovation.squaredNorm() / static_cast<double>(kStateDim);
  if (options_.change_detection.enabled) {
    const bool alarm = detector_.Update(innovation);
    summary_.normalised_innovation = detector_.last_normalised();
    summary_.change_statistic = detector_.statistic();
    const bool settling = last_alarm_sample_ >= 0 &&
                          summary_.samples_seen - last_alarm_sample_ < options_.alarm_refractory_samples;
    if (alarm && !settling) {
      last_alarm_sample_ = summary_.samples_seen;
      summary_.change_detected = true;
      ++summary_.changes_detected;
      // Samples since the onset, this one excluded (it is added below).
      const int onset = static_cast<int>(std::min<long>(detector_.run_length() - 1, history_size_));
      if (window_) {
        window_->Shrink(std::max(0, onset));
      } else {
        rls_->Discount(options_.alarm_retain);
        for (int i = history_size_ - onset; i < history_size_; ++i) {
          const auto slot = static_cast<std::size_t>((history_head_ + i) % options_.max_onset_samples);
          rls_->Add(history_g_[slot], history_y_[slot]);
        }
      }
    }
  }
  if (rls_) {
    rls_->Add(g, y);
  } else {
    window_->Add(g, y);
  }
  // Remember the sample for a later change onset.
  const int cap = options_.max_onset_samples;
  const int slot = (history_head_ + history_size_) % cap;
  history_g_[static_cast<std::size_t>(slot)] = g;
  history_y_[static_cast<std::size_t>(slot)] = y;
  if (history_size_ < cap) {
    ++history_size_;
  } else {
    history_head_ = (history_head_ + 1) % cap;
  }
  ++summary_.samples_seen;
  Solve();
  return summary_;
}

void CoefficientEstimator::Solve() {
  const Eigen::VectorXd& fit = rls_ ? rls_->Solve() : window_->Solve();
  summary_.diagnostics = rls_ ? rls_->Diagnostics() : window_->Diagnostics();
  summary_.window_in_force = window_ ? window_->size() : 0;
  const auto& d = summary_.diagnostics;
  auto acceptable = [&](const Eigen::VectorXd& a) {
    return a.allFinite() && (a - prior_).norm() <= options_.max_coefficient_deviation;
  };

  std::ostringstream reason;
  bool low = false;
  if (d.effective_samples < options_.min_effective_samples) {
    low = true;
    reason << "effective samples " << d.effective_samples << " < " << options_.min_effective_samples;
  } else if (d.min_eigenvalue < options_.min_eigenvalue) {
    low = true;
    reason << "smallest Gram eigenvalue " << d.min_eigenvalue << " < " << options_.min_eigenvalue;
  }

  if (!low) {
    if (acceptable(fit)) {
      output_ = fit;
      last_good_ = fit;
      summary_.status = AdaptStatus::kOk;
      summary_.message.clear();
    } else {
      output_ = last_good_;
      summary_.status = AdaptStatus::kRejected;
      summary_.message = fit.allFinite() ? "fit beyond max_coefficient_deviation of the prior; holding last good"
                                         : "non-finite fit; holding last good";
    }
    return;
  }

  summary_.status = AdaptStatus::kLowExcitation;
  const double extra = options_.min_eigenvalue;
  const Eigen::VectorXd* anchor = nullptr;
  switch (options_.low_excitation) {
    case LowExcitationPolicy::kNone:
      reason << "; plain fit";
      break;
    case LowExcitationPolicy::kHoldLastGood:
      reason << "; holding last good";
      break;
    case LowExcitationPolicy::kShrinkToPrior:
      anchor = &prior_;
      reason << "; shrinking toward the prior";
      break;
    case LowExcitationPolicy::kShrinkToLastGood:
      anchor = &last_good_;
      reason << "; shrinking toward the last good";
      break;
  }
  Eigen::VectorXd candidate = last_good_;
  if (options_.low_excitation == LowExcitationPolicy::kNone) {
    candidate = fit;
  } else if (anchor != nullptr && extra > 0.0) {
    const Eigen::VectorXd anchor_copy = *anchor;  // Solve may not alias its own state
    candidate = rls_ ? rls_->Solve(extra, &anchor_copy) : window_->Solve(extra, &anchor_copy);
  } else if (anchor != nullptr) {
    candidate = fit;
  }
  if (acceptable(candidate)) {
    output_ = candidate;
  } else {
    output_ = last_good_;
    reason << "; fit rejected, holding last good";
  }
  summary_.message = reason.str();
}

// ---------------------------------------------------------------- transitions

std::vector<RegressionSample> MakeSamples(const models::BasisSet& bases, const std::vector<data::Transition>& transitions) {
  std::vector<RegressionSample> samples;
  if (transitions.empty()) return samples;
  const auto n = static_cast<Eigen::Index>(transitions.size());
  const models::ModelBatch batch = models::ToModelBatch(transitions);
  const auto increments = bases.Increments(batch);
  const int k = bases.num_bases();
  // FE + Res: α is fitted on dx − g_res.
  const models::StateBatch residual = bases.ResidualIncrement(batch);
  samples.resize(transitions.size());
  for (Eigen::Index i = 0; i < n; ++i) {
    auto& s = samples[static_cast<std::size_t>(i)];
    s.basis.resize(kStateDim, k);
    for (int j = 0; j < k; ++j) s.basis.col(j) = increments[static_cast<std::size_t>(j)].row(i).transpose();
    for (int c = 0; c < kStateDim; ++c) s.target[c] = transitions[static_cast<std::size_t>(i)].delta[c] - residual(i, c);
  }
  return samples;
}

OnlineAdapter::OnlineAdapter(std::shared_ptr<const models::BasisSet> bases, AdaptationOptions options,
                             Eigen::VectorXd prior)
    : bases_(std::move(bases)),
      estimator_((bases_ ? bases_->num_bases() : 0), std::move(options), std::move(prior)) {
  if (!bases_) throw std::invalid_argument("OnlineAdapter: no basis set");
  if (bases_->config().kind != models::ModelKind::kFunctionEncoder) {
    throw std::invalid_argument("OnlineAdapter: the basis set is a '" + models::ToString(bases_->config().kind) +
                                "' model, not a function encoder ('fe')");
  }
}

const AdaptSummary& OnlineAdapter::Update(const data::Transition& transition) {
  const auto samples = MakeSamples(*bases_, {transition});
  return estimator_.Update(samples.front().basis, samples.front().target);
}

const AdaptSummary& OnlineAdapter::Update(const StateArray& x, const CommandArray& u, double dt,
                                          const StateArray& x_next) {
  if (!(dt > 0.0) || !std::isfinite(dt)) {
    throw std::invalid_argument("OnlineAdapter::Update: dt = " + std::to_string(dt) + ", must be > 0 and finite");
  }
  data::Transition t;
  t.state = x;
  t.command = u;
  t.dt = dt;
  t.delta = BodyFrameDelta(x, x_next);
  return Update(t);
}

std::vector<data::Transition> EvenlySpaced(const std::vector<data::Transition>& transitions, std::size_t max_count) {
  const std::size_t n = transitions.size();
  if (max_count == 0 || n <= max_count) return transitions;
  std::vector<data::Transition> chosen;
  chosen.reserve(max_count);
  for (std::size_t i = 0; i < max_count; ++i) chosen.push_back(transitions[i * n / max_count]);
  return chosen;
}

Eigen::VectorXd MeanTerrainCoefficients(const models::BasisSet& bases, const std::vector<data::TransitionSet>& sets,
                                        double lambda, std::size_t min_transitions, std::size_t max_per_set) {
  Eigen::VectorXd sum = Eigen::VectorXd::Zero(bases.num_bases());
  int used = 0;
  for (const auto& set : sets) {
    if (set.size() < std::max<std::size_t>(min_transitions, 1)) continue;
    const std::vector<data::Transition> chosen = EvenlySpaced(set.transitions, max_per_set);
    sum += BatchRidge(MakeSamples(bases, chosen), lambda).coefficients;
    ++used;
  }
  if (used == 0) {
    throw std::invalid_argument("MeanTerrainCoefficients: no set has at least " + std::to_string(min_transitions) +
                                " transitions");
  }
  return sum / used;
}

}  // namespace terrafe::adapt
