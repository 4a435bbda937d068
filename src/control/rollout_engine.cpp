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

#include "terrafe/models/model_config.h"

namespace terrafe::control {
namespace {

using dnnl::memory;
using DataType = memory::data_type;

constexpr int kIn = models::ModelConfig::kInputDim;    // [s (6), u (2)]
constexpr int kOut = models::ModelConfig::kOutputDim;  // ds/dt (6)
constexpr int kSplitK = 4 * kIn;                        // the split-bf16 input layer's K

// ---------------------------------------------------------------------------------------
// OpenMP thread count of the calling thread. oneDNN (Debian: OpenMP runtime) splits each
// primitive over omp_get_max_threads() of the thread that executes it; libgomp is already
// loaded as oneDNN's dependency, so it is reached without linking OpenMP ourselves.
class OmpControl {
 public:
  OmpControl() {
#if DNNL_CPU_THREADING_RUNTIME == DNNL_RUNTIME_OMP
    set_ = reinterpret_cast<void (*)(int)>(dlsym(RTLD_DEFAULT, "omp_set_num_threads"));
    get_ = reinterpret_cast<int (*)()>(dlsym(RTLD_DEFAULT, "omp_get_max_threads"));
#endif
  }
  int Get() const { return get_ != nullptr ? get_() : 1; }
  void Set(int n) const {
    if (set_ != nullptr) set_(n);
  }

 private:
  void (*set_)(int) = nullptr;
  int (*get_)() = nullptr;
};

// Restores the calling thread's OpenMP thread count on scope exit.
class ScopedOmpThreads {
 public:
  ScopedOmpThreads(const OmpControl& omp, int n) : omp_(omp), saved_(omp.Get()) {
    if (saved_ != n) omp_.Set(n);
  }
  ~ScopedOmpThreads() {
    if (omp_.Get() != saved_) omp_.Set(saved_);
  }
  ScopedOmpThreads(const ScopedOmpThreads&) = delete;
  ScopedOmpThreads& operator=(const ScopedOmpThreads&) = delete;

 private:
  const OmpControl& omp_;
  int saved_;
};

int AvailableCores() {
  cpu_set_t set;
  CPU_ZERO(&set);
  if (sched_getaffinity(0, sizeof(set), &set) == 0) return std::max(1, CPU_COUNT(&set));
  return std::max(1u, std::thread::hardware_concurrency());
}

// ---------------------------------------------------------------------------------------
// 64-byte aligned raw storage that oneDNN memory objects wrap.
struct FreeDeleter {
  void operator()(void* p) const { std::free(p); }
};
using AlignedBytes = std::unique_ptr<std::byte, FreeDeleter>;

AlignedBytes AllocateAligned(std::size_t bytes) {
  const std::size_t rounded = (std::max<std::size_t>(bytes, 1) + 63) / 64 * 64;
  void* p = std::aligned_alloc(64, rounded);
  if (p == nullptr) throw std::bad_alloc();
  std::memset(p, 0, rounded);
  return AlignedBytes(static_cast<std::byte*>(p));
}

// fp32 -> bf16, round to nearest even, NaN kept NaN.
std::uint16_t ToBf16Scalar(float f) {
  std::uint32_t u;
  std::memcpy(&u, &f, sizeof(u));
  if ((u & 0x7fffffffu) > 0x7f800000u) return static_cast<std::uint16_t>((u >> 16) | 0x40u);
  u += 0x7fffu + ((u >> 16) & 1u);
  return static_cast<std::uint16_t>(u >> 16);
}

__attribute__((target("avx512f,avx512bw,avx512vl,avx512bf16"))) void ToBf16Avx512(const float* src, std::uint16_t* dst,
                                                                                  std::size_t n) {
  std::size_t i = 0;
  for (; i + 16 <= n; i += 16) {
    const __m256bh packed = _mm512_cvtneps_pbh(_mm512_loadu_ps(src + i));
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(dst + i), reinterpret_cast<const __m256i&>(packed));
  }
  for (; i < n; ++i) dst[i] = ToBf16Scalar(src[i]);
}

void ToBf16(const float* src, std::uint16_t* dst, std::size_t n, bool avx512bf16) {
  if (avx512bf16) {
    ToBf16Avx512(src, dst, n);
    return;
  }
  for (std::size_t i = 0; i < n; ++i) dst[i] = ToBf16Scalar(src[i]);
}

// The K = 8 input layer, hand-vectorised: out[r] = relu(b + W x[r]) for the stage
// inputs x [rows][8], written as fp32 or bf16 for the oneDNN layers that follow (fuses
// the activation and the bf16 conversion; oneDNN's matmul at K = 8 runs far below peak
// and bf16 would need an extra pass over its output). For each block of 16 outputs the
// 8 weight columns stay in registers while the rows stream through.
// wt: [8][width] (W transposed), b: [width]. ReLU as max(0, a) keeps NaN (vmaxps returns
// its second operand when either is NaN).
template <bool kBf16Out>
__attribute__((target("avx512f,avx512bw,avx512vl,avx512bf16"))) void InputLayerAvx512(const float* x, int rows,
                                                                                      const float* wt, const float* b,
                                                                                      int width, void* out) {
  const __m512 zero = _mm512_setzero_ps();
  for (int o = 0; o < width; o += 16) {
    const int left = width - o;
    const auto mask = static_cast<__mmask16>(left >= 16 ? 0xffffu : (1u << left) - 1u);
    const __m512 bias = _mm512_maskz_loadu_ps(mask, b + o);
    __m512 w[kIn];
    for (int c = 0; c < kIn; ++c) w[c] = _mm512_maskz_loadu_ps(mask, wt + static_cast<std::ptrdiff_t>(c) * width + o);
    for (int r = 0; r < rows; ++r) {
      const float* xr = x + static_cast<std::ptrdiff_t>(r) * kIn;
      // Two accumulation chains to hide the FMA latency.
      __m512 a0 = _mm512_fmadd_ps(_mm512_set1_ps(xr[0]), w[0], bias);
      __m512 a1 = _mm512_mul_ps(_mm512_set1_ps(xr[1]), w[1]);
      a0 = _mm512_fmadd_ps(_mm512_set1_ps(xr[2]), w[2], a0);
      a1 = _mm512_fmadd_ps(_mm512_set1_ps(xr[3]), w[3], a1);
      a0 = _mm512_fmadd_ps(_mm512_set1_ps(xr[4]), w[4], a0);
      a1 = _mm512_fmadd_ps(_mm512_set1_ps(xr[5]), w[5], a1);
      a0 = _mm512_fmadd_ps(_mm512_set1_ps(xr[6]), w[6], a0);
      a1 = _mm512_fmadd_ps(_mm512_set1_ps(xr[7]), w[7], a1);
      const __m512 h = _mm512_maskz_max_ps(static_cast<__mmask16>(0xffff), zero, _mm512_add_ps(a0, a1));
      const std::ptrdiff_t at = static_cast<std::ptrdiff_t>(r) * width + o;
      if constexpr (kBf16Out) {
        const __m256bh packed = _mm512_cvtneps_pbh(h);
        _mm256_mask_storeu_epi16(static_cast<std::uint16_t*>(out) + at, mask, reinterpret_cast<const __m256i&>(packed));
      } else {
        _mm512_mask_storeu_ps(static_cast<float*>(out) + at, mask, h);
      }
    }
  }
}

// Rows of 8 floats -> rows of 32 bf16 [hi(8) lo(8) hi(8) lo(8)], hi = bf16(x),
// lo = bf16(x − hi): the split input of the AMX input layer (rows must be even-padded:
// the buffers hold capacity rows rounded up to 2).
__attribute__((target("avx512f,avx512bw,avx512vl,avx512bf16"))) void SplitBf16Rows(const float* x, int rows,
                                                                                   std::uint16_t* z) {
  for (int r = 0; r < rows; r += 2) {
    const __mmask16 mask = static_cast<__mmask16>(r + 1 < rows ? 0xffffu : 0x00ffu);
    const __m512 v = _mm512_maskz_loadu_ps(mask, x + static_cast<std::ptrdiff_t>(r) * kIn);
    const __m256bh hi = _mm512_cvtneps_pbh(v);
    // The maskz forms (all lanes) avoid GCC's maybe-uninitialized false positive.
    const __mmask16 all = 0xffffu;
    const __m512 hi_f = _mm512_castsi512_ps(
        _mm512_maskz_slli_epi32(all, _mm512_maskz_cvtepu16_epi32(all, reinterpret_cast<const __m256i&>(hi)), 16));
    const __m256bh lo = _mm512_cvtneps_pbh(_mm512_sub_ps(v, hi_f));
    const __m256i h = reinterpret_cast<const __m256i&>(hi), l = reinterpret_cast<const __m256i&>(lo);
    for (int q = 0; q < 2 && r + q < rows; ++q) {
      const __m128i hq = q == 0 ? _mm256_castsi256_si128(h) : _mm256_extracti128_si256(h, 1);
      const __m128i lq = q == 0 ? _mm256_castsi256_si128(l) : _mm256_extracti128_si256(l, 1);
      auto* row = reinterpret_cast<__m128i*>(z + static_cast<std::ptrdiff_t>(r + q) * 32);
      _mm_storeu_si128(row + 0, hq);
      _mm_storeu_si128(row + 1, lq);
      _mm_storeu_si128(row + 2, hq);
      _mm_storeu_si128(row + 3, lq);
    }
  }
}

// A float rounded to bf16 (nearest even) and back, for the weight split.
float RoundToBf16(float f) {
  std::uint32_t u = 0;
  std::memcpy(&u, &f, sizeof(u));
  u += 0x7fffu + ((u >> 16) & 1u);
  u &= 0xffff0000u;
  float out = 0.0f;
  std::memcpy(&out, &u, sizeof(out));
  return out;
}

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

// One model input row [0, 0, 0, vx, vy, wz, v, w] from a state s [6] and a command u [2];
// returns false when any used value is non-finite.
inline bool FillModelInput(const float* s, const float* u, float* x) {
  x[0] = x[1] = x[2] = 0.0f;
  x[3] = s[3];
  x[4] = s[4];
  x[5] = s[5];
  x[6] = u[0];
  x[7] = u[1];
  return std::isfinite(s[3] + s[4] + s[5] + u[0] + u[1]);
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
  if (precision != Precision::kFp32 && precision != Precision::kBf16) return fail("precision is not fp32 or bf16");
  if (threading != Threading::kPartitionSamples && threading != Threading::kOneDnnOpenMp) {
    return fail("threading is not a known mode");
  }
  return true;
}

std::string ToString(Precision precision) { return precision == Precision::kBf16 ? "bf16" : "fp32"; }

Precision ParsePrecision(const std::string& name) {
  if (name == "fp32") return Precision::kFp32;
  if (name == "bf16") return Precision::kBf16;
  throw std::invalid_argument("unknown precision '" + name + "' (accepted: fp32, bf16)");
}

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
  };

  Impl(const models::BasisSet& b, const RolloutEngineOptions& o) : bases(b), options(o) {}
  ~Impl() { StopThreads(); }

  void Build();
  void BuildWorkers();
  PrimitiveSet& SetFor(Worker& worker, int rows);
  PrimitiveSet MakeSet(Worker& worker, int rows);
  const PackedLayer& PackedFor(int layer, const memory::desc& desc);
  void Run(const Job& job);
  void RunChunk(int w, const Job& job);
  void Forward(Worker& worker, PrimitiveSet& set, int basis, const float* k_prev, float coef);
  void Step(Worker& worker, PrimitiveSet& set, float dt);
  void PoisonNonFinite(Worker& worker, int rows);
  void StopThreads();
  std::pair<int, int> Chunk(int w, int samples) const;

  models::BasisSet bases;
  RolloutEngineOptions options;
  OmpControl omp;
  bool bf16 = false;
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

  std::vector<std::thread> pool;
  std::atomic<std::uint64_t> generation{0};
  std::atomic<int> pending{0};
  std::atomic<bool> stopping{false};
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
  avx512bf16 = __builtin_cpu_supports("avx512bf16");
  num_stages = config.integrator == models::Integrator::kEuler ? 1 : 4;
  // Until SetCoefficients: 1/k each (the mean of the bases, as ReferenceNeuralRollout),
  // so a forgotten call never rolls out a zero model. A neural ODE's one basis has weight 1.
  alpha.assign(static_cast<std::size_t>(k), 1.0f / static_cast<float>(k));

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

  engine = dnnl::engine(dnnl::engine::kind::cpu, 0);
  packed.resize(shapes.size());
  bias.resize(shapes.size());
  for (std::size_t l = 0; l < shapes.size(); ++l) {
    const memory::desc desc({1, shapes[l].out}, DataType::f32, memory::format_tag::ab);
    for (int j = 0; j < k; ++j) {
      const auto& b = bases.bases()[static_cast<std::size_t>(j)].layers[l].bias;
      bias[l].emplace_back(desc, engine, const_cast<float*>(b.data()));
    }
  }
  BuildWorkers();
  // Build the primitives for the configured batch now, so that construction fails
  // (not the first rollout) when oneDNN offers only a reference implementation.
  for (int w = 0; w < num_workers; ++w) {
    const auto [begin, end] = Chunk(w, options.max_samples);
    if (end > begin) SetFor(workers[static_cast<std::size_t>(w)], end - begin);
  }

  for (int w = 1; w < num_workers; ++w) {
    pool.emplace_back([this, w] {
      omp.Set(omp_threads_per_worker);
      std::uint64_t seen = 0;
      for (;;) {
        generation.wait(seen, std::memory_order_acquire);
        seen = generation.load(std::memory_order_acquire);
        if (stopping.load(std::memory_order_acquire)) return;
        RunChunk(w, job);
        if (pending.fetch_sub(1, std::memory_order_acq_rel) == 1) pending.notify_all();
      }
    });
  }
}

void NeuralRolloutEngine::Impl::BuildWorkers() {
  const int capacity = (options.max_samples + num_workers - 1) / num_workers;
  const std::size_t act_bytes = bf16 ? sizeof(std::uint16_t) : sizeof(float);
  const auto rows = static_cast<std::size_t>(capacity);
  workers.resize(static_cast<std::size_t>(num_workers));
  for (Worker& worker : workers) {
    worker.capacity = capacity;
    worker.stream = dnnl::stream(engine);
    worker.in0 = AllocateAligned(rows * kIn * sizeof(float));
    worker.in = AllocateAligned(rows * kIn * sizeof(float));
    worker.tmp = AllocateAligned(bf16 ? rows * static_cast<std::size_t>(shapes[0].out) * sizeof(float) : 0);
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
  for (int j = 0; j < k; ++j) {
    const auto& w = bases.bases()[static_cast<std::size_t>(j)].layers[static_cast<std::size_t>(layer)].weight;
    memory source(plain, engine, const_cast<float*>(w.data()));
    if (split) {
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
  for (int l = 0; l < L; ++l) {
    const LayerShape& shape = shapes[static_cast<std::size_t>(l)];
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
                               : (l == 0 && bf16 && !amx_input ? static_cast<void*>(worker.tmp.get())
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
    if (bf16) {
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
  }
  for (std::size_t l = 1; l < L; ++l) Execute(set.layers[l], worker.stream, set.args[j * L + l].data());
}

// acc = Σ_j α_j G_j for the model-frame inputs already in in0 (one integrator step).
void NeuralRolloutEngine::Impl::Step(Worker& worker, PrimitiveSet& set, float dt) {
  const int n = set.rows * kOut;
  float* kout = reinterpret_cast<float*>(worker.kout.get());
  float* ksum = reinterpret_cast<float*>(worker.ksum.get());
  float* acc = reinterpret_cast<float*>(worker.acc.get());
  std::fill(acc, acc + n, 0.0f);
  const float half = 0.5f * dt;
  for (int j = 0; j < k; ++j) {
    const float a = alpha[static_cast<std::size_t>(j)];
    if (num_stages == 1) {
      Forward(worker, set, j, nullptr, 0.0f);
      const float w = a * dt;
      for (int i = 0; i < n; ++i) acc[i] += w * kout[i];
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
    const float w = a * dt / 6.0f;
    for (int i = 0; i < n; ++i) acc[i] += w * (ksum[i] + kout[i]);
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
      Step(worker, set, task.dt);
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
  ScopedOmpThreads scoped(omp, omp_threads_per_worker);
  job = task;
  if (num_workers > 1) {
    pending.store(num_workers - 1, std::memory_order_release);
    generation.fetch_add(1, std::memory_order_acq_rel);
    generation.notify_all();
  }
  RunChunk(0, job);
  if (num_workers > 1) {
    for (int p = pending.load(std::memory_order_acquire); p != 0; p = pending.load(std::memory_order_acquire)) {
      pending.wait(p, std::memory_order_acquire);
    }
  }
  for (Worker& worker : workers) {
    if (worker.error) {
      std::exception_ptr error = worker.error;
      worker.error = nullptr;
      std::rethrow_exception(error);
    }
  }
}

void NeuralRolloutEngine::Impl::StopThreads() {
  if (pool.empty()) return;
  stopping.store(true, std::memory_order_release);
  generation.fetch_add(1, std::memory_order_acq_rel);
  generation.notify_all();
  for (std::thread& t : pool) t.join();
  pool.clear();
}

// ---------------------------------------------------------------------------------------
NeuralRolloutEngine::NeuralRolloutEngine(const models::BasisSet& bases, const RolloutEngineOptions& options)
    : impl_(std::make_unique<Impl>(bases, options)) {
  impl_->Build();
}

NeuralRolloutEngine::~NeuralRolloutEngine() = default;

std::string NeuralRolloutEngine::name() const {
  const auto& config = impl_->bases.config();
  return (config.kind == models::ModelKind::kNeuralOde ? "node" : "fe") + std::string("-engine(k=") +
         std::to_string(impl_->k) + ", " + ToString(impl_->options.precision) + ")";
}

void NeuralRolloutEngine::SetCoefficients(std::span<const double> coefficients) {
  if (impl_->bases.config().kind == models::ModelKind::kNeuralOde) return;
  if (static_cast<int>(coefficients.size()) != impl_->k) {
    throw std::invalid_argument("NeuralRolloutEngine::SetCoefficients: expected " + std::to_string(impl_->k) +
                                " coefficients, got " + std::to_string(coefficients.size()));
  }
  for (std::size_t j = 0; j < coefficients.size(); ++j) {
    if (!std::isfinite(coefficients[j])) {
      throw std::invalid_argument("NeuralRolloutEngine::SetCoefficients: coefficient " + std::to_string(j) +
                                  " is not finite");
    }
  }
  for (std::size_t j = 0; j < coefficients.size(); ++j) impl_->alpha[j] = static_cast<float>(coefficients[j]);
}

void NeuralRolloutEngine::Rollout(const StateArray& x0, std::span<const float> controls, int num_samples, int horizon,
                                  float dt, std::span<float> states) {
  const int max = impl_->options.max_samples;
  if (num_samples < 1 || num_samples > max) {
    throw std::invalid_argument("NeuralRolloutEngine::Rollout: num_samples must be in [1, " + std::to_string(max) +
                                "] (max_samples), got " + std::to_string(num_samples));
  }
  if (horizon < 0) throw std::invalid_argument("NeuralRolloutEngine::Rollout: horizon must be >= 0");
  if (!(dt > 0.0f) || !std::isfinite(dt)) {
    throw std::invalid_argument("NeuralRolloutEngine::Rollout: dt must be finite and > 0, got " + std::to_string(dt));
  }
  const auto K = static_cast<std::size_t>(num_samples), T = static_cast<std::size_t>(horizon);
  if (controls.size() != K * T * kCommandDim || states.size() != K * (T + 1) * kStateDim) {
    throw std::invalid_argument("NeuralRolloutEngine::Rollout: expected controls of " +
                                std::to_string(K * T * kCommandDim) + " and states of " +
                                std::to_string(K * (T + 1) * kStateDim) + " floats, got " +
                                std::to_string(controls.size()) + " and " + std::to_string(states.size()));
  }
  for (std::size_t s = 0; s < K; ++s) {
    for (int m = 0; m < kStateDim; ++m)
      states[s * (T + 1) * kStateDim + static_cast<std::size_t>(m)] =
          static_cast<float>(x0[static_cast<std::size_t>(m)]);
  }
  if (horizon == 0) return;
  Impl::Job task;
  task.controls = controls.data();
  task.states = states.data();
  task.samples = num_samples;
  task.horizon = horizon;
  task.dt = dt;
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
      info += " terrafe:avx512_fused";
      continue;
    }
    if (l == 0 && impl_->amx_input) info += " split-bf16 K=32";
    for (const std::string& impl : seen) info += " " + impl;
  }
  return info;
}

int NeuralRolloutEngine::num_bases() const { return impl_->k; }
const RolloutEngineOptions& NeuralRolloutEngine::options() const { return impl_->options; }
int NeuralRolloutEngine::num_threads() const { return impl_->threads; }

double NeuralRolloutEngine::MatmulFlops(int num_samples, int horizon) const {
  double per_forward = 0.0;
  for (const auto& shape : impl_->shapes) per_forward += 2.0 * shape.in * shape.out;
  return per_forward * impl_->num_stages * impl_->k * static_cast<double>(num_samples) * horizon;
}

}  // namespace terrafe::control
