#pragma once
// The batched rollout engine for learned models (function encoder, neural ODE):
// K samples × T steps × RK4 stages × k bases of MLP forwards as GEMM-shaped oneDNN
// matmuls with bias + activation fused as post-ops, weights packed once at
// construction, both cores busy, no allocation inside Rollout() after warm-up.
// fp32, bf16 (AMX) or int8 (AVX-512 VNNI / AMX) matmuls; accumulation and state
// integration stay fp32 (int8: s32 accumulation, dequantised per layer).
// Rolls out in the model frame of DESIGN.md: each step predicts dx from
// [0,0,0,vx,vy,wz], u, dt and composes it onto the world pose.

#include <array>
#include <cstdint>
#include <memory>
#include <span>
#include <string>

#include "terrafe/control/rollout_model.h"
#include "terrafe/core/thread_pool.h"
#include "terrafe/models/basis_set.h"

namespace terrafe::control {

// kInt8: the hidden→hidden and hidden→output layers as u8 × s8 → s32 oneDNN matmuls
// (static per-layer activation scales calibrated at construction, per-output-channel
// weight scales, hidden outputs requantised to u8, the last layer dequantised to fp32);
// the K = 8 input layer stays fp32 with its output quantised to u8 in the same pass.
// ReLU models only (u8 activations). See docs/rollout_precision.md.
enum class Precision { kFp32, kBf16, kInt8 };

// The deterministic calibration of the int8 activation scales: `samples` model inputs
// drawn (Rng(seed)) uniformly from the box below, every integrator stage evaluated in
// fp32 at step `dt`, the scale of each hidden layer of each basis = its largest
// activation / 255 (u8). Inputs outside the box may saturate a layer (clip at 255).
struct Int8Calibration {
  // Box of the model input [vx, vy, wz, v_cmd, w_cmd] (m/s, m/s, rad/s, m/s, rad/s):
  // MPPI's default command bounds (v ∈ [-1, 3], |w| ≤ 1.5) with a margin, and the
  // velocities a ground robot reaches under them.
  std::array<float, 5> low = {-1.5f, -1.0f, -2.5f, -1.0f, -1.5f};
  std::array<float, 5> high = {3.5f, 1.0f, 2.5f, 3.0f, 1.5f};
  float dt = 0.1f;
  int samples = 4096;
  std::uint64_t seed = 1;
  bool IsValid(std::string* error) const;
};

// How the cores share a rollout.
//   kPartitionSamples: each of num_threads workers rolls out its own contiguous block of
//     samples through its own single-threaded oneDNN primitives; the threads meet once
//     per Rollout() call. Robust when the cores are shared (no per-matmul barrier).
//   kOneDnnOpenMp: one worker, every matmul split over num_threads by oneDNN's OpenMP.
enum class Threading { kPartitionSamples, kOneDnnOpenMp };

struct RolloutEngineOptions {
  Precision precision = Precision::kFp32;
  int num_threads = 0;     // 0: all cores available to this process
  int max_samples = 1000;  // workspaces are sized for this many samples
  Threading threading = Threading::kPartitionSamples;
  // The K = 8 input layer as a hand-vectorised AVX-512 kernel fused with the RK4 stage
  // combination and the bf16 conversion (ReLU models on AVX-512 CPUs; otherwise, or
  // when false, a oneDNN matmul). The other layers are always oneDNN matmuls.
  bool fused_input_layer = true;
  // bf16 only, off by default (measured here: no faster than the fused kernel, 207 vs
  // 213 ms per MPPI iteration on a loaded machine): the K = 8 input layer as an AMX
  // matmul instead, on a split-bf16 input:
  // x = x_hi + x_lo and W = W_hi + W_lo (each part bf16) packed as one K = 32 product
  // [x_hi x_lo x_hi x_lo]·[W_hi; W_hi; W_lo; W_lo] = (x_hi + x_lo)(W_hi + W_lo), so the
  // layer keeps ~16 mantissa bits (fp32 accumulation) at AMX speed; its output is
  // bf16 like every AMX layer's. Needs avx512_bf16; takes precedence over the fused kernel.
  bool amx_input_layer = false;
  // int8 only: how the activation scales are calibrated (see Int8Calibration).
  Int8Calibration int8_calibration;
  // Testing seam: behave as on a CPU without AVX-512 VNNI, so that the int8 refusal
  // can be tested on any machine.
  bool int8_pretend_no_vnni = false;
  // A pool to run the workers on, shared with other users (e.g. the simulator oracle or
  // a second engine), so that one process starts one set of threads; its calls are
  // serialised (core/thread_pool.h), so sharers never oversubscribe the cores. Null: the
  // engine starts its own num_threads − 1 threads. Not compared by IsValid.
  std::shared_ptr<ThreadPool> thread_pool;
  bool IsValid(std::string* error) const;
};

std::string ToString(Precision precision);  // "fp32" | "bf16" | "int8"
// Throws std::invalid_argument listing the accepted names.
Precision ParsePrecision(const std::string& name);
// True where this CPU runs bf16 rollouts in bf16 hardware (avx512_bf16, which every AMX CPU
// also has): there bf16 planning is ≈ 1.8× faster than fp32 (docs/rollout_precision.md).
// Elsewhere oneDNN emulates bf16 and fp32 is the faster choice.
bool CpuRunsBf16Natively();

// Throws std::invalid_argument on invalid options and std::runtime_error when oneDNN
// offers only a reference (ref:*) implementation for a matmul, or, for int8, when the
// CPU lacks AVX-512 VNNI or oneDNN picks no VNNI/AMX kernel for an int8 layer. One Rollout() at a time
// per engine (it drives its own worker threads); use one engine per planning thread.
class NeuralRolloutEngine final : public RolloutModel {
 public:
  NeuralRolloutEngine(const models::BasisSet& bases, const RolloutEngineOptions& options);
  ~NeuralRolloutEngine() override;

  std::string name() const override;
  // FE coefficients α (k values; 1/k each until set, like ReferenceNeuralRollout);
  // a neural ODE ignores them (its one basis has weight 1). Throws std::invalid_argument
  // on a wrong count or a non-finite value. Not to be called during Rollout().
  void SetCoefficients(std::span<const double> coefficients);
  int max_samples() const override;       // options().max_samples
  int num_coefficients() const override;  // k for a function encoder, 0 for a neural ODE
  // oneDNN implementation of every primitive (e.g. "brg:avx512_core_amx"), for checks
  // that no primitive fell back to a reference implementation.
  std::string implementation_info() const;

  // One model step for n independent model-frame inputs (no rollout): states [n][6]
  // (pose columns are ignored, as the model is pose-invariant), commands [n][2], one dt
  // (s) for all -> dx [n][6] = Σ_j α_j G_j (FE) or G_1 (NODE), in the model frame.
  // Same kernels as Rollout(); n <= max_samples. For parity tests and batch evaluation.
  void PredictIncrements(std::span<const float> states, std::span<const float> commands, int n, float dt,
                         std::span<float> dx);

  int num_bases() const;
  const RolloutEngineOptions& options() const;
  int num_threads() const;  // the resolved thread count
  // Bytes of the per-worker buffers the constructor allocates for this model and these
  // options (∝ max_samples × the widest layer; T does not matter), saturating. oneDNN's
  // packed weights and scratchpads come on top. The constructor refuses
  // (InsufficientMemoryError, core/memory.h) when they exceed the available memory.
  static std::uint64_t WorkspaceBytes(const models::ModelConfig& config, const RolloutEngineOptions& options);
  // Floating-point operations of the matmuls of one Rollout(): 2·in·out per layer, per
  // sample, integrator stage, basis and step (≈ 116 GFLOP at the paper's size).
  double MatmulFlops(int num_samples, int horizon) const;

 private:
  // One batched rollout, each row with its own α (the per-sample path of Rollout()).
  void DoRolloutPerSampleCoefficients(const StateArray& x0, std::span<const float> controls, int num_samples,
                                      int horizon, float dt, std::span<float> states,
                                      std::span<const double> coefficients) override;
  // Coefficients passed with the call override the set ones for that call only.
  void DoRollout(const StateArray& x0, std::span<const float> controls, int num_samples, int horizon, float dt,
                 std::span<float> states, std::span<const double> coefficients) override;

  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace terrafe::control
