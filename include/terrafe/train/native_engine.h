#pragma once
// The native training engine (TrainerOptions::engine = kNative): the one-step loss of the
// function encoder (k MLP vector fields through one RK4 or Euler step, the ridge LS
// (G + λI)α = F per function, the MSE of the query predictions) and of the neural ODE,
// with a hand-written backward pass, gradient clipping and Adam as the LibTorch trainer
// does them, and no LibTorch anywhere. Matmuls run in oneDNN (fp32, or bf16 inputs with
// fp32 accumulation when options.bf16_matmuls; fp32 master weights), tiled over points
// so that a tile's activations stay in cache; the points are split over one thread pool
// (each worker runs its oneDNN primitives on one thread, so cores are never
// oversubscribed). Results are deterministic for a given thread count.
//
// The parameters use the LibTorch network's order and layout (BasisNetwork::parameters()):
// for each layer l, weight_l [k, in, out] then bias_l [k, 1, out], row-major float, so
// checkpoints move between the two engines by plain copies (train/ does that when it
// saves or resumes).

#include <memory>
#include <string>
#include <vector>

#include "terrafe/data/transition.h"
#include "terrafe/models/basis_set.h"
#include "terrafe/train/trainer.h"

namespace terrafe::train {

// Columns of a packed transition row: s (6, pose zeroed), u (2), dt, dx (6).
inline constexpr int kPackedColumns = 15;
// Transitions as rows of kPackedColumns floats (the LibTorch trainer's packing).
std::vector<float> PackTransitionRows(const std::vector<data::Transition>& transitions);

class NativeEngine {
 public:
  // Throws TrainingError naming the option when `options` asks for what the engine does
  // not do (loss.horizon_steps > 1); weights start at zero (SetParameters).
  // tile_rows: points per tile (0: the default).
  explicit NativeEngine(const TrainerOptions& options, int tile_rows = 0);
  ~NativeEngine();
  NativeEngine(const NativeEngine&) = delete;
  NativeEngine& operator=(const NativeEngine&) = delete;

  // 2 × layers tensors: weight_0, bias_0, weight_1, ... (sizes in TensorSizes).
  int num_tensors() const;
  std::vector<long> TensorSizes(int tensor) const;
  std::vector<float>& parameter(int tensor);
  const std::vector<float>& parameter(int tensor) const;
  const std::vector<float>& gradient(int tensor) const;
  // Adam's state in LibTorch's terms (AdamParamState): step count and the moments.
  long adam_step() const;
  void set_adam_step(long step);
  std::vector<float>& exp_avg(int tensor);
  std::vector<float>& exp_avg_sq(int tensor);
  int num_threads() const;
  int tile_rows() const;

  // The loss of one batch and its gradients (gradient()). batch: `functions` × `points`
  // packed rows (PackTransitionRows), function-major. FE: each function's first
  // example_points rows fit α, the others are scored; NODE: every row is scored.
  // Throws TrainingError when a ridge solve fails or the loss is not finite.
  double LossAndGradients(const float* batch, int functions, int points);
  // torch::nn::utils::clip_grad_norm_: scales the gradients by min(1, max/(norm + 1e-6));
  // returns the total 2-norm before clipping.
  double ClipGradients(double max_norm);
  // One step of torch::optim::Adam (betas 0.9, 0.999, eps 1e-8, no weight decay).
  void AdamStep();

  // The weights in torch-free form (what LoadCheckpoint returns for the same weights).
  models::BasisSet Export() const;
  // The implementation of each matmul, for benchmarks and tests: oneDNN's ("brg:avx512_core",
  // ...) or "hand avx512_bf16 (bf16_gemm)" where the hand kernels run it (bf16 mode with
  // TERRAFE_NATIVE_GEMM=hand on CPUs with avx512_bf16: the hidden layers and the last
  // layer's weight gradient; TERRAFE_NATIVE_GEMM=onednn or unset: oneDNN everywhere).
  std::vector<std::string> MatmulImplementations() const;
  // Multiply-adds × 2 of one LossAndGradients call at this batch (what it executes,
  // recomputation included) and of the minimal forward + backward (no recomputation).
  double FlopsPerStep(int functions, int points) const;
  double MinimalFlopsPerStep(int functions, int points) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace terrafe::train
