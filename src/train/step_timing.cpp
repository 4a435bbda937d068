// Timing of training steps of either engine (terrafe/train/step_timing.h).
#include "terrafe/train/step_timing.h"

#include <chrono>
#include <ctime>
#include <stdexcept>
#if defined(__GLIBC__)
#include <malloc.h>
#endif

#include <torch/torch.h>

#include "terrafe/core/rng.h"
#include "terrafe/train/native_engine.h"
#include "multistep_loss.h"
#include "native/torch_bridge.h"
#include "torch_networks.h"

namespace terrafe::train {
namespace {

// Random transitions in the range of the robot logs: a batch to time, not to learn from.
std::vector<float> SyntheticBatch(long rows, std::uint64_t seed) {
  Rng rng(seed);
  std::vector<float> batch(static_cast<std::size_t>(rows) * kPackedColumns, 0.0f);
  for (long r = 0; r < rows; ++r) {
    float* row = batch.data() + r * kPackedColumns;
    row[3] = static_cast<float>(rng.Uniform(0, 3));
    row[4] = static_cast<float>(rng.Uniform(-0.4, 0.4));
    row[5] = static_cast<float>(rng.Uniform(-1, 1));
    row[6] = static_cast<float>(rng.Uniform(0, 4));
    row[7] = static_cast<float>(rng.Uniform(-1, 1));
    row[8] = static_cast<float>(rng.Uniform(0.08, 0.12));
    for (int c = 9; c < kPackedColumns; ++c) row[c] = static_cast<float>(rng.Uniform(-0.3, 0.3));
  }
  return batch;
}

double ProcessCpuSeconds() {
  timespec t{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

// Times one call of `step` into `times` (unless it is the warm-up).
template <typename Step>
void Timed(bool record, StepTimes& times, Step&& step) {
  const double cpu = ProcessCpuSeconds();
  const auto start = std::chrono::steady_clock::now();
  step();
  if (!record) return;
  times.wall_s.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
  times.cpu_s.push_back(ProcessCpuSeconds() - cpu);
}

}  // namespace

double TrainingStepFlops(const TrainerOptions& options) {
  std::vector<int> widths{models::ModelConfig::kInputDim};
  widths.insert(widths.end(), options.model.hidden.begin(), options.model.hidden.end());
  widths.push_back(models::ModelConfig::kOutputDim);
  double per_eval = 0.0;
  for (std::size_t l = 0; l + 1 < widths.size(); ++l) per_eval += static_cast<double>(widths[l]) * widths[l + 1];
  const double points = static_cast<double>(options.functions_per_batch) * (options.example_points + options.query_points);
  const double stages = options.model.integrator == models::Integrator::kRk4 ? 4.0 : 1.0;
  const double evals = points * options.model.num_bases * stages;
  // forward, weight gradients, input gradients (none at the first layer of the first stage)
  return 2.0 * (3.0 * per_eval * evals - static_cast<double>(widths[0]) * widths[1] * points * options.model.num_bases);
}

StepTimes TimeTrainingSteps(const TrainerOptions& options, int repetitions, int tile_rows) {
  std::string error;
  if (!options.IsValid(&error)) throw std::invalid_argument(error);
  if (repetitions < 1) throw std::invalid_argument("TimeTrainingSteps: repetitions must be >= 1");
  const int b = options.functions_per_batch;
  const int points = options.example_points + options.query_points;
  const auto batch_rows = SyntheticBatch(static_cast<long>(b) * points, options.seed + 1);
  torch::manual_seed(options.seed);
  models::torch_impl::BasisNetwork network(options.model);
  StepTimes times;
  if (options.engine == TrainEngine::kNative) {
    NativeEngine engine(options, tile_rows);
    CopyFromTorch(network, nullptr, engine);
    for (int r = 0; r <= repetitions; ++r) {
      Timed(r > 0, times, [&] {
        engine.LossAndGradients(batch_rows.data(), b, points);
        engine.ClipGradients(options.grad_clip_norm);
        engine.AdamStep();
      });
    }
    return times;
  }
  // The LibTorch trainer's one-step branch (trainer.cpp), with its heap setting (freed
  // activation buffers stay in the heap instead of returning to the kernel).
#if defined(__GLIBC__)
  mallopt(M_MMAP_MAX, 0);
  mallopt(M_TRIM_THRESHOLD, 1 << 30);
#endif
  const int saved_threads = torch::get_num_threads();
  if (options.num_threads > 0) torch::set_num_threads(options.num_threads);
  network->set_bf16_matmuls(options.bf16_matmuls);
  torch::optim::Adam adam(network->parameters(), torch::optim::AdamOptions(options.learning_rate));
  const auto batch =
      torch::from_blob(const_cast<float*>(batch_rows.data()), {b, points, kPackedColumns}, torch::kFloat32).clone();
  const long n = options.model.kind == models::ModelKind::kFunctionEncoder ? options.example_points : 0;
  for (int r = 0; r <= repetitions; ++r) Timed(r > 0, times, [&] {
    const auto flat = batch.reshape({static_cast<long>(b) * points, kPackedColumns});
    const auto split = models::torch_impl::SplitResidual(
        network->Increments(flat.slice(1, 0, 6), flat.slice(1, 6, 8), flat.slice(1, 8, 9).reshape({-1}))
            .reshape({options.model.NumNetworks(), b, points, kStateDim}),
        options.model);
    const auto& g = split.bases;
    const auto dx = batch.slice(2, 9, 15);
    torch::Tensor loss;
    if (n > 0) {
      const auto& r = split.residual;
      const auto alpha = models::torch_impl::FitCoefficients(
          g.slice(2, 0, n), models::torch_impl::FitTargets(dx.slice(1, 0, n), r.defined() ? r.slice(1, 0, n) : r),
          options.model.ridge_lambda);
      auto prediction = models::torch_impl::CombineBases(alpha, g.slice(2, n, points));
      if (r.defined()) prediction = prediction + r.slice(1, n, points);
      loss = OneStepLoss(prediction, dx.slice(1, n, points), options.loss);
    } else {
      loss = OneStepLoss(g[0], dx, options.loss);
    }
    loss.item<double>();
    adam.zero_grad();
    loss.backward();
    torch::nn::utils::clip_grad_norm_(network->parameters(), options.grad_clip_norm);
    adam.step();
  });
  torch::set_num_threads(saved_threads);
  return times;
}

}  // namespace terrafe::train
