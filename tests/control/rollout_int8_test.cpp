// NeuralRolloutEngine in int8 (u8 × s8 VNNI matmuls, calibrated static activation
// scales): its error against fp32 on one step and over a 10 s rollout, determinism of the
// calibration, the kernels oneDNN picks, and the refusals (no VNNI, non-ReLU model, typos).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

#include "rollout_engine_test_util.h"
#include "terrafe/control/rollout_engine.h"

namespace terrafe::control {
namespace {

using models::ModelConfig;

RolloutEngineOptions Options(Precision precision, int max_samples = 256, bool fused = true) {
  RolloutEngineOptions o;
  o.precision = precision;
  o.fused_input_layer = fused;
  o.max_samples = max_samples;
  o.num_threads = 2;
  o.int8_calibration.samples = 1024;  // fewer than the default: the tests build many engines
  return o;
}

bool CpuHasVnni() { return __builtin_cpu_supports("avx512vnni") && __builtin_cpu_supports("avx512bw"); }

// Model-frame inputs inside the default calibration box (pose columns nonzero: ignored).
void BoxInputs(int n, std::uint64_t seed, std::vector<float>* s, std::vector<float>* u) {
  Rng rng(seed);
  s->resize(static_cast<std::size_t>(n) * 6);
  u->resize(static_cast<std::size_t>(n) * 2);
  for (int i = 0; i < n; ++i) {
    float* x = s->data() + i * 6;
    x[0] = static_cast<float>(rng.Uniform(-20, 20));
    x[1] = static_cast<float>(rng.Uniform(-20, 20));
    x[2] = static_cast<float>(rng.Uniform(-3, 3));
    x[3] = static_cast<float>(rng.Uniform(-1, 3));
    x[4] = static_cast<float>(rng.Uniform(-0.5, 0.5));
    x[5] = static_cast<float>(rng.Uniform(-1.5, 1.5));
    (*u)[static_cast<std::size_t>(i) * 2] = static_cast<float>(rng.Uniform(-1, 3));
    (*u)[static_cast<std::size_t>(i) * 2 + 1] = static_cast<float>(rng.Uniform(-1.5, 1.5));
  }
}

// ||a − b|| / ||b|| over all values.
double RelativeError(const std::vector<float>& a, const std::vector<float>& b) {
  double num = 0, den = 0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    num += (double(a[i]) - b[i]) * (double(a[i]) - b[i]);
    den += double(b[i]) * b[i];
  }
  return std::sqrt(num / den);
}

std::vector<float> Predict(NeuralRolloutEngine& engine, const std::vector<double>& alpha, const std::vector<float>& s,
                           const std::vector<float>& u, int n) {
  if (!alpha.empty()) engine.SetCoefficients(alpha);
  std::vector<float> dx(static_cast<std::size_t>(n) * 6);
  engine.PredictIncrements(s, u, n, 0.1f, dx);
  return dx;
}

// One step at dt = 0.1 s: relative error of dx against fp32 for the paper's FE (every
// basis alone and a random α) and NODE. The bound: a u8 activation step is 1/255 of the
// layer's calibrated range and an s8 weight step 1/127 of the channel's largest weight;
// these errors are independent across the 128 inputs of a layer, so the relative error
// of a layer output is ~1 % and of dx a few %. 5 % is far below what a learned model
// misses by (one-step model errors of the quick FE are tens of % of dx on held-out
// terrain), so an error this size does not change what MPPI learns about the terrain.
TEST(EngineInt8, OneStepMatchesFp32WithinFivePercent) {
  if (!CpuHasVnni()) GTEST_SKIP() << "no AVX-512 VNNI on this CPU";
  constexpr int n = 256;
  std::vector<float> s, u;
  BoxInputs(n, 7, &s, &u);
  for (const ModelConfig& config : {ModelConfig::PaperFunctionEncoder(), ModelConfig::PaperNeuralOde()}) {
    const models::BasisSet bases = test::RandomBasisSet(config, 5);
    const bool node = config.kind == models::ModelKind::kNeuralOde;
    std::vector<std::vector<double>> alphas;
    if (node) {
      alphas.push_back({});
    } else {
      for (int j = 0; j < config.num_bases; ++j) {
        alphas.emplace_back(static_cast<std::size_t>(config.num_bases), 0.0);
        alphas.back()[static_cast<std::size_t>(j)] = 1.0;
      }
      alphas.push_back(test::RandomCoefficients(config.num_bases, 9));
    }
    double worst = 0.0;
    NeuralRolloutEngine fp32(bases, Options(Precision::kFp32));
    NeuralRolloutEngine int8_fused(bases, Options(Precision::kInt8, 256, true));
    NeuralRolloutEngine int8_onednn(bases, Options(Precision::kInt8, 256, false));
    for (const auto& alpha : alphas) {
      const std::vector<float> f32 = Predict(fp32, alpha, s, u, n);
      for (bool fused : {true, false}) {
        const std::vector<float> i8 = Predict(fused ? int8_fused : int8_onednn, alpha, s, u, n);
        const double e = RelativeError(i8, f32);
        worst = std::max(worst, e);
        EXPECT_LT(e, 0.05) << models::ModelName(config) << (fused ? " fused" : " oneDNN") << " input layer";
      }
    }
    std::printf("[ int8     ] %s one step, worst relative error of dx vs fp32: %.4f\n",
                models::ModelName(config).c_str(), worst);
  }
}

// 100 steps (10 s) of the paper's FE: int8 stays within 5 % of the path length of fp32
// on average (the bf16 test's bound, rollout_engine_test.cpp), and no sample ends more
// than 25 % of its path away.
TEST(EngineInt8, RolloutStaysNearFp32OverTenSeconds) {
  if (!CpuHasVnni()) GTEST_SKIP() << "no AVX-512 VNNI on this CPU";
  constexpr int K = 32, T = 100;
  const models::BasisSet bases = test::RandomBasisSet(ModelConfig::PaperFunctionEncoder(), 31);
  const std::vector<double> alpha = test::RandomCoefficients(8, 32);
  const std::vector<float> controls = test::RandomControls(K, T, 33);
  const StateArray x0 = {3.0, -1.0, 0.7, 1.5, 0.0, 0.1};
  std::vector<std::vector<float>> out;
  for (Precision p : {Precision::kFp32, Precision::kInt8}) {
    NeuralRolloutEngine engine(bases, Options(p, 64));
    engine.SetCoefficients(alpha);
    out.emplace_back(static_cast<std::size_t>(K) * (T + 1) * 6);
    engine.Rollout(x0, controls, K, T, 0.1f, out.back());
  }
  double mean_error = 0, mean_path = 0, worst_ratio = 0;
  for (int k = 0; k < K; ++k) {
    const float* a = out[1].data() + static_cast<std::ptrdiff_t>(k) * (T + 1) * 6;
    const float* b = out[0].data() + static_cast<std::ptrdiff_t>(k) * (T + 1) * 6;
    double path = 0;
    for (int t = 0; t < T; ++t) path += std::hypot(b[(t + 1) * 6] - b[t * 6], b[(t + 1) * 6 + 1] - b[t * 6 + 1]);
    const double e = std::hypot(a[T * 6] - b[T * 6], a[T * 6 + 1] - b[T * 6 + 1]);
    ASSERT_TRUE(std::isfinite(e));
    mean_error += e / K;
    mean_path += path / K;
    worst_ratio = std::max(worst_ratio, e / std::max(path, 1.0));
  }
  std::printf("[ int8     ] int8 vs fp32 after %d steps: position mean %.3f m (mean path %.1f m), worst %.1f %% of path\n",
              T, mean_error, mean_path, 100.0 * worst_ratio);
  EXPECT_LT(mean_error, 0.05 * mean_path);
  EXPECT_LT(worst_ratio, 0.25);
}

TEST(EngineInt8, CalibrationIsDeterministicAndKernelsAreVnni) {
  if (!CpuHasVnni()) GTEST_SKIP() << "no AVX-512 VNNI on this CPU";
  const models::BasisSet bases = test::RandomBasisSet(ModelConfig::PaperFunctionEncoder(), 41);
  constexpr int K = 12, T = 20;
  const std::vector<float> controls = test::RandomControls(K, T, 42);
  std::vector<std::vector<float>> out;
  for (int rep = 0; rep < 2; ++rep) {
    NeuralRolloutEngine engine(bases, Options(Precision::kInt8, 1000));
    const std::string info = engine.implementation_info();
    std::printf("[ impl     ] %s: %s\n", engine.name().c_str(), info.c_str());
    EXPECT_EQ(engine.name(), "fe-engine(k=8, int8)");
    EXPECT_EQ(info.find("ref"), std::string::npos) << info;
    EXPECT_NE(info.find("terrafe:avx512_fused_u8"), std::string::npos) << info;
    const std::string after_first = info.substr(info.find(';'));
    EXPECT_TRUE(after_first.find("vnni") != std::string::npos || after_first.find("amx") != std::string::npos) << info;
    out.emplace_back(static_cast<std::size_t>(K) * (T + 1) * 6);
    engine.Rollout({0, 0, 0, 1, 0, 0}, controls, K, T, 0.1f, out.back());
  }
  EXPECT_EQ(out[0], out[1]);
  // Another calibration seed gives other scales, hence (slightly) other rollouts.
  RolloutEngineOptions other = Options(Precision::kInt8, 1000);
  other.int8_calibration.seed = 2;
  NeuralRolloutEngine engine(bases, other);
  std::vector<float> third(out[0].size());
  engine.Rollout({0, 0, 0, 1, 0, 0}, controls, K, T, 0.1f, third);
  EXPECT_NE(third, out[0]);
}

TEST(EngineInt8, NonFiniteInputsStayInTheirSample) {
  if (!CpuHasVnni()) GTEST_SKIP() << "no AVX-512 VNNI on this CPU";
  const models::BasisSet bases = test::RandomBasisSet(ModelConfig::PaperFunctionEncoder(), 51);
  NeuralRolloutEngine engine(bases, Options(Precision::kInt8, 64));
  constexpr int K = 8, T = 5;
  std::vector<float> u = test::RandomControls(K, T, 53);
  std::vector<float> clean(K * (T + 1) * 6), dirty(clean.size());
  engine.Rollout({0, 0, 0, 1, 0, 0}, u, K, T, 0.1f, clean);
  u[(3 * T + 2) * 2] = std::nanf("");
  engine.Rollout({0, 0, 0, 1, 0, 0}, u, K, T, 0.1f, dirty);
  for (int k = 0; k < K; ++k) {
    const float* s = dirty.data() + k * (T + 1) * 6;
    const float* c = clean.data() + k * (T + 1) * 6;
    if (k == 3) {
      EXPECT_FALSE(std::isfinite(s[T * 6]));
    } else {
      for (int i = 0; i < (T + 1) * 6; ++i) ASSERT_EQ(s[i], c[i]) << "sample " << k;
    }
  }
}

TEST(EngineInt8, RefusesWithoutVnniAndForNonReluModels) {
  const models::BasisSet bases = test::RandomBasisSet(ModelConfig::PaperFunctionEncoder(), 61);
  RolloutEngineOptions o = Options(Precision::kInt8, 16);
  o.int8_pretend_no_vnni = true;  // the path a CPU without VNNI takes
  try {
    NeuralRolloutEngine engine(bases, o);
    FAIL() << "an int8 engine without VNNI was built";
  } catch (const std::runtime_error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("AVX-512 VNNI"), std::string::npos) << what;
    EXPECT_NE(what.find("use fp32 or bf16"), std::string::npos) << what;
  }
  ModelConfig tanh = ModelConfig::PaperFunctionEncoder();
  tanh.activation = models::Activation::kTanh;
  try {
    NeuralRolloutEngine engine(test::RandomBasisSet(tanh, 62), Options(Precision::kInt8, 16));
    FAIL() << "an int8 engine for a tanh model was built";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("ReLU"), std::string::npos) << e.what();
  }
  // fp32 and bf16 do not look at the seam.
  RolloutEngineOptions fp32 = Options(Precision::kFp32, 16);
  fp32.int8_pretend_no_vnni = true;
  EXPECT_NO_THROW(NeuralRolloutEngine(bases, fp32));
}

TEST(EngineInt8, PrecisionNamesAndCalibrationValidation) {
  EXPECT_EQ(ParsePrecision("int8"), Precision::kInt8);
  EXPECT_EQ(ToString(Precision::kInt8), "int8");
  EXPECT_EQ(ToString(Precision::kBf16), "bf16");
  EXPECT_EQ(ToString(Precision::kFp32), "fp32");
  try {
    ParsePrecision("int4");
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("accepted: fp32, bf16, int8"), std::string::npos) << e.what();
  }
  RolloutEngineOptions o = Options(Precision::kInt8);
  std::string error;
  EXPECT_TRUE(o.IsValid(&error)) << error;
  o.int8_calibration.high[1] = -2.0f;  // below low
  EXPECT_FALSE(o.IsValid(&error));
  EXPECT_NE(error.find("vy"), std::string::npos) << error;
  o = Options(Precision::kInt8);
  o.int8_calibration.samples = 0;
  EXPECT_FALSE(o.IsValid(&error));
  EXPECT_NE(error.find("samples"), std::string::npos) << error;
  o.precision = Precision::kFp32;  // the calibration matters only to int8
  EXPECT_TRUE(o.IsValid(&error)) << error;
  o = Options(Precision::kInt8);
  o.int8_calibration.dt = 0.0f;
  EXPECT_THROW(NeuralRolloutEngine(test::RandomBasisSet(ModelConfig::PaperFunctionEncoder(), 1), o),
               std::invalid_argument);
}

// reproduce plans in bf16 exactly where CpuRunsBf16Natively(): it must agree with the flags
// the kernel lists, and there the bf16 engine's matmuls must be bf16 kernels (avx512_core_bf16
// or AMX), not an emulation that would be slower than fp32.
TEST(EnginePrecision, Bf16IsNativeExactlyWhereTheCpuListsAvx512Bf16) {
  std::FILE* cpuinfo = std::fopen("/proc/cpuinfo", "r");
  if (cpuinfo == nullptr) GTEST_SKIP() << "no /proc/cpuinfo";
  std::string flags;
  char line[8192];
  while (std::fgets(line, sizeof line, cpuinfo) != nullptr) {
    if (std::string(line).rfind("flags", 0) == 0) {
      flags = line;
      break;
    }
  }
  std::fclose(cpuinfo);
  ASSERT_FALSE(flags.empty());
  const bool listed = flags.find(" avx512_bf16") != std::string::npos;
  EXPECT_EQ(CpuRunsBf16Natively(), listed) << flags;
  if (!listed) GTEST_SKIP() << "no avx512_bf16: bf16 rollouts are emulated here";
  const models::BasisSet bases = test::RandomBasisSet(ModelConfig::PaperFunctionEncoder(), 43);
  NeuralRolloutEngine engine(bases, Options(Precision::kBf16, 64));
  const std::string info = engine.implementation_info();
  std::printf("[ impl     ] %s: %s\n", engine.name().c_str(), info.c_str());
  EXPECT_EQ(info.find("ref"), std::string::npos) << info;
  const std::string matmuls = info.substr(info.find(';'));
  EXPECT_TRUE(matmuls.find("avx512_core_bf16") != std::string::npos || matmuls.find("amx") != std::string::npos)
      << info;
}

}  // namespace
}  // namespace terrafe::control
