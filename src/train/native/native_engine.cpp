// The native training engine (terrafe/train/native_engine.h): oneDNN matmuls, a
// hand-written backward pass, no LibTorch.
//
// One step of an FE batch (B functions × P points, k bases, S integrator stages):
//  pass 1  for every (basis, tile of points): the forward pass through the S stages,
//          keeping only the increments G [k, B·P, 6];
//  solve   per function: α = (G_eᵀG_e/n + λI)⁻¹ G_eᵀy_e/n over its n example points,
//          the query predictions, the loss and dL/dG for every point (queries: α_j ·
//          dL/dpred; examples through the solve: (v_j r − α_j Σ_l v_l G_l)/n with
//          v = A⁻¹ dL/dα and r the example residual);
//  pass 2  for every (basis, tile): the forward pass again, now keeping the tile's
//          activations (recomputing costs one forward, ~1/3 of the step; keeping them for
//          the whole batch costs ~1 GB of memory traffic), then the backward pass.
// A neural ODE has no solve: one pass, forward then backward per tile.
// Tiles are padded to full size with dt = 0 rows whose dL/dG is 0, so one set of
// primitives serves every tile. Work items are split statically over the workers and
// each worker accumulates its own gradients, summed in worker order: deterministic.
#include "terrafe/train/native_engine.h"

#include <dlfcn.h>
#include <sched.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <thread>
#include <type_traits>

#include <Eigen/Dense>
#include <immintrin.h>
#include <oneapi/dnnl/dnnl.hpp>

#include "bf16_gemm.h"
#include "terrafe/core/thread_pool.h"

namespace terrafe::train {

std::vector<float> PackTransitionRows(const std::vector<data::Transition>& transitions) {
  std::vector<float> rows(transitions.size() * kPackedColumns);
  for (std::size_t i = 0; i < transitions.size(); ++i) {
    const auto& t = transitions[i];
    float* r = rows.data() + i * kPackedColumns;
    for (int c = 0; c < 3; ++c) r[c] = 0.0f;
    for (int c = 3; c < 6; ++c) r[c] = static_cast<float>(t.state[c]);
    r[6] = static_cast<float>(t.command[0]);
    r[7] = static_cast<float>(t.command[1]);
    r[8] = static_cast<float>(t.dt);
    for (int c = 0; c < 6; ++c) r[9 + c] = static_cast<float>(t.delta[c]);
  }
  return rows;
}

namespace {

using dnnl::memory;
using Tag = memory::format_tag;
using DataType = memory::data_type;

constexpr int kIn = models::ModelConfig::kInputDim;    // 8
constexpr int kOut = models::ModelConfig::kOutputDim;  // 6
constexpr int kDefaultTileRows = 256;

// OpenMP thread count of the calling thread: oneDNN (Debian: OpenMP runtime) splits a
// primitive over omp_get_max_threads() of the thread that runs it; each worker runs its
// primitives on one thread. libgomp is already loaded with oneDNN.
class ScopedOneOmpThread {
 public:
  ScopedOneOmpThread() {
#if DNNL_CPU_THREADING_RUNTIME == DNNL_RUNTIME_OMP
    static auto* set = reinterpret_cast<void (*)(int)>(dlsym(RTLD_DEFAULT, "omp_set_num_threads"));
    static auto* get = reinterpret_cast<int (*)()>(dlsym(RTLD_DEFAULT, "omp_get_max_threads"));
    set_ = set;
    if (set != nullptr && get != nullptr) {
      saved_ = get();
      if (saved_ != 1) set(1);
    }
#endif
  }
  ~ScopedOneOmpThread() {
    if (set_ != nullptr && saved_ != 1 && saved_ > 0) set_(saved_);
  }
  ScopedOneOmpThread(const ScopedOneOmpThread&) = delete;
  ScopedOneOmpThread& operator=(const ScopedOneOmpThread&) = delete;

 private:
  void (*set_)(int) = nullptr;
  int saved_ = 0;
};

int AvailableCores() {
  cpu_set_t set;
  CPU_ZERO(&set);
  if (sched_getaffinity(0, sizeof(set), &set) == 0) return std::max(1, CPU_COUNT(&set));
  return std::max(1u, std::thread::hardware_concurrency());
}

void Execute(const dnnl::primitive& primitive, const dnnl::stream& stream, std::initializer_list<dnnl_exec_arg_t> args) {
  // The C entry point: the C++ execute() builds an unordered_map per call.
  const dnnl_status_t status =
      dnnl_primitive_execute(primitive.get(), stream.get(), static_cast<int>(args.size()), args.begin());
  if (status != dnnl_success) {
    throw TrainingError("native engine: oneDNN matmul failed with status " + std::to_string(status));
  }
}

// TERRAFE_NATIVE_PROFILE=1: timers around the phases of a step and around every matmul,
// printed to stderr when the engine is destroyed (per step, the first step left out).
// Wall clocks (steady_clock, ~20 ns a read) for the matmul/element-wise split inside a
// worker, thread CPU clocks for the phases.
using ProfileClock = std::chrono::steady_clock;
double Seconds(ProfileClock::duration d) { return std::chrono::duration<double>(d).count(); }
double ThreadCpuSeconds() {
  timespec t{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}
bool ProfileRequested() {
  const char* v = std::getenv("TERRAFE_NATIVE_PROFILE");
  return v != nullptr && *v != '\0' && *v != '0';
}
// Matmul classes: direction (forward, backward data, backward weights) × layer (first,
// hidden, last); then the element-wise work of Forward and Backward (all but the matmuls).
enum ProfileCategory {
  kFwdFirst, kFwdHidden, kFwdLast, kBwdDataFirst, kBwdDataHidden, kBwdDataLast, kBwdWeightsFirst, kBwdWeightsHidden,
  kBwdWeightsLast, kForwardTotal, kBackwardTotal, kNumCategories
};
constexpr const char* kCategoryNames[kNumCategories] = {
    "matmul fwd first (K=8)", "matmul fwd hidden", "matmul fwd last (N=6)", "matmul bwd-data first",
    "matmul bwd-data hidden", "matmul bwd-data last", "matmul bwd-weights first", "matmul bwd-weights hidden",
    "matmul bwd-weights last", "Forward() total", "Backward() total"};
enum ProfilePhase { kPhaseFill, kPhasePass1, kPhaseSolve, kPhaseQuery, kPhaseExampleGrad, kPhasePass3, kPhaseReduce,
                    kPhaseClip, kPhaseAdam, kNumPhases };
constexpr const char* kPhaseNames[kNumPhases] = {"split/pad batch", "examples forward (pass 1)", "ridge solve",
                                                 "query fwd+loss+bwd", "dL/dG through solve",
                                                 "examples fwd+bwd (pass 3)", "sum worker grads", "clip", "Adam"};

float Sigmoid(float a) { return 1.0f / (1.0f + std::exp(-a)); }

// Element-wise kernels of the backward pass, branch-free and vectorised (one clone per
// ISA, picked at load time): a branch per element costs more than the matmuls around it
// (the ReLU mask is a coin flip for the branch predictor).
#define TERRAFE_VECTOR_CLONES __attribute__((target_clones("avx512f", "avx2", "default")))

// sums[c] += Σ_r x[r][c] over rows × cols.
TERRAFE_VECTOR_CLONES void AddColumnSums(const float* __restrict x, int rows, int cols, float* __restrict sums) {
  for (int r = 0; r < rows; ++r) {
    const float* __restrict row = x + static_cast<std::ptrdiff_t>(r) * cols;
    for (int c = 0; c < cols; ++c) sums[c] += row[c];
  }
}

// y += a x.
TERRAFE_VECTOR_CLONES void Axpy(float a, const float* __restrict x, float* __restrict y, std::size_t n) {
  for (std::size_t i = 0; i < n; ++i) y[i] += a * x[i];
}

// bf16 <-> fp32. Rounding to nearest even, as oneDNN's conversions and torch's .to(kBFloat16)
// do (a NaN may come out as an infinity: the loss check reports either).
inline std::uint16_t ToBf16(float f) {
  std::uint32_t u;
  std::memcpy(&u, &f, sizeof(u));
  u += 0x7fffu + ((u >> 16) & 1u);
  return static_cast<std::uint16_t>(u >> 16);
}
inline float FromBf16(std::uint16_t b) {
  const std::uint32_t u = static_cast<std::uint32_t>(b) << 16;
  float f;
  std::memcpy(&f, &u, sizeof(f));
  return f;
}

TERRAFE_VECTOR_CLONES void ConvertToBf16(const float* __restrict x, std::uint16_t* __restrict out, std::size_t n) {
  for (std::size_t i = 0; i < n; ++i) out[i] = ToBf16(x[i]);
}

// The activation derivatives, dA = dH ⊙ act'(·) from the stored hidden outputs H, with the
// column sums of dA (the previous layer's bias gradient) added to sums[cols] in the same
// pass, row after row as AddColumnSums does (the same sums, bit for bit). H and dA are
// fp32 or bf16 (bf16 mode: H is stored in bf16, and dA is written in bf16 where it is the
// input of bf16 matmuls, in fp32 for the fp32 first layer).
inline float Load(float v) { return v; }
inline float Load(std::uint16_t v) { return FromBf16(v); }
inline void Store(float v, float* out) { *out = v; }
inline void Store(float v, std::uint16_t* out) { *out = ToBf16(v); }

template <bool kRelu, typename H, typename Out>
__attribute__((always_inline)) inline void ActivationBackwardSumsBody(const float* __restrict dh, const H* __restrict h,
                                                                      Out* __restrict out, int rows, int cols,
                                                                      float* __restrict sums) {
  for (int r = 0; r < rows; ++r) {
    const std::ptrdiff_t o = static_cast<std::ptrdiff_t>(r) * cols;
    for (int c = 0; c < cols; ++c) {
      const float hv = Load(h[o + c]);
      const float v = kRelu ? (hv > 0.0f ? dh[o + c] : 0.0f) : dh[o + c] * (1.0f - hv * hv);
      Store(v, out + o + c);
      sums[c] += v;
    }
  }
}

#define TERRAFE_ACTIVATION_BACKWARD(name, relu, H, Out)                                                         \
  TERRAFE_VECTOR_CLONES void name(const float* __restrict dh, const H* __restrict h, Out* __restrict out, int rows, \
                                  int cols, float* __restrict sums) {                                             \
    ActivationBackwardSumsBody<relu>(dh, h, out, rows, cols, sums);                                              \
  }
TERRAFE_ACTIVATION_BACKWARD(ReluBackwardSums, true, float, float)
TERRAFE_ACTIVATION_BACKWARD(TanhBackwardSums, false, float, float)
TERRAFE_ACTIVATION_BACKWARD(ReluBackwardSums, true, std::uint16_t, std::uint16_t)
TERRAFE_ACTIVATION_BACKWARD(TanhBackwardSums, false, std::uint16_t, std::uint16_t)
TERRAFE_ACTIVATION_BACKWARD(ReluBackwardSums, true, std::uint16_t, float)
TERRAFE_ACTIVATION_BACKWARD(TanhBackwardSums, false, std::uint16_t, float)
#undef TERRAFE_ACTIVATION_BACKWARD

// The bf16 mode's activation backward (bf16 H in, bf16 or fp32 dA out) by hand in AVX-512:
// the same operations in the same order as ActivationBackwardSumsBody, so the same bits,
// faster than the compiler's vectorisation of it (which reloads and re-stores the column
// sums for every row) at cols = 16 kVectors, the sums kept in registers over the rows;
// used for the FE's width 128 only (a masked version for the NODE's 362 measured no
// faster than the compiler's). The bf16 mode runs only where oneDNN has AVX-512 bf16
// kernels; HasAvx512Bw guards it anyway.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"  // GCC 12, the masked intrinsics
template <bool kRelu, typename Out>
__attribute__((target("avx512f,avx512bw,avx512vl"), always_inline)) inline __m512 ActivationBackward16(
    const float* __restrict dh, const std::uint16_t* __restrict h, Out* __restrict out, __mmask16 mask) {
  const __m512i hw = _mm512_cvtepu16_epi32(_mm256_maskz_loadu_epi16(mask, h));
  const __m512 hv = _mm512_castsi512_ps(_mm512_slli_epi32(hw, 16));
  __m512 d;
  if constexpr (kRelu) {
    d = _mm512_maskz_loadu_ps(_mm512_mask_cmp_ps_mask(mask, hv, _mm512_setzero_ps(), _CMP_GT_OQ), dh);
  } else {
    d = _mm512_mul_ps(_mm512_maskz_loadu_ps(mask, dh), _mm512_sub_ps(_mm512_set1_ps(1.0f), _mm512_mul_ps(hv, hv)));
  }
  if constexpr (std::is_same_v<Out, float>) {
    _mm512_mask_storeu_ps(out, mask, d);
  } else {
    __m512i u = _mm512_castps_si512(d);
    u = _mm512_add_epi32(u, _mm512_add_epi32(_mm512_set1_epi32(0x7fff),
                                             _mm512_and_si512(_mm512_srli_epi32(u, 16), _mm512_set1_epi32(1))));
    _mm256_mask_storeu_epi16(out, mask, _mm512_cvtepi32_epi16(_mm512_srli_epi32(u, 16)));
  }
  return d;
}

template <bool kRelu, typename Out, int kVectors>
__attribute__((target("avx512f,avx512bw,avx512vl"))) void ActivationBackwardSumsAvx512(const float* __restrict dh,
                                                                              const std::uint16_t* __restrict h,
                                                                              Out* __restrict out, int rows, int cols,
                                                                              float* __restrict sums) {
  static_assert(kVectors > 0 && kVectors <= 24, "the sums stay in zmm registers");
  __m512 acc[kVectors];
  for (int v = 0; v < kVectors; ++v) acc[v] = _mm512_loadu_ps(sums + 16 * v);
  for (int r = 0; r < rows; ++r) {
    const std::ptrdiff_t o = static_cast<std::ptrdiff_t>(r) * cols;
#pragma GCC unroll 24
    for (int v = 0; v < kVectors; ++v) {
      const std::ptrdiff_t i = o + 16 * v;
      acc[v] = _mm512_add_ps(acc[v], ActivationBackward16<kRelu>(dh + i, h + i, out + i, 0xffff));
    }
  }
  for (int v = 0; v < kVectors; ++v) _mm512_storeu_ps(sums + 16 * v, acc[v]);
}
#pragma GCC diagnostic pop

bool HasAvx512Bw() {
  static const bool has = __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") &&
                           __builtin_cpu_supports("avx512vl");
  return has;
}

// hand_kernels: false runs the compiler-vectorised kernel (TERRAFE_NATIVE_GENERIC_KERNELS=1,
// for the test that the two give the same bits).
template <typename Out>
void ActivationBackwardSumsBf16(bool hand_kernels, bool relu, const float* dh, const std::uint16_t* h, Out* out,
                                int rows, int cols, float* sums) {
  if (hand_kernels && cols == 128 && HasAvx512Bw()) {
    relu ? ActivationBackwardSumsAvx512<true, Out, 8>(dh, h, out, rows, cols, sums)
         : ActivationBackwardSumsAvx512<false, Out, 8>(dh, h, out, rows, cols, sums);
    return;
  }
  relu ? ReluBackwardSums(dh, h, out, rows, cols, sums) : TanhBackwardSums(dh, h, out, rows, cols, sums);
}

}  // namespace

struct NativeEngine::Impl {
  TrainerOptions options;
  models::ModelConfig config;
  int k = 1;
  int layers = 0;               // L: weight matrices per basis
  std::vector<int> widths;      // L + 1: 8, hidden..., 6
  int stages = 4;
  std::array<float, 4> input_coef{0.0f, 0.5f, 0.5f, 1.0f};  // stage input x0 + c·dt·k_{s−1}
  std::array<float, 4> combine{1.0f, 2.0f, 2.0f, 1.0f};     // G = dt/6 Σ c_s k_s (RK4); dt·k (Euler)
  float combine_scale = 1.0f / 6.0f;
  bool silu = false;
  // bf16_matmuls: every matmul reads bf16 inputs (activations, weights, activation
  // gradients) and accumulates in fp32 into an fp32 output (the last layer's k, dW, dH) or,
  // for the hidden layers' forward, a bf16 output rounded after the fp32 bias and
  // activation. The weights are rounded from the fp32 master copy at every step.
  bool bf16 = false;
  // The inputs of layer l's matmuls: bf16 in the bf16 mode except the first layer, which
  // stays fp32 (its K = 8 inputs are the RK4 stage states z0 + c dt k, whose increments a
  // bf16 rounding of z would mostly erase; it is 1/18 of the FE's multiply-adds).
  DataType LayerType(int l) const { return bf16 && l > 0 ? DataType::bf16 : DataType::f32; }
  int tile = kDefaultTileRows;
  std::array<double, 6> weights{};

  std::vector<std::vector<float>> params, grads, m1, m2;
  long adam_step = 0;

  dnnl::engine engine{dnnl::engine::kind::cpu, 0};
  std::vector<dnnl::matmul> forward, backward_data, backward_weights;
  std::vector<std::string> impl_info;
  std::size_t scratch_bytes = 1;
  // Shared read-only views of the weights: per basis and layer, W [in, out], Wᵀ and b.
  std::vector<std::vector<memory>> w_mem, wt_mem, b_mem;
  std::vector<std::vector<std::uint16_t>> weights_bf16;  // bf16 mode: per layer, all bases [k, in, out]
  // hand_gemm (TERRAFE_NATIVE_GEMM=hand, bf16 mode, on a CPU with avx512_bf16; otherwise
  // oneDNN): the hidden layers' three matmuls and the last layer's transposed weight
  // gradient dWᵀ += dkᵀ H run in the hand kernels of bf16_gemm.h instead of oneDNN (the
  // tanh forward stays in oneDNN, its post-op; the last layer's forward and backward data
  // too: at N = 6 and K = 6 the hand kernel is slower). Not the default: on this
  // project's Zen 5 they run as fast as oneDNN 2.6's brgemm (hand / oneDNN time 0.95–1.11
  // in bench_train_gemm, no difference measurable in the engine; docs/training_engine.md,
  // "Hand bf16 kernels"), with bit-identical results on the tests' shapes.
  // w_pairs, wt_pairs: per hidden layer and basis, W pair-packed for the forward and Wᵀ
  // for the backward data, every step.
  bool hand_gemm = false;
  bool HandLayer(int l) const { return hand_gemm && l > 0 && l + 1 < layers; }
  bool HandLastWeights() const { return hand_gemm && layers > 1; }
  bool HandForward(int l) const { return HandLayer(l) && config.activation != models::Activation::kTanh; }
  std::vector<std::vector<std::vector<std::uint16_t>>> w_pairs, wt_pairs;  // [l][basis]

  // Points of one role (FE: the example points, the query points; NODE: all in queries),
  // padded to whole tiles with dt = 0 rows.
  struct PointSet {
    long count = 0, padded = 0;
    std::vector<float> x0, dt, y;  // [padded, 8], [padded], [padded, 6]
    std::vector<int> function;     // [padded]: the function of each row (−1: padding)
    long tiles(int tile) const { return padded / tile; }
  };

  struct Worker {
    dnnl::stream stream;
    std::vector<float> scratch_buffer;
    memory scratch;
    std::vector<std::vector<float>> grads;
    double loss = 0.0;
    std::vector<double> dalpha;  // [B, k]: this worker's part of dL/dα
    // Per activation slot (one per basis: the query pass keeps every basis' activations of
    // a tile) and stage: the input z [T, 8] and the hidden outputs H_l [T, w_{l+1}] (SiLU:
    // also the pre-activations A_l); per layer: the gradients of its output (dA) and
    // input (dH).
    std::vector<std::vector<std::vector<float>>> z;                   // [slot][stage]
    std::vector<std::vector<std::vector<std::vector<float>>>> h, a;   // [slot][stage][l]
    // bf16 mode: the bf16 matmul inputs (H, dk, dA of layers > 0); h is then unused.
    std::vector<std::vector<std::vector<std::vector<std::uint16_t>>>> hb;  // [slot][stage][l]
    std::vector<std::vector<std::uint16_t>> dkb, dab;                    // [stage], [l]
    std::vector<float> h0;  // the fp32 first layer's output, before its rounding to bf16
    memory h0_mem;
    std::vector<float> x0, kout, gsum, dt, y, dg;
    std::vector<int> function;
    std::vector<std::vector<float>> gtile, dgtile;  // [basis][T, 6]
    std::vector<std::vector<float>> dk;             // per stage [T, 6]
    std::vector<std::vector<float>> da, dh;
    std::vector<std::vector<memory>> z_mem, zt_mem;                   // [slot][stage]
    std::vector<std::vector<std::vector<memory>>> h_mem, ht_mem, a_mem;  // [slot][stage][l]
    std::vector<memory> dk_mem, da_mem, dh_mem;
    std::vector<std::vector<memory>> dw_mem;  // [basis][layer] over grads
    // The last layer's dWᵀ [k][out][in] (its slot in grads stays 0 until the step's sum).
    std::vector<float> dwt;
    std::vector<memory> dwt_mem;  // [basis]
    // hand_gemm: a layer's input H and output gradient dA (the last layer: dk) of one
    // tile, pair-packed for its weight gradient.
    std::vector<std::uint16_t> h_pairs, da_pairs;
    std::vector<memory> dkt_mem;  // [stage]: dk [T, 6] read as [6, T]
    memory kout_mem;
  };
  std::vector<Worker> workers;
  std::unique_ptr<ThreadPool> pool;

  // TERRAFE_NATIVE_GENERIC_KERNELS=1 (read at construction): the compiler-vectorised
  // element-wise kernels instead of the hand AVX-512 ones.
  bool hand_kernels = true;
  // TERRAFE_NATIVE_PROFILE
  bool profile = false;
  long profiled_steps = 0;  // LossAndGradients calls counted (the first is left out)
  std::array<double, kNumPhases> phase_wall{}, phase_cpu{};          // main thread's view
  std::vector<std::array<double, kNumPhases>> phase_worker_cpu, phase_worker_wall;  // [worker]
  std::vector<std::array<double, kNumCategories>> category_wall;      // [worker]
  int current_phase = 0;
  void ResetProfile();
  void PrintProfile() const;
  void Run(Worker& w, const dnnl::primitive& primitive, int category, std::initializer_list<dnnl_exec_arg_t> args);
  template <typename Kernel>
  void RunTimed(Worker& w, int category, Kernel&& kernel);
  int WorkerIndex(const Worker& w) const { return static_cast<int>(&w - workers.data()); }
  // Times one phase after another on the calling thread (profile mode only).
  class PhaseTimer {
   public:
    PhaseTimer(Impl& e, int phase) : e_(e) { Next(phase); }
    ~PhaseTimer() { Stop(); }
    void Next(int phase) {
      Stop();
      if (!e_.profile) return;
      phase_ = phase;
      e_.current_phase = phase;
      wall_ = ProfileClock::now();
      cpu_ = ThreadCpuSeconds();
    }
    void Stop() {
      if (phase_ < 0) return;
      e_.phase_wall[static_cast<std::size_t>(phase_)] += Seconds(ProfileClock::now() - wall_);
      e_.phase_cpu[static_cast<std::size_t>(phase_)] += ThreadCpuSeconds() - cpu_;
      phase_ = -1;
    }
   private:
    Impl& e_;
    int phase_ = -1;
    ProfileClock::time_point wall_;
    double cpu_ = 0.0;
  };

  // The batch of the current step.
  PointSet examples, queries;
  int functions = 0;
  std::vector<float> g_examples, dg_examples;  // [k, examples.padded, 6]
  std::vector<double> alpha;                   // [B, k]
  std::vector<Eigen::PartialPivLU<Eigen::MatrixXd>> gram_lu;

  explicit Impl(const TrainerOptions& o, int tile_rows);
  void BuildPrimitives();
  void RoundWeights();
  void BuildWorker(Worker& w);
  void LoadTile(Worker& w, const PointSet& set, long first);
  void Forward(Worker& w, int basis, int slot);
  void Backward(Worker& w, int basis, int slot);
  void ForwardBody(Worker& w, int basis, int slot);
  void BackwardBody(Worker& w, int basis, int slot);
  void Activate(Worker& w, int slot, int stage, int l);
  template <typename Body>
  void ForEachItem(int num_items, Body&& body);
  void Solve();
  void QueryLoss(Worker& w, long first);
  void ExampleGradients();
};

NativeEngine::Impl::Impl(const TrainerOptions& o, int tile_rows) : options(o), config(o.model) {
  k = config.num_bases;
  widths.push_back(kIn);
  widths.insert(widths.end(), config.hidden.begin(), config.hidden.end());
  widths.push_back(kOut);
  layers = static_cast<int>(widths.size()) - 1;
  if (config.integrator == models::Integrator::kEuler) {
    stages = 1;
    combine = {1.0f, 0.0f, 0.0f, 0.0f};
    combine_scale = 1.0f;
  }
  silu = config.activation == models::Activation::kSilu;
  bf16 = o.bf16_matmuls;
  tile = tile_rows > 0 ? tile_rows : kDefaultTileRows;
  for (int c = 0; c < 6; ++c) weights[static_cast<std::size_t>(c)] = o.loss.component_weights[static_cast<std::size_t>(c)];
  for (int l = 0; l < layers; ++l) {
    const auto size_w = static_cast<std::size_t>(k) * widths[l] * widths[l + 1];
    const auto size_b = static_cast<std::size_t>(k) * widths[l + 1];
    for (const auto size : {size_w, size_b}) {
      params.emplace_back(size, 0.0f);
      grads.emplace_back(size, 0.0f);
      m1.emplace_back(size, 0.0f);
      m2.emplace_back(size, 0.0f);
    }
  }
  const int threads = o.num_threads > 0 ? o.num_threads : AvailableCores();
  pool = std::make_unique<ThreadPool>(threads);
  profile = ProfileRequested();
  const char* generic = std::getenv("TERRAFE_NATIVE_GENERIC_KERNELS");
  hand_kernels = generic == nullptr || *generic == '\0' || *generic == '0';
  const char* gemm = std::getenv("TERRAFE_NATIVE_GEMM");
  const std::string gemm_choice = gemm != nullptr ? gemm : "";
  if (!gemm_choice.empty() && gemm_choice != "hand" && gemm_choice != "onednn") {
    throw TrainingError("native engine: TERRAFE_NATIVE_GEMM='" + gemm_choice + "' (expected 'hand' or 'onednn')");
  }
  hand_gemm = bf16 && gemm_choice == "hand" && bf16_gemm::Supported();
  phase_worker_cpu.assign(static_cast<std::size_t>(threads), {});
  phase_worker_wall.assign(static_cast<std::size_t>(threads), {});
  category_wall.assign(static_cast<std::size_t>(threads), {});
  BuildPrimitives();
  auto mark_hand = [&](int l, int direction) {
    std::string& info = impl_info[static_cast<std::size_t>(3 * l + direction)];
    info = info.substr(0, info.find(": ")) + ": hand avx512_bf16 (bf16_gemm)";
  };
  for (int l = 0; l < layers; ++l) {
    if (!HandLayer(l)) continue;
    for (int d = HandForward(l) ? 0 : 1; d < 3; ++d) mark_hand(l, d);
  }
  if (HandLastWeights()) mark_hand(layers - 1, 2);
  workers.resize(static_cast<std::size_t>(threads));
  for (auto& w : workers) BuildWorker(w);
}

void NativeEngine::Impl::BuildPrimitives() {
  ScopedOneOmpThread one_thread;
  const memory::dim T = tile;
  auto make = [&](const memory::desc& src, const memory::desc& wei, const memory::desc* bias, const memory::desc& dst,
                  const dnnl::post_ops& post, const std::string& what) {
    dnnl::primitive_attr attr;
    attr.set_post_ops(post);
    attr.set_scratchpad_mode(dnnl::scratchpad_mode::user);
    const auto desc = bias != nullptr ? dnnl::matmul::desc(src, wei, *bias, dst) : dnnl::matmul::desc(src, wei, dst);
    dnnl::matmul::primitive_desc pd(desc, attr, engine);
    const std::string impl = pd.impl_info_str();
    if (impl.find("ref") != std::string::npos) {
      throw TrainingError("native engine: oneDNN offers only a reference implementation ('" + impl + "') for " + what);
    }
    impl_info.push_back(what + ": " + impl);
    scratch_bytes = std::max(scratch_bytes, pd.scratchpad_desc().get_size());
    return dnnl::matmul(pd);
  };
  for (int l = 0; l < layers; ++l) {
    const memory::dim in = widths[l], out = widths[l + 1];
    const bool hidden = l + 1 < layers;
    const std::string shape = "layer " + std::to_string(l) + " [" + std::to_string(in) + "->" + std::to_string(out) + "]";
    dnnl::post_ops act;
    if (hidden && !silu) {
      act.append_eltwise(1.0f,
                         config.activation == models::Activation::kRelu ? dnnl::algorithm::eltwise_relu
                                                                        : dnnl::algorithm::eltwise_tanh,
                         0.0f, 0.0f);
    }
    const memory::desc bias({1, out}, DataType::f32, Tag::ab);
    const DataType mt = LayerType(l);
    // bf16 mode: a hidden layer's output is the next matmul's input, in bf16 (SiLU: its
    // pre-activation stays fp32, the backward pass needs it; the fp32 first layer: oneDNN
    // 2.6 has no f32 -> bf16 matmul, its output is rounded by Forward); the last layer's k
    // is fp32 (the RK4 combination runs in fp32).
    const DataType forward_dst = hidden && !silu ? mt : DataType::f32;
    forward.push_back(make(memory::desc({T, in}, mt, Tag::ab), memory::desc({in, out}, mt, Tag::ab), &bias,
                           memory::desc({T, out}, forward_dst, Tag::ab), act, "forward " + shape));
    // dH = dA Wᵀ: the weights [in, out] read as [out, in].
    backward_data.push_back(make(memory::desc({T, out}, mt, Tag::ab), memory::desc({out, in}, mt, Tag::ba), nullptr,
                                 memory::desc({T, in}, DataType::f32, Tag::ab), dnnl::post_ops(), "backward data " + shape));
    // dW += Hᵀ dA: the inputs [T, in] read as [in, T], accumulated in fp32 (sum post-op).
    // The last layer (N = 6) computes the transpose, dWᵀ += dkᵀ H [6, in], into a buffer of
    // its own (Worker::dwt): with N = in the kernel runs ~2× faster than with N = 6 (oneDNN
    // has no fast kernel for a transposed destination); the step's sum transposes it.
    dnnl::post_ops sum;
    sum.append_sum(1.0f);
    if (hidden) {
      backward_weights.push_back(make(memory::desc({in, T}, mt, Tag::ba), memory::desc({T, out}, mt, Tag::ab), nullptr,
                                      memory::desc({in, out}, DataType::f32, Tag::ab), sum, "backward weights " + shape));
    } else {
      backward_weights.push_back(make(memory::desc({out, T}, mt, Tag::ba), memory::desc({T, in}, mt, Tag::ab), nullptr,
                                      memory::desc({out, in}, DataType::f32, Tag::ab), sum,
                                      "backward weights (transposed) " + shape));
    }
  }
  w_mem.assign(static_cast<std::size_t>(k), {});
  wt_mem.assign(static_cast<std::size_t>(k), {});
  b_mem.assign(static_cast<std::size_t>(k), {});
  if (bf16) {
    for (int l = 0; l < layers; ++l) weights_bf16.emplace_back(params[static_cast<std::size_t>(2 * l)].size(), 0);
  }
  w_pairs.assign(static_cast<std::size_t>(layers), {});
  wt_pairs.assign(static_cast<std::size_t>(layers), {});
  for (int l = 0; l < layers; ++l) {
    if (!HandLayer(l)) continue;
    for (int j = 0; j < k; ++j) {
      w_pairs[static_cast<std::size_t>(l)].emplace_back(bf16_gemm::PackedSize(widths[l], widths[l + 1]), 0);
      wt_pairs[static_cast<std::size_t>(l)].emplace_back(bf16_gemm::PackedSize(widths[l + 1], widths[l]), 0);
    }
  }
  for (int j = 0; j < k; ++j) {
    for (int l = 0; l < layers; ++l) {
      const memory::dim in = widths[l], out = widths[l + 1];
      const std::ptrdiff_t offset = static_cast<std::ptrdiff_t>(j) * in * out;
      void* w = LayerType(l) == DataType::bf16 ? static_cast<void*>(weights_bf16[static_cast<std::size_t>(l)].data() + offset)
                     : static_cast<void*>(params[static_cast<std::size_t>(2 * l)].data() + offset);
      float* b = params[static_cast<std::size_t>(2 * l + 1)].data() + static_cast<std::ptrdiff_t>(j) * out;
      w_mem[j].emplace_back(memory::desc({in, out}, LayerType(l), Tag::ab), engine, w);
      wt_mem[j].emplace_back(memory::desc({out, in}, LayerType(l), Tag::ba), engine, w);
      b_mem[j].emplace_back(memory::desc({1, out}, DataType::f32, Tag::ab), engine, b);
    }
  }
}

template <typename Kernel>
void NativeEngine::Impl::RunTimed(Worker& w, int category, Kernel&& kernel) {
  if (!profile) {
    kernel();
    return;
  }
  const auto started = ProfileClock::now();
  kernel();
  category_wall[static_cast<std::size_t>(WorkerIndex(w))][static_cast<std::size_t>(category)] +=
      Seconds(ProfileClock::now() - started);
}

void NativeEngine::Impl::Run(Worker& w, const dnnl::primitive& primitive, int category,
                             std::initializer_list<dnnl_exec_arg_t> args) {
  RunTimed(w, category, [&] { Execute(primitive, w.stream, args); });
}

void NativeEngine::Impl::ResetProfile() {
  phase_wall = {};
  phase_cpu = {};
  for (auto& a : phase_worker_cpu) a = {};
  for (auto& a : phase_worker_wall) a = {};
  for (auto& a : category_wall) a = {};
}

void NativeEngine::Impl::PrintProfile() const {
  const long steps = profiled_steps - 1;
  if (steps < 1) return;
  const double per = 1.0 / static_cast<double>(steps);
  const std::size_t nw = workers.size();
  std::fprintf(stderr, "native engine profile: %s %s, %ld steps after the first, tile %d, %zu workers (seconds per step)\n",
               config.kind == models::ModelKind::kFunctionEncoder ? "FE" : "NODE", bf16 ? "bf16" : "fp32", steps, tile,
               nw);
  std::fprintf(stderr, "%-28s %9s %9s", "phase", "wall", "main cpu");
  for (std::size_t wi = 0; wi < nw; ++wi) std::fprintf(stderr, "  w%zu wall  w%zu cpu", wi, wi);
  std::fprintf(stderr, "\n");
  double total_wall = 0.0, total_cpu = 0.0;
  for (int p = 0; p < kNumPhases; ++p) {
    total_wall += phase_wall[static_cast<std::size_t>(p)];
    std::fprintf(stderr, "%-28s %9.4f %9.4f", kPhaseNames[p], phase_wall[static_cast<std::size_t>(p)] * per,
                 phase_cpu[static_cast<std::size_t>(p)] * per);
    for (std::size_t wi = 0; wi < nw; ++wi) {
      std::fprintf(stderr, " %9.4f %8.4f", phase_worker_wall[wi][static_cast<std::size_t>(p)] * per,
                   phase_worker_cpu[wi][static_cast<std::size_t>(p)] * per);
      total_cpu += phase_worker_cpu[wi][static_cast<std::size_t>(p)];
    }
    std::fprintf(stderr, "\n");
  }
  std::fprintf(stderr, "%-28s %9.4f  (workers' cpu in parallel phases %.4f)\n", "total", total_wall * per, total_cpu * per);
  std::fprintf(stderr, "%-28s", "wall inside workers");
  for (std::size_t wi = 0; wi < nw; ++wi) std::fprintf(stderr, "  w%zu %8s", wi, "");
  std::fprintf(stderr, "\n");
  for (int c = 0; c < kNumCategories; ++c) {
    std::fprintf(stderr, "%-28s", kCategoryNames[c]);
    for (std::size_t wi = 0; wi < nw; ++wi) std::fprintf(stderr, " %11.4f", category_wall[wi][static_cast<std::size_t>(c)] * per);
    std::fprintf(stderr, "\n");
  }
  for (std::size_t wi = 0; wi < nw; ++wi) {
    const auto& c = category_wall[wi];
    double matmul = 0.0;
    for (int i = 0; i < kForwardTotal; ++i) matmul += c[static_cast<std::size_t>(i)];
    double busy = 0.0;
    for (int p = 0; p < kNumPhases; ++p) busy += phase_worker_wall[wi][static_cast<std::size_t>(p)];
    std::fprintf(stderr,
                 "worker %zu: busy %.4f, Forward+Backward %.4f, matmuls %.4f (%.1f %% of Forward+Backward), "
                 "element-wise in Forward/Backward %.4f, outside Forward/Backward %.4f\n",
                 wi, busy * per, (c[kForwardTotal] + c[kBackwardTotal]) * per, matmul * per,
                 100.0 * matmul / (c[kForwardTotal] + c[kBackwardTotal]),
                 (c[kForwardTotal] + c[kBackwardTotal] - matmul) * per,
                 (busy - c[kForwardTotal] - c[kBackwardTotal]) * per);
  }
}

// bf16 mode: the matmuls' weights, rounded from the fp32 master weights.
void NativeEngine::Impl::RoundWeights() {
  if (!bf16) return;
  for (int l = 1; l < layers; ++l) {
    const auto& w = params[static_cast<std::size_t>(2 * l)];
    ConvertToBf16(w.data(), weights_bf16[static_cast<std::size_t>(l)].data(), w.size());
    if (!HandLayer(l)) continue;
    const int in = widths[l], out = widths[l + 1];
    for (int j = 0; j < k; ++j) {
      const std::uint16_t* wj = weights_bf16[static_cast<std::size_t>(l)].data() + static_cast<std::ptrdiff_t>(j) * in * out;
      bf16_gemm::PackPairs(wj, in, out, out, w_pairs[static_cast<std::size_t>(l)][static_cast<std::size_t>(j)].data());
      bf16_gemm::PackPairsTransposed(wj, out, in, out,
                                     wt_pairs[static_cast<std::size_t>(l)][static_cast<std::size_t>(j)].data());
    }
  }
}

void NativeEngine::Impl::BuildWorker(Worker& w) {
  const memory::dim T = tile;
  const auto rows = static_cast<std::size_t>(tile);
  auto view = [&](std::vector<float>& buffer, memory::dim r, memory::dim c, Tag tag) {
    return memory(memory::desc({r, c}, DataType::f32, tag), engine, buffer.data());
  };
  auto view_bf16 = [&](std::vector<std::uint16_t>& buffer, memory::dim r, memory::dim c, Tag tag) {
    return memory(memory::desc({r, c}, DataType::bf16, tag), engine, buffer.data());
  };
  w.stream = dnnl::stream(engine);
  w.scratch_buffer.assign(scratch_bytes / sizeof(float) + 16, 0.0f);
  w.scratch = memory(memory::desc({static_cast<memory::dim>(scratch_bytes)}, DataType::u8, Tag::a), engine,
                     w.scratch_buffer.data());
  for (const auto& p : params) w.grads.emplace_back(p.size(), 0.0f);
  const auto slots = static_cast<std::size_t>(k);
  w.z.assign(slots, std::vector<std::vector<float>>(static_cast<std::size_t>(stages), std::vector<float>(rows * kIn, 0.0f)));
  w.h.assign(slots, std::vector<std::vector<std::vector<float>>>(static_cast<std::size_t>(stages)));
  w.a = w.h;
  if (bf16) {
    w.hb.assign(slots, std::vector<std::vector<std::vector<std::uint16_t>>>(static_cast<std::size_t>(stages)));
  }
  w.z_mem.assign(slots, {});
  w.zt_mem.assign(slots, {});
  w.h_mem.assign(slots, std::vector<std::vector<memory>>(static_cast<std::size_t>(stages)));
  w.ht_mem = w.h_mem;
  w.a_mem = w.h_mem;
  for (std::size_t slot = 0; slot < slots; ++slot) {
    for (int s = 0; s < stages; ++s) {
      w.z_mem[slot].push_back(view(w.z[slot][s], T, kIn, Tag::ab));
      w.zt_mem[slot].push_back(view(w.z[slot][s], kIn, T, Tag::ba));
      for (int l = 0; l + 1 < layers; ++l) {
        const memory::dim width = widths[l + 1];
        if (bf16) {
          w.hb[slot][s].emplace_back(rows * width, 0);
          w.h_mem[slot][s].push_back(view_bf16(w.hb[slot][s].back(), T, width, Tag::ab));
          w.ht_mem[slot][s].push_back(view_bf16(w.hb[slot][s].back(), width, T, Tag::ba));
        } else {
          w.h[slot][s].emplace_back(rows * width, 0.0f);
          w.h_mem[slot][s].push_back(view(w.h[slot][s].back(), T, width, Tag::ab));
          w.ht_mem[slot][s].push_back(view(w.h[slot][s].back(), width, T, Tag::ba));
        }
        if (silu) {
          w.a[slot][s].emplace_back(rows * width, 0.0f);
          w.a_mem[slot][s].push_back(view(w.a[slot][s].back(), T, width, Tag::ab));
        }
      }
    }
  }
  if (bf16) {
    w.h0.assign(rows * widths[1], 0.0f);
    w.h0_mem = view(w.h0, T, widths[1], Tag::ab);
  }
  w.x0.assign(rows * kIn, 0.0f);
  w.kout.assign(rows * kOut, 0.0f);
  w.kout_mem = view(w.kout, T, kOut, Tag::ab);
  w.gsum.assign(rows * kOut, 0.0f);
  w.dt.assign(rows, 0.0f);
  w.y.assign(rows * kOut, 0.0f);
  w.dg.assign(rows * kOut, 0.0f);
  w.function.assign(rows, -1);
  w.gtile.assign(slots, std::vector<float>(rows * kOut, 0.0f));
  w.dgtile = w.gtile;
  w.dk.assign(static_cast<std::size_t>(stages), std::vector<float>(rows * kOut, 0.0f));
  if (bf16) w.dkb.assign(static_cast<std::size_t>(stages), std::vector<std::uint16_t>(rows * kOut, 0));
  for (int s = 0; s < stages; ++s) {
    w.dk_mem.push_back(bf16 ? view_bf16(w.dkb[s], T, kOut, Tag::ab) : view(w.dk[s], T, kOut, Tag::ab));
    w.dkt_mem.push_back(LayerType(layers - 1) == DataType::bf16 ? view_bf16(w.dkb[s], kOut, T, Tag::ba)
                                                                : view(w.dk[s], kOut, T, Tag::ba));
  }
  for (int l = 0; l < layers; ++l) {
    w.da.emplace_back(rows * widths[l + 1], 0.0f);
    w.dh.emplace_back(rows * widths[l], 0.0f);
    if (bf16) w.dab.emplace_back(rows * widths[l + 1], 0);
    if (LayerType(l) == DataType::bf16) {
      w.da_mem.push_back(view_bf16(w.dab.back(), T, widths[l + 1], Tag::ab));
    } else {
      w.da_mem.push_back(view(w.da.back(), T, widths[l + 1], Tag::ab));
    }
    w.dh_mem.push_back(view(w.dh.back(), T, widths[l], Tag::ab));
  }
  for (int l = 0; l < layers; ++l) {
    if (!HandLayer(l)) continue;
    w.h_pairs.resize(std::max(w.h_pairs.size(), bf16_gemm::PackedSize(tile, widths[l])));
    w.da_pairs.resize(std::max(w.da_pairs.size(), bf16_gemm::PackedSize(tile, widths[l + 1])));
  }
  if (HandLastWeights()) {
    w.h_pairs.resize(std::max(w.h_pairs.size(), bf16_gemm::PackedSize(tile, widths[layers - 1])));
    w.da_pairs.resize(std::max(w.da_pairs.size(), bf16_gemm::PackedSize(tile, kOut)));
  }
  const memory::dim last_in = widths[layers - 1];
  w.dwt.assign(static_cast<std::size_t>(k) * kOut * last_in, 0.0f);
  for (int j = 0; j < k; ++j) {
    w.dwt_mem.emplace_back(memory::desc({kOut, last_in}, DataType::f32, Tag::ab), engine,
                           w.dwt.data() + static_cast<std::ptrdiff_t>(j) * kOut * last_in);
  }
  w.dw_mem.assign(static_cast<std::size_t>(k), {});
  for (int j = 0; j < k; ++j) {
    for (int l = 0; l < layers; ++l) {
      const memory::dim in = widths[l], out = widths[l + 1];
      float* dw = w.grads[static_cast<std::size_t>(2 * l)].data() + static_cast<std::ptrdiff_t>(j) * in * out;
      w.dw_mem[j].emplace_back(memory::desc({in, out}, DataType::f32, Tag::ab), engine, dw);
    }
  }
}

// The tile's stage-0 inputs, dt, targets and functions (padding rows: zeros, dt = 0, −1).
void NativeEngine::Impl::LoadTile(Worker& w, const PointSet& set, long first) {
  const auto rows = static_cast<std::size_t>(tile);
  std::memcpy(w.x0.data(), set.x0.data() + first * kIn, sizeof(float) * rows * kIn);
  std::memcpy(w.dt.data(), set.dt.data() + first, sizeof(float) * rows);
  std::memcpy(w.y.data(), set.y.data() + first * kOut, sizeof(float) * rows * kOut);
  std::memcpy(w.function.data(), set.function.data() + first, sizeof(int) * rows);
}

void NativeEngine::Impl::Activate(Worker& w, int slot, int s, int l) {
  if (!silu) return;
  const float* a = w.a[slot][s][l].data();
  const std::size_t n = static_cast<std::size_t>(tile) * widths[l + 1];
  if (bf16) {
    std::uint16_t* h = w.hb[slot][s][l].data();
    for (std::size_t i = 0; i < n; ++i) h[i] = ToBf16(a[i] * Sigmoid(a[i]));
    return;
  }
  float* h = w.h[slot][s][l].data();
  for (std::size_t i = 0; i < n; ++i) h[i] = a[i] * Sigmoid(a[i]);
}

// The forward pass of basis j over the loaded tile: w.gsum = G [T, 6]. The activations
// go to `slot`, one buffer per stage, so that they hold what the backward pass needs.
void NativeEngine::Impl::Forward(Worker& w, int j, int slot) {
  const auto started = profile ? ProfileClock::now() : ProfileClock::time_point();
  ForwardBody(w, j, slot);
  if (profile) category_wall[static_cast<std::size_t>(WorkerIndex(w))][kForwardTotal] += Seconds(ProfileClock::now() - started);
}

void NativeEngine::Impl::ForwardBody(Worker& w, int j, int slot) {
  const int T = tile;
  std::fill(w.gsum.begin(), w.gsum.end(), 0.0f);
  std::memcpy(w.z[slot][0].data(), w.x0.data(), sizeof(float) * static_cast<std::size_t>(T) * kIn);
  for (int s = 0; s < stages; ++s) {
    if (s > 0) {
      // z_s = z_0 + c dt k_{s−1} on the state columns; the command columns stay.
      const float c = input_coef[static_cast<std::size_t>(s)];
      const float* z0 = w.x0.data();
      float* z = w.z[slot][s].data();
      for (int r = 0; r < T; ++r) {
        const float step = c * w.dt[r];
        for (int m = 0; m < kOut; ++m) z[r * kIn + m] = z0[r * kIn + m] + step * w.kout[r * kOut + m];
        z[r * kIn + 6] = z0[r * kIn + 6];
        z[r * kIn + 7] = z0[r * kIn + 7];
      }
    }
    for (int l = 0; l < layers; ++l) {
      const bool last = l + 1 == layers;
      const memory& src = l == 0 ? w.z_mem[slot][s] : w.h_mem[slot][s][l - 1];
      const bool round_output = bf16 && l == 0 && !last && !silu;  // fp32 first layer, bf16 H_0
      if (HandForward(l)) {
        // H_l = bf16(ReLU(H_{l−1} W + b)), or SiLU's fp32 pre-activation A_l = H_{l−1} W + b.
        const int in = widths[l], out = widths[l + 1];
        bf16_gemm::Output o;
        o.ldc = out;
        o.bias = params[static_cast<std::size_t>(2 * l + 1)].data() + static_cast<std::ptrdiff_t>(j) * out;
        if (silu) {
          o.f32 = w.a[slot][s][l].data();
        } else {
          o.bf16 = w.hb[slot][s][l].data();
          o.relu = true;
        }
        RunTimed(w, kFwdHidden, [&] {
          bf16_gemm::Gemm(bf16_gemm::MatrixA::Rows(w.hb[slot][s][l - 1].data(), in),
                          w_pairs[static_cast<std::size_t>(l)][static_cast<std::size_t>(j)].data(), T, out, in, o);
        });
        Activate(w, slot, s, l);
        continue;
      }
      const memory& dst =
          last ? w.kout_mem : (silu ? w.a_mem[slot][s][l] : (round_output ? w.h0_mem : w.h_mem[slot][s][l]));
      Run(w, forward[l], l == 0 ? kFwdFirst : (last ? kFwdLast : kFwdHidden),
              {{DNNL_ARG_SRC, src.get()},
               {DNNL_ARG_WEIGHTS, w_mem[j][l].get()},
               {DNNL_ARG_BIAS, b_mem[j][l].get()},
               {DNNL_ARG_DST, dst.get()},
               {DNNL_ARG_SCRATCHPAD, w.scratch.get()}});
      if (round_output) ConvertToBf16(w.h0.data(), w.hb[slot][s][0].data(), w.h0.size());
      if (!last) Activate(w, slot, s, l);
    }
    Axpy(combine[static_cast<std::size_t>(s)], w.kout.data(), w.gsum.data(), static_cast<std::size_t>(T) * kOut);
  }
  for (int r = 0; r < T; ++r) {
    const float step = combine_scale * w.dt[r];
    for (int m = 0; m < kOut; ++m) w.gsum[r * kOut + m] *= step;
  }
}

// The backward pass of basis j over the tile whose forward pass left its activations in
// `slot`, from w.dg = dL/dG [T, 6]: adds dL/dW and dL/db to the worker's gradients.
void NativeEngine::Impl::Backward(Worker& w, int j, int slot) {
  const auto started = profile ? ProfileClock::now() : ProfileClock::time_point();
  BackwardBody(w, j, slot);
  if (profile) category_wall[static_cast<std::size_t>(WorkerIndex(w))][kBackwardTotal] += Seconds(ProfileClock::now() - started);
}

void NativeEngine::Impl::BackwardBody(Worker& w, int j, int slot) {
  const int T = tile;
  for (int s = 0; s < stages; ++s) {
    const float c = combine[static_cast<std::size_t>(s)] * combine_scale;
    float* dk = w.dk[s].data();
    for (int r = 0; r < T; ++r) {
      const float step = c * w.dt[r];
      for (int m = 0; m < kOut; ++m) dk[r * kOut + m] = step * w.dg[r * kOut + m];
    }
  }
  for (int s = stages - 1; s >= 0; --s) {
    // dk_s is complete here (stage s + 1 has added its part).
    if (bf16) ConvertToBf16(w.dk[s].data(), w.dkb[s].data(), static_cast<std::size_t>(T) * kOut);
    bool bias_summed = false;  // dL/db_l already added by the activation's backward kernel
    for (int l = layers - 1; l >= 0; --l) {
      const int out = widths[l + 1], in = widths[l];
      const bool last = l + 1 == layers;
      const memory& da = last ? w.dk_mem[s] : w.da_mem[l];
      const float* da_ptr = last ? w.dk[s].data() : w.da[l].data();
      if (HandLayer(l)) {
        // dW += H_{l−1}ᵀ dA_l from the tile's pair-packed H_{l−1} and dA_l.
        bf16_gemm::Output o;
        o.f32 = w.grads[static_cast<std::size_t>(2 * l)].data() + static_cast<std::ptrdiff_t>(j) * in * out;
        o.ldc = out;
        o.accumulate = true;
        RunTimed(w, kBwdWeightsHidden, [&] {
          bf16_gemm::PackPairs(w.hb[slot][s][l - 1].data(), T, in, in, w.h_pairs.data());
          bf16_gemm::PackPairs(w.dab[l].data(), T, out, out, w.da_pairs.data());
          bf16_gemm::Gemm(bf16_gemm::MatrixA::Packed(w.h_pairs.data()), w.da_pairs.data(), in, out, T, o);
        });
      } else if (last && HandLastWeights()) {
        // dWᵀ += dkᵀ H from the pair-packed dk and H.
        bf16_gemm::Output o;
        o.f32 = w.dwt.data() + static_cast<std::ptrdiff_t>(j) * kOut * in;
        o.ldc = in;
        o.accumulate = true;
        RunTimed(w, kBwdWeightsLast, [&] {
          bf16_gemm::PackPairs(w.dkb[s].data(), T, kOut, kOut, w.da_pairs.data());
          bf16_gemm::PackPairs(w.hb[slot][s][l - 1].data(), T, in, in, w.h_pairs.data());
          bf16_gemm::Gemm(bf16_gemm::MatrixA::Packed(w.da_pairs.data()), w.h_pairs.data(), kOut, in, T, o);
        });
      } else if (last) {
        // dWᵀ += dkᵀ H.
        const memory& input = l == 0 ? w.z_mem[slot][s] : w.h_mem[slot][s][l - 1];
        Run(w, backward_weights[l], kBwdWeightsLast,
            {{DNNL_ARG_SRC, w.dkt_mem[s].get()},
             {DNNL_ARG_WEIGHTS, input.get()},
             {DNNL_ARG_DST, w.dwt_mem[j].get()},
             {DNNL_ARG_SCRATCHPAD, w.scratch.get()}});
      } else {
        const memory& input_t = l == 0 ? w.zt_mem[slot][s] : w.ht_mem[slot][s][l - 1];
        Run(w, backward_weights[l], l == 0 ? kBwdWeightsFirst : kBwdWeightsHidden,
            {{DNNL_ARG_SRC, input_t.get()},
             {DNNL_ARG_WEIGHTS, da.get()},
             {DNNL_ARG_DST, w.dw_mem[j][l].get()},
             {DNNL_ARG_SCRATCHPAD, w.scratch.get()}});
      }
      float* db = w.grads[static_cast<std::size_t>(2 * l + 1)].data() + static_cast<std::ptrdiff_t>(j) * out;
      if (!bias_summed) AddColumnSums(da_ptr, T, out, db);
      bias_summed = false;
      if (l == 0 && s == 0) break;  // the data do not need a gradient
      if (HandLayer(l)) {
        // dH_l = dA_l Wᵀ.
        bf16_gemm::Output o;
        o.f32 = w.dh[l].data();
        o.ldc = in;
        RunTimed(w, kBwdDataHidden, [&] {
          bf16_gemm::Gemm(bf16_gemm::MatrixA::Rows(w.dab[l].data(), out),
                          wt_pairs[static_cast<std::size_t>(l)][static_cast<std::size_t>(j)].data(), T, in, out, o);
        });
      } else {
        Run(w, backward_data[l], l == 0 ? kBwdDataFirst : (last ? kBwdDataLast : kBwdDataHidden),
            {{DNNL_ARG_SRC, da.get()},
             {DNNL_ARG_WEIGHTS, wt_mem[j][l].get()},
             {DNNL_ARG_DST, w.dh_mem[l].get()},
             {DNNL_ARG_SCRATCHPAD, w.scratch.get()}});
      }
      if (l > 0) {
        // dA_{l−1} = dH_l ⊙ act'(A_{l−1}).
        const std::size_t n = static_cast<std::size_t>(T) * in;
        const float* dh = w.dh[l].data();
        float* prev = w.da[l - 1].data();
        float* prev_db = w.grads[static_cast<std::size_t>(2 * l - 1)].data() + static_cast<std::ptrdiff_t>(j) * in;
        if (bf16 && !silu) {
          const std::uint16_t* h = w.hb[slot][s][l - 1].data();
          const bool relu = config.activation == models::Activation::kRelu;
          if (LayerType(l - 1) == DataType::bf16) {
            ActivationBackwardSumsBf16(hand_kernels, relu, dh, h, w.dab[l - 1].data(), T, in, prev_db);
          } else {
            ActivationBackwardSumsBf16(hand_kernels, relu, dh, h, prev, T, in, prev_db);
          }
          bias_summed = true;
          continue;
        }
        const float* h = bf16 ? nullptr : w.h[slot][s][l - 1].data();
        switch (config.activation) {
          case models::Activation::kRelu:
            ReluBackwardSums(dh, h, prev, T, in, prev_db);
            bias_summed = true;
            break;
          case models::Activation::kTanh:
            TanhBackwardSums(dh, h, prev, T, in, prev_db);
            bias_summed = true;
            break;
          case models::Activation::kSilu: {
            const float* a = w.a[slot][s][l - 1].data();
            for (std::size_t i = 0; i < n; ++i) {
              const float sg = Sigmoid(a[i]);
              prev[i] = dh[i] * (sg + a[i] * sg * (1.0f - sg));
            }
            break;
          }
        }
        if (bf16) ConvertToBf16(prev, w.dab[l - 1].data(), n);
      }
    }
    if (s > 0) {
      // z_s = z_0 + c dt k_{s−1}: dk_{s−1} += c dt dz_s (state columns).
      const float c = input_coef[static_cast<std::size_t>(s)];
      const float* dz = w.dh[0].data();
      float* dk = w.dk[s - 1].data();
      for (int r = 0; r < T; ++r) {
        const float step = c * w.dt[r];
        for (int m = 0; m < kOut; ++m) dk[r * kOut + m] += step * dz[r * kIn + m];
      }
    }
  }
}

// body(worker, item) for items 0..n−1, split into one contiguous range per worker.
template <typename Body>
void NativeEngine::Impl::ForEachItem(int num_items, Body&& body) {
  const int n_workers = static_cast<int>(workers.size());
  pool->ParallelFor(n_workers, [&](int wi) {
    ScopedOneOmpThread one_thread;
    const int begin = static_cast<int>(static_cast<long>(num_items) * wi / n_workers);
    const int end = static_cast<int>(static_cast<long>(num_items) * (wi + 1) / n_workers);
    const auto started = profile ? ProfileClock::now() : ProfileClock::time_point();
    const double cpu_started = profile ? ThreadCpuSeconds() : 0.0;
    for (int item = begin; item < end; ++item) body(workers[static_cast<std::size_t>(wi)], item);
    if (profile) {
      phase_worker_wall[static_cast<std::size_t>(wi)][static_cast<std::size_t>(current_phase)] +=
          Seconds(ProfileClock::now() - started);
      phase_worker_cpu[static_cast<std::size_t>(wi)][static_cast<std::size_t>(current_phase)] +=
          ThreadCpuSeconds() - cpu_started;
    }
  });
}

// α of every function: the ridge solve on its example increments (in double).
void NativeEngine::Impl::Solve() {
  const long n = options.example_points;
  const auto P = static_cast<std::size_t>(examples.padded);
  auto gat = [&](int j, std::size_t p, int c) { return static_cast<double>(g_examples[(j * P + p) * kOut + c]); };
  alpha.assign(static_cast<std::size_t>(functions) * k, 0.0);
  gram_lu.clear();
  for (int b = 0; b < functions; ++b) {
    Eigen::MatrixXd a = Eigen::MatrixXd::Zero(k, k);
    Eigen::VectorXd f = Eigen::VectorXd::Zero(k);
    for (long i = 0; i < n; ++i) {
      const std::size_t p = static_cast<std::size_t>(b * n + i);
      for (int c = 0; c < kOut; ++c) {
        for (int j = 0; j < k; ++j) {
          const double gj = gat(j, p, c);
          f(j) += gj * examples.y[p * kOut + c];
          for (int l = 0; l <= j; ++l) a(j, l) += gj * gat(l, p, c);
        }
      }
    }
    for (int j = 0; j < k; ++j) {
      for (int l = 0; l < j; ++l) a(l, j) = a(j, l);
    }
    a /= static_cast<double>(n);
    f /= static_cast<double>(n);
    a.diagonal().array() += options.model.ridge_lambda;
    gram_lu.emplace_back(a);
    const Eigen::VectorXd solution = gram_lu.back().solve(f);
    if (!solution.allFinite()) {
      throw TrainingError("native engine: the ridge solve of function " + std::to_string(b) +
                          " of the batch gave non-finite coefficients (basis increments or Gram matrix not finite)");
    }
    for (int j = 0; j < k; ++j) alpha[static_cast<std::size_t>(b) * k + j] = solution(j);
  }
}

// The loaded query tile after the forward pass of every basis (w.gtile): the loss, the
// dL/dG of each basis (w.dgtile: α_j dL/dpred) and this worker's part of dL/dα.
// A neural ODE: the prediction is G itself.
void NativeEngine::Impl::QueryLoss(Worker& w, long /*first*/) {
  const bool fe = config.kind == models::ModelKind::kFunctionEncoder;
  const double scale = 2.0 / (static_cast<double>(queries.count) * kOut);
  for (auto& d : w.dgtile) std::fill(d.begin(), d.end(), 0.0f);
  for (int r = 0; r < tile; ++r) {
    const int b = w.function[static_cast<std::size_t>(r)];
    if (b < 0) continue;  // padding
    const double* a = fe ? alpha.data() + static_cast<std::size_t>(b) * k : nullptr;
    for (int c = 0; c < kOut; ++c) {
      const std::size_t i = static_cast<std::size_t>(r) * kOut + c;
      double pred = 0.0;
      for (int j = 0; j < k; ++j) pred += (fe ? a[j] : 1.0) * w.gtile[j][i];
      const double e = pred - w.y[i];
      const double wc = weights[static_cast<std::size_t>(c)];
      w.loss += wc * e * e;
      const double dpred = scale * wc * e;
      for (int j = 0; j < k; ++j) {
        w.dgtile[j][i] = static_cast<float>((fe ? a[j] : 1.0) * dpred);
        if (fe) w.dalpha[static_cast<std::size_t>(b) * k + j] += dpred * w.gtile[j][i];
      }
    }
  }
}

// dL/dG of the example points through the solve: v = A⁻¹ dL/dα, then
// (v_j r − α_j Σ_l v_l G_l)/n with r the residual of the example fit.
void NativeEngine::Impl::ExampleGradients() {
  const long n = options.example_points;
  const auto P = static_cast<std::size_t>(examples.padded);
  std::fill(dg_examples.begin(), dg_examples.end(), 0.0f);
  for (int b = 0; b < functions; ++b) {
    Eigen::VectorXd dalpha = Eigen::VectorXd::Zero(k);
    for (const auto& w : workers) {
      for (int j = 0; j < k; ++j) dalpha(j) += w.dalpha[static_cast<std::size_t>(b) * k + j];
    }
    const Eigen::VectorXd v = gram_lu[static_cast<std::size_t>(b)].solve(dalpha);
    const double* a = alpha.data() + static_cast<std::size_t>(b) * k;
    for (long i = 0; i < n; ++i) {
      const std::size_t p = static_cast<std::size_t>(b * n + i);
      for (int c = 0; c < kOut; ++c) {
        double pred = 0.0, vg = 0.0;
        for (int j = 0; j < k; ++j) {
          const double g = g_examples[(j * P + p) * kOut + c];
          pred += a[j] * g;
          vg += v(j) * g;
        }
        const double r = examples.y[p * kOut + c] - pred;
        for (int j = 0; j < k; ++j) {
          dg_examples[(j * P + p) * kOut + c] = static_cast<float>((v(j) * r - a[j] * vg) / static_cast<double>(n));
        }
      }
    }
  }
}

NativeEngine::NativeEngine(const TrainerOptions& options, int tile_rows) {
  std::string error;
  if (!options.IsValid(&error)) throw std::invalid_argument(error);
  if (options.loss.horizon_steps > 1) {
    throw TrainingError("the native training engine supports only the one-step loss: loss.horizon_steps = " +
                        std::to_string(options.loss.horizon_steps) + " needs engine: libtorch");
  }
  impl_ = std::make_unique<Impl>(options, tile_rows);
}

NativeEngine::~NativeEngine() {
  if (impl_->profile) impl_->PrintProfile();
}

int NativeEngine::num_tensors() const { return static_cast<int>(impl_->params.size()); }

std::vector<long> NativeEngine::TensorSizes(int tensor) const {
  const int l = tensor / 2;
  const long in = impl_->widths[l], out = impl_->widths[l + 1];
  return tensor % 2 == 0 ? std::vector<long>{impl_->k, in, out} : std::vector<long>{impl_->k, 1, out};
}
std::vector<float>& NativeEngine::parameter(int tensor) { return impl_->params.at(static_cast<std::size_t>(tensor)); }
const std::vector<float>& NativeEngine::parameter(int tensor) const {
  return impl_->params.at(static_cast<std::size_t>(tensor));
}
const std::vector<float>& NativeEngine::gradient(int tensor) const {
  return impl_->grads.at(static_cast<std::size_t>(tensor));
}
long NativeEngine::adam_step() const { return impl_->adam_step; }
void NativeEngine::set_adam_step(long step) { impl_->adam_step = step; }
std::vector<float>& NativeEngine::exp_avg(int tensor) { return impl_->m1.at(static_cast<std::size_t>(tensor)); }
std::vector<float>& NativeEngine::exp_avg_sq(int tensor) { return impl_->m2.at(static_cast<std::size_t>(tensor)); }
int NativeEngine::num_threads() const { return static_cast<int>(impl_->workers.size()); }
int NativeEngine::tile_rows() const { return impl_->tile; }
std::vector<std::string> NativeEngine::MatmulImplementations() const { return impl_->impl_info; }

double NativeEngine::LossAndGradients(const float* batch, int functions, int points) {
  Impl& e = *impl_;
  const bool fe = e.config.kind == models::ModelKind::kFunctionEncoder;
  if (functions < 1 || points < 1 || (fe && points <= e.options.example_points)) {
    throw std::invalid_argument("NativeEngine::LossAndGradients: " + std::to_string(functions) + " functions x " +
                                std::to_string(points) + " points (FE needs more than example_points = " +
                                std::to_string(e.options.example_points) + " per function)");
  }
  const int n = fe ? e.options.example_points : 0;
  e.functions = functions;
  if (e.profile && e.profiled_steps == 0) e.ResetProfile();  // leave the first (warm-up) step out
  Impl::PhaseTimer phase(e, kPhaseFill);
  e.RoundWeights();
  // Split the rows into example and query sets, each padded to whole tiles.
  auto fill = [&](Impl::PointSet& set, int first_row, int rows_per_function) {
    set.count = static_cast<long>(functions) * rows_per_function;
    set.padded = (set.count + e.tile - 1) / e.tile * e.tile;
    set.x0.assign(static_cast<std::size_t>(set.padded) * kIn, 0.0f);
    set.dt.assign(static_cast<std::size_t>(set.padded), 0.0f);
    set.y.assign(static_cast<std::size_t>(set.padded) * kOut, 0.0f);
    set.function.assign(static_cast<std::size_t>(set.padded), -1);
    long p = 0;
    for (int b = 0; b < functions; ++b) {
      for (int i = 0; i < rows_per_function; ++i, ++p) {
        const float* row = batch + (static_cast<long>(b) * points + first_row + i) * kPackedColumns;
        float* x = set.x0.data() + p * kIn;
        // pose invariance: the networks see [0, 0, 0, vx, vy, wz]
        for (int c = 3; c < 8; ++c) x[c] = row[c];
        set.dt[static_cast<std::size_t>(p)] = row[8];
        for (int c = 0; c < kOut; ++c) set.y[static_cast<std::size_t>(p) * kOut + c] = row[9 + c];
        set.function[static_cast<std::size_t>(p)] = b;
      }
    }
  };
  fill(e.examples, 0, n);
  fill(e.queries, n, points - n);
  for (auto& w : e.workers) {
    for (auto& grad : w.grads) std::fill(grad.begin(), grad.end(), 0.0f);
    std::fill(w.dwt.begin(), w.dwt.end(), 0.0f);
    w.loss = 0.0;
    w.dalpha.assign(static_cast<std::size_t>(functions) * e.k, 0.0);
  }
  const int example_tiles = static_cast<int>(e.examples.tiles(e.tile));
  const auto Pe = static_cast<std::size_t>(e.examples.padded);
  const auto tile_values = static_cast<std::size_t>(e.tile) * kOut;
  if (fe) {
    // Pass 1: the example increments, for the solve.
    phase.Next(kPhasePass1);
    e.g_examples.assign(static_cast<std::size_t>(e.k) * Pe * kOut, 0.0f);
    e.dg_examples.assign(e.g_examples.size(), 0.0f);
    e.ForEachItem(example_tiles * e.k, [&](Impl::Worker& w, int item) {
      const int j = item / example_tiles;
      const long first = static_cast<long>(item % example_tiles) * e.tile;
      e.LoadTile(w, e.examples, first);
      e.Forward(w, j, 0);
      std::memcpy(e.g_examples.data() + (j * Pe + static_cast<std::size_t>(first)) * kOut, w.gsum.data(),
                  sizeof(float) * tile_values);
    });
    phase.Next(kPhaseSolve);
    e.Solve();
  }
  phase.Next(kPhaseQuery);
  // Pass 2: per query tile, every basis forward (activations kept), the loss, backward.
  e.ForEachItem(static_cast<int>(e.queries.tiles(e.tile)), [&](Impl::Worker& w, int item) {
    const long first = static_cast<long>(item) * e.tile;
    e.LoadTile(w, e.queries, first);
    for (int j = 0; j < e.k; ++j) {
      e.Forward(w, j, j);
      std::copy(w.gsum.begin(), w.gsum.end(), w.gtile[static_cast<std::size_t>(j)].begin());
    }
    e.QueryLoss(w, first);
    for (int j = 0; j < e.k; ++j) {
      std::copy(w.dgtile[static_cast<std::size_t>(j)].begin(), w.dgtile[static_cast<std::size_t>(j)].end(), w.dg.begin());
      e.Backward(w, j, j);
    }
  });
  if (fe) {
    // Pass 3: the example points again (forward recomputed: they are ~1/11 of the
    // points), backward from their gradient through the solve.
    phase.Next(kPhaseExampleGrad);
    e.ExampleGradients();
    phase.Next(kPhasePass3);
    e.ForEachItem(example_tiles * e.k, [&](Impl::Worker& w, int item) {
      const int j = item / example_tiles;
      const long first = static_cast<long>(item % example_tiles) * e.tile;
      e.LoadTile(w, e.examples, first);
      e.Forward(w, j, 0);
      std::memcpy(w.dg.data(), e.dg_examples.data() + (j * Pe + static_cast<std::size_t>(first)) * kOut,
                  sizeof(float) * tile_values);
      e.Backward(w, j, 0);
    });
  }
  phase.Next(kPhaseReduce);
  for (std::size_t t = 0; t < e.params.size(); ++t) {
    auto& total = e.grads[t];
    std::copy(e.workers[0].grads[t].begin(), e.workers[0].grads[t].end(), total.begin());
    for (std::size_t wi = 1; wi < e.workers.size(); ++wi) {
      const auto& part = e.workers[wi].grads[t];
      for (std::size_t i = 0; i < total.size(); ++i) total[i] += part[i];
    }
  }
  {
    // The last layer's weight gradient from the workers' dWᵀ, summed in worker order.
    const int in = e.widths[e.layers - 1];
    auto& total = e.grads[static_cast<std::size_t>(2 * (e.layers - 1))];
    for (int j = 0; j < e.k; ++j) {
      for (int i = 0; i < in; ++i) {
        for (int o = 0; o < kOut; ++o) {
          const std::size_t from = (static_cast<std::size_t>(j) * kOut + o) * in + i;
          float sum = e.workers[0].dwt[from];
          for (std::size_t wi = 1; wi < e.workers.size(); ++wi) sum += e.workers[wi].dwt[from];
          total[(static_cast<std::size_t>(j) * in + i) * kOut + o] = sum;
        }
      }
    }
  }
  phase.Stop();
  ++e.profiled_steps;
  double loss = 0.0;
  for (const auto& w : e.workers) loss += w.loss;
  loss /= static_cast<double>(e.queries.count) * kOut;
  if (!std::isfinite(loss)) {
    std::ostringstream message;
    message << "native engine: the training loss is " << (std::isnan(loss) ? std::string("NaN") : std::to_string(loss));
    throw TrainingError(message.str());
  }
  return loss;
}

double NativeEngine::ClipGradients(double max_norm) {
  // As clip_grad_norm_: the 2-norm of the per-tensor 2-norms, one float coefficient for all.
  Impl::PhaseTimer phase(*impl_, kPhaseClip);
  double sum = 0.0;
  for (const auto& grad : impl_->grads) {
    double s = 0.0;
    for (const float v : grad) s += static_cast<double>(v) * v;
    const auto norm = static_cast<float>(std::sqrt(s));
    sum += static_cast<double>(norm) * norm;
  }
  const auto total = static_cast<float>(std::sqrt(sum));
  const float coef = std::min(1.0f, static_cast<float>(max_norm / (static_cast<double>(total) + 1e-6)));
  if (coef < 1.0f) {
    for (auto& grad : impl_->grads) {
      for (float& v : grad) v *= coef;
    }
  }
  return total;
}

void NativeEngine::AdamStep() {
  Impl& e = *impl_;
  constexpr double kBeta1 = 0.9, kBeta2 = 0.999, kEps = 1e-8;
  Impl::PhaseTimer phase(e, kPhaseAdam);
  ++e.adam_step;
  const double bias1 = 1.0 - std::pow(kBeta1, static_cast<double>(e.adam_step));
  const double bias2 = 1.0 - std::pow(kBeta2, static_cast<double>(e.adam_step));
  const auto step_size = static_cast<float>(e.options.learning_rate / bias1);
  const auto sqrt_bias2 = static_cast<float>(std::sqrt(bias2));
  const auto b1 = static_cast<float>(kBeta1), b2 = static_cast<float>(kBeta2);
  const auto one_minus_b1 = static_cast<float>(1.0 - kBeta1), one_minus_b2 = static_cast<float>(1.0 - kBeta2);
  const auto eps = static_cast<float>(kEps);
  for (std::size_t t = 0; t < e.params.size(); ++t) {
    float* p = e.params[t].data();
    const float* g = e.grads[t].data();
    float* m = e.m1[t].data();
    float* v = e.m2[t].data();
    const std::size_t n = e.params[t].size();
    for (std::size_t i = 0; i < n; ++i) {
      m[i] = m[i] * b1 + one_minus_b1 * g[i];
      v[i] = v[i] * b2 + one_minus_b2 * (g[i] * g[i]);
      const float denom = std::sqrt(v[i]) / sqrt_bias2 + eps;
      p[i] = p[i] - step_size * (m[i] / denom);
    }
  }
}

models::BasisSet NativeEngine::Export() const {
  const Impl& e = *impl_;
  std::vector<models::MlpWeights> bases(static_cast<std::size_t>(e.k));
  for (int j = 0; j < e.k; ++j) {
    auto& mlp = bases[static_cast<std::size_t>(j)];
    mlp.activation = e.config.activation;
    for (int l = 0; l < e.layers; ++l) {
      const int in = e.widths[l], out = e.widths[l + 1];
      const float* w = e.params[static_cast<std::size_t>(2 * l)].data() + static_cast<std::ptrdiff_t>(j) * in * out;
      const float* b = e.params[static_cast<std::size_t>(2 * l + 1)].data() + static_cast<std::ptrdiff_t>(j) * out;
      models::DenseLayer layer;
      layer.weight.resize(out, in);  // [out, in]
      for (int o = 0; o < out; ++o) {
        for (int i = 0; i < in; ++i) layer.weight(o, i) = w[i * out + o];
      }
      layer.bias = Eigen::Map<const Eigen::VectorXf>(b, out);
      mlp.layers.push_back(std::move(layer));
    }
  }
  return models::BasisSet(e.config, std::move(bases));
}

double NativeEngine::MinimalFlopsPerStep(int functions, int points) const {
  const Impl& e = *impl_;
  double per_eval = 0.0;  // multiply-adds of one MLP forward
  for (int l = 0; l < e.layers; ++l) per_eval += static_cast<double>(e.widths[l]) * e.widths[l + 1];
  const double evals = static_cast<double>(functions) * points * e.k * e.stages;
  // forward + backward weights + backward data (no input gradient at the first layer of stage 0)
  const double first = static_cast<double>(e.widths[0]) * e.widths[1];
  return 2.0 * (3.0 * per_eval * evals - first * static_cast<double>(functions) * points * e.k);
}

double NativeEngine::FlopsPerStep(int functions, int points) const {
  const Impl& e = *impl_;
  const long n = e.config.kind == models::ModelKind::kFunctionEncoder ? e.options.example_points : 0;
  auto padded = [&](long rows) { return static_cast<double>((rows + e.tile - 1) / e.tile * e.tile); };
  const double pe = padded(static_cast<long>(functions) * n), pq = padded(static_cast<long>(functions) * (points - n));
  double per_eval = 0.0;
  for (int l = 0; l < e.layers; ++l) per_eval += static_cast<double>(e.widths[l]) * e.widths[l + 1];
  const double first = static_cast<double>(e.widths[0]) * e.widths[1];
  // Examples: forward twice (the solve, then again for the backward pass); queries: once.
  const double rows_fwd = (2.0 * pe + pq) * e.k * e.stages, rows_bwd = (pe + pq) * e.k * e.stages;
  return 2.0 * (per_eval * rows_fwd + 2.0 * per_eval * rows_bwd - first * (pe + pq) * e.k);
}

}  // namespace terrafe::train
