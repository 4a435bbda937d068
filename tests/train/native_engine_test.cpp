// Parity of the native training engine with the LibTorch trainer: gradients against
// autograd, one step of clipping + Adam, 100-step loss curves, checkpoints both ways.
#include "terrafe/train/native_engine.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <string>
#include <tuple>

#include "multistep_loss.h"
#include "native/torch_bridge.h"
#include "terrafe/core/body_frame.h"
#include "terrafe/core/rng.h"
#include "terrafe/models/checkpoint.h"
#include "terrafe/train/checkpoint_io.h"
#include "terrafe/train/evaluate.h"
#include "terrafe/train/metrics_csv.h"
#include "test_support.h"
#include "torch_networks.h"

namespace terrafe::train {
namespace {

namespace fs = std::filesystem;
using models::Activation;
using models::Integrator;
using models::ModelKind;

// Transitions of a smooth synthetic vehicle (a first-order lag toward the command with a
// per-terrain gain), one Euler-free exact-enough step in double.
std::vector<data::Transition> Terrain(double a, int n, std::uint64_t seed) {
  Rng rng(seed);
  std::vector<data::Transition> out;
  for (int i = 0; i < n; ++i) {
    data::Transition t;
    t.state = {rng.Uniform(-1, 1), rng.Uniform(-1, 1),     rng.Uniform(-3, 3),
               rng.Uniform(0, 3),  rng.Uniform(-0.4, 0.4), rng.Uniform(-1, 1)};
    t.command = {rng.Uniform(0, 4), rng.Uniform(-1, 1)};
    t.dt = rng.Uniform(0.08, 0.12);
    const double vx = t.state[kVx], vy = t.state[kVy], wz = t.state[kWz];
    t.delta = {vx * t.dt,
               vy * t.dt,
               wz * t.dt,
               a * (t.command[0] - vx) * t.dt,
               -a * vy * t.dt + 0.1 * vx * wz * t.dt,
               a * (t.command[1] - wz) * t.dt};
    out.push_back(t);
  }
  return out;
}

TrainerOptions Tiny(ModelKind kind, Activation activation, Integrator integrator) {
  TrainerOptions options;
  options.model.kind = kind;
  options.model.num_bases = kind == ModelKind::kFunctionEncoder ? 3 : 1;
  options.model.hidden = kind == ModelKind::kFunctionEncoder ? std::vector<int>{16, 12} : std::vector<int>{20, 16};
  options.model.activation = activation;
  options.model.integrator = integrator;
  options.functions_per_batch = 3;
  options.example_points = 5;
  options.query_points = 9;
  options.num_threads = 2;
  options.seed = 7;
  return options;
}

// A batch [B, points, 15] of packed transitions, function f from terrain a = 0.5 + f.
std::vector<float> Batch(const TrainerOptions& options) {
  const int points = options.example_points + options.query_points;
  std::vector<float> batch;
  for (int f = 0; f < options.functions_per_batch; ++f) {
    const auto rows = PackTransitionRows(Terrain(0.5 + f, points, 100 + static_cast<std::uint64_t>(f)));
    batch.insert(batch.end(), rows.begin(), rows.end());
  }
  return batch;
}

// The LibTorch trainer's one-step loss of `batch` (trainer.cpp, one-step branch).
torch::Tensor TorchLoss(const models::torch_impl::BasisNetwork& network, const TrainerOptions& options,
                        const std::vector<float>& batch_rows) {
  const long b = options.functions_per_batch;
  const long points = options.example_points + options.query_points;
  const auto batch =
      torch::from_blob(const_cast<float*>(batch_rows.data()), {b, points, kPackedColumns}, torch::kFloat32).clone();
  const auto flat = batch.reshape({b * points, kPackedColumns});
  const auto g = network->Increments(flat.slice(1, 0, 6), flat.slice(1, 6, 8), flat.slice(1, 8, 9).reshape({-1}))
                     .reshape({options.model.num_bases, b, points, kStateDim});
  const auto dx = batch.slice(2, 9, 15);
  if (options.model.kind == ModelKind::kNeuralOde) return OneStepLoss(g[0], dx, options.loss);
  const long n = options.example_points;
  const auto alpha =
      models::torch_impl::FitCoefficients(g.slice(2, 0, n), dx.slice(1, 0, n), options.model.ridge_lambda);
  const auto prediction = models::torch_impl::CombineBases(alpha, g.slice(2, n, points));
  return OneStepLoss(prediction, dx.slice(1, n, points), options.loss);
}

// max |a − b| / max |b| over one tensor.
double RelativeError(const std::vector<float>& a, const torch::Tensor& reference) {
  const auto ref = reference.contiguous();
  const float* r = ref.data_ptr<float>();
  double diff = 0.0, scale = 0.0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    diff = std::max(diff, std::abs(static_cast<double>(a[i]) - r[i]));
    scale = std::max(scale, std::abs(static_cast<double>(r[i])));
  }
  return scale > 0 ? diff / scale : diff;
}

using GradientCase = std::tuple<ModelKind, Activation, Integrator>;

// The network the gradient tests start from: seed 3, weights 2.5× nn.Linear's default so
// that the activations leave their linear range.
models::torch_impl::BasisNetwork ScaledNetwork(const models::ModelConfig& config) {
  torch::manual_seed(3);
  models::torch_impl::BasisNetwork network(config);
  torch::NoGradGuard no_grad;
  for (auto& p : network->parameters()) p.mul_(2.5);
  return network;
}

class NativeGradients : public ::testing::TestWithParam<GradientCase> {};

// dL/dθ of the native engine equals LibTorch autograd within 1e-4 (max-abs error over a
// tensor relative to its largest entry), for every parameter tensor; the loss within 1e-5.
TEST_P(NativeGradients, EqualLibTorchAutogradWithin1e4Relative) {
  const auto [kind, activation, integrator] = GetParam();
  TrainerOptions options = Tiny(kind, activation, integrator);
  options.loss.component_weights = {1.0, 0.5, 2.0, 1.0, 1.5, 1.0};  // the weighted loss path too
  auto network = ScaledNetwork(options.model);
  const auto batch = Batch(options);
  const auto loss = TorchLoss(network, options, batch);
  loss.backward();

  // Tiles of 16 rows: several tiles per basis, the last one padded.
  NativeEngine engine(options, 16);
  CopyFromTorch(network, nullptr, engine);
  const double native_loss =
      engine.LossAndGradients(batch.data(), options.functions_per_batch, options.example_points + options.query_points);
  EXPECT_NEAR(native_loss, loss.item<double>(), 1e-5 * std::abs(loss.item<double>()));
  const auto params = network->parameters();
  ASSERT_EQ(static_cast<int>(params.size()), engine.num_tensors());
  double worst = 0.0;
  for (int i = 0; i < engine.num_tensors(); ++i) {
    const auto& grad = params[static_cast<std::size_t>(i)].grad();
    EXPECT_GT(grad.abs().max().item<double>(), 0.0) << "tensor " << i;
    const double error = RelativeError(engine.gradient(i), grad);
    worst = std::max(worst, error);
    EXPECT_LT(error, 1e-4) << "tensor " << i << " (weight_/bias_ " << i / 2 << ")";
  }
  std::cout << "worst relative gradient error " << worst << "\n";
}

std::string CaseName(const ::testing::TestParamInfo<GradientCase>& info) {
  const auto [kind, activation, integrator] = info.param;
  return std::string(kind == ModelKind::kFunctionEncoder ? "Fe" : "Node") + "_" + models::ToString(activation) + "_" +
         models::ToString(integrator);
}

INSTANTIATE_TEST_SUITE_P(AllModels, NativeGradients,
                         ::testing::Combine(::testing::Values(ModelKind::kFunctionEncoder, ModelKind::kNeuralOde),
                                            ::testing::Values(Activation::kRelu, Activation::kTanh, Activation::kSilu),
                                            ::testing::Values(Integrator::kRk4, Integrator::kEuler)),
                         CaseName);

// bf16 matmuls (bf16 inputs, fp32 accumulation, fp32 master weights): every gradient
// tensor equals fp32 LibTorch autograd within kBf16GradientTolerance (max-abs error over
// the tensor relative to its largest entry; bf16 keeps 8 significant bits, 2^-9 = 0.2 %
// relative rounding per input, and a gradient passes through ~2 × layers × stages
// rounded matmuls), the loss within 1 %; and it is not the fp32 result (the matmuls did
// run in bf16).
constexpr double kBf16GradientTolerance = 3e-2;

// oneDNN has bf16 matmul kernels on this CPU (AVX-512 or newer); without them the engine
// refuses the bf16 mode (it never runs oneDNN's reference kernels) and the bf16 tests skip.
bool Bf16KernelsAvailable() {
  TrainerOptions options;
  options.bf16_matmuls = true;
  try {
    NativeEngine engine(options);
    return true;
  } catch (const TrainingError& error) {
    std::cout << "no bf16 matmul kernels: " << error.what() << "\n";
    return false;
  }
}
#define TERRAFE_SKIP_WITHOUT_BF16() \
  if (!Bf16KernelsAvailable()) GTEST_SKIP() << "oneDNN has no optimised bf16 matmul on this CPU"

class NativeBf16Gradients : public ::testing::TestWithParam<GradientCase> {};

void ExpectBf16GradientsNearFp32Autograd(TrainerOptions options) {
  auto network = ScaledNetwork(options.model);
  const auto batch = Batch(options);
  const auto loss = TorchLoss(network, options, batch);
  loss.backward();
  const int points = options.example_points + options.query_points;

  NativeEngine fp32(options, 16);
  CopyFromTorch(network, nullptr, fp32);
  fp32.LossAndGradients(batch.data(), options.functions_per_batch, points);
  options.bf16_matmuls = true;
  NativeEngine engine(options, 16);
  CopyFromTorch(network, nullptr, engine);
  const double bf16_loss = engine.LossAndGradients(batch.data(), options.functions_per_batch, points);
  EXPECT_NEAR(bf16_loss, loss.item<double>(), 1e-2 * std::abs(loss.item<double>()));
  const auto params = network->parameters();
  double worst = 0.0, worst_vs_fp32 = 0.0;
  for (int i = 0; i < engine.num_tensors(); ++i) {
    const auto& grad = params[static_cast<std::size_t>(i)].grad();
    const double error = RelativeError(engine.gradient(i), grad);
    worst = std::max(worst, error);
    EXPECT_LT(error, kBf16GradientTolerance) << "tensor " << i << " (weight_/bias_ " << i / 2 << ")";
    const auto fp32_grad = torch::from_blob(const_cast<float*>(fp32.gradient(i).data()),
                                            {static_cast<long>(fp32.gradient(i).size())}, torch::kFloat32);
    worst_vs_fp32 = std::max(worst_vs_fp32, RelativeError(engine.gradient(i), fp32_grad));
  }
  EXPECT_GT(worst_vs_fp32, 1e-5) << "the bf16 gradients equal the fp32 engine's: no bf16 matmul ran";
  std::cout << "worst relative gradient error (bf16 vs fp32 autograd) " << worst << ", vs the fp32 engine "
            << worst_vs_fp32 << "\n";
}

TEST_P(NativeBf16Gradients, EqualLibTorchFp32AutogradWithinBf16Tolerance) {
  TERRAFE_SKIP_WITHOUT_BF16();
  const auto [kind, activation, integrator] = GetParam();
  ExpectBf16GradientsNearFp32Autograd(Tiny(kind, activation, integrator));
}

// Hidden width 128 (the paper's FE): the bf16 activation backward's hand AVX-512 kernel
// (bias-gradient sums kept in registers; the tiny widths above take the generic kernel)
// gives the same bits as the compiler-vectorised kernel (TERRAFE_NATIVE_GENERIC_KERNELS=1).
TEST(NativeBf16Gradients, Width128HandKernelsEqualGenericKernelsExactly) {
  TERRAFE_SKIP_WITHOUT_BF16();
  for (const auto activation : {Activation::kRelu, Activation::kTanh}) {
    SCOPED_TRACE(models::ToString(activation));
    TrainerOptions options = Tiny(ModelKind::kFunctionEncoder, activation, Integrator::kRk4);
    options.model.num_bases = 2;
    options.model.hidden = {128, 128};
    options.bf16_matmuls = true;
    auto network = ScaledNetwork(options.model);
    const auto batch = Batch(options);
    const int points = options.example_points + options.query_points;
    NativeEngine hand(options, 16);
    ::setenv("TERRAFE_NATIVE_GENERIC_KERNELS", "1", 1);
    NativeEngine generic(options, 16);
    ::unsetenv("TERRAFE_NATIVE_GENERIC_KERNELS");
    CopyFromTorch(network, nullptr, hand);
    CopyFromTorch(network, nullptr, generic);
    EXPECT_EQ(hand.LossAndGradients(batch.data(), options.functions_per_batch, points),
              generic.LossAndGradients(batch.data(), options.functions_per_batch, points));
    for (int i = 0; i < hand.num_tensors(); ++i) EXPECT_EQ(hand.gradient(i), generic.gradient(i)) << "tensor " << i;
  }
}

bool CpuHasAvx512Bf16() {
  std::ifstream cpuinfo("/proc/cpuinfo");
  for (std::string line; std::getline(cpuinfo, line);) {
    if (line.rfind("flags", 0) == 0) return line.find(" avx512_bf16") != std::string::npos;
  }
  return false;
}

// The hand bf16 GEMM (src/train/native/bf16_gemm.h, TERRAFE_NATIVE_GEMM=hand) runs the
// hidden layers' three matmuls and the last layer's dW on an avx512_bf16 CPU and gives the
// loss and gradients of oneDNN's kernels up to the fp32 summation order (where it differs,
// the bf16 roundings of the activations differ by an ulp here and there; on these shapes
// the two sum in the same order and agree bit for bit). FE [8, 128, 128, 6] (the hand
// kernel's full 8 × 48 blocks and a 32-column tail) and NODE [8, 20, 16, 6] (every tail), each activation (tanh:
// the forward stays in oneDNN, its post-op).
TEST(NativeBf16Gradients, HandGemmEqualsOneDnnGemmWithinSummationOrder) {
  TERRAFE_SKIP_WITHOUT_BF16();
  if (!CpuHasAvx512Bf16()) GTEST_SKIP() << "no avx512_bf16: the engine runs oneDNN only";
  for (const auto kind : {ModelKind::kFunctionEncoder, ModelKind::kNeuralOde}) {
    for (const auto activation : {Activation::kRelu, Activation::kTanh, Activation::kSilu}) {
      SCOPED_TRACE(std::string(kind == ModelKind::kFunctionEncoder ? "FE " : "NODE ") + models::ToString(activation));
      TrainerOptions options = Tiny(kind, activation, Integrator::kRk4);
      if (kind == ModelKind::kFunctionEncoder) {
        options.model.num_bases = 2;
        options.model.hidden = {128, 128};
      }
      options.bf16_matmuls = true;
      auto network = ScaledNetwork(options.model);
      const auto batch = Batch(options);
      const int points = options.example_points + options.query_points;
      ::setenv("TERRAFE_NATIVE_GEMM", "hand", 1);
      NativeEngine hand(options, 16);
      ::unsetenv("TERRAFE_NATIVE_GEMM");
      NativeEngine onednn(options, 16);
      EXPECT_NE(hand.MatmulImplementations()[4].find("hand avx512_bf16"), std::string::npos);
      EXPECT_EQ(onednn.MatmulImplementations()[4].find("hand"), std::string::npos);
      CopyFromTorch(network, nullptr, hand);
      CopyFromTorch(network, nullptr, onednn);
      const double loss_hand = hand.LossAndGradients(batch.data(), options.functions_per_batch, points);
      const double loss_onednn = onednn.LossAndGradients(batch.data(), options.functions_per_batch, points);
      EXPECT_NEAR(loss_hand, loss_onednn, 1e-3 * std::abs(loss_onednn));
      double worst = 0.0;
      for (int i = 0; i < hand.num_tensors(); ++i) {
        const auto& a = hand.gradient(i);
        const auto& b = onednn.gradient(i);
        float scale = 0.0f, error = 0.0f;
        for (std::size_t e = 0; e < a.size(); ++e) {
          scale = std::max(scale, std::abs(b[e]));
          error = std::max(error, std::abs(a[e] - b[e]));
        }
        EXPECT_LE(error, 5e-3f * scale) << "tensor " << i;
        worst = std::max(worst, static_cast<double>(error / scale));
      }
      std::cout << "worst relative gradient difference, hand vs oneDNN GEMM: " << worst << "\n";
    }
  }
}

INSTANTIATE_TEST_SUITE_P(AllModels, NativeBf16Gradients,
                         ::testing::Combine(::testing::Values(ModelKind::kFunctionEncoder, ModelKind::kNeuralOde),
                                            ::testing::Values(Activation::kRelu, Activation::kTanh, Activation::kSilu),
                                            ::testing::Values(Integrator::kRk4, Integrator::kEuler)),
                         CaseName);

// One training step with clipping active: the parameters and Adam moments after
// LossAndGradients + ClipGradients + AdamStep equal LibTorch's (zero_grad, backward,
// clip_grad_norm_, Adam::step) within 1e-5 relative; the returned norms agree.
TEST(NativeEngine, ClippedAdamStepsEqualLibTorch) {
  TrainerOptions options = Tiny(ModelKind::kFunctionEncoder, Activation::kRelu, Integrator::kRk4);
  options.grad_clip_norm = 1e-3;  // far below the gradient norm: clipping scales every step
  torch::manual_seed(5);
  models::torch_impl::BasisNetwork network(options.model);
  torch::optim::Adam adam(network->parameters(), torch::optim::AdamOptions(options.learning_rate));
  NativeEngine engine(options, 32);
  CopyFromTorch(network, &adam, engine);
  const auto batch = Batch(options);
  const int points = options.example_points + options.query_points;
  for (int step = 0; step < 3; ++step) {
    adam.zero_grad();
    TorchLoss(network, options, batch).backward();
    const double torch_norm = torch::nn::utils::clip_grad_norm_(network->parameters(), options.grad_clip_norm);
    adam.step();
    engine.LossAndGradients(batch.data(), options.functions_per_batch, points);
    const double native_norm = engine.ClipGradients(options.grad_clip_norm);
    engine.AdamStep();
    EXPECT_NEAR(native_norm, torch_norm, 1e-5 * torch_norm) << "step " << step;
    ASSERT_GT(torch_norm, 10 * options.grad_clip_norm);
  }
  EXPECT_EQ(engine.adam_step(), 3);
  const auto params = network->parameters();
  for (int i = 0; i < engine.num_tensors(); ++i) {
    EXPECT_LT(RelativeError(engine.parameter(i), params[static_cast<std::size_t>(i)].detach()), 1e-5) << "tensor " << i;
  }
}

// Training runs through Train(): the same batches, seeds, checkpoints and metrics.
class NativeTraining : public ::testing::Test {
 protected:
  void SetUp() override {
    out_ = terrafe::testing::TempRoot() /
           ("terrafe_native_" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
    fs::remove_all(out_);
    int seed = 0;
    for (double a : {0.6, 1.4, 2.6}) {
      SceneData scene;
      scene.scene = "a" + std::to_string(a);
      scene.train = Terrain(a, 300, ++seed);
      scene.test = Terrain(a, 100, ++seed);
      scenes_.push_back(scene);
    }
    eval_.push_back({"heldout", "interpolation", Terrain(2.0, 200, 99)});
  }
  void TearDown() override { fs::remove_all(out_); }

  static TrainerOptions Options(ModelKind kind, TrainEngine engine) {
    TrainerOptions options = Tiny(kind, Activation::kRelu, Integrator::kRk4);
    options.model.hidden = {24, 24};
    options.functions_per_batch = 4;
    options.example_points = 20;
    options.query_points = 40;
    options.steps = 100;
    options.learning_rate = 3e-3;
    options.eval_every = 1;  // every step's loss in metrics.csv
    options.checkpoint_every = 50;
    options.eval_examples = 20;
    options.eval_max_queries = 50;
    options.num_threads = 2;
    options.engine = engine;
    return options;
  }

  // 100 steps from the same initialisation: the native engine with bf16 matmuls against the
  // fp32 LibTorch trainer, every step's loss within `tolerance` relative.
  void ExpectBf16CurveNearFp32(ModelKind kind, double tolerance) {
    Train(Options(kind, TrainEngine::kLibTorch), scenes_, eval_, out_ / "torch", false);
    auto bf16 = Options(kind, TrainEngine::kNative);
    bf16.bf16_matmuls = true;
    Train(bf16, scenes_, eval_, out_ / "native", false);
    ExpectSameCurve(LossCurve(out_ / "native"), LossCurve(out_ / "torch"), tolerance);
  }

  std::vector<double> LossCurve(const fs::path& dir) {
    std::vector<double> curve;
    for (const auto& row : ReadMetricsCsv(dir / "metrics.csv").rows) curve.push_back(row.at(2));
    return curve;
  }

  void ExpectSameCurve(const std::vector<double>& native, const std::vector<double>& reference, double tolerance) {
    ASSERT_EQ(native.size(), reference.size());
    double worst = 0.0;
    for (std::size_t i = 0; i < native.size(); ++i) {
      worst = std::max(worst, std::abs(native[i] - reference[i]) / std::abs(reference[i]));
    }
    EXPECT_LT(worst, tolerance);
    EXPECT_LT(reference.back(), 0.5 * reference.front());  // it trained
    std::cout << "worst relative loss difference over " << native.size() << " steps " << worst << " (loss "
              << reference.front() << " -> " << reference.back() << ")\n";
  }

  fs::path out_;
  std::vector<SceneData> scenes_;
  std::vector<EvalSet> eval_;
};

// 100 steps from the same initialisation: every step's loss within 1e-3 relative.
TEST_F(NativeTraining, FunctionEncoderLossCurveEqualsLibTorchOver100Steps) {
  Train(Options(ModelKind::kFunctionEncoder, TrainEngine::kLibTorch), scenes_, eval_, out_ / "torch", false);
  Train(Options(ModelKind::kFunctionEncoder, TrainEngine::kNative), scenes_, eval_, out_ / "native", false);
  ExpectSameCurve(LossCurve(out_ / "native"), LossCurve(out_ / "torch"), 1e-3);
}

TEST_F(NativeTraining, NeuralOdeLossCurveEqualsLibTorchOver100Steps) {
  Train(Options(ModelKind::kNeuralOde, TrainEngine::kLibTorch), scenes_, eval_, out_ / "torch", false);
  Train(Options(ModelKind::kNeuralOde, TrainEngine::kNative), scenes_, eval_, out_ / "native", false);
  ExpectSameCurve(LossCurve(out_ / "native"), LossCurve(out_ / "torch"), 1e-3);
}

// bf16 matmuls: 100 steps from the same initialisation, every step's loss within 2 %
// relative of the fp32 LibTorch trainer's (the bf16 tolerance).
TEST_F(NativeTraining, FunctionEncoderBf16LossCurveWithin2PercentOfFp32Over100Steps) {
  TERRAFE_SKIP_WITHOUT_BF16();
  ExpectBf16CurveNearFp32(ModelKind::kFunctionEncoder, 2e-2);
}

TEST_F(NativeTraining, NeuralOdeBf16LossCurveWithin2PercentOfFp32Over100Steps) {
  TERRAFE_SKIP_WITHOUT_BF16();
  ExpectBf16CurveNearFp32(ModelKind::kNeuralOde, 2e-2);
}

// The checkpoint a native run writes loads through the LibTorch loader, evaluates to
// the very MSE the run recorded (computed from the engine's own weights), and a
// LibTorch run resumes it (weights and Adam state) on the native curve, and the reverse.
TEST_F(NativeTraining, CheckpointLoadsThroughLibTorchAndResumesWithEitherEngine) {
  auto native = Options(ModelKind::kFunctionEncoder, TrainEngine::kNative);
  const auto summary = Train(native, scenes_, eval_, out_ / "native", false);
  const auto loaded = LoadCheckpoint(out_ / "native");
  OneStepOptions eval_options;
  eval_options.num_examples = native.eval_examples;
  eval_options.max_queries = native.eval_max_queries;
  eval_options.seed = native.seed * 1000003ULL;
  EXPECT_EQ(EvaluateOneStep(loaded.bases, eval_[0].transitions, eval_options).mse, summary.final_mse.at(0).second);
  EXPECT_EQ(loaded.manifest.training.value("engine", std::string()), "native");

  // Half natively, the rest in LibTorch from the native checkpoint.
  auto half = native;
  half.steps = 50;
  Train(half, scenes_, eval_, out_ / "mixed", false);
  auto rest = native;
  rest.engine = TrainEngine::kLibTorch;
  Train(rest, scenes_, eval_, out_ / "mixed", false);
  ExpectSameCurve(LossCurve(out_ / "mixed"), LossCurve(out_ / "native"), 1e-3);

  // And the other way: half in LibTorch, the rest natively from its weights and Adam state.
  auto torch_half = half;
  torch_half.engine = TrainEngine::kLibTorch;
  Train(torch_half, scenes_, eval_, out_ / "mixed2", false);
  Train(native, scenes_, eval_, out_ / "mixed2", false);
  ExpectSameCurve(LossCurve(out_ / "mixed2"), LossCurve(out_ / "native"), 1e-3);
}

TEST(NativeEngine, UnsupportedOptionsAreRefusedNamingThem) {
  TrainerOptions options = Tiny(ModelKind::kFunctionEncoder, Activation::kRelu, Integrator::kRk4);
  options.engine = TrainEngine::kNative;
  options.loss.horizon_steps = 4;
  std::string error;
  EXPECT_FALSE(options.IsValid(&error));
  EXPECT_NE(error.find("loss.horizon_steps"), std::string::npos) << error;
  EXPECT_NE(error.find("engine"), std::string::npos) << error;
  options.loss.horizon_steps = 1;
  options.bf16_matmuls = true;  // the native engine has a bf16 mode
  EXPECT_TRUE(options.IsValid(&error)) << error;
  options.engine = TrainEngine::kLibTorch;
  options.loss.horizon_steps = 4;
  options.bf16_matmuls = false;
  EXPECT_THROW(NativeEngine{options}, TrainingError);

  // "engine" round-trips through JSON and is written only when native (hashes unchanged).
  TrainerOptions defaults;
  EXPECT_FALSE(nlohmann::json(defaults).contains("engine"));
  defaults.engine = TrainEngine::kNative;
  const nlohmann::json json = defaults;
  EXPECT_EQ(json.at("engine"), "native");
  EXPECT_EQ(json.get<TrainerOptions>().engine, TrainEngine::kNative);
  EXPECT_THROW(ParseTrainEngine("tensorflow"), std::invalid_argument);
}

TEST(NativeEngine, MatmulsUseOptimisedOneDnnKernels) {
  NativeEngine engine(TrainerOptions{});
  const auto impls = engine.MatmulImplementations();
  ASSERT_EQ(impls.size(), 9u);  // 3 layers × forward, backward data, backward weights
  for (const auto& impl : impls) EXPECT_EQ(impl.find("ref"), std::string::npos) << impl;
}

// bf16 mode at the paper's FE size: every matmul has a non-reference kernel (on this
// machine's avx512_bf16 CPU: brg:avx512_core_bf16 for layers 1 and 2, brg:avx512_core
// for the fp32 first layer), and the hidden and last layers do run in bf16.
TEST(NativeEngine, Bf16MatmulsUseOptimisedOneDnnKernels) {
  TERRAFE_SKIP_WITHOUT_BF16();
  TrainerOptions options;
  options.bf16_matmuls = true;
  NativeEngine engine(options);
  const auto impls = engine.MatmulImplementations();
  ASSERT_EQ(impls.size(), 9u);
  for (const auto& impl : impls) {
    EXPECT_EQ(impl.find("ref"), std::string::npos) << impl;
    std::cout << impl << "\n";
  }
  if (CpuHasAvx512Bf16()) {
    for (std::size_t i = 3; i < impls.size(); ++i) EXPECT_NE(impls[i].find("bf16"), std::string::npos) << impls[i];
  }
}

// Dispatch: the hidden layer's three matmuls and the last layer's weight gradient take the
// hand bf16 kernels exactly when TERRAFE_NATIVE_GEMM=hand and the CPU has avx512_bf16
// (CPUID); unset or onednn, oneDNN runs them; the first layer, the last layer's forward
// and backward data, and the fp32 mode always run oneDNN; an unknown value is refused.
TEST(NativeEngine, HiddenLayersTakeHandBf16KernelsOnlyWhenAskedOnAvx512Bf16) {
  TERRAFE_SKIP_WITHOUT_BF16();
  TrainerOptions options;
  options.bf16_matmuls = true;
  const bool cpu_bf16 = CpuHasAvx512Bf16();
  const std::vector<std::size_t> hidden_rows = {3, 4, 5, 8}, none;  // + the last layer's dW
  const auto hand_rows = [](const std::vector<std::string>& impls) {
    std::vector<std::size_t> rows;
    for (std::size_t i = 0; i < impls.size(); ++i) {
      if (impls[i].find("hand avx512_bf16") != std::string::npos) rows.push_back(i);
    }
    return rows;
  };
  {
    NativeEngine engine(options);
    const auto rows = hand_rows(engine.MatmulImplementations());
    EXPECT_EQ(rows, none);
  }
  for (const char* value : {"hand", "onednn"}) {
    ::setenv("TERRAFE_NATIVE_GEMM", value, 1);
    NativeEngine engine(options);
    const auto impls = engine.MatmulImplementations();
    const bool hand = std::string(value) == "hand" && cpu_bf16;
    EXPECT_EQ(hand_rows(impls), hand ? hidden_rows : none) << value;
    if (!hand) {
      for (std::size_t i = 3; i < 6; ++i) EXPECT_NE(impls[i].find("brg"), std::string::npos) << impls[i];
    }
  }
  ::setenv("TERRAFE_NATIVE_GEMM", "mkl", 1);
  EXPECT_THROW(NativeEngine engine(options), TrainingError);
  ::unsetenv("TERRAFE_NATIVE_GEMM");
  options.bf16_matmuls = false;
  NativeEngine fp32(options);
  EXPECT_TRUE(hand_rows(fp32.MatmulImplementations()).empty());
}

}  // namespace
}  // namespace terrafe::train
