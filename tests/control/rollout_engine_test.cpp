// NeuralRolloutEngine: parity with the LibTorch model (one forward) and with the
// exported model's double-precision rollout, bf16 error, threading, non-finite values,
// and that no primitive runs a oneDNN reference implementation.
#include "terrafe/control/rollout_engine.h"

#include <gtest/gtest.h>

#include "terrafe/core/thread_pool.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <limits>
#include <string>
#include <vector>

#include "rollout_engine_test_util.h"
#include "torch_networks.h"

namespace terrafe::control {
namespace {

using models::ModelConfig;

RolloutEngineOptions Options(Precision precision, int max_samples = 256, int threads = 2, bool fused = true,
                             bool amx_input = true) {
  RolloutEngineOptions o;
  o.precision = precision;
  o.fused_input_layer = fused;
  o.amx_input_layer = amx_input;
  o.max_samples = max_samples;
  o.num_threads = threads;
  return o;
}

bool CpuHasAmx() {
  std::ifstream cpuinfo("/proc/cpuinfo");
  std::string line;
  while (std::getline(cpuinfo, line)) {
    if (line.rfind("flags", 0) == 0) return line.find("amx_bf16") != std::string::npos;
  }
  return false;
}

// Random model-frame inputs [n][6] (pose columns nonzero, they must be ignored) and [n][2].
void RandomInputs(int n, std::uint64_t seed, std::vector<float>* s, std::vector<float>* u) {
  Rng rng(seed);
  s->resize(static_cast<std::size_t>(n) * 6);
  u->resize(static_cast<std::size_t>(n) * 2);
  for (int i = 0; i < n; ++i) {
    float* x = s->data() + i * 6;
    x[0] = static_cast<float>(rng.Uniform(-50, 50));
    x[1] = static_cast<float>(rng.Uniform(-50, 50));
    x[2] = static_cast<float>(rng.Uniform(-3, 3));
    x[3] = static_cast<float>(rng.Uniform(-1, 5));
    x[4] = static_cast<float>(rng.Uniform(-1, 1));
    x[5] = static_cast<float>(rng.Uniform(-1.5, 1.5));
    (*u)[static_cast<std::size_t>(i) * 2] = static_cast<float>(rng.Uniform(0, 5));
    (*u)[static_cast<std::size_t>(i) * 2 + 1] = static_cast<float>(rng.Uniform(-1.1, 1.1));
  }
}

// ||a - b|| / ||b|| of the engine (float) against LibTorch (float tensor [n, 6]).
double RelativeError(const std::vector<float>& ours, const torch::Tensor& theirs) {
  const auto t = theirs.to(torch::kFloat64).contiguous();
  const double* p = t.data_ptr<double>();
  double num = 0, den = 0;
  for (std::size_t i = 0; i < ours.size(); ++i) {
    num += (ours[i] - p[i]) * (ours[i] - p[i]);
    den += p[i] * p[i];
  }
  return std::sqrt(num / den);
}

// One forward: every basis of the LibTorch network against the engine (α = e_j), and a
// random combination. Returns the worst relative error.
double ForwardError(const ModelConfig& config, Precision precision, std::uint64_t seed, bool fused,
                    bool amx_input = false) {
  torch::manual_seed(seed);
  models::torch_impl::BasisNetwork net(config);
  const models::BasisSet exported = models::torch_impl::Export(net);
  constexpr int n = 200;
  constexpr float dt = 0.1f;
  std::vector<float> s, u;
  RandomInputs(n, seed + 1, &s, &u);
  torch::NoGradGuard no_grad;
  const auto ts = torch::from_blob(s.data(), {n, 6}, torch::kFloat32);
  const auto tu = torch::from_blob(u.data(), {n, 2}, torch::kFloat32);
  const auto g = net->Increments(ts, tu, torch::full({n}, dt));  // [k, n, 6]
  NeuralRolloutEngine engine(exported, Options(precision, 256, 2, fused, amx_input));
  const int k = config.num_bases;
  std::vector<float> dx(static_cast<std::size_t>(n) * 6);
  double worst = 0;
  const bool node = config.kind == models::ModelKind::kNeuralOde;
  for (int j = 0; j < k; ++j) {
    std::vector<double> e(static_cast<std::size_t>(k), 0.0);
    e[static_cast<std::size_t>(j)] = 1.0;
    if (!node) engine.SetCoefficients(e);
    engine.PredictIncrements(s, u, n, dt, dx);
    worst = std::max(worst, RelativeError(dx, g[j]));
  }
  if (!node) {
    const std::vector<double> alpha = test::RandomCoefficients(k, seed + 2);
    engine.SetCoefficients(alpha);
    engine.PredictIncrements(s, u, n, dt, dx);
    const auto a = torch::tensor(std::vector<float>(alpha.begin(), alpha.end())).reshape({k, 1, 1});
    worst = std::max(worst, RelativeError(dx, (a * g).sum(0)));
  }
  return worst;
}

// Both input-layer paths: the fused AVX-512 kernel and oneDNN's matmul.
TEST(EngineParity, Fp32ForwardMatchesLibTorch) {
  for (bool fused : {true, false}) {
    const double fe = ForwardError(ModelConfig::PaperFunctionEncoder(), Precision::kFp32, 11, fused);
    const double node = ForwardError(ModelConfig::PaperNeuralOde(), Precision::kFp32, 12, fused);
    std::printf(
        "[ parity   ] one forward vs LibTorch fp32 (%s input layer): FE k=8 [8,128,128,6] rel %.2e, "
        "NODE [8,362,362,6] rel %.2e\n",
        fused ? "fused" : "oneDNN", fe, node);
    EXPECT_LT(fe, 1e-5) << fused;
    EXPECT_LT(node, 1e-5) << fused;
  }
}

// The three bf16 input-layer paths: the split-bf16 AMX matmul (default), the fused
// AVX-512 kernel and oneDNN's fp32 matmul. The split path keeps ~16 mantissa bits in the
// input layer, so it must be no less accurate than the fp32 input layers (same bf16
// rounding of the activations after it).
TEST(EngineParity, Bf16ForwardErrorIsSmall) {
  double error[3][2] = {};
  const char* names[3] = {"split-bf16 AMX", "fused", "oneDNN"};
  for (int path = 0; path < 3; ++path) {
    const bool amx = path == 0, fused = path != 2;
    error[path][0] = ForwardError(ModelConfig::PaperFunctionEncoder(), Precision::kBf16, 11, fused, amx);
    error[path][1] = ForwardError(ModelConfig::PaperNeuralOde(), Precision::kBf16, 12, fused, amx);
    std::printf("[ parity   ] one forward vs LibTorch fp32, engine bf16 (%s input layer): FE rel %.2e, NODE rel %.2e\n",
                names[path], error[path][0], error[path][1]);
    EXPECT_LT(error[path][0], 2e-2) << names[path];
    EXPECT_LT(error[path][1], 2e-2) << names[path];
  }
  if (__builtin_cpu_supports("avx512bf16")) {
    EXPECT_LT(error[0][0], 1.25 * error[1][0]);
    EXPECT_LT(error[0][1], 1.25 * error[1][1]);
  }
}

// Activations other than ReLU and the Euler integrator, against the exported model.
TEST(EngineParity, OtherActivationsAndEulerMatchBasisSet) {
  for (const auto& [activation, integrator] : {std::pair{models::Activation::kTanh, models::Integrator::kRk4},
                                               std::pair{models::Activation::kSilu, models::Integrator::kRk4},
                                               std::pair{models::Activation::kRelu, models::Integrator::kEuler}}) {
    ModelConfig config;
    config.num_bases = 3;
    config.hidden = {32, 48, 32};
    config.activation = activation;
    config.integrator = integrator;
    const models::BasisSet bases = test::RandomBasisSet(config, 21);
    NeuralRolloutEngine engine(bases, Options(Precision::kFp32, 64));
    const std::vector<double> alpha = test::RandomCoefficients(3, 22);
    engine.SetCoefficients(alpha);
    constexpr int n = 50;
    std::vector<float> s, u, dx(n * 6);
    RandomInputs(n, 23, &s, &u);
    engine.PredictIncrements(s, u, n, 0.1f, dx);
    models::ModelBatch batch;
    batch.states.resize(n, 6);
    batch.commands.resize(n, 2);
    batch.dt = models::TimeBatch::Constant(n, 0.1f);
    for (int i = 0; i < n; ++i) {
      for (int m = 0; m < 6; ++m) batch.states(i, m) = s[static_cast<std::size_t>(i * 6 + m)];
      for (int m = 0; m < 2; ++m) batch.commands(i, m) = u[static_cast<std::size_t>(i * 2 + m)];
    }
    const auto g = bases.Increments(batch);
    double num = 0, den = 0;
    for (int i = 0; i < n; ++i) {
      for (int m = 0; m < 6; ++m) {
        double ref = 0;
        for (int j = 0; j < 3; ++j) ref += alpha[static_cast<std::size_t>(j)] * g[static_cast<std::size_t>(j)](i, m);
        num += std::pow(dx[static_cast<std::size_t>(i * 6 + m)] - ref, 2);
        den += ref * ref;
      }
    }
    EXPECT_LT(std::sqrt(num / den), 1e-5) << models::ToString(activation) << " " << models::ToString(integrator);
  }
}

struct Divergence {
  double max_position = 0;  // m
  double mean_position = 0;
  double max_heading = 0;   // rad
  double max_velocity = 0;  // m/s or rad/s
  double path_length = 0;   // mean over samples, m
};

template <typename A, typename B>
Divergence Compare(const A& a, const B& b, int samples, int horizon) {
  Divergence d;
  const auto T = static_cast<std::size_t>(horizon);
  for (std::size_t k = 0; k < static_cast<std::size_t>(samples); ++k) {
    const std::size_t last = (k * (T + 1) + T) * 6;
    const double dp = std::hypot(a[last] - b[last], a[last + 1] - b[last + 1]);
    d.max_position = std::max(d.max_position, dp);
    d.mean_position += dp / samples;
    d.max_heading = std::max(d.max_heading, std::abs(double(a[last + 2]) - double(b[last + 2])));
    for (int m = 3; m < 6; ++m)
      d.max_velocity = std::max(d.max_velocity, std::abs(double(a[last + m]) - double(b[last + m])));
    for (std::size_t t = 0; t < T; ++t) {
      const std::size_t i = (k * (T + 1) + t) * 6;
      d.path_length += std::hypot(b[i + 6] - b[i], b[i + 7] - b[i + 1]) / samples;
    }
  }
  return d;
}

class EngineRolloutTest : public ::testing::Test {
 protected:
  static constexpr int kSamples = 16;
  static constexpr int kHorizon = 100;
  static constexpr float kDt = 0.1f;
  EngineRolloutTest()
      : bases_(test::RandomBasisSet(ModelConfig::PaperFunctionEncoder(), 31)),
        alpha_(test::RandomCoefficients(8, 32)),
        controls_(test::RandomControls(kSamples, kHorizon, 33)) {}

  std::vector<float> Run(Precision precision, bool fused = true) {
    RolloutEngineOptions o = Options(precision, 64, 2, fused);
    NeuralRolloutEngine engine(bases_, o);
    engine.SetCoefficients(alpha_);
    std::vector<float> states(kSamples * (kHorizon + 1) * 6);
    engine.Rollout(x0_, controls_, kSamples, kHorizon, kDt, states);
    return states;
  }

  models::BasisSet bases_;
  std::vector<double> alpha_;
  std::vector<float> controls_;
  StateArray x0_ = {3.0, -1.0, 0.7, 1.5, 0.0, 0.1};
};

TEST_F(EngineRolloutTest, Fp32MatchesDoublePrecisionReference) {
  const std::vector<double> ref = test::ReferenceRollout(bases_, alpha_, x0_, controls_, kSamples, kHorizon, kDt);
  for (bool fused : {true, false}) {
    const std::vector<float> ours = Run(Precision::kFp32, fused);
    for (std::size_t k = 0; k < kSamples; ++k) {
      for (int m = 0; m < 6; ++m) EXPECT_EQ(ours[k * (kHorizon + 1) * 6 + m], static_cast<float>(x0_[m]));
    }
    const Divergence d = Compare(ours, ref, kSamples, kHorizon);
    std::printf(
        "[ parity   ] fp32 engine (%s input layer) vs double reference, %d steps: position max %.2e m "
        "(mean %.2e, path %.1f m), heading %.2e rad, velocity %.2e\n",
        fused ? "fused" : "oneDNN", kHorizon, d.max_position, d.mean_position, d.path_length, d.max_heading,
        d.max_velocity);
    EXPECT_LT(d.max_position, 1e-3 * std::max(1.0, d.path_length));
    EXPECT_LT(d.max_heading, 1e-3);
    EXPECT_LT(d.max_velocity, 1e-3);
  }
}

TEST_F(EngineRolloutTest, Bf16DivergenceFromFp32IsReported) {
  const std::vector<float> fp32 = Run(Precision::kFp32);
  const std::vector<float> bf16 = Run(Precision::kBf16);
  const Divergence d = Compare(bf16, fp32, kSamples, kHorizon);
  std::printf(
      "[ bf16     ] bf16 vs fp32 after %d steps (%.0f s): position max %.3f m, mean %.3f m (mean path %.1f m), "
      "heading max %.4f rad, velocity max %.4f\n",
      kHorizon, kHorizon * kDt, d.max_position, d.mean_position, d.path_length, d.max_heading, d.max_velocity);
  RecordProperty("bf16_100step_mean_position_m", std::to_string(d.mean_position));
  EXPECT_LT(d.mean_position, 0.05 * d.path_length);
}

TEST(EngineRollout, ThreadingModesAgree) {
  // 8 steps: oneDNN's OpenMP mode waits at a barrier per matmul, slow on loaded cores.
  constexpr int K = 16, T = 8;
  const models::BasisSet bases = test::RandomBasisSet(ModelConfig::PaperFunctionEncoder(), 81);
  const std::vector<float> u = test::RandomControls(K, T, 82);
  auto run = [&](int threads, Threading threading) {
    RolloutEngineOptions o = Options(Precision::kFp32, 64, threads);
    o.threading = threading;
    NeuralRolloutEngine engine(bases, o);
    engine.SetCoefficients(test::RandomCoefficients(8, 83));
    std::vector<float> states(K * (T + 1) * 6);
    engine.Rollout({1, 2, 0.5, 1.0, 0.1, 0.0}, u, K, T, 0.1f, states);
    return states;
  };
  const std::vector<float> two = run(2, Threading::kPartitionSamples);
  const std::vector<float> one = run(1, Threading::kPartitionSamples);
  const std::vector<float> omp = run(2, Threading::kOneDnnOpenMp);
  const Divergence a = Compare(one, two, K, T);
  const Divergence b = Compare(omp, two, K, T);
  EXPECT_LT(a.max_position, 1e-3);
  EXPECT_LT(b.max_position, 1e-3);
  EXPECT_LT(std::max(a.max_velocity, b.max_velocity), 1e-4);
}

// Two engines on one shared pool (as the controller's engine and the oracle share one in
// navigation) roll out exactly what an engine with threads of its own does, and the pool
// is not consumed: both keep working, in turn.
TEST(EngineRollout, SharedThreadPoolGivesIdenticalRollouts) {
  constexpr int K = 24, T = 6;
  const models::BasisSet bases = test::RandomBasisSet(ModelConfig::PaperFunctionEncoder(), 91);
  const std::vector<float> u = test::RandomControls(K, T, 92);
  const auto pool = std::make_shared<ThreadPool>(2);
  auto run = [&](NeuralRolloutEngine& engine) {
    engine.SetCoefficients(test::RandomCoefficients(8, 93));
    std::vector<float> states(K * (T + 1) * 6);
    engine.Rollout({1, 2, 0.5, 1.0, 0.1, 0.0}, u, K, T, 0.1f, states);
    return states;
  };
  NeuralRolloutEngine own(bases, Options(Precision::kFp32, 32, 2));
  RolloutEngineOptions shared_options = Options(Precision::kFp32, 32, 2);
  shared_options.thread_pool = pool;
  NeuralRolloutEngine first(bases, shared_options), second(bases, shared_options);
  const std::vector<float> expected = run(own);
  EXPECT_EQ(run(first), expected);
  EXPECT_EQ(run(second), expected);
  EXPECT_EQ(run(first), expected);
}

TEST(EngineRollout, SampleCountsBelowMaximumAndHorizonZero) {
  const models::BasisSet bases = test::RandomBasisSet(ModelConfig::PaperFunctionEncoder(), 41);
  NeuralRolloutEngine engine(bases, Options(Precision::kFp32, 100));
  engine.SetCoefficients(test::RandomCoefficients(8, 42));
  constexpr int T = 5;
  const std::vector<float> u = test::RandomControls(100, T, 43);
  const StateArray x0 = {0, 0, 0, 1, 0, 0};
  std::vector<float> full(100 * (T + 1) * 6);
  engine.Rollout(x0, u, 100, T, 0.1f, full);
  for (int samples : {37, 1, 100}) {
    // The first `samples` sequences of u are a valid [samples][T][2] array.
    std::vector<float> part(static_cast<std::size_t>(samples) * (T + 1) * 6);
    engine.Rollout(x0, std::span<const float>(u).first(static_cast<std::size_t>(samples) * T * 2), samples, T, 0.1f,
                   part);
    for (std::size_t i = 0; i < part.size(); ++i) ASSERT_NEAR(part[i], full[i], 1e-5) << samples << " samples";
  }
  std::vector<float> start(3 * 6);
  engine.Rollout(x0, {}, 3, 0, 0.1f, start);
  EXPECT_EQ(start[13], 0.0f);
  EXPECT_EQ(start[15], 1.0f);
  EXPECT_EQ(engine.implementation_info().find("ref"), std::string::npos) << engine.implementation_info();
}

TEST(EngineRollout, NonFiniteValuesStayInTheirSample) {
  const models::BasisSet bases = test::RandomBasisSet(ModelConfig::PaperFunctionEncoder(), 51);
  for (Precision p : {Precision::kFp32, Precision::kBf16}) {
    NeuralRolloutEngine engine(bases, Options(p, 64));
    engine.SetCoefficients(test::RandomCoefficients(8, 52));
    constexpr int K = 20, T = 10;
    std::vector<float> u = test::RandomControls(K, T, 53);
    const StateArray x0 = {0, 0, 0, 1, 0, 0};
    std::vector<float> clean(K * (T + 1) * 6), dirty(clean.size());
    engine.Rollout(x0, u, K, T, 0.1f, clean);
    u[(3 * T + 4) * 2] = std::nanf("");                                // sample 3, step 4
    u[(15 * T + 0) * 2 + 1] = std::numeric_limits<float>::infinity();  // sample 15, step 0
    engine.Rollout(x0, u, K, T, 0.1f, dirty);
    for (int k = 0; k < K; ++k) {
      const float* s = dirty.data() + k * (T + 1) * 6;
      const float* c = clean.data() + k * (T + 1) * 6;
      if (k == 3 || k == 15) {
        const int bad_step = k == 3 ? 4 : 0;
        EXPECT_TRUE(std::isfinite(s[bad_step * 6 + 3])) << "state before the bad command";
        for (int m = 0; m < 6; ++m) {
          EXPECT_FALSE(std::isfinite(s[(bad_step + 1) * 6 + m])) << ToString(p) << " sample " << k << " index " << m;
          EXPECT_FALSE(std::isfinite(s[T * 6 + m])) << ToString(p) << " sample " << k << " index " << m;
        }
      } else {
        for (int i = 0; i < (T + 1) * 6; ++i) ASSERT_EQ(s[i], c[i]) << ToString(p) << " sample " << k;
      }
    }
    // A non-finite initial state gives non-finite rollouts, not a crash.
    engine.Rollout({0, 0, 0, std::nan(""), 0, 0}, u, K, T, 0.1f, dirty);
    for (int m = 0; m < 6; ++m) EXPECT_FALSE(std::isfinite(dirty[T * 6 + m]));
    // One-step predictions too.
    std::vector<float> s(2 * 6, 0.5f), c(2 * 2, 1.0f), dx(2 * 6);
    s[6 + 4] = std::numeric_limits<float>::infinity();
    engine.PredictIncrements(s, c, 2, 0.1f, dx);
    EXPECT_TRUE(std::isfinite(dx[0]));
    EXPECT_FALSE(std::isfinite(dx[6]));
  }
}

TEST(EngineRollout, RejectsBadArguments) {
  const models::BasisSet bases = test::RandomBasisSet(ModelConfig::PaperFunctionEncoder(), 61);
  NeuralRolloutEngine engine(bases, Options(Precision::kFp32, 10));
  std::vector<float> u(11 * 2 * 2), x(11 * 3 * 6);
  EXPECT_THROW(engine.Rollout({}, u, 11, 2, 0.1f, x), std::invalid_argument);  // > max_samples
  EXPECT_THROW(
      engine.Rollout({}, std::span<const float>(u).first(10 * 4), 10, 2, 0.0f, std::span<float>(x).first(10 * 18)),
      std::invalid_argument);  // dt
  EXPECT_THROW(engine.Rollout({}, std::span<const float>(u).first(10 * 4), 10, 2, 0.1f, x), std::invalid_argument);
  EXPECT_THROW(engine.SetCoefficients(std::vector<double>(7, 0.0)), std::invalid_argument);
  EXPECT_THROW(engine.SetCoefficients(std::vector<double>(8, std::nan(""))), std::invalid_argument);
  RolloutEngineOptions bad;
  bad.max_samples = 0;
  std::string error;
  EXPECT_FALSE(bad.IsValid(&error));
  EXPECT_NE(error.find("max_samples"), std::string::npos);
  EXPECT_THROW(NeuralRolloutEngine(bases, bad), std::invalid_argument);
  EXPECT_EQ(ParsePrecision("bf16"), Precision::kBf16);
  EXPECT_THROW(ParsePrecision("fp16"), std::invalid_argument);
}

TEST(EngineImplementation, NoPrimitiveIsReferenceAndBf16UsesAmx) {
  for (const ModelConfig& config : {ModelConfig::PaperFunctionEncoder(), ModelConfig::PaperNeuralOde()}) {
    const models::BasisSet bases = test::RandomBasisSet(config, 71);
    for (Precision p : {Precision::kFp32, Precision::kBf16}) {
      for (int max_samples : {1000, 7}) {
        NeuralRolloutEngine engine(bases, Options(p, max_samples));
        const std::string info = engine.implementation_info();
        std::printf("[ impl     ] %s %s K=%d: %s\n", engine.name().c_str(), ToString(p).c_str(), max_samples,
                    info.c_str());
        EXPECT_EQ(info.find("ref"), std::string::npos) << info;
        if (p == Precision::kBf16 && CpuHasAmx()) {
          // Hidden and output layers (all but the K = 8 input layer) run on AMX.
          const std::string after_first = info.substr(info.find(';'));
          EXPECT_NE(after_first.find("amx"), std::string::npos) << info;
          // The split-bf16 input layer (default) too, at the full batch.
          if (max_samples == 1000) {
            EXPECT_NE(info.substr(0, info.find(';')).find("amx"), std::string::npos) << info;
          }
        }
      }
    }
  }
}

}  // namespace
}  // namespace terrafe::control
