#include "terrafe/control/rollout_engine.h"

#include <dlfcn.h>
#include <immintrin.h>
#include <sched.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <limits>
#include <oneapi/dnnl/dnnl.hpp>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "terrafe/core/memory.h"
#include "terrafe/core/rng.h"
#include "terrafe/core/thread_pool.h"
#include "terrafe/models/model_config.h"

#include "aligned_buffer.h"
#include "engine_threads.h"
#include "rollout_kernels.h"

namespace terrafe::control {
namespace {

using namespace detail;  // the engine's internal kernels, buffers and thread control
using dnnl::memory;
using DataType = memory::data_type;

constexpr int kOut = models::ModelConfig::kOutputDim;  // ds/dt (6)
constexpr int kSplitK = 4 * kIn;                        // the split-bf16 input layer's K

dnnl::algorithm EltwiseOf(models::Activation activation, float* alpha) {
  *alpha = 0.0f;
  switch (activation) {
    case models::Activation::kRelu:
      return dnnl::algorithm::eltwise_relu;
    case models::Activation::kTanh:
      return dnnl::algorithm::eltwise_tanh;
    case models::Activation::kSilu:
      *alpha = 1.0f;
      return dnnl::algorithm::eltwise_swish;  // x·σ(αx)
  }
  throw std::invalid_argument("NeuralRolloutEngine: unknown activation");
}

}  // namespace

// ---------------------------------------------------------------------------------------
bool RolloutEngineOptions::IsValid(std::string* error) const {
  auto fail = [&](const std::string& message) {
    if (error != nullptr) *error = message;
    return false;
  };
  if (num_threads < 0) return fail("num_threads must be >= 0 (0: all cores), got " + std::to_string(num_threads));
  if (max_samples < 1) return fail("max_samples must be >= 1, got " + std::to_string(max_samples));
  if (precision != Precision::kFp32 && precision != Precision::kBf16 && precision != Precision::kInt8) {
    return fail("precision is not fp32, bf16 or int8");
  }
  if (precision == Precision::kInt8) {
    std::string calibration_error;
    if (!int8_calibration.IsValid(&calibration_error)) return fail("int8_calibration: " + calibration_error);
  }
  if (threading != Threading::kPartitionSamples && threading != Threading::kOneDnnOpenMp) {
    return fail("threading is not a known mode");
  }
  return true;
}

bool Int8Calibration::IsValid(std::string* error) const {
  auto fail = [&](const std::string& message) {
    if (error != nullptr) *error = message;
    return false;
  };
  static constexpr const char* kNames[] = {"vx", "vy", "wz", "v_cmd", "w_cmd"};
  for (std::size_t i = 0; i < low.size(); ++i) {
    if (!std::isfinite(low[i]) || !std::isfinite(high[i]) || !(low[i] <= high[i])) {
      return fail(std::string("the box of ") + kNames[i] + " must be finite with low <= high, got [" +
                  std::to_string(low[i]) + ", " + std::to_string(high[i]) + "]");
    }
  }
  if (!(dt > 0.0f) || !std::isfinite(dt)) return fail("dt must be finite and > 0, got " + std::to_string(dt));
  if (samples < 1 || samples > 1 << 20) {
    return fail("samples must be in [1, 1048576], got " + std::to_string(samples));
  }
  return true;
}

std::string ToString(Precision precision) {
  switch (precision) {
    case Precision::kBf16:
      return "bf16";
    case Precision::kInt8:
      return "int8";
    case Precision::kFp32:
      break;
  }
  return "fp32";
}

Precision ParsePrecision(const std::string& name) {
  if (name == "fp32") return Precision::kFp32;
  if (name == "bf16") return Precision::kBf16;
  if (name == "int8") return Precision::kInt8;
  throw std::invalid_argument("unknown precision '" + name + "' (accepted: fp32, bf16, int8)");
}

bool CpuRunsBf16Natively() { return __builtin_cpu_supports("avx512bf16"); }

// ---------------------------------------------------------------------------------------
struct NeuralRolloutEngine::Impl {
  struct LayerShape {
    int in = 0;
    int out = 0;
    bool last = false;
  };

  // Weights of one layer of every basis, packed in the layout a primitive chose.
  struct PackedLayer {
    memory::desc desc;
    std::vector<memory> per_basis;
  };

  // Primitives, memory objects and argument lists of one worker for one row count.
  struct PrimitiveSet {
    int rows = 0;
    std::vector<dnnl::matmul> layers;
    // int8: [basis * L + layer] for layers >= 1 (the output scales are static, one set
    // per basis and layer: oneDNN 2.6 runs runtime scales on gemm:jit, ~1.35× slower).
    std::vector<dnnl::matmul> basis_layers;
    std::vector<std::string> impl;
    std::vector<memory> src;  // per layer (layer 0: `in`; stage 0 uses `in0` below)
    std::vector<memory> dst;  // per layer
    memory in0;
    memory scratchpad;
    AlignedBytes scratch_bytes;
    using Args = std::array<dnnl_exec_arg_t, 5>;
    std::vector<Args> first_stage_args;  // [basis]: layer 0 reading in0
    std::vector<Args> args;              // [basis * L + layer]
  };

  // Per-thread workspace (MuJoCo's mjData): buffers sized for `capacity` rows.
  struct Worker {
    int capacity = 0;
    dnnl::stream stream;
    AlignedBytes in0, in, tmp, split, act[2], kout, ksum, acc;
    std::vector<unsigned char> bad;  // [capacity]: the sample's input is not finite
    std::vector<PrimitiveSet> sets;  // by row count; a new count builds one (warm-up)
    std::exception_ptr error;
  };

  // What the workers are asked to do, published before waking them.
  struct Job {
    bool predict = false;
    const float* controls = nullptr;     // rollout [K][T][2] | predict commands [n][2]
    float* states = nullptr;             // rollout [K][T+1][6]
    const float* pred_states = nullptr;  // predict [n][6]
    float* pred_dx = nullptr;            // predict [n][6]
    int samples = 0;
    int horizon = 0;
    float dt = 0.0f;
    const float* sample_alpha = nullptr;  // [K][k]: each row's α (else active_alpha for all)
  };

  // A rollout job over K = samples sequences of T = horizon steps (α set by the caller).
  static Job RolloutJob(std::span<const float> controls, std::span<float> states, int samples, int horizon, float dt) {
    Job job;
    job.controls = controls.data();
    job.states = states.data();
    job.samples = samples;
    job.horizon = horizon;
    job.dt = dt;
    return job;
  }

  // An FE + Res runs as a plain FE of k + 1 bases, the residual first with coefficient 1
  // (models::ResidualAsBasis): the kernels never see the difference.
  Impl(const models::BasisSet& b, const RolloutEngineOptions& o)
      : bases(models::ResidualAsBasis(b)), options(o), fixed(b.has_residual() ? 1 : 0), residual(b.has_residual()) {}

  void Build();
  void BuildWorkers();
  PrimitiveSet& SetFor(Worker& worker, int rows);
  PrimitiveSet MakeSet(Worker& worker, int rows);
  const PackedLayer& PackedFor(int layer, const memory::desc& desc);
  void Run(const Job& job);
  void RunChunk(int w, const Job& job);
  void Forward(Worker& worker, PrimitiveSet& set, int basis, const float* k_prev, float coef);
  // begin: the first row's sample index (for job.sample_alpha).
  void Step(Worker& worker, PrimitiveSet& set, float dt, int begin = 0);
  void PoisonNonFinite(Worker& worker, int rows);
  std::pair<int, int> Chunk(int w, int samples) const;
  void CalibrateInt8();
  void QuantizeInt8();

  models::BasisSet bases;
  RolloutEngineOptions options;
  int fixed = 0;          // leading networks of coefficient 1 (the FE + Res residual), not the caller's α
  bool residual = false;  // the model is an FE + Res
  OmpControl omp;
  bool bf16 = false;
  bool int8 = false;
  bool avx512bf16 = false;
  int threads = 1;
  int num_workers = 1;
  int omp_threads_per_worker = 1;
  int num_stages = 4;
  int k = 1;
  std::vector<LayerShape> shapes;
  int max_width = 0;
  std::vector<float> alpha;  // [k]
  dnnl::engine engine;
  std::vector<std::vector<PackedLayer>> packed;  // [layer] -> layouts seen
  std::vector<std::vector<memory>> bias;         // [layer][basis], f32 {1, out}
  bool fused_input = false;                      // InputLayerAvx512 instead of oneDNN's layer 0
  bool amx_input = false;                        // layer 0 as a split-bf16 K = 32 AMX matmul
  std::vector<std::vector<float>> input_wt;      // [basis]: layer-0 W transposed, [8][width]
  std::vector<Worker> workers;
  // int8: act_scale[j][l] is the u8 step of hidden layer l's output of basis j (real =
  // step · u8); for layers l >= 1, the s8 weights [in][out], the bias divided by the
  // input step times the weight scale, and oneDNN's per-output-channel output scales.
  std::vector<std::vector<float>> act_scale;
  std::vector<float> act_inv_scale;  // [basis]: 1 / act_scale[j][0] (the input layer's quantisation)
  std::vector<std::vector<std::vector<std::int8_t>>> q_weight;  // [layer][basis]
  std::vector<std::vector<std::vector<float>>> q_bias;          // [layer][basis]
  std::vector<std::vector<std::vector<float>>> q_scale;         // [layer][basis]

  std::shared_ptr<ThreadPool> pool;  // options.thread_pool, or num_workers threads of its own; null for one worker
  const float* active_alpha = nullptr;  // this call's α: `alpha` or `call_alpha`
  std::vector<float> call_alpha;        // [k]: coefficients passed with a Rollout() call
  std::vector<float> sample_alpha;      // [K][k]: RolloutPerSampleCoefficients (grown on first use)
  Job job;
};

void NeuralRolloutEngine::Impl::Build() {
  std::string error;
  if (!options.IsValid(&error)) throw std::invalid_argument("RolloutEngineOptions: " + error);
  const models::ModelConfig& config = bases.config();
  k = bases.num_bases();
  if (config.kind == models::ModelKind::kNeuralOde && k != 1) {
    throw std::invalid_argument("NeuralRolloutEngine: a neural ODE has one basis, got " + std::to_string(k));
  }
  bf16 = options.precision == Precision::kBf16;
  int8 = options.precision == Precision::kInt8;
  avx512bf16 = CpuRunsBf16Natively();
  num_stages = config.integrator == models::Integrator::kEuler ? 1 : 4;
  // Until SetCoefficients: 1/k each (the mean of the bases, as ReferenceNeuralRollout),
  // so a forgotten call never rolls out a zero model. A neural ODE's one basis has weight 1.
  alpha.assign(static_cast<std::size_t>(k), 1.0f / static_cast<float>(k - fixed));
  call_alpha.assign(static_cast<std::size_t>(k), 0.0f);
  for (int j = 0; j < fixed; ++j) alpha[static_cast<std::size_t>(j)] = call_alpha[static_cast<std::size_t>(j)] = 1.0f;
  active_alpha = alpha.data();

  int in = kIn;
  for (int width : config.hidden) {
    shapes.push_back({in, width, false});
    max_width = std::max(max_width, width);
    in = width;
  }
  shapes.push_back({in, kOut, true});

  threads = options.num_threads > 0 ? options.num_threads : AvailableCores();
  if (options.threading == Threading::kPartitionSamples) {
    num_workers = std::min(threads, options.max_samples);
    omp_threads_per_worker = 1;
  } else {
    num_workers = 1;
    omp_threads_per_worker = threads;
  }

  if (int8) {
    if (config.activation != models::Activation::kRelu || shapes.size() < 2) {
      throw std::invalid_argument("NeuralRolloutEngine: int8 needs a ReLU model with hidden layers (u8 activations); "
                                  "this one uses " +
                                  models::ToString(config.activation) + " with " +
                                  std::to_string(shapes.size() - 1) + " hidden layer(s): use fp32 or bf16");
    }
    const bool vnni = !options.int8_pretend_no_vnni && __builtin_cpu_supports("avx512f") &&
                      __builtin_cpu_supports("avx512bw") && __builtin_cpu_supports("avx512vl") &&
                      __builtin_cpu_supports("avx512vnni");
    if (!vnni) {
      throw std::runtime_error(
          "NeuralRolloutEngine: int8 rollouts need a CPU with AVX-512 VNNI (avx512f, avx512bw, avx512vl, "
          "avx512_vnni: u8 x s8 dot products); this CPU lacks it: use fp32 or bf16");
    }
  }
  fused_input = options.fused_input_layer && shapes.size() > 1 && config.activation == models::Activation::kRelu &&
                __builtin_cpu_supports("avx512f") && (!bf16 || avx512bf16);
  amx_input = bf16 && avx512bf16 && options.amx_input_layer && shapes.size() > 1;
  if (amx_input) fused_input = false;
  for (int j = 0; fused_input && j < k; ++j) {
    const auto& w = bases.bases()[static_cast<std::size_t>(j)].layers[0].weight;  // [width, 8]
    std::vector<float> wt(static_cast<std::size_t>(kIn) * static_cast<std::size_t>(w.rows()));
    for (int o = 0; o < w.rows(); ++o) {
      for (int c = 0; c < kIn; ++c) wt[static_cast<std::size_t>(c * w.rows() + o)] = w(o, c);
    }
    input_wt.push_back(std::move(wt));
  }

  if (int8) {
    CalibrateInt8();
    QuantizeInt8();
  }
  engine = dnnl::engine(dnnl::engine::kind::cpu, 0);
  packed.resize(shapes.size());
  bias.resize(shapes.size());
  for (std::size_t l = 0; l < shapes.size(); ++l) {
    const memory::desc desc({1, shapes[l].out}, DataType::f32, memory::format_tag::ab);
    for (int j = 0; j < k; ++j) {
      const auto& b = bases.bases()[static_cast<std::size_t>(j)].layers[l].bias;
      float* data = int8 && l > 0 ? q_bias[l][static_cast<std::size_t>(j)].data() : const_cast<float*>(b.data());
      bias[l].emplace_back(desc, engine, data);
    }
  }
  BuildWorkers();
  // Build the primitives for the configured batch now, so that construction fails
  // (not the first rollout) when oneDNN offers only a reference implementation.
  for (int w = 0; w < num_workers; ++w) {
    const auto [begin, end] = Chunk(w, options.max_samples);
    if (end > begin) SetFor(workers[static_cast<std::size_t>(w)], end - begin);
  }

  // The workers' threads start once; each Rollout() is one fork-join over them.
  if (num_workers > 1) pool = options.thread_pool != nullptr ? options.thread_pool : std::make_shared<ThreadPool>(num_workers);
}

// The int8 activation steps, static and deterministic: the fp32 forward of every basis
// over Int8Calibration's box sample, every integrator stage (stage inputs x + c·k from the
// basis's own fp32 field, as in Step), the largest output of each hidden layer / 255.
void NeuralRolloutEngine::Impl::CalibrateInt8() {
  using models::RowMatrixXf;
  const Int8Calibration& c = options.int8_calibration;
  const int n = c.samples;
  const auto L = static_cast<int>(shapes.size());
  RowMatrixXf x0 = RowMatrixXf::Zero(n, kIn);
  Rng rng(c.seed);
  for (int r = 0; r < n; ++r) {
    for (int i = 0; i < 5; ++i) {
      x0(r, 3 + i) = static_cast<float>(rng.Uniform(c.low[static_cast<std::size_t>(i)], c.high[static_cast<std::size_t>(i)]));
    }
  }
  const float stage_coef[4] = {0.0f, 0.5f * c.dt, 0.5f * c.dt, c.dt};
  act_scale.assign(static_cast<std::size_t>(k), std::vector<float>(static_cast<std::size_t>(L - 1), 0.0f));
  act_inv_scale.assign(static_cast<std::size_t>(k), 1.0f);
  for (int j = 0; j < k; ++j) {
    const auto& net = bases.bases()[static_cast<std::size_t>(j)];
    std::vector<float>& largest = act_scale[static_cast<std::size_t>(j)];
    RowMatrixXf field;
    for (int stage = 0; stage < num_stages; ++stage) {
      RowMatrixXf h = x0;
      if (stage > 0) h.leftCols(kOut) += stage_coef[stage] * field;
      for (int l = 0; l < L; ++l) {
        const auto& layer = net.layers[static_cast<std::size_t>(l)];
        RowMatrixXf z = h * layer.weight.transpose();
        z.rowwise() += layer.bias.transpose();
        if (l + 1 < L) {
          z = z.cwiseMax(0.0f);
          largest[static_cast<std::size_t>(l)] = std::max(largest[static_cast<std::size_t>(l)], z.maxCoeff());
        }
        h = std::move(z);
      }
      field = std::move(h);
    }
    // A layer that never fires gets step 1 (its u8 outputs are 0 whatever the step).
    for (float& v : largest) v = v > 0.0f && std::isfinite(v) ? v / 255.0f : 1.0f;
    act_inv_scale[static_cast<std::size_t>(j)] = 1.0f / largest[0];
  }
}

// s8 weights per output channel (step max_c |W[o][c]| / 127, round to nearest), and
// oneDNN's dst = scale[o] · (acc + bias[o]) with acc = Σ u8 · s8: real pre-activation
// a = s_in · sw[o] · acc + b[o], so scale[o] = s_in · sw[o] / s_out (s_out = 1 for the
// fp32 last layer) and bias[o] = b[o] / (s_in · sw[o]); ReLU commutes with the positive
// scale.
void NeuralRolloutEngine::Impl::QuantizeInt8() {
  const std::size_t L = shapes.size();
  q_weight.assign(L, {});
  q_bias.assign(L, {});
  q_scale.assign(L, {});
  for (std::size_t l = 1; l < L; ++l) {
    const LayerShape& shape = shapes[l];
    for (int j = 0; j < k; ++j) {
      const auto& layer = bases.bases()[static_cast<std::size_t>(j)].layers[l];
      const float s_in = act_scale[static_cast<std::size_t>(j)][l - 1];
      const float s_out = shape.last ? 1.0f : act_scale[static_cast<std::size_t>(j)][l];
      std::vector<std::int8_t> w(static_cast<std::size_t>(shape.in) * static_cast<std::size_t>(shape.out));
      std::vector<float> b(static_cast<std::size_t>(shape.out)), scale(static_cast<std::size_t>(shape.out));
      for (int o = 0; o < shape.out; ++o) {
        const float largest = layer.weight.row(o).cwiseAbs().maxCoeff();
        const float sw = largest > 0.0f ? largest / 127.0f : 1.0f;
        for (int i = 0; i < shape.in; ++i) {
          const float q = std::nearbyint(layer.weight(o, i) / sw);
          w[static_cast<std::size_t>(i) * static_cast<std::size_t>(shape.out) + static_cast<std::size_t>(o)] =
              static_cast<std::int8_t>(std::clamp(q, -127.0f, 127.0f));
        }
        b[static_cast<std::size_t>(o)] = layer.bias[o] / (s_in * sw);
        scale[static_cast<std::size_t>(o)] = s_in * sw / s_out;
      }
      q_weight[l].push_back(std::move(w));
      q_bias[l].push_back(std::move(b));
      q_scale[l].push_back(std::move(scale));
    }
  }
}

namespace {
// The bytes BuildWorkers allocates per worker for `capacity` rows (keep the two in step).
// Bytes of one hidden activation in the worker buffers act[0], act[1].
std::size_t ActivationBytes(Precision precision) {
  return precision == Precision::kFp32   ? sizeof(float)
         : precision == Precision::kBf16 ? sizeof(std::uint16_t)
                                         : sizeof(std::uint8_t);
}

std::uint64_t WorkerBufferBytes(std::uint64_t rows, std::uint64_t first_width, std::uint64_t max_width,
                                Precision precision, bool amx_input) {
  const bool has_tmp = precision != Precision::kFp32;  // the fp32 layer-0 output before bf16/u8 conversion
  const std::uint64_t act_bytes = ActivationBytes(precision);
  const std::uint64_t sizes[] = {
      AlignedSize(SaturatingProduct({rows, kIn, sizeof(float)})),                           // in0
      AlignedSize(SaturatingProduct({rows, kIn, sizeof(float)})),                           // in
      AlignedSize(has_tmp ? SaturatingProduct({rows, first_width, sizeof(float)}) : 0),     // tmp
      AlignedSize(amx_input ? SaturatingProduct({rows + 1, kSplitK, sizeof(std::uint16_t)}) : 0),  // split
      AlignedSize(SaturatingProduct({rows, max_width, act_bytes})),                         // act[0]
      AlignedSize(SaturatingProduct({rows, max_width, act_bytes})),                         // act[1]
      AlignedSize(SaturatingProduct({rows, kOut, sizeof(float)})),                          // kout
      AlignedSize(SaturatingProduct({rows, kOut, sizeof(float)})),                          // ksum
      AlignedSize(SaturatingProduct({rows, kOut, sizeof(float)})),                          // acc
      rows,                                                                                 // bad
  };
  std::uint64_t total = 0;
  for (std::uint64_t size : sizes) total = SaturatingSum(total, size);
  return total;
}
}  // namespace

void NeuralRolloutEngine::Impl::BuildWorkers() {
  const int capacity = (options.max_samples + num_workers - 1) / num_workers;
  const int first_width = shapes[0].out;
  RequireMemory(SaturatingProduct({static_cast<std::uint64_t>(num_workers),
                                   WorkerBufferBytes(static_cast<std::uint64_t>(capacity),
                                                     static_cast<std::uint64_t>(first_width),
                                                     static_cast<std::uint64_t>(max_width), options.precision,
                                                     amx_input)}),
                "the rollout engine's workspace",
                "K = " + std::to_string(options.max_samples) + " samples over " + std::to_string(num_workers) +
                    " worker(s)");
  const std::size_t act_bytes = ActivationBytes(options.precision);
  const auto rows = static_cast<std::size_t>(capacity);
  workers.resize(static_cast<std::size_t>(num_workers));
  for (Worker& worker : workers) {
    worker.capacity = capacity;
    worker.stream = dnnl::stream(engine);
    worker.in0 = AllocateAligned(rows * kIn * sizeof(float));
    worker.in = AllocateAligned(rows * kIn * sizeof(float));
    worker.tmp = AllocateAligned(bf16 || int8 ? rows * static_cast<std::size_t>(shapes[0].out) * sizeof(float) : 0);
    worker.split = AllocateAligned(amx_input ? (rows + 1) * kSplitK * sizeof(std::uint16_t) : 0);
    for (auto& a : worker.act) a = AllocateAligned(rows * static_cast<std::size_t>(max_width) * act_bytes);
    worker.kout = AllocateAligned(rows * kOut * sizeof(float));
    worker.ksum = AllocateAligned(rows * kOut * sizeof(float));
    worker.acc = AllocateAligned(rows * kOut * sizeof(float));
    worker.bad.assign(rows, 0);
    worker.sets.reserve(8);
  }
}

std::pair<int, int> NeuralRolloutEngine::Impl::Chunk(int w, int samples) const {
  const int base = samples / num_workers;
  const int extra = samples % num_workers;
  const int begin = w * base + std::min(w, extra);
  return {begin, begin + base + (w < extra ? 1 : 0)};
}

const NeuralRolloutEngine::Impl::PackedLayer& NeuralRolloutEngine::Impl::PackedFor(int layer,
                                                                                   const memory::desc& desc) {
  auto& layouts = packed[static_cast<std::size_t>(layer)];
  for (const PackedLayer& p : layouts) {
    if (p.desc == desc) return p;
  }
  const LayerShape& shape = shapes[static_cast<std::size_t>(layer)];
  PackedLayer p;
  p.desc = desc;
  dnnl::stream stream(engine);
  // BasisSet stores W as [out, in] row-major: the matmul's {in, out} weights in "ba".
  const memory::desc plain({shape.in, shape.out}, DataType::f32, memory::format_tag::ba);
  const bool split = layer == 0 && amx_input;
  const memory::desc split_plain({kSplitK, shape.out}, DataType::f32, memory::format_tag::ab);
  std::vector<float> stacked;
  const bool quantized = int8 && layer > 0;
  const memory::desc q_plain({shape.in, shape.out}, DataType::s8, memory::format_tag::ab);
  for (int j = 0; j < k; ++j) {
    const auto& w = bases.bases()[static_cast<std::size_t>(j)].layers[static_cast<std::size_t>(layer)].weight;
    memory source(plain, engine, const_cast<float*>(w.data()));
    if (quantized) {
      source = memory(q_plain, engine,
                      q_weight[static_cast<std::size_t>(layer)][static_cast<std::size_t>(j)].data());
    } else if (split) {
      // [W_hi; W_hi; W_lo; W_lo] (rows of {in, out}), each part exact in bf16.
      stacked.assign(static_cast<std::size_t>(kSplitK) * shape.out, 0.0f);
      for (int c = 0; c < kIn; ++c) {
        for (int o = 0; o < shape.out; ++o) {
          const float hi = RoundToBf16(w(o, c)), lo = RoundToBf16(w(o, c) - hi);
          for (int part = 0; part < 4; ++part) {
            stacked[static_cast<std::size_t>((part * kIn + c) * shape.out + o)] = part < 2 ? hi : lo;
          }
        }
      }
      source = memory(split_plain, engine, stacked.data());
    }
    memory target(desc, engine);
    dnnl::reorder(source, target).execute(stream, source, target);
    stream.wait();  // `stacked` is reused by the next basis
    p.per_basis.push_back(target);
  }
  layouts.push_back(std::move(p));
  return layouts.back();
}

NeuralRolloutEngine::Impl::PrimitiveSet NeuralRolloutEngine::Impl::MakeSet(Worker& worker, int rows) {
  ScopedOmpThreads scoped(omp, omp_threads_per_worker);
  PrimitiveSet set;
  set.rows = rows;
  const DataType act = bf16 ? DataType::bf16 : DataType::f32;
  const auto L = static_cast<int>(shapes.size());
  std::size_t scratch = 0;
  std::vector<dnnl::matmul::primitive_desc> pds;
  if (int8) set.basis_layers.resize(static_cast<std::size_t>(k) * static_cast<std::size_t>(L));
  for (int l = 0; l < L; ++l) {
    const LayerShape& shape = shapes[static_cast<std::size_t>(l)];
    if (int8 && l > 0) {
      // u8 (the previous ReLU's output) × s8 → s32, then per-channel output scale,
      // bias (pre-divided by the scales), ReLU; u8 out (saturating) or fp32 for the last.
      const memory::desc src({rows, shape.in}, DataType::u8, memory::format_tag::ab);
      const memory::desc wei({shape.in, shape.out}, DataType::s8, memory::format_tag::any);
      const memory::desc bia({1, shape.out}, DataType::f32, memory::format_tag::ab);
      const memory::desc dst({rows, shape.out}, shape.last ? DataType::f32 : DataType::u8, memory::format_tag::ab);
      dnnl::post_ops post;
      if (!shape.last) post.append_eltwise(1.0f, dnnl::algorithm::eltwise_relu, 0.0f, 0.0f);
      for (int j = 0; j < k; ++j) {
        dnnl::primitive_attr attr;
        attr.set_post_ops(post);
        attr.set_scratchpad_mode(dnnl::scratchpad_mode::user);
        attr.set_output_scales(1 << 1, q_scale[static_cast<std::size_t>(l)][static_cast<std::size_t>(j)]);
        dnnl::matmul::primitive_desc pd(dnnl::matmul::desc(src, wei, bia, dst), attr, engine);
        const std::string impl = pd.impl_info_str();
        if (impl.find("ref") != std::string::npos ||
            (impl.find("vnni") == std::string::npos && impl.find("amx") == std::string::npos)) {
          throw std::runtime_error("NeuralRolloutEngine: oneDNN offers no AVX-512 VNNI or AMX kernel ('" + impl +
                                   "') for the int8 layer " + std::to_string(l) + " [" + std::to_string(rows) + "," +
                                   std::to_string(shape.in) + "]x[" + std::to_string(shape.in) + "," +
                                   std::to_string(shape.out) + "]: use fp32 or bf16");
        }
        scratch = std::max(scratch, pd.scratchpad_desc().get_size());
        set.basis_layers[static_cast<std::size_t>(j * L + l)] = dnnl::matmul(pd);
        if (j == 0) {
          set.impl.push_back(impl);
          set.layers.push_back(set.basis_layers[static_cast<std::size_t>(l)]);
          pds.push_back(pd);
        }
      }
      continue;
    }
    // Layer 0 (K = 8) stays fp32: no AMX gain at K = 8 and the state input keeps full
    // precision; in bf16 mode its output is converted for the AMX layers that follow.
    // With amx_input, layer 0 is the split-bf16 K = 32 product, bf16 in and out.
    const bool split = l == 0 && amx_input;
    const DataType src_type = l == 0 && !split ? DataType::f32 : act;
    const DataType dst_type = shape.last ? DataType::f32 : (l == 0 && !split ? DataType::f32 : act);
    const int in_dim = split ? kSplitK : shape.in;
    const memory::desc src({rows, in_dim}, src_type, memory::format_tag::ab);
    const memory::desc wei({in_dim, shape.out}, src_type, memory::format_tag::any);
    const memory::desc bia({1, shape.out}, DataType::f32, memory::format_tag::ab);
    const memory::desc dst({rows, shape.out}, dst_type, memory::format_tag::ab);
    dnnl::post_ops post;
    if (!shape.last) {
      float a = 0.0f;
      const dnnl::algorithm algo = EltwiseOf(bases.config().activation, &a);
      post.append_eltwise(1.0f, algo, a, 0.0f);
    }
    dnnl::primitive_attr attr;
    attr.set_post_ops(post);
    attr.set_scratchpad_mode(dnnl::scratchpad_mode::user);
    dnnl::matmul::primitive_desc pd(dnnl::matmul::desc(src, wei, bia, dst), attr, engine);
    const std::string impl = pd.impl_info_str();
    if (impl.find("ref") != std::string::npos) {
      throw std::runtime_error("NeuralRolloutEngine: oneDNN offers only a reference implementation ('" + impl +
                               "') for layer " + std::to_string(l) + " [" + std::to_string(rows) + "," +
                               std::to_string(shape.in) + "]x[" + std::to_string(shape.in) + "," +
                               std::to_string(shape.out) + "] in " + ToString(options.precision));
    }
    scratch = std::max(scratch, pd.scratchpad_desc().get_size());
    set.impl.push_back(impl);
    set.layers.emplace_back(pd);
    pds.push_back(pd);
  }
  set.scratch_bytes = AllocateAligned(scratch);
  set.scratchpad = memory(
      memory::desc({static_cast<memory::dim>(std::max<std::size_t>(scratch, 1))}, DataType::u8, memory::format_tag::a),
      engine, set.scratch_bytes.get());

  // Memory objects over the worker's buffers; layer l reads what layer l-1 wrote.
  for (int l = 0; l < L; ++l) {
    const auto& pd = pds[static_cast<std::size_t>(l)];
    const LayerShape& shape = shapes[static_cast<std::size_t>(l)];
    void* src_ptr = l == 0 ? (amx_input ? static_cast<void*>(worker.split.get()) : static_cast<void*>(worker.in.get()))
                           : static_cast<void*>(worker.act[(l - 1) % 2].get());
    void* dst_ptr = shape.last ? static_cast<void*>(worker.kout.get())
                               : (l == 0 && (bf16 || int8) && !amx_input ? static_cast<void*>(worker.tmp.get())
                                                               : static_cast<void*>(worker.act[l % 2].get()));
    set.src.emplace_back(pd.src_desc(), engine, src_ptr);
    set.dst.emplace_back(pd.dst_desc(), engine, dst_ptr);
  }
  set.in0 = memory(pds[0].src_desc(), engine, amx_input ? worker.split.get() : worker.in0.get());

  for (int j = 0; j < k; ++j) {
    for (int l = 0; l < L; ++l) {
      const PackedLayer& weights = PackedFor(l, pds[static_cast<std::size_t>(l)].weights_desc());
      PrimitiveSet::Args args = {{{DNNL_ARG_SRC, set.src[static_cast<std::size_t>(l)].get()},
                                  {DNNL_ARG_WEIGHTS, weights.per_basis[static_cast<std::size_t>(j)].get()},
                                  {DNNL_ARG_BIAS, bias[static_cast<std::size_t>(l)][static_cast<std::size_t>(j)].get()},
                                  {DNNL_ARG_DST, set.dst[static_cast<std::size_t>(l)].get()},
                                  {DNNL_ARG_SCRATCHPAD, set.scratchpad.get()}}};
      set.args.push_back(args);
      if (l == 0) {
        args[0].memory = set.in0.get();
        set.first_stage_args.push_back(args);
      }
    }
  }
  return set;
}

NeuralRolloutEngine::Impl::PrimitiveSet& NeuralRolloutEngine::Impl::SetFor(Worker& worker, int rows) {
  for (PrimitiveSet& set : worker.sets) {
    if (set.rows == rows) return set;
  }
  worker.sets.push_back(MakeSet(worker, rows));
  return worker.sets.back();
}

namespace {

void Execute(const dnnl::matmul& primitive, const dnnl::stream& stream, const dnnl_exec_arg_t* args) {
  // The C entry point with a prebuilt argument array: the C++ execute() would build an
  // std::unordered_map per call.
  const dnnl_status_t status = dnnl_primitive_execute(primitive.get(), stream.get(), 5, args);
  if (status != dnnl_success) {
    throw std::runtime_error("NeuralRolloutEngine: oneDNN matmul failed with status " + std::to_string(status));
  }
}

}  // namespace

// One MLP forward of basis j on the stage input in0 + coef * k (k == nullptr: in0) -> kout.
void NeuralRolloutEngine::Impl::Forward(Worker& worker, PrimitiveSet& set, int basis, const float* k_prev, float coef) {
  const auto L = static_cast<std::size_t>(shapes.size());
  const auto j = static_cast<std::size_t>(basis);
  const int rows = set.rows;
  const float* in0 = reinterpret_cast<const float*>(worker.in0.get());
  float* in = reinterpret_cast<float*>(worker.in.get());
  if (k_prev != nullptr) {
    for (int r = 0; r < rows; ++r) {
      const float* x = in0 + r * kIn;
      const float* d = k_prev + r * kOut;
      float* y = in + r * kIn;
      for (int m = 0; m < kOut; ++m) y[m] = x[m] + coef * d[m];
      y[6] = x[6];
      y[7] = x[7];
    }
  }
  if (amx_input) {
    SplitBf16Rows(k_prev == nullptr ? in0 : in, rows, reinterpret_cast<std::uint16_t*>(worker.split.get()));
    Execute(set.layers[0], worker.stream, set.args[j * L].data());
  } else if (fused_input) {
    const float* x = k_prev == nullptr ? in0 : in;
    const float* b = bases.bases()[j].layers[0].bias.data();
    if (int8) {
      InputLayerU8Avx512(x, rows, input_wt[j].data(), b, shapes[0].out, act_inv_scale[j],
                         reinterpret_cast<std::uint8_t*>(worker.act[0].get()));
    } else if (bf16) {
      InputLayerAvx512<true>(x, rows, input_wt[j].data(), b, shapes[0].out, worker.act[0].get());
    } else {
      InputLayerAvx512<false>(x, rows, input_wt[j].data(), b, shapes[0].out, worker.act[0].get());
    }
  } else {
    Execute(set.layers[0], worker.stream, k_prev == nullptr ? set.first_stage_args[j].data() : set.args[j * L].data());
    if (bf16 && L > 1) {
      ToBf16(reinterpret_cast<const float*>(worker.tmp.get()), reinterpret_cast<std::uint16_t*>(worker.act[0].get()),
             static_cast<std::size_t>(rows) * static_cast<std::size_t>(shapes[0].out), avx512bf16);
    }
    if (int8) {
      QuantizeU8(reinterpret_cast<const float*>(worker.tmp.get()), reinterpret_cast<std::uint8_t*>(worker.act[0].get()),
                 static_cast<std::size_t>(rows) * static_cast<std::size_t>(shapes[0].out), act_inv_scale[j]);
    }
  }
  // int8: each basis has its own primitives (static output scales); otherwise one per layer.
  for (std::size_t l = 1; l < L; ++l) {
    Execute(int8 ? set.basis_layers[j * L + l] : set.layers[l], worker.stream, set.args[j * L + l].data());
  }
}

// acc = Σ_j α_j G_j for the model-frame inputs already in in0 (one integrator step).
void NeuralRolloutEngine::Impl::Step(Worker& worker, PrimitiveSet& set, float dt, int begin) {
  const int n = set.rows * kOut;
  float* kout = reinterpret_cast<float*>(worker.kout.get());
  float* ksum = reinterpret_cast<float*>(worker.ksum.get());
  float* acc = reinterpret_cast<float*>(worker.acc.get());
  std::fill(acc, acc + n, 0.0f);
  const float half = 0.5f * dt;
  // acc += w · v (v2: + v2) with w = α_j dt (Euler) or α_j dt / 6 (RK4): one α for every
  // row, or each row's own (job.sample_alpha, rows from `begin`).
  const float* rows_alpha = job.sample_alpha;
  const auto weight = [&](float a) { return num_stages == 1 ? a * dt : a * dt / 6.0f; };
  const auto accumulate = [&](int j, const float* v, const float* v2) {
    if (rows_alpha == nullptr) {
      const float w = weight(active_alpha[j]);
      if (v2 == nullptr) {
        for (int i = 0; i < n; ++i) acc[i] += w * v[i];
      } else {
        for (int i = 0; i < n; ++i) acc[i] += w * (v[i] + v2[i]);
      }
      return;
    }
    for (int r = 0; r < set.rows; ++r) {
      const float w = weight(rows_alpha[static_cast<std::ptrdiff_t>(begin + r) * k + j]);
      for (int m = r * kOut; m < (r + 1) * kOut; ++m) acc[m] += w * (v2 == nullptr ? v[m] : v[m] + v2[m]);
    }
  };
  for (int j = 0; j < k; ++j) {
    if (num_stages == 1) {
      Forward(worker, set, j, nullptr, 0.0f);
      accumulate(j, kout, nullptr);
      continue;
    }
    // RK4 with u held: k1 = f(x), k2 = f(x + dt/2 k1), k3 = f(x + dt/2 k2), k4 = f(x + dt k3),
    // G = dt/6 (k1 + 2 k2 + 2 k3 + k4); the field sees the full 6-state of each stage.
    // The next stage reads kout (as its k_prev) before the forward overwrites it.
    Forward(worker, set, j, nullptr, 0.0f);
    std::copy(kout, kout + n, ksum);
    for (int s = 1; s < 4; ++s) {
      Forward(worker, set, j, kout, s < 3 ? half : dt);
      if (s < 3) {
        for (int i = 0; i < n; ++i) ksum[i] += 2.0f * kout[i];
      }
    }
    accumulate(j, ksum, kout);
  }
}

// oneDNN's ReLU maps NaN to 0, which would launder a non-finite input into a finite
// prediction: a sample whose input is not finite gets a NaN increment instead, so that
// MPPI sees it (and the pose becomes NaN too).
void NeuralRolloutEngine::Impl::PoisonNonFinite(Worker& worker, int rows) {
  float* acc = reinterpret_cast<float*>(worker.acc.get());
  for (int r = 0; r < rows; ++r) {
    if (worker.bad[static_cast<std::size_t>(r)] != 0) {
      std::fill(acc + r * kOut, acc + (r + 1) * kOut, std::numeric_limits<float>::quiet_NaN());
    }
  }
}

void NeuralRolloutEngine::Impl::RunChunk(int w, const Job& task) {
  Worker& worker = workers[static_cast<std::size_t>(w)];
  try {
    const auto [begin, end] = Chunk(w, task.samples);
    if (end <= begin) return;
    PrimitiveSet& set = SetFor(worker, end - begin);
    const int rows = end - begin;
    float* in0 = reinterpret_cast<float*>(worker.in0.get());
    const float* acc = reinterpret_cast<const float*>(worker.acc.get());
    if (task.predict) {
      for (int r = 0; r < rows; ++r) {
        const float* s = task.pred_states + static_cast<std::ptrdiff_t>(begin + r) * kOut;
        const float* u = task.controls + static_cast<std::ptrdiff_t>(begin + r) * 2;
        worker.bad[static_cast<std::size_t>(r)] = !FillModelInput(s, u, in0 + r * kIn);
      }
      Step(worker, set, task.dt);
      PoisonNonFinite(worker, rows);
      std::copy(acc, acc + static_cast<std::ptrdiff_t>(rows) * kOut,
                task.pred_dx + static_cast<std::ptrdiff_t>(begin) * kOut);
      return;
    }
    const int T = task.horizon;
    for (int t = 0; t < T; ++t) {
      for (int r = 0; r < rows; ++r) {
        const float* s = task.states + (static_cast<std::ptrdiff_t>(begin + r) * (T + 1) + t) * kOut;
        const float* u = task.controls + (static_cast<std::ptrdiff_t>(begin + r) * T + t) * 2;
        worker.bad[static_cast<std::size_t>(r)] = !FillModelInput(s, u, in0 + r * kIn);
      }
      Step(worker, set, task.dt, begin);
      PoisonNonFinite(worker, rows);
      // Compose the model-frame increment onto the world-frame state (DESIGN.md):
      // pose_{t+1} = pose_t ⊕ (dx_b, dy_b, dpsi); v_{t+1} = R(dpsi)^T (v_t + dv); wz += dwz.
      for (int r = 0; r < rows; ++r) {
        const float* x = task.states + (static_cast<std::ptrdiff_t>(begin + r) * (T + 1) + t) * kOut;
        float* y = const_cast<float*>(x) + kOut;
        const float* d = acc + r * kOut;
        const float c = std::cos(x[2]), s = std::sin(x[2]);
        const float cd = std::cos(d[2]), sd = std::sin(d[2]);
        const float vx = x[3] + d[3], vy = x[4] + d[4];
        y[0] = x[0] + c * d[0] - s * d[1];
        y[1] = x[1] + s * d[0] + c * d[1];
        y[2] = x[2] + d[2];
        y[3] = cd * vx + sd * vy;
        y[4] = -sd * vx + cd * vy;
        y[5] = x[5] + d[5];
      }
    }
  } catch (...) {
    worker.error = std::current_exception();
  }
}

void NeuralRolloutEngine::Impl::Run(const Job& task) {
  // New row counts build their primitives here, on the calling thread (warm-up).
  for (int w = 0; w < num_workers; ++w) {
    const auto [begin, end] = Chunk(w, task.samples);
    if (end > begin) SetFor(workers[static_cast<std::size_t>(w)], end - begin);
  }
  job = task;
  if (pool == nullptr) {
    ScopedOmpThreads scoped(omp, omp_threads_per_worker);
    RunChunk(0, job);
  } else {
    pool->ParallelFor(num_workers, [this](int w) {
      // oneDNN splits each primitive over the OpenMP threads of the thread that runs it.
      ScopedOmpThreads scoped(omp, omp_threads_per_worker);
      RunChunk(w, job);
    });
  }
  for (Worker& worker : workers) {
    if (worker.error) {
      std::exception_ptr error = worker.error;
      worker.error = nullptr;
      std::rethrow_exception(error);
    }
  }
}

// ---------------------------------------------------------------------------------------
NeuralRolloutEngine::NeuralRolloutEngine(const models::BasisSet& bases, const RolloutEngineOptions& options)
    : impl_(std::make_unique<Impl>(bases, options)) {
  impl_->Build();
}

NeuralRolloutEngine::~NeuralRolloutEngine() = default;

std::string NeuralRolloutEngine::name() const {
  const auto& config = impl_->bases.config();
  return (config.kind == models::ModelKind::kNeuralOde ? "node" : impl_->residual ? "fe-res" : "fe") +
         std::string("-engine(k=") + std::to_string(impl_->k - impl_->fixed) + ", " +
         ToString(impl_->options.precision) + ")";
}

void NeuralRolloutEngine::SetCoefficients(std::span<const double> coefficients) {
  if (impl_->bases.config().kind == models::ModelKind::kNeuralOde) return;
  if (static_cast<int>(coefficients.size()) != impl_->k - impl_->fixed) {
    throw std::invalid_argument("NeuralRolloutEngine::SetCoefficients: expected " +
                                std::to_string(impl_->k - impl_->fixed) +
                                " coefficients, got " + std::to_string(coefficients.size()));
  }
  for (std::size_t j = 0; j < coefficients.size(); ++j) {
    if (!std::isfinite(coefficients[j])) {
      throw std::invalid_argument("NeuralRolloutEngine::SetCoefficients: coefficient " + std::to_string(j) +
                                  " is not finite");
    }
  }
  for (std::size_t j = 0; j < coefficients.size(); ++j) {
    impl_->alpha[j + static_cast<std::size_t>(impl_->fixed)] = static_cast<float>(coefficients[j]);
  }
}

int NeuralRolloutEngine::max_samples() const { return impl_->options.max_samples; }

int NeuralRolloutEngine::num_coefficients() const {
  return impl_->bases.config().kind == models::ModelKind::kNeuralOde ? 0 : impl_->k - impl_->fixed;
}

void NeuralRolloutEngine::DoRollout(const StateArray& /*x0*/, std::span<const float> controls, int num_samples,
                                    int horizon, float dt, std::span<float> states,
                                    std::span<const double> coefficients) {
  // RolloutModel::Rollout checked the arguments and wrote x0 into states[k][0].
  struct UseCoefficients {  // this call's α, back to the set ones on any exit
    Impl& impl;
    ~UseCoefficients() { impl.active_alpha = impl.alpha.data(); }
  } use{*impl_};
  if (!coefficients.empty()) {
    for (std::size_t j = 0; j < coefficients.size(); ++j) {
      impl_->call_alpha[j + static_cast<std::size_t>(impl_->fixed)] = static_cast<float>(coefficients[j]);
    }
    impl_->active_alpha = impl_->call_alpha.data();
  }
  Impl::Job task = Impl::RolloutJob(controls, states, num_samples, horizon, dt);
  impl_->Run(task);
}

void NeuralRolloutEngine::DoRolloutPerSampleCoefficients(const StateArray& /*x0*/, std::span<const float> controls,
                                                         int num_samples, int horizon, float dt,
                                                         std::span<float> states,
                                                         std::span<const double> coefficients) {
  // RolloutModel checked the arguments (K*k finite values, K <= max_samples) and wrote x0.
  // Sized by the first call for this many samples (warm-up), not at construction: the
  // engine's memory check (WorkspaceBytes) comes first.
  // FE + Res: each row [1, α_1..k] (the residual first).
  const auto k = static_cast<std::size_t>(impl_->k), fixed = static_cast<std::size_t>(impl_->fixed);
  const std::size_t rows = coefficients.size() / (k - fixed);
  if (impl_->sample_alpha.size() < rows * k) impl_->sample_alpha.resize(rows * k);
  for (std::size_t r = 0; r < rows; ++r) {
    for (std::size_t j = 0; j < fixed; ++j) impl_->sample_alpha[r * k + j] = 1.0f;
    for (std::size_t j = fixed; j < k; ++j) {
      impl_->sample_alpha[r * k + j] = static_cast<float>(coefficients[r * (k - fixed) + j - fixed]);
    }
  }
  Impl::Job task = Impl::RolloutJob(controls, states, num_samples, horizon, dt);
  task.sample_alpha = impl_->sample_alpha.data();
  impl_->Run(task);
}

void NeuralRolloutEngine::PredictIncrements(std::span<const float> states, std::span<const float> commands, int n,
                                            float dt, std::span<float> dx) {
  const int max = impl_->options.max_samples;
  if (n < 1 || n > max) {
    throw std::invalid_argument("NeuralRolloutEngine::PredictIncrements: n must be in [1, " + std::to_string(max) +
                                "], got " + std::to_string(n));
  }
  if (!(dt > 0.0f) || !std::isfinite(dt)) {
    throw std::invalid_argument("NeuralRolloutEngine::PredictIncrements: dt must be finite and > 0");
  }
  const auto N = static_cast<std::size_t>(n);
  if (states.size() != N * kStateDim || commands.size() != N * kCommandDim || dx.size() != N * kStateDim) {
    throw std::invalid_argument(
        "NeuralRolloutEngine::PredictIncrements: expected states [n][6], commands [n][2] "
        "and dx [n][6] for n = " +
        std::to_string(n));
  }
  Impl::Job task;
  task.predict = true;
  task.controls = commands.data();
  task.pred_states = states.data();
  task.pred_dx = dx.data();
  task.samples = n;
  task.dt = dt;
  impl_->Run(task);
}

std::string NeuralRolloutEngine::implementation_info() const {
  // Every layer's implementation(s) over all workers and row counts built so far.
  std::string info;
  for (std::size_t l = 0; l < impl_->shapes.size(); ++l) {
    std::vector<std::string> seen;
    for (const Impl::Worker& worker : impl_->workers) {
      for (const Impl::PrimitiveSet& set : worker.sets) {
        if (std::find(seen.begin(), seen.end(), set.impl[l]) == seen.end()) seen.push_back(set.impl[l]);
      }
    }
    const auto& shape = impl_->shapes[l];
    info += (l == 0 ? "" : "; ") + std::string("layer") + std::to_string(l) + " [" + std::to_string(shape.in) + "x" +
            std::to_string(shape.out) + "]:";
    if (l == 0 && impl_->fused_input) {
      info += impl_->int8 ? " terrafe:avx512_fused_u8" : " terrafe:avx512_fused";
      continue;
    }
    if (l == 0 && impl_->amx_input) info += " split-bf16 K=32";
    for (const std::string& impl : seen) info += " " + impl;
  }
  return info;
}

int NeuralRolloutEngine::num_bases() const { return impl_->k - impl_->fixed; }
const RolloutEngineOptions& NeuralRolloutEngine::options() const { return impl_->options; }
int NeuralRolloutEngine::num_threads() const { return impl_->threads; }

std::uint64_t NeuralRolloutEngine::WorkspaceBytes(const models::ModelConfig& config,
                                                  const RolloutEngineOptions& options) {
  // The same resolution as Build(): workers, rows per worker, the bf16 and AMX buffers.
  const int threads = options.num_threads > 0 ? options.num_threads : AvailableCores();
  const int workers =
      options.threading == Threading::kPartitionSamples ? std::max(1, std::min(threads, options.max_samples)) : 1;
  const int capacity = (std::max(options.max_samples, 0) + workers - 1) / workers;
  const bool bf16 = options.precision == Precision::kBf16;
  const bool amx_input =
      bf16 && __builtin_cpu_supports("avx512bf16") && options.amx_input_layer && !config.hidden.empty();
  int max_width = 0;
  for (int width : config.hidden) max_width = std::max(max_width, width);
  const int first_width = config.hidden.empty() ? kOut : config.hidden.front();
  return SaturatingProduct({static_cast<std::uint64_t>(workers),
                            WorkerBufferBytes(static_cast<std::uint64_t>(capacity),
                                              static_cast<std::uint64_t>(first_width),
                                              static_cast<std::uint64_t>(max_width), options.precision,
                                              amx_input)});
}

double NeuralRolloutEngine::MatmulFlops(int num_samples, int horizon) const {
  double per_forward = 0.0;
  for (const auto& shape : impl_->shapes) per_forward += 2.0 * shape.in * shape.out;
  return per_forward * impl_->num_stages * impl_->k * static_cast<double>(num_samples) * horizon;
}

}  // namespace terrafe::control
