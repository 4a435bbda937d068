// Latency of one online-adaptation update at the paper's k = 8 (µs).
//   BM_RlsAdd / BM_WindowAdd      the bare least-squares update (square-root RLS QR
//                                 update; window add + subtract of rank-6 terms)
//   BM_RlsAddSolve / ...          plus the coefficient solve
//   BM_Estimator*                 CoefficientEstimator::Update: update, solve, Gram
//                                 eigenvalues (excitation check), change detection
// Run: bench_adapt --benchmark_repetitions=3 --benchmark_report_aggregates_only=true
#include <benchmark/benchmark.h>

#include <vector>

#include "terrafe/adapt/coefficient_estimator.h"
#include "terrafe/adapt/least_squares.h"
#include "terrafe/core/rng.h"

namespace {

using terrafe::adapt::BasisMatrix;
using terrafe::adapt::Vector6d;

constexpr int kK = 8;
constexpr int kSamples = 1024;

struct Samples {
  std::vector<BasisMatrix> g;
  std::vector<Vector6d> y;
};

const Samples& RandomSamples() {
  static const Samples samples = [] {
    Samples s;
    terrafe::Rng rng(7);
    Eigen::VectorXd alpha(kK);
    for (int j = 0; j < kK; ++j) alpha[j] = rng.Normal();
    for (int i = 0; i < kSamples; ++i) {
      BasisMatrix g(terrafe::kStateDim, kK);
      for (int r = 0; r < g.rows(); ++r) {
        for (int c = 0; c < kK; ++c) g(r, c) = rng.Normal(0.0, 0.3);
      }
      Vector6d y = g * alpha;
      for (int c = 0; c < 6; ++c) y[c] += rng.Normal(0.0, 0.01);
      s.g.push_back(g);
      s.y.push_back(y);
    }
    return s;
  }();
  return samples;
}

void BM_RlsAdd(benchmark::State& state) {
  const auto& s = RandomSamples();
  terrafe::adapt::RecursiveLs rls(kK, 0.98, 1e-3);
  std::size_t i = 0;
  for (auto _ : state) {
    rls.Add(s.g[i], s.y[i]);
    benchmark::DoNotOptimize(rls.sqrt_information().data());
    i = (i + 1) % kSamples;
  }
}
BENCHMARK(BM_RlsAdd)->Unit(benchmark::kMicrosecond);

void BM_RlsAddSolve(benchmark::State& state) {
  const auto& s = RandomSamples();
  terrafe::adapt::RecursiveLs rls(kK, 0.98, 1e-3);
  std::size_t i = 0;
  for (auto _ : state) {
    rls.Add(s.g[i], s.y[i]);
    benchmark::DoNotOptimize(rls.Solve().data());
    i = (i + 1) % kSamples;
  }
}
BENCHMARK(BM_RlsAddSolve)->Unit(benchmark::kMicrosecond);

void BM_WindowAdd(benchmark::State& state) {
  const auto& s = RandomSamples();
  terrafe::adapt::SlidingWindowLs window(kK, static_cast<int>(state.range(0)), 1e-3);
  std::size_t i = 0;
  for (auto _ : state) {
    window.Add(s.g[i], s.y[i]);
    benchmark::DoNotOptimize(window.gram_sum().data());
    i = (i + 1) % kSamples;
  }
}
BENCHMARK(BM_WindowAdd)->Arg(50)->Unit(benchmark::kMicrosecond);

void BM_WindowAddSolve(benchmark::State& state) {
  const auto& s = RandomSamples();
  terrafe::adapt::SlidingWindowLs window(kK, static_cast<int>(state.range(0)), 1e-3);
  std::size_t i = 0;
  for (auto _ : state) {
    window.Add(s.g[i], s.y[i]);
    benchmark::DoNotOptimize(window.Solve().data());
    i = (i + 1) % kSamples;
  }
}
BENCHMARK(BM_WindowAddSolve)->Arg(50)->Unit(benchmark::kMicrosecond);

void RunEstimator(benchmark::State& state, terrafe::adapt::EstimatorMethod method, bool detect) {
  const auto& s = RandomSamples();
  terrafe::adapt::AdaptationOptions o;
  o.method = method;
  o.change_detection.enabled = detect;
  terrafe::adapt::CoefficientEstimator estimator(kK, o);
  std::size_t i = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(&estimator.Update(s.g[i], s.y[i]));
    i = (i + 1) % kSamples;
  }
}
void BM_EstimatorRls(benchmark::State& state) { RunEstimator(state, terrafe::adapt::EstimatorMethod::kRecursive, false); }
void BM_EstimatorRlsDetect(benchmark::State& state) {
  RunEstimator(state, terrafe::adapt::EstimatorMethod::kRecursive, true);
}
void BM_EstimatorWindow(benchmark::State& state) {
  RunEstimator(state, terrafe::adapt::EstimatorMethod::kSlidingWindow, false);
}
BENCHMARK(BM_EstimatorRls)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_EstimatorRlsDetect)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_EstimatorWindow)->Unit(benchmark::kMicrosecond);

}  // namespace
