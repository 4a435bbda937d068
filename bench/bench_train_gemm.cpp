// Single-thread microbenchmark of the native training engine's hidden-layer bf16 matmuls
// (a tile of T = 256 points through an [in, out] layer), oneDNN (the engine's primitives:
// the same descriptors, post-ops and user scratchpad) against the hand AVX-512 kernels of
// src/train/native/bf16_gemm.h:
//   forward        Y [T, out] = bf16(ReLU(X [T, in] · W [in, out] + b))
//   backward data  dX [T, in] = dA [T, out] · Wᵀ                      (fp32 out)
//   backward wts   dW [in, out] += Xᵀ · dA                             (fp32, accumulated;
//                  the hand kernel's per-tile pair packing of X and dA is inside the timing)
// and the same three for the last layer (out = 6): k = X W + b (fp32), dX = dk Wᵀ and the
// transposed dWᵀ [6, in] += dkᵀ X (as the engine computes them).
// Counters: GFLOP/s (2·T·in·out per call) and the fraction of one core's bf16 peak
// (measured clock × 2 pipes × 16 lanes × 2 pairs × 2 FLOP). Run with
//   bench_train_gemm --benchmark_repetitions=15 --benchmark_report_aggregates_only=true
// (the median, min (time) and max (GFLOP/s) of the repetitions are reported).
#include <benchmark/benchmark.h>
#include <dlfcn.h>

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <ctime>
#include <oneapi/dnnl/dnnl.hpp>
#include <vector>

#include "native/bf16_gemm.h"
#include "terrafe/core/rng.h"

namespace {

using dnnl::memory;
using Tag = memory::format_tag;
using DataType = memory::data_type;
namespace gemm = terrafe::train::bf16_gemm;

constexpr int kTile = 256;

double ThreadCpuSeconds() {
  timespec t{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

// The core clock (GHz) from a dependent imul chain (3 cycles each) over thread CPU time.
double ClockGhz() {
  static const double ghz = [] {
    std::uint64_t x = 3;
    double best = 0.0;
    for (int trial = 0; trial < 3; ++trial) {
      const double start = ThreadCpuSeconds();
      for (long i = 0; i < 2000000; ++i) {
        asm volatile(
            "imul %0, %0\n\timul %0, %0\n\timul %0, %0\n\timul %0, %0\n\timul %0, %0\n\t"
            "imul %0, %0\n\timul %0, %0\n\timul %0, %0\n\timul %0, %0\n\timul %0, %0"
            : "+r"(x));
      }
      const double seconds = ThreadCpuSeconds() - start;
      if (seconds > 0) best = std::max(best, 3.0 * 10 * 2000000 / seconds * 1e-9);
    }
    return best;
  }();
  return ghz;
}

std::uint16_t ToBf16(float f) {
  std::uint32_t u;
  std::memcpy(&u, &f, sizeof(u));
  u += 0x7fffu + ((u >> 16) & 1u);
  return static_cast<std::uint16_t>(u >> 16);
}

std::vector<std::uint16_t> RandomBf16(std::size_t n, std::uint64_t seed, double scale) {
  terrafe::Rng rng(seed);
  std::vector<std::uint16_t> v(n);
  for (auto& x : v) x = ToBf16(static_cast<float>(rng.Uniform(-scale, scale)));
  return v;
}

// The hidden layer's three products, then the last layer's (N = 6: k = H W + b in fp32,
// dH = dk Wᵀ, dWᵀ += dkᵀ H as the engine computes it).
enum Product { kForward, kBackwardData, kBackwardWeights, kLastForward, kLastBackwardData, kLastBackwardWeights };
bool LastLayer(Product p) { return p >= kLastForward; }

struct Operands {
  int in, out;
  std::vector<std::uint16_t> x, w, da;  // [T, in], [in, out], [T, out]
  std::vector<float> bias, y32, dx, dw;
  std::vector<std::uint16_t> y16;
  Operands(int in_, int out_)
      : in(in_), out(out_), x(RandomBf16(static_cast<std::size_t>(kTile) * in_, 1, 1.0)),
        w(RandomBf16(static_cast<std::size_t>(in_) * out_, 2, 0.1)),
        da(RandomBf16(static_cast<std::size_t>(kTile) * out_, 3, 0.01)), bias(static_cast<std::size_t>(out_), 0.01f),
        y32(static_cast<std::size_t>(kTile) * out_), dx(static_cast<std::size_t>(kTile) * in_),
        dw(static_cast<std::size_t>(in_) * out_, 0.0f), y16(static_cast<std::size_t>(kTile) * out_) {}
};

void SetCounters(benchmark::State& state, int in, int out) {
  const double flops = 2.0 * kTile * in * out;
  state.counters["GFLOP/s"] = benchmark::Counter(flops * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
  // One core's bf16 peak in GFLOP/s: clock × 2 vdpbf16ps pipes × 16 lanes × 2 pairs × 2.
  state.counters["bf16 peak %"] = benchmark::Counter(flops * 1e-9 * 100.0 / (ClockGhz() * 128.0),
                                                     benchmark::Counter::kIsIterationInvariantRate);
}

// args: product, width (in = width; out = width, or 6 for the last layer), operand sets:
// the calls cycle over that many separate sets of operands (1: everything stays in L1/L2,
// as a kernel alone; 8: ≈ 3 MB of operands for the width 128, the scale of what a worker
// of the engine touches between two uses of one basis' activations in the query pass).
void BM_OneDnn(benchmark::State& state) {
  // One thread, as each engine worker runs its primitives (Debian's oneDNN: OpenMP).
  if (auto* set = reinterpret_cast<void (*)(int)>(dlsym(RTLD_DEFAULT, "omp_set_num_threads"))) set(1);
  const auto product = static_cast<Product>(state.range(0));
  const int in = static_cast<int>(state.range(1)), out = LastLayer(product) ? 6 : in;
  const auto sets = static_cast<std::size_t>(state.range(2));
  std::vector<Operands> ops;
  ops.reserve(sets);
  for (std::size_t i = 0; i < sets; ++i) ops.emplace_back(in, out);
  dnnl::engine engine(dnnl::engine::kind::cpu, 0);
  dnnl::stream stream(engine);
  const memory::dim T = kTile;
  dnnl::primitive_attr attr;
  attr.set_scratchpad_mode(dnnl::scratchpad_mode::user);
  dnnl::post_ops post;
  memory::desc src, wei, dst;
  const memory::desc bias({1, out}, DataType::f32, Tag::ab);
  const bool forward = product == kForward || product == kLastForward;
  switch (product) {
    case kLastForward:
      src = memory::desc({T, in}, DataType::bf16, Tag::ab);
      wei = memory::desc({in, out}, DataType::bf16, Tag::ab);
      dst = memory::desc({T, out}, DataType::f32, Tag::ab);
      break;
    case kLastBackwardWeights:
      post.append_sum(1.0f);
      src = memory::desc({out, T}, DataType::bf16, Tag::ba);
      wei = memory::desc({T, in}, DataType::bf16, Tag::ab);
      dst = memory::desc({out, in}, DataType::f32, Tag::ab);
      break;
    case kForward:
      post.append_eltwise(1.0f, dnnl::algorithm::eltwise_relu, 0.0f, 0.0f);
      src = memory::desc({T, in}, DataType::bf16, Tag::ab);
      wei = memory::desc({in, out}, DataType::bf16, Tag::ab);
      dst = memory::desc({T, out}, DataType::bf16, Tag::ab);
      break;
    case kBackwardData:
    case kLastBackwardData:
      src = memory::desc({T, out}, DataType::bf16, Tag::ab);
      wei = memory::desc({out, in}, DataType::bf16, Tag::ba);
      dst = memory::desc({T, in}, DataType::f32, Tag::ab);
      break;
    case kBackwardWeights:
      post.append_sum(1.0f);
      src = memory::desc({in, T}, DataType::bf16, Tag::ba);
      wei = memory::desc({T, out}, DataType::bf16, Tag::ab);
      dst = memory::desc({in, out}, DataType::f32, Tag::ab);
      break;
  }
  attr.set_post_ops(post);
  const auto desc = forward ? dnnl::matmul::desc(src, wei, bias, dst) : dnnl::matmul::desc(src, wei, dst);
  dnnl::matmul::primitive_desc pd(desc, attr, engine);
  dnnl::matmul matmul(pd);
  std::vector<std::uint8_t> scratch(std::max<std::size_t>(1, pd.scratchpad_desc().get_size()));
  memory scratch_mem(pd.scratchpad_desc(), engine, scratch.data());
  std::vector<memory> keep;  // the memory objects behind the argument lists
  std::vector<std::vector<dnnl_exec_arg_t>> args(sets);
  for (std::size_t i = 0; i < sets; ++i) {
    Operands& op = ops[i];
    void *s_ptr = nullptr, *w_ptr = nullptr, *d_ptr = nullptr;
    switch (product) {
      case kForward: s_ptr = op.x.data(); w_ptr = op.w.data(); d_ptr = op.y16.data(); break;
      case kLastForward: s_ptr = op.x.data(); w_ptr = op.w.data(); d_ptr = op.y32.data(); break;
      case kLastBackwardWeights: s_ptr = op.da.data(); w_ptr = op.x.data(); d_ptr = op.dw.data(); break;
      case kBackwardData:
      case kLastBackwardData: s_ptr = op.da.data(); w_ptr = op.w.data(); d_ptr = op.dx.data(); break;
      case kBackwardWeights: s_ptr = op.x.data(); w_ptr = op.da.data(); d_ptr = op.dw.data(); break;
    }
    keep.emplace_back(src, engine, s_ptr);
    keep.emplace_back(wei, engine, w_ptr);
    keep.emplace_back(dst, engine, d_ptr);
    keep.emplace_back(bias, engine, op.bias.data());
    const std::size_t b = keep.size() - 4;
    args[i] = {{DNNL_ARG_SRC, keep[b].get()},
               {DNNL_ARG_WEIGHTS, keep[b + 1].get()},
               {DNNL_ARG_DST, keep[b + 2].get()},
               {DNNL_ARG_SCRATCHPAD, scratch_mem.get()}};
    if (forward) args[i].push_back({DNNL_ARG_BIAS, keep[b + 3].get()});
  }
  std::size_t i = 0;
  for (auto _ : state) {
    const auto& a = args[i];
    i = i + 1 == sets ? 0 : i + 1;
    dnnl_primitive_execute(matmul.get(), stream.get(), static_cast<int>(a.size()), a.data());
    benchmark::ClobberMemory();
  }
  state.SetLabel(pd.impl_info_str());
  SetCounters(state, in, out);
}

void BM_Hand(benchmark::State& state) {
  if (!gemm::Supported()) {
    state.SkipWithError("no avx512_bf16 on this CPU");
    return;
  }
  const auto product = static_cast<Product>(state.range(0));
  const int in = static_cast<int>(state.range(1)), out = LastLayer(product) ? 6 : in;
  const auto sets = static_cast<std::size_t>(state.range(2));
  std::vector<Operands> ops;
  ops.reserve(sets);
  std::vector<std::vector<std::uint16_t>> w_packed, wt_packed;
  for (std::size_t i = 0; i < sets; ++i) {
    ops.emplace_back(in, out);
    w_packed.emplace_back(gemm::PackedSize(in, out));
    wt_packed.emplace_back(gemm::PackedSize(out, in));
    gemm::PackPairs(ops[i].w.data(), in, out, out, w_packed[i].data());
    gemm::PackPairsTransposed(ops[i].w.data(), out, in, out, wt_packed[i].data());
  }
  std::vector<std::uint16_t> x_pairs(gemm::PackedSize(kTile, in)), da_pairs(gemm::PackedSize(kTile, out));
  std::size_t i = 0;
  for (auto _ : state) {
    Operands& op = ops[i];
    const std::uint16_t* wp = w_packed[i].data();
    const std::uint16_t* wtp = wt_packed[i].data();
    i = i + 1 == sets ? 0 : i + 1;
    switch (product) {
      case kForward: {
        gemm::Output o;
        o.bf16 = op.y16.data();
        o.ldc = out;
        o.bias = op.bias.data();
        o.relu = true;
        gemm::Gemm(gemm::MatrixA::Rows(op.x.data(), in), wp, kTile, out, in, o);
        break;
      }
      case kLastForward: {
        gemm::Output o;
        o.f32 = op.y32.data();
        o.ldc = out;
        o.bias = op.bias.data();
        gemm::Gemm(gemm::MatrixA::Rows(op.x.data(), in), wp, kTile, out, in, o);
        break;
      }
      case kLastBackwardWeights: {
        // dWᵀ [6, in] += dkᵀ H: A = dkᵀ from the pair-packed dk, B = the pair-packed H.
        gemm::PackPairs(op.da.data(), kTile, out, out, da_pairs.data());
        gemm::PackPairs(op.x.data(), kTile, in, in, x_pairs.data());
        gemm::Output o;
        o.f32 = op.dw.data();
        o.ldc = in;
        o.accumulate = true;
        gemm::Gemm(gemm::MatrixA::Packed(da_pairs.data()), x_pairs.data(), out, in, kTile, o);
        break;
      }
      case kBackwardData:
      case kLastBackwardData: {
        gemm::Output o;
        o.f32 = op.dx.data();
        o.ldc = in;
        gemm::Gemm(gemm::MatrixA::Rows(op.da.data(), out), wtp, kTile, in, out, o);
        break;
      }
      case kBackwardWeights: {
        gemm::PackPairs(op.x.data(), kTile, in, in, x_pairs.data());
        gemm::PackPairs(op.da.data(), kTile, out, out, da_pairs.data());
        gemm::Output o;
        o.f32 = op.dw.data();
        o.ldc = out;
        o.accumulate = true;
        gemm::Gemm(gemm::MatrixA::Packed(x_pairs.data()), da_pairs.data(), in, out, kTile, o);
        break;
      }
    }
    benchmark::ClobberMemory();
  }
  state.SetLabel("hand avx512_bf16");
  SetCounters(state, in, out);
}

// min: the best time; max: the best GFLOP/s (the statistics apply to time and counters alike).
double Min(const std::vector<double>& v) { return *std::min_element(v.begin(), v.end()); }
double Max(const std::vector<double>& v) { return *std::max_element(v.begin(), v.end()); }

void Shapes(benchmark::internal::Benchmark* b) {
  b->ArgNames({"product", "width", "sets"});
  for (int width : {128, 362}) {
    for (int product : {kForward, kBackwardData, kBackwardWeights, kLastForward, kLastBackwardData, kLastBackwardWeights}) {
      b->Args({product, width, 1});
    }
  }
  // The hidden 128 × 128 products with operands cycled over 8 and 32 sets (out of cache).
  for (int sets : {8, 32}) {
    for (int product : {kForward, kBackwardData, kBackwardWeights}) b->Args({product, 128, sets});
  }
  b->ComputeStatistics("min", Min);
  b->ComputeStatistics("max", Max);
}

BENCHMARK(BM_OneDnn)->Apply(Shapes);
BENCHMARK(BM_Hand)->Apply(Shapes);

}  // namespace
