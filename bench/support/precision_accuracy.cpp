#include "terrafe/bench/precision_accuracy.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <memory>
#include <sstream>
#include <stdexcept>

#include "terrafe/core/rng.h"
#include "terrafe/core/statistics.h"

namespace terrafe::control {
namespace {

std::vector<float> MppiLikeControls(int samples, int horizon, std::uint64_t seed) {
  Rng rng(seed);
  std::vector<float> u(static_cast<std::size_t>(samples) * static_cast<std::size_t>(horizon) * 2);
  for (int k = 0; k < samples; ++k) {
    const double v0 = rng.Uniform(0.0, 2.5), w0 = rng.Uniform(-1.0, 1.0);
    for (int t = 0; t < horizon; ++t) {
      const std::size_t i = (static_cast<std::size_t>(k) * static_cast<std::size_t>(horizon) + t) * 2;
      u[i] = static_cast<float>(std::clamp(v0 + rng.Normal(0.0, 0.5), -1.0, 3.0));
      u[i + 1] = static_cast<float>(std::clamp(w0 + rng.Normal(0.0, 0.5), -1.5, 1.5));
    }
  }
  return u;
}

}  // namespace

std::vector<PrecisionAccuracy> MeasurePrecisionAccuracy(const models::BasisSet& bases, std::span<const double> alpha,
                                                        const std::vector<Precision>& precisions,
                                                        const PrecisionAccuracyOptions& options) {
  const int K = options.samples, T = options.horizon;
  if (K < 1 || T < 1) throw std::invalid_argument("MeasurePrecisionAccuracy: samples and horizon must be >= 1");
  std::vector<int> steps;
  for (double s : options.at_s) {
    const int step = static_cast<int>(std::lround(s / options.dt));
    if (step < 1 || step > T) {
      throw std::invalid_argument("MeasurePrecisionAccuracy: time " + std::to_string(s) + " s is outside the horizon");
    }
    steps.push_back(step);
  }
  const std::vector<float> controls = MppiLikeControls(K, T, options.seed);
  const StateArray x0 = {0.0, 0.0, 0.0, 1.0, 0.0, 0.0};
  const std::size_t stride = static_cast<std::size_t>(T + 1) * 6;
  auto make_engine = [&](Precision precision) {
    RolloutEngineOptions eo;
    eo.precision = precision;
    eo.max_samples = K;
    eo.num_threads = options.num_threads;
    auto engine = std::make_unique<NeuralRolloutEngine>(bases, eo);
    if (!alpha.empty()) engine->SetCoefficients(alpha);
    return engine;
  };
  const std::unique_ptr<NeuralRolloutEngine> reference = make_engine(Precision::kFp32);
  std::vector<float> ref_states, ref_dx, s, u;
  ref_states.assign(static_cast<std::size_t>(K) * stride, 0.0f);
  reference->Rollout(x0, controls, K, T, options.dt, ref_states);
  // One-step inputs: the fp32 rollouts' states every 10 steps, up to K of them.
  for (int k = 0, t = 0; static_cast<int>(s.size() / 6) < K && k < K; ++k) {
    t = (t + 10) % T;
    const float* x = ref_states.data() + static_cast<std::size_t>(k) * stride + static_cast<std::size_t>(t) * 6;
    s.insert(s.end(), x, x + 6);
    const float* c = controls.data() + (static_cast<std::size_t>(k) * T + t) * 2;
    u.insert(u.end(), c, c + 2);
  }
  ref_dx.assign(s.size(), 0.0f);
  reference->PredictIncrements(s, u, static_cast<int>(s.size() / 6), options.dt, ref_dx);

  std::vector<double> paths(steps.size(), 0.0);
  for (int k = 0; k < K; ++k) {
    const float* b = ref_states.data() + static_cast<std::size_t>(k) * stride;
    double path = 0;
    std::size_t next = 0;
    for (int t = 0; t < T && next < steps.size(); ++t) {
      path += std::hypot(b[(t + 1) * 6] - b[t * 6], b[(t + 1) * 6 + 1] - b[t * 6 + 1]);
      while (next < steps.size() && steps[next] == t + 1) paths[next++] += path / K;
    }
  }
  std::vector<PrecisionAccuracy> results;
  PrecisionAccuracy ref;
  ref.at_s = options.at_s;
  ref.median_m = ref.p95_m = ref.max_m = std::vector<double>(steps.size(), 0.0);
  ref.mean_path_m = paths;
  ref.implementation = reference->implementation_info();
  results.push_back(ref);
  for (Precision precision : precisions) {
    if (precision == Precision::kFp32) continue;
    PrecisionAccuracy r;
    r.precision = precision;
    r.at_s = options.at_s;
    r.mean_path_m = paths;
    std::vector<float> states(ref_states.size()), dx(s.size());
    const std::unique_ptr<NeuralRolloutEngine> engine = make_engine(precision);
    engine->Rollout(x0, controls, K, T, options.dt, states);
    engine->PredictIncrements(s, u, static_cast<int>(s.size() / 6), options.dt, dx);
    r.implementation = engine->implementation_info();
    double num = 0, den = 0;
    for (std::size_t i = 0; i < dx.size(); ++i) {
      num += (double(dx[i]) - ref_dx[i]) * (double(dx[i]) - ref_dx[i]);
      den += double(ref_dx[i]) * ref_dx[i];
    }
    r.one_step_relative = std::sqrt(num / den);
    for (int step : steps) {
      std::vector<double> e(static_cast<std::size_t>(K));
      for (int k = 0; k < K; ++k) {
        const std::size_t i = static_cast<std::size_t>(k) * stride + static_cast<std::size_t>(step) * 6;
        const double d = std::hypot(double(states[i]) - ref_states[i], double(states[i + 1]) - ref_states[i + 1]);
        e[static_cast<std::size_t>(k)] = std::isfinite(d) ? d : std::numeric_limits<double>::infinity();
      }
      r.median_m.push_back(Quantile(e, 0.5));
      r.p95_m.push_back(Quantile(e, 0.95));
      r.max_m.push_back(*std::max_element(e.begin(), e.end()));
    }
    results.push_back(std::move(r));
  }
  return results;
}

std::string FormatPrecisionAccuracy(const std::vector<PrecisionAccuracy>& results) {
  std::ostringstream out;
  if (results.empty()) return "";
  const PrecisionAccuracy& ref = results.front();
  out << "| precision | one-step rel. error of dx |";
  for (double s : ref.at_s) out << " pos. error @" << s << " s: median / p95 / max (m) |";
  out << "\n|---|---|";
  for (std::size_t i = 0; i < ref.at_s.size(); ++i) out << "---|";
  out << "\n";
  char buf[128];
  for (const PrecisionAccuracy& r : results) {
    std::snprintf(buf, sizeof(buf), "| %s | %.4f |", ToString(r.precision).c_str(), r.one_step_relative);
    out << buf;
    for (std::size_t i = 0; i < r.at_s.size(); ++i) {
      std::snprintf(buf, sizeof(buf), " %.4f / %.4f / %.4f |", r.median_m[i], r.p95_m[i], r.max_m[i]);
      out << buf;
    }
    out << "\n";
  }
  out << "| fp32 mean path (m) | |";
  for (double p : ref.mean_path_m) {
    std::snprintf(buf, sizeof(buf), " %.2f |", p);
    out << buf;
  }
  out << "\n";
  return out.str();
}

}  // namespace terrafe::control
